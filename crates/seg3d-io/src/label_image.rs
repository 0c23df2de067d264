//! Instance masks as images: one 16-bit label image for all instances
//! (`instances.png`) and one 8-bit PNG per instance.

use std::path::Path;

use image::codecs::png::PngEncoder;
use image::{DynamicImage, ImageBuffer, Luma};

use seg3d_core::CoreError;

use crate::error::{IoError, Result};
use seg3d_core::{Instance, Mask};

/// A 16-bit instance-label image: 0 is background, `i + 1` is instance `i`
/// (its position in the input).
///
/// Where masks overlap, the pixel goes to the instance with the highest
/// score, and between equal scores to the one earlier in the input (so a
/// detector's score-sorted output gives each pixel to its first mask).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InstanceLabels {
    width: u32,
    height: u32,
    labels: Vec<u16>,
}

impl InstanceLabels {
    /// Labels `width` x `height` pixels from the instances' masks (each must
    /// have that size; at most 65535 instances).
    pub fn from_instances(width: u32, height: u32, instances: &[Instance]) -> Result<InstanceLabels> {
        if instances.len() > u16::MAX as usize {
            return Err(IoError::Unrepresentable(format!(
                "{} instances, but a 16-bit label image holds at most {}",
                instances.len(),
                u16::MAX
            )));
        }
        for (i, inst) in instances.iter().enumerate() {
            let m = &inst.mask;
            if (m.width(), m.height()) != (width, height) {
                return Err(IoError::Core(CoreError::SizeMismatch {
                    what: format!("the mask of instance {i}"),
                    found: (m.width(), m.height()),
                    reference: "the label image".into(),
                    expected: (width, height),
                    hint: "give masks in the image's pixels".into(),
                }));
            }
        }
        let mut order: Vec<usize> = (0..instances.len()).collect();
        // Stable: equal scores keep input order.
        order.sort_by(|&a, &b| instances[b].score.total_cmp(&instances[a].score));
        let mut labels = vec![0u16; width as usize * height as usize];
        for i in order {
            let label = i as u16 + 1;
            for (l, &inside) in labels.iter_mut().zip(instances[i].mask.as_slice()) {
                if inside && *l == 0 {
                    *l = label;
                }
            }
        }
        Ok(InstanceLabels { width, height, labels })
    }

    /// Reads a 16-bit (or 8-bit) grey label PNG.
    pub fn from_png(path: impl AsRef<Path>) -> Result<InstanceLabels> {
        let path = path.as_ref();
        let img = crate::image_file::read_image(path, "label image")?;
        if img.color().channel_count() != 1 {
            return Err(IoError::ImageFile {
                path: path.to_path_buf(),
                message: format!("has {:?} pixels; a label image is single-channel grey", img.color()),
            });
        }
        let luma = img.to_luma16();
        let (width, height) = luma.dimensions();
        Ok(InstanceLabels { width, height, labels: luma.into_raw() })
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The label at `(u, v)`.
    pub fn get(&self, u: u32, v: u32) -> u16 {
        self.labels[v as usize * self.width as usize + u as usize]
    }

    /// All labels, row-major.
    pub fn as_slice(&self) -> &[u16] {
        &self.labels
    }

    /// Writes a 16-bit grey PNG; with `overwrite = false` an existing file
    /// is an error and is left untouched.
    pub fn write_png(&self, path: impl AsRef<Path>, overwrite: bool) -> Result<()> {
        let img = ImageBuffer::<Luma<u16>, _>::from_raw(self.width, self.height, self.labels.clone())
            .expect("one label per pixel");
        write_png(path.as_ref(), DynamicImage::ImageLuma16(img), overwrite)
    }
}

/// Writes a mask as an 8-bit grey PNG, 255 inside and 0 outside (what
/// [`Mask::from_png`] reads back); with `overwrite = false` an existing file
/// is an error and is left untouched.
pub fn write_mask_png(path: impl AsRef<Path>, mask: &Mask, overwrite: bool) -> Result<()> {
    let bytes = mask.as_slice().iter().map(|&b| if b { 255 } else { 0 }).collect();
    let img = ImageBuffer::<Luma<u8>, _>::from_raw(mask.width(), mask.height(), bytes).expect("one byte per pixel");
    write_png(path.as_ref(), DynamicImage::ImageLuma8(img), overwrite)
}

fn write_png(path: &Path, img: DynamicImage, overwrite: bool) -> Result<()> {
    crate::output_file::write_output_with(path, overwrite, |w| {
        img.write_with_encoder(PngEncoder::new(w)).map_err(std::io::Error::other)
    })
}

//! Coloured point clouds.

use crate::error::{CoreError, Result};

/// A point cloud in the camera frame (x right, y down, z forward), metres.
///
/// Points lifted from an image keep the pixel they came from, in row-major
/// order (the order Open3D's `create_from_rgbd_image` uses), so clouds can
/// be compared index by index or projected back onto the image.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    points: Vec<[f32; 3]>,
    colors: Option<Vec<[u8; 3]>>,
    pixels: Vec<[u32; 2]>,
}

impl PointCloud {
    /// A cloud from points and optional per-point RGB colours (no pixel
    /// coordinates).
    pub fn new(points: Vec<[f32; 3]>, colors: Option<Vec<[u8; 3]>>) -> Result<PointCloud> {
        if let Some(c) = &colors
            && c.len() != points.len()
        {
            return Err(CoreError::InvalidBuffer(format!(
                "{} colours for {} points; give one colour per point or none",
                c.len(),
                points.len()
            )));
        }
        Ok(PointCloud { points, colors, pixels: Vec::new() })
    }

    /// An empty cloud with room for `n` points, with colours if `colored`; filled with
    /// [`push`](Self::push) by a lifter.
    pub fn with_capacity(n: usize, colored: bool) -> PointCloud {
        PointCloud {
            points: Vec::with_capacity(n),
            colors: colored.then(|| Vec::with_capacity(n)),
            pixels: Vec::with_capacity(n),
        }
    }

    /// Appends point `p` (metres), its colour (kept only if the cloud is coloured) and the
    /// pixel `[u, v]` it was lifted from.
    #[inline(always)]
    pub fn push(&mut self, p: [f32; 3], color: Option<[u8; 3]>, pixel: [u32; 2]) {
        self.points.push(p);
        if let (Some(c), Some(col)) = (self.colors.as_mut(), color) {
            c.push(col);
        }
        self.pixels.push(pixel);
    }

    /// The same cloud with every point mapped by `f` (colours and pixels kept).
    pub(crate) fn map_points(&self, f: impl Fn([f32; 3]) -> [f32; 3]) -> PointCloud {
        PointCloud {
            points: self.points.iter().map(|&p| f(p)).collect(),
            colors: self.colors.clone(),
            pixels: self.pixels.clone(),
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The points, metres.
    pub fn points(&self) -> &[[f32; 3]] {
        &self.points
    }

    /// Per-point RGB colours, if the cloud has them.
    pub fn colors(&self) -> Option<&[[u8; 3]]> {
        self.colors.as_deref()
    }

    /// Per-point source pixel `[u, v]` (column, row); empty for clouds not
    /// lifted from an image.
    pub fn pixels(&self) -> &[[u32; 2]] {
        &self.pixels
    }
}

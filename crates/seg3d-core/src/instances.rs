//! The instances of one image: what a segmenter hands over, and what every later stage (lifting,
//! the writers, evaluation) reads, so that no stage re-derives a mask.

use crate::error::{CoreError, Result};
use crate::mask::Mask;

/// One detected object instance, as any instance segmenter reports it.
#[derive(Clone, Debug)]
pub struct Instance {
    /// The object's pixels; must have the depth image's size. A mask made
    /// with [`Mask::from_probability`] or [`Mask::with_probability`] also
    /// carries the segmenter's probabilities, for a sub-pixel outline.
    pub mask: Mask,
    /// Class label, e.g. `"cup"`.
    pub class_name: String,
    /// Detection confidence in [0, 1].
    pub score: f32,
    /// The detector's 2D box `[x0, y0, x1, y1]` in pixels, if it has one
    /// (carried into the report unchanged).
    pub bbox: Option<[f32; 4]>,
    /// The segmenter's number for the class, if it numbers its classes (a detector's label:
    /// torchvision's 1-based with background 0, detectron2's 0-based).
    pub label: Option<usize>,
}

/// All instances of one image, in the segmenter's order (highest score first for a detector), every
/// mask of the image's size: one value, as detectron2's `Instances`, that travels from the detector
/// to every writer.
#[derive(Clone, Debug)]
pub struct Instances {
    width: u32,
    height: u32,
    items: Vec<Instance>,
}

impl Instances {
    /// No instances in a `width` x `height` image.
    pub fn empty(width: u32, height: u32) -> Instances {
        Instances { width, height, items: Vec::new() }
    }

    /// `items` of a `width` x `height` image; fails if a mask has another size.
    pub fn new(width: u32, height: u32, items: Vec<Instance>) -> Result<Instances> {
        let mut all = Instances::empty(width, height);
        for item in items {
            all.push(item)?;
        }
        Ok(all)
    }

    /// Appends `item`; fails if its mask is not of the image's size.
    pub fn push(&mut self, item: Instance) -> Result<()> {
        let found = (item.mask.width(), item.mask.height());
        if found != (self.width, self.height) {
            return Err(CoreError::SizeMismatch {
                what: format!("the mask of instance {} ({})", self.items.len(), item.class_name),
                found,
                reference: "the image".to_string(),
                expected: (self.width, self.height),
                hint: "paste every mask into the full image".to_string(),
            });
        }
        self.items.push(item);
        Ok(())
    }

    /// The image's `(width, height)`.
    pub fn image_size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The instances, in order.
    pub fn as_slice(&self) -> &[Instance] {
        &self.items
    }

    /// Keeps the instances for which `keep` is true, in order.
    pub fn retain(&mut self, keep: impl FnMut(&Instance) -> bool) {
        self.items.retain(keep);
    }
}

/// The instances read as a slice (indexing, `len`, `iter`), as a `Vec` reads; only
/// [`Instances::push`] adds to them, so every mask keeps the image's size.
impl std::ops::Deref for Instances {
    type Target = [Instance];

    fn deref(&self) -> &[Instance] {
        &self.items
    }
}

impl<'a> IntoIterator for &'a Instances {
    type Item = &'a Instance;
    type IntoIter = std::slice::Iter<'a, Instance>;

    fn into_iter(self) -> Self::IntoIter {
        self.items.iter()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn instance(w: u32, h: u32) -> Instance {
        Instance {
            mask: Mask::from_fn(w, h, |u, _| u == 0),
            class_name: "cup".into(),
            score: 0.9,
            bbox: None,
            label: None,
        }
    }

    #[test]
    fn every_mask_has_the_image_size() {
        let all = Instances::new(4, 3, vec![instance(4, 3), instance(4, 3)]).unwrap();
        assert_eq!((all.len(), all.image_size()), (2, (4, 3)));
        let e = Instances::new(4, 3, vec![instance(4, 3), instance(3, 4)]).unwrap_err();
        let text = e.to_string();
        assert!(text.contains("the mask of instance 1 (cup) is 3x4 but the image is 4x3"), "{text}");
    }
}

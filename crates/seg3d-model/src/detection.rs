//! What the model returns: per detection the box, score, label, class name and mask.

use serde::Serialize;

/// A mask pasted into the image, stored as the probability patch covering its box region
/// (pixels outside the patch have probability 0).
#[derive(Debug, Clone, PartialEq)]
pub struct InstanceMask {
    /// Image size `[h, w]`.
    pub image_size: [usize; 2],
    /// Top-left corner of the patch `[x0, y0]`.
    pub origin: [usize; 2],
    /// Patch size `[h, w]`.
    pub size: [usize; 2],
    /// Probabilities, row-major, `size[0] * size[1]`.
    pub probs: Vec<f32>,
    /// Probability threshold of the mask.
    pub threshold: f32,
    /// Whether a pixel exactly at the threshold belongs to the mask (detectron2 `>=`) or not
    /// (torchvision users' `> 0.5`).
    pub inclusive: bool,
}

impl InstanceMask {
    /// A mask with no pixel (its box lies outside an image of `image_size = [h, w]`).
    pub fn empty(image_size: [usize; 2], threshold: f32, inclusive: bool) -> InstanceMask {
        InstanceMask { image_size, origin: [0, 0], size: [0, 0], probs: Vec::new(), threshold, inclusive }
    }

    /// Probability at pixel `(x, y)` of the image.
    pub fn prob(&self, x: usize, y: usize) -> f32 {
        let [x0, y0] = self.origin;
        if x < x0 || y < y0 || x >= x0 + self.size[1] || y >= y0 + self.size[0] {
            return 0.0;
        }
        self.probs[(y - y0) * self.size[1] + (x - x0)]
    }

    /// The full-size probability map, row-major.
    pub fn full_probs(&self) -> Vec<f32> {
        let [h, w] = self.image_size;
        let mut out = vec![0.0f32; h * w];
        let [x0, y0] = self.origin;
        for (r, row) in self.probs.chunks_exact(self.size[1].max(1)).enumerate() {
            let d = (y0 + r) * w + x0;
            out[d..d + row.len()].copy_from_slice(row);
        }
        out
    }

    /// Whether probability `p` is inside the mask.
    pub fn contains(&self, p: f32) -> bool {
        if self.inclusive { p >= self.threshold } else { p > self.threshold }
    }

    /// The full-size binary mask, row-major.
    pub fn binary(&self) -> Vec<bool> {
        self.full_probs().into_iter().map(|p| self.contains(p)).collect()
    }

    /// Number of mask pixels.
    pub fn area(&self) -> usize {
        self.probs.iter().filter(|&&p| self.contains(p)).count()
    }
}

/// One detected instance, in original image coordinates.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Detection {
    /// Box `[x0, y0, x1, y1]` in pixels.
    pub bbox: [f32; 4],
    /// Class probability.
    pub score: f32,
    /// Class id as the model numbers it (torchvision: 1-based with background 0; detectron2:
    /// 0-based foreground).
    pub label: usize,
    /// Class name.
    pub class_name: String,
    /// The mask.
    #[serde(skip)]
    pub mask: InstanceMask,
}

//! What the model returns: per detection the box, score, label, class name and mask.

use seg3d_core::{CoreError, Instance, Instances, Mask, ProbabilityMap};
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

/// The detections of one `width` x `height` image in seg3d's vocabulary: each mask pasted into
/// the image once, carrying the model's probabilities (the object's outline is then the 0.5
/// crossing at sub-pixel precision, not pixel edges) and the binary mask exactly as the model
/// thresholds it (`InstanceMask::contains`), with the box, score, label and class name.
pub fn as_instances(detections: &[Detection], width: u32, height: u32) -> Result<Instances, CoreError> {
    let mut instances = Instances::empty(width, height);
    for d in detections {
        let probs = d.mask.full_probs();
        let binary = probs.iter().map(|&p| d.mask.contains(p)).collect();
        instances.push(Instance {
            mask: Mask::new(width, height, binary)?.with_probability(ProbabilityMap::new(width, height, probs)?)?,
            class_name: d.class_name.clone(),
            score: d.score,
            bbox: Some(d.bbox),
            label: Some(d.label),
        })?;
    }
    Ok(instances)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instances_carry_the_pasted_mask_its_probabilities_and_the_label() {
        // A 2x2 patch at (1, 1) of a 4x3 image; detectron2's inclusive 0.5 threshold.
        let mask = InstanceMask {
            image_size: [3, 4],
            origin: [1, 1],
            size: [2, 2],
            probs: vec![0.2, 0.5, 0.9, 0.49],
            threshold: 0.5,
            inclusive: true,
        };
        let d = Detection { bbox: [1.0, 1.0, 3.0, 3.0], score: 0.8, label: 7, class_name: "cup".into(), mask };
        let all = as_instances(std::slice::from_ref(&d), 4, 3).unwrap();
        assert_eq!((all.len(), all.image_size()), (1, (4, 3)));
        let inst = &all[0];
        assert_eq!((inst.label, inst.bbox, inst.class_name.as_str()), (Some(7), Some([1.0, 1.0, 3.0, 3.0]), "cup"));
        let inside: Vec<(u32, u32)> =
            (0..3).flat_map(|v| (0..4).map(move |u| (u, v))).filter(|&(u, v)| inst.mask.get(u, v)).collect();
        assert_eq!(inside, [(2, 1), (1, 2)], "p >= 0.5 inside the patch, nothing outside it");
        assert_eq!(inst.mask.probability().unwrap().get(2, 2), 0.49);
        assert_eq!(inst.mask.count(), d.mask.area());
        // A mask of another size than the image is refused, not pasted.
        assert!(as_instances(&[d], 5, 3).is_err());
    }
}

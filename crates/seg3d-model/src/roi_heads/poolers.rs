//! Multi-scale RoI pooling: assigns each box to a pyramid level by its size and runs RoIAlign
//! there (torchvision `MultiScaleRoIAlign` + `LevelMapper`, detectron2 `ROIPooler` +
//! `assign_boxes_to_levels`).

use burn::tensor::Tensor;
use rayon::prelude::*;

use crate::backbone::{FeatureMap, FeatureMaps};
use crate::config::Flavour;
use crate::host_device::to_device;
use crate::layers::host_sampling::Taps;
use crate::layers::roi_align::{RoiAlignParams, push_roi_taps, restore_order, roi_align};

/// Canonical box size and level of the level mapping (both flavours).
const CANONICAL_SIZE: f32 = 224.0;
const CANONICAL_LEVEL: f32 = 4.0;

/// The pyramid level index (0 = p2) of each box, over levels p2..p5.
pub fn assign_levels(flavour: Flavour, boxes: &[[f32; 4]], k_min: i32, k_max: i32) -> Vec<usize> {
    boxes
        .iter()
        .map(|b| {
            let s = ((b[2] - b[0]) * (b[3] - b[1])).sqrt();
            let lvl = match flavour {
                // torchvision: floor(lvl0 + log2(s / s0) + eps), eps = 1e-6
                Flavour::Torchvision => (CANONICAL_LEVEL + (s / CANONICAL_SIZE).log2() + 1e-6f32).floor(),
                // detectron2: floor(canonical_level + log2(s / canonical_size + 1e-8))
                Flavour::Detectron2 => (CANONICAL_LEVEL + (s / CANONICAL_SIZE + 1e-8f32).log2()).floor(),
            };
            // NaN (empty boxes) clamps to the lowest level, as torch.clamp + int cast do.
            let lvl = if lvl.is_nan() { k_min as f32 } else { lvl.clamp(k_min as f32, k_max as f32) };
            (lvl as i32 - k_min) as usize
        })
        .collect()
}

/// The levels the box and mask poolers read.
pub const ROI_IN_FEATURES: [&str; 4] = ["p2", "p3", "p4", "p5"];

/// Multi-scale RoIAlign over [`ROI_IN_FEATURES`] with one head's settings.
#[derive(Debug, Clone)]
pub struct RoiPooler {
    flavour: Flavour,
    /// Output side.
    pub output: usize,
    sampling_ratio: usize,
    aligned: bool,
}

impl RoiPooler {
    /// A pooler of `output x output` bins.
    pub fn new(flavour: Flavour, output: usize, sampling_ratio: usize, aligned: bool) -> RoiPooler {
        RoiPooler { flavour, output, sampling_ratio, aligned }
    }

    /// Pools `boxes` (resized-image coordinates of an image `image_h` high before padding),
    /// returning `[R, C, P, P]` in box order. torchvision infers each level's scale from its
    /// height over `image_h`, rounded to a power of two; detectron2 takes 1 / stride.
    ///
    /// On the CPU backends every box's bins are computed on the host straight into its place
    /// in one channel-last buffer (`[R, P, P, C]` in memory, returned as the `[R, C, P, P]`
    /// view of it): no per-level tensors to concatenate and reorder, and the box head reads
    /// the rows as they are (see `BoxHead`). The values are those of the per-level path.
    pub fn forward(&self, features: &FeatureMaps, boxes: &[[f32; 4]], image_h: usize) -> Tensor<4> {
        let levels = features.select(&ROI_IN_FEATURES);
        let scales: Vec<f32> = levels
            .iter()
            .map(|l| match self.flavour {
                Flavour::Torchvision => {
                    let approx = l.tensor.dims()[2] as f32 / image_h as f32;
                    2f32.powf(approx.log2().round())
                }
                Flavour::Detectron2 => 1.0 / l.stride as f32,
            })
            .collect();
        let k_min = (-scales[0].log2()).round() as i32;
        let k_max = (-scales[scales.len() - 1].log2()).round() as i32;
        let assignment = assign_levels(self.flavour, boxes, k_min, k_max);
        let params = |li: usize| RoiAlignParams {
            output: self.output,
            spatial_scale: scales[li],
            sampling_ratio: self.sampling_ratio,
            aligned: self.aligned,
        };
        match self.forward_host(&levels, boxes, &assignment, &params) {
            Some(pooled) => pooled,
            None => Self::forward_levels(&levels, boxes, &assignment, &params),
        }
    }

    /// [`Self::forward`] level by level: each level's boxes pooled together, concatenated, put
    /// back in box order.
    fn forward_levels(
        levels: &[&FeatureMap],
        boxes: &[[f32; 4]],
        assignment: &[usize],
        params: &dyn Fn(usize) -> RoiAlignParams,
    ) -> Tensor<4> {
        let mut outputs = Vec::new();
        let mut order = Vec::with_capacity(boxes.len());
        for (li, level) in levels.iter().enumerate() {
            let members: Vec<usize> = (0..boxes.len()).filter(|&i| assignment[i] == li).collect();
            if members.is_empty() {
                continue;
            }
            let level_boxes: Vec<[f32; 4]> = members.iter().map(|&i| boxes[i]).collect();
            outputs.push(roi_align(&level.tensor, level.host(), &level_boxes, &params(li)));
            order.extend(members);
        }
        restore_order(Tensor::cat(outputs, 0), &order)
    }

    /// [`Self::forward`] on the host: `None` where a level has no host window (the GPU) or its
    /// window does not cover its boxes' taps, or there are no boxes.
    fn forward_host(
        &self,
        levels: &[&FeatureMap],
        boxes: &[[f32; 4]],
        assignment: &[usize],
        params: &dyn Fn(usize) -> RoiAlignParams,
    ) -> Option<Tensor<4>> {
        let first = levels.first()?;
        let c = first.tensor.dims()[1];
        if boxes.is_empty() || levels.iter().any(|l| l.tensor.dims()[1] != c) {
            return None;
        }
        // Each level's taps, its boxes in box order; each box's level and place among them.
        let mut taps: Vec<Taps> = (0..levels.len()).map(|_| Taps::new()).collect();
        let mut place = Vec::with_capacity(boxes.len());
        let mut counts = vec![0usize; levels.len()];
        for (b, &li) in boxes.iter().zip(assignment) {
            let [_, _, h, w] = levels[li].tensor.dims();
            push_roi_taps(&mut taps[li], *b, h, w, &params(li));
            place.push((li, counts[li]));
            counts[li] += 1;
        }
        let mut windows = Vec::with_capacity(levels.len());
        for (level, t) in levels.iter().zip(&taps) {
            let window = level.host().filter(|w| t.outputs() == 0 || w.covers(t))?;
            windows.push(window);
        }
        let bins = self.output * self.output;
        let mut rows = vec![0f32; boxes.len() * bins * c];
        rows.par_chunks_mut(bins * c).zip(&place).for_each(|(out, &(li, j))| {
            windows[li].apply_rows(&taps[li], j * bins, out);
        });
        let p = self.output;
        Some(to_device(rows, [boxes.len(), p, p, c], &first.tensor.device()).permute([0, 3, 1, 2]))
    }
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Device, Distribution};

    use super::*;
    use crate::backbone::PYRAMID_LEVELS;
    use crate::host_device::floats;

    /// The host pooler gives, bit for bit, what pooling level by level gives (each level's
    /// boxes together, concatenated, reordered), for boxes on every level, in mixed order, one
    /// reaching past the map; and the generic path is what the GPU runs.
    #[test]
    fn the_host_pooler_equals_pooling_level_by_level() {
        let device = Device::flex();
        let (c, image) = (5, [512usize, 768usize]);
        let maps: Vec<Tensor<4>> = PYRAMID_LEVELS
            .iter()
            .map(|&(_, s)| Tensor::random([1, c, image[0] / s, image[1] / s], Distribution::Normal(0.0, 1.0), &device))
            .collect();
        let features = FeatureMaps::new(&PYRAMID_LEVELS, maps);
        // Sides about 500, 30, 250, 120, 60 and 20: p5, p2, p4, p3, p2, p2; one past the image.
        let boxes = [
            [3.0, 4.0, 520.0, 500.0],
            [10.0, 12.0, 40.0, 42.0],
            [100.0, 50.0, 350.0, 300.0],
            [50.5, 30.25, 170.0, 150.0],
            [730.0, 480.0, 790.0, 540.0],
            [5.0, 60.0, 25.0, 80.0],
        ];
        for flavour in [Flavour::Torchvision, Flavour::Detectron2] {
            let pooler = RoiPooler::new(flavour, 7, 2, flavour == Flavour::Detectron2);
            let host = pooler.forward(&features, &boxes, image[0]);
            let levels = features.select(&ROI_IN_FEATURES);
            let scales: Vec<f32> = levels.iter().map(|l| 1.0 / l.stride as f32).collect();
            let assignment = assign_levels(flavour, &boxes, 2, 5);
            assert!(assignment.iter().collect::<std::collections::BTreeSet<_>>().len() >= 3, "{assignment:?}");
            let params = |li: usize| RoiAlignParams {
                output: 7,
                spatial_scale: scales[li],
                sampling_ratio: 2,
                aligned: flavour == Flavour::Detectron2,
            };
            // `forward` takes the host path on flex (it would fall back to the levels silently).
            let direct = pooler.forward_host(&levels, &boxes, &assignment, &params).expect("flex pools on the host");
            let by_level = RoiPooler::forward_levels(&levels, &boxes, &assignment, &params);
            assert_eq!(host.dims(), [boxes.len(), c, 7, 7]);
            let (h, d) = (floats(host.clone()).unwrap(), floats(direct).unwrap());
            assert_eq!(h.len(), d.len(), "{flavour:?}: the host path's length");
            assert!(h.iter().zip(&d).all(|(x, y)| x.to_bits() == y.to_bits()), "{flavour:?}: forward is the host path");
            let (a, b) = (floats(host).unwrap(), floats(by_level).unwrap());
            assert_eq!(a.len(), b.len(), "{flavour:?}: the levels path's length");
            assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()), "{flavour:?}");
        }
    }
}

//! The PointRend mask head (detectron2 `PointRendMaskHead` with a `ConvFCHead`-style coarse
//! head, `mask_head.py`), inference only. Every step runs on the device but the choice of the
//! points (and, on the CPU backends, the subdivision's bookkeeping):
//!
//! 1. coarse head: p2 point-sampled on a regular grid inside each box, 2x2 stride-2 conv,
//!    fully connected layers, coarse logits `[D, K, 7, 7]`;
//! 2. subdivision: the point head on the regular `init` grid gives the first logits; each
//!    further step upsamples 2x (bilinear), takes the most uncertain points (smallest
//!    |logit| of the predicted class, [`get_uncertain_point_coords_on_grid`]), runs the point
//!    head there and writes the results back. The choice of the points is a host step: on the
//!    CPU backends the logits grid lives on the host and is ranked where it lies, on the others
//!    it is read back; the top-k is taken on the host (see [`crate::layers::top_k`] for why),
//!    the indices go back up.
//!
//! Only the predicted class's channel is refined: detectron2 upsamples and scatters all K
//! channels, but nothing reads the others (uncertainty and the output use the predicted class),
//! so the result for that channel is identical and K times cheaper. Likewise the point head's
//! predictor computes that class only (bit for bit the same logits), unless the steps are
//! traced, when every class's logits are kept.
//! Implicit PointRend is not implemented. Names below the mask head's scope:
//! `coarse_head.{reduce_channel_dim_conv, reduce_spatial_dim_conv, coarse_mask_fc{i},
//! prediction}`, `point_head.*` ([`StandardPointHead`]).

use std::borrow::Cow;

use burn::module::Module;
use burn::tensor::module::interpolate;
use burn::tensor::ops::{IndexingUpdateOp, InterpolateMode, InterpolateOptions};
use burn::tensor::{Device, Int, Tensor};

use super::point_features::{
    boxes_window, fine_features, get_uncertain_point_coords_on_grid, point_feature_rows, regular_grid,
};
use super::point_head::{PointLogits, StandardPointHead, own_class};
use crate::backbone::FeatureMaps;
use crate::config::{ModelConfig, PointRendConfig};
use crate::error::{ModelError, Result};
use crate::host_device::{self, index_tensor, to_device};
use crate::layers::conv::{Conv2dLayer, ConvSpec};
use crate::layers::host_sampling::on_host;
use crate::layers::linear::LinearLayer;
use crate::layers::upsample::upsample_2x_bilinear;
use crate::roi_heads::mask_head::mask_classes;
use crate::weights::WeightScope;

/// The feature map both heads sample.
const IN_FEATURE: &str = "p2";

/// The tensors of one subdivision step, kept on the device (for the parity tests).
#[derive(Debug, Clone)]
pub struct StepTrace {
    /// Flat indices into the step's grid, `[D, P]`.
    pub point_indices: Tensor<2, Int>,
    /// Box-normalised `(x, y)` of the points, `[D, P, 2]`.
    pub point_coords: Tensor<3>,
    /// Point head output, all classes, `[D, K, P]`.
    pub point_logits: Tensor<3>,
    /// Predicted-class logits grid after the step, `[D, 1, S, S]`.
    pub logits: Tensor<4>,
}

/// What the PointRend head computed.
#[derive(Debug, Clone)]
pub struct PointRendOutput {
    /// p2 on the regular grid of each box, `[D, C, G, G]`.
    pub coarse_features: Tensor<4>,
    /// Coarse logits, `[D, K, 7, 7]`.
    pub coarse_logits: Tensor<4>,
    /// Final predicted-class logits, `[D, 1, S, S]`.
    pub logits: Tensor<4>,
    /// Per-step tensors, when traced.
    pub steps: Vec<StepTrace>,
}

/// The predicted-class logits of every detection on the current step's `S x S` grid: on the
/// host for the CPU backends (each step's upsampling, uncertainty and write-back are then a pass
/// or two over host memory, the maps split across threads), else `[D, 1, S, S]` on the device.
enum LogitsGrid {
    /// `D` row-major `side x side` maps.
    Host { values: Vec<f32>, maps: usize, side: usize },
    /// `[D, 1, S, S]` (boxed: a `Tensor` is a large value).
    Device(Box<Tensor<4>>),
}

impl LogitsGrid {
    /// The grid of `logits [D, 1, S, S]`, read to the host on the CPU backends.
    fn new(logits: Tensor<4>) -> Result<Self> {
        let [maps, _, side, _] = logits.dims();
        Ok(if on_host(&logits.device()) {
            LogitsGrid::Host { values: host_device::floats(logits)?, maps, side }
        } else {
            LogitsGrid::Device(Box::new(logits))
        })
    }

    fn side(&self) -> usize {
        match self {
            LogitsGrid::Host { side, .. } => *side,
            LogitsGrid::Device(t) => t.dims()[2],
        }
    }

    /// Upsampled 2x, bilinear, `align_corners = false` (detectron2's `interpolate`).
    fn upsampled(self) -> Self {
        match self {
            LogitsGrid::Host { values, maps, side } => {
                LogitsGrid::Host { values: upsample_2x_bilinear(&values, maps, side), maps, side: 2 * side }
            }
            LogitsGrid::Device(t) => {
                let side = 2 * t.dims()[2];
                let options = InterpolateOptions::new(InterpolateMode::Bilinear)
                    .with_align_corners(false)
                    .with_output_size([side, side]);
                LogitsGrid::Device(Box::new(interpolate(*t, options)))
            }
        }
    }

    /// The logits of every cell, `D` rows of `S * S`, on the host: the grid itself on the CPU
    /// backends (no copy), else read back.
    fn host_values(&self) -> Result<Cow<'_, [f32]>> {
        match self {
            LogitsGrid::Host { values, .. } => Ok(Cow::Borrowed(values)),
            LogitsGrid::Device(t) => {
                let [d, _, s, _] = t.dims();
                Ok(Cow::Owned(host_device::floats((**t).clone().reshape([d, s * s]))?))
            }
        }
    }

    /// The grid with cells `chosen` (`D` rows of `P` flat indices) set to `values [D, 1, P]`.
    fn assign(self, chosen: &[i64], values: Tensor<3>) -> Result<Self> {
        let [d, _, p] = values.dims();
        match self {
            LogitsGrid::Host { values: mut values_host, maps, side } => {
                let new = host_device::floats(values)?;
                for (i, (&cell, v)) in chosen.iter().zip(new).enumerate() {
                    values_host[(i / p) * side * side + cell as usize] = v;
                }
                Ok(LogitsGrid::Host { values: values_host, maps, side })
            }
            LogitsGrid::Device(t) => {
                let [_, _, s, _] = t.dims();
                let idx = index_tensor(chosen.to_vec(), &values.device()).reshape([d, 1, p]);
                let t = t.reshape([d, 1, s * s]).scatter(2, idx, values, IndexingUpdateOp::Assign);
                Ok(LogitsGrid::Device(Box::new(t.reshape([d, 1, s, s]))))
            }
        }
    }

    /// [`Self::tensor`], consuming the grid.
    fn into_tensor(self, device: &Device) -> Tensor<4> {
        match self {
            LogitsGrid::Host { values, maps, side } => to_device(values, [maps, 1, side, side], device),
            LogitsGrid::Device(t) => *t,
        }
    }

    /// The grid as `[D, 1, S, S]` on `device`.
    fn tensor(&self, device: &Device) -> Tensor<4> {
        match self {
            LogitsGrid::Host { values, maps, side } => to_device(values.clone(), [*maps, 1, *side, *side], device),
            LogitsGrid::Device(t) => (**t).clone(),
        }
    }
}

/// detectron2 `_init_point_head`: start at the coarse side and double while four times the
/// square still fits in the point budget, one step fewer per doubling.
pub fn subdivision_schedule(pr: &PointRendConfig) -> (usize, usize) {
    let mut res = pr.coarse_output_side;
    let mut steps = pr.subdivision_steps;
    while 4 * res * res <= pr.subdivision_num_points && steps > 0 {
        res *= 2;
        steps -= 1;
    }
    (res, steps)
}

/// The coarse head: optional 1x1 channel reduction, 2x2 stride-2 conv, fully connected layers
/// and the coarse prediction.
#[derive(Module, Debug)]
pub struct CoarseMaskHead {
    reduce_channel: Option<Conv2dLayer>,
    reduce_spatial: Conv2dLayer,
    fcs: Vec<LinearLayer>,
    prediction: LinearLayer,
    classes: usize,
    side: usize,
}

impl CoarseMaskHead {
    fn load(w: &WeightScope<'_>, pr: &PointRendConfig, c: usize, k: usize, device: &Device) -> Result<Self> {
        let mut in_ch = c;
        let reduce_channel = if c > pr.coarse_conv_dim {
            let l = Conv2dLayer::load(
                &w.pp("reduce_channel_dim_conv"),
                ConvSpec::same(c, pr.coarse_conv_dim, 1, 1),
                device,
            )?;
            in_ch = pr.coarse_conv_dim;
            Some(l)
        } else {
            None
        };
        let reduce_spatial = Conv2dLayer::load(
            &w.pp("reduce_spatial_dim_conv"),
            ConvSpec { in_channels: in_ch, out_channels: pr.coarse_conv_dim, kernel: 2, stride: 2, padding: 0 },
            device,
        )?;
        let side = pr.coarse_pooler_resolution / 2;
        let mut inputs = pr.coarse_conv_dim * side * side;
        let mut fcs = Vec::new();
        for i in 1..=pr.coarse_num_fc {
            fcs.push(LinearLayer::load(&w.pp(format!("coarse_mask_fc{i}")), inputs, pr.coarse_fc_dim, device)?);
            inputs = pr.coarse_fc_dim;
        }
        let out_side = pr.coarse_output_side;
        let prediction = LinearLayer::load(&w.pp("prediction"), inputs, k * out_side * out_side, device)?;
        Ok(CoarseMaskHead { reduce_channel, reduce_spatial, fcs, prediction, classes: k, side: out_side })
    }

    /// Coarse logits `[D, K, side, side]` of grid features `[D, C, G, G]`.
    fn forward(&self, features: Tensor<4>) -> Tensor<4> {
        let d = features.dims()[0];
        let mut x = features;
        if let Some(rc) = &self.reduce_channel {
            x = rc.forward_relu(x);
        }
        let x = self.reduce_spatial.forward_relu(x);
        let mut x: Tensor<2> = x.flatten(1, 3);
        for fc in &self.fcs {
            x = fc.forward_relu(x);
        }
        let s = self.side;
        self.prediction.forward(x).reshape([d, self.classes, s, s])
    }
}

/// Coarse head plus point head, with the subdivision settings.
#[derive(Module, Debug)]
pub struct PointRendMaskHead {
    coarse_head: CoarseMaskHead,
    point_head: StandardPointHead,
    #[module(skip)]
    settings: PointRendConfig,
}

impl PointRendMaskHead {
    /// Loads both heads from `w` (the mask head's scope, `roi_heads.mask_head`) and keeps the
    /// subdivision settings. The published (`coarse_mask_fc{i}`) and later (`fc{i}`) names of
    /// the coarse layers are both read (see `weights`' checkpoint names).
    pub fn load(w: &WeightScope<'_>, config: &ModelConfig, device: &Device) -> Result<Self> {
        let pr = config.point_rend.as_ref().ok_or_else(|| {
            ModelError::Config("mask_head.kind is point_rend but there is no point_rend section".into())
        })?;
        if pr.coarse_in_features != [IN_FEATURE] || pr.point_in_features != [IN_FEATURE] {
            return Err(ModelError::Config(format!(
                "PointRend here samples {IN_FEATURE} only (coarse_in_features and point_in_features must be \
                 [\"{IN_FEATURE}\"])"
            )));
        }
        let k = mask_classes(config);
        let c = config.fpn.out_channels;
        Ok(PointRendMaskHead {
            coarse_head: CoarseMaskHead::load(&w.pp("coarse_head"), pr, c, k, device)?,
            point_head: StandardPointHead::load(&w.pp("point_head"), pr, c, k, device)?,
            settings: pr.clone(),
        })
    }

    /// The subdivision settings.
    pub fn settings(&self) -> &PointRendConfig {
        &self.settings
    }

    /// Subdivision inference: the predicted-class mask logits `[D, 1, S, S]` of the detections
    /// with `boxes` (resized-image coordinates, on an image padded to `padded`) and class
    /// channel `labels`, plus the coarse features and logits, and (when `trace`) the tensors
    /// of every step.
    pub fn forward(
        &self,
        features: &FeatureMaps,
        boxes: &[[f32; 4]],
        labels: &[usize],
        padded: [usize; 2],
        trace: bool,
    ) -> Result<PointRendOutput> {
        let map = features.get(IN_FEATURE);
        let device = map.tensor.device();
        let d = boxes.len();
        let c = map.tensor.dims()[1];
        let box_t = to_device(boxes.iter().flatten().copied().collect(), [d, 4], &device);
        let g = self.settings.coarse_pooler_resolution;
        let grid: Vec<f32> = regular_grid(g).repeat(d);
        let coarse_features =
            point_feature_rows(map, boxes, &box_t, &grid, padded, &device).reshape([d, g, g, c]).permute([0, 3, 1, 2]);
        let coarse = self.coarse_head.forward(coarse_features.clone());
        // The point head at box-normalised points (host values and their device copy).
        let projections = self.point_head.project_coarse(&coarse)?;
        let (init, steps) = subdivision_schedule(&self.settings);
        // On flex, with more points to come than cells under the boxes, the first fc's product
        // runs once on those cells and the points sample it (see `project_fine`).
        let per_step = (1..=steps).map(|i| self.settings.subdivision_num_points.min((init << i) * (init << i)));
        let points = d * (init * init + per_step.sum::<usize>());
        let projected = match map.host() {
            Some(window) => self.point_head.project_fine(window, boxes_window(map, boxes, padded), points)?,
            None => None,
        };
        // All classes when traced (the parity tests compare them), else the predicted class only.
        let which = if trace { PointLogits::All } else { PointLogits::Own(labels) };
        let point_logits = |coords_host: &[f32], coords: Tensor<3>| -> Tensor<3> {
            let fine = fine_features(map, boxes, &box_t, coords_host, padded, &device);
            self.point_head.forward_features(fine, &projections, coords, coords_host, which, projected.as_ref())
        };
        let own = |t: Tensor<3>| if trace { own_class(t, labels) } else { t };
        let mut steps_trace = Vec::new();

        // Step 0: the regular grid.
        let grid = regular_grid(init).repeat(d);
        let coords = to_device(grid.clone(), [d, init * init, 2], &device);
        let first = point_logits(&grid, coords.clone());
        let mut logits = LogitsGrid::new(own(first.clone()).reshape([d, 1, init, init]))?;
        if trace {
            let idx: Vec<i64> = (0..(init * init) as i64).collect();
            let idx = index_tensor(idx, &device).reshape([1, init * init]).expand([d, init * init]);
            steps_trace.push(StepTrace {
                point_indices: idx,
                point_coords: coords,
                point_logits: first,
                logits: logits.tensor(&device),
            });
        }
        for _ in 0..steps {
            logits = logits.upsampled();
            let side = logits.side();
            let n = self.settings.subdivision_num_points.min(side * side);
            let (chosen, coords_host) = get_uncertain_point_coords_on_grid(&logits.host_values()?, side, n);
            let coords = to_device(coords_host.clone(), [d, n, 2], &device);
            let step_logits = point_logits(&coords_host, coords.clone());
            let idx = trace.then(|| index_tensor(chosen.clone(), &device).reshape([d, n]));
            logits = logits.assign(&chosen, own(step_logits.clone()))?;
            if let Some(idx) = idx {
                steps_trace.push(StepTrace {
                    point_indices: idx,
                    point_coords: coords,
                    point_logits: step_logits,
                    logits: logits.tensor(&device),
                });
            }
        }
        let logits = logits.into_tensor(&device);
        Ok(PointRendOutput { coarse_features, coarse_logits: coarse, logits, steps: steps_trace })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detectron2_default_schedule_starts_at_28_with_3_steps() {
        let config = ModelConfig::detectron2_pointrend_rcnn_r50_fpn_3x_coco();
        assert_eq!(subdivision_schedule(config.point_rend.as_ref().unwrap()), (28, 3));
    }
}

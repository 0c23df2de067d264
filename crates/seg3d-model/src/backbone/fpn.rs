//! Feature pyramid network: 1x1 laterals, nearest 2x top-down pathway, 3x3 outputs, and the
//! extra max-pooled level (torchvision `LastLevelMaxPool`, detectron2's p6). Names below the
//! backbone's scope: `fpn_lateral{2..5}` / `fpn_output{2..5}` (detectron2's; `weights` finds
//! torchvision's `fpn.inner_blocks.{i}.0` / `fpn.layer_blocks.{i}.0` for them).

use burn::module::Module;
use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
use burn::tensor::{Device, Tensor};

use super::feature_maps::{BODY_STAGES, FeatureMaps, PYRAMID_LEVELS};
use crate::config::{ModelConfig, TopBlock};
use crate::error::Result;
use crate::layers::conv::{Conv2dLayer, ConvSpec};
use crate::layers::max_pool::max_pool2d;
use crate::weights::WeightScope;

/// The pyramid.
#[derive(Module, Debug)]
pub struct Fpn {
    laterals: Vec<Conv2dLayer>,
    outputs: Vec<Conv2dLayer>,
}

/// The scopes of the lateral and output convs of body stage `i` (0-based; res2 is level 2).
fn scopes<'a>(w: &WeightScope<'a>, i: usize) -> (WeightScope<'a>, WeightScope<'a>) {
    (w.pp(format!("fpn_lateral{}", i + 2)), w.pp(format!("fpn_output{}", i + 2)))
}

/// Nearest-neighbour upsampling to `target`: a 2x repeat when it is exactly twice the size
/// (bit-identical to `interpolate(nearest)` there, and cheaper), else `interpolate`.
///
/// The repeat runs in channels-last order and hands back the NCHW view of an NHWC buffer: on
/// flex the input is a conv's output, whose memory is already NHWC, so this is one sequential
/// copy, and the lateral conv that takes the result as its residual reads it in place (in NCHW
/// order it was three copies of the level, one of them strided: 55 MB each at P2).
fn upsample_nearest(x: Tensor<4>, target: [usize; 2]) -> Tensor<4> {
    let [n, c, h, w] = x.dims();
    if [h * 2, w * 2] == target {
        x.permute([0, 2, 3, 1])
            .reshape([n, h, 1, w, 1, c])
            .expand([n, h, 2, w, 2, c])
            .reshape([n, h * 2, w * 2, c])
            .permute([0, 3, 1, 2])
    } else {
        interpolate(x, InterpolateOptions::new(InterpolateMode::Nearest).with_output_size(target))
    }
}

impl Fpn {
    /// Loads the laterals and outputs of every body stage from `w` (the backbone's scope).
    pub fn load(w: &WeightScope<'_>, config: &ModelConfig, device: &Device) -> Result<Self> {
        let oc = config.fpn.out_channels;
        let mut laterals = Vec::new();
        let mut outputs = Vec::new();
        for (i, &ic) in config.backbone.out_channels.iter().enumerate() {
            let (lat, out) = scopes(w, i);
            laterals.push(Conv2dLayer::load(&lat, ConvSpec::same(ic, oc, 1, 1), device)?);
            outputs.push(Conv2dLayer::load(&out, ConvSpec::same(oc, oc, 3, 1), device)?);
        }
        match config.fpn.top_block {
            TopBlock::MaxPool => {}
        }
        Ok(Fpn { laterals, outputs })
    }

    /// The pyramid levels [`PYRAMID_LEVELS`] from the body's stages [`BODY_STAGES`].
    pub fn forward(&self, body: FeatureMaps) -> FeatureMaps {
        let stages: Vec<Tensor<4>> = BODY_STAGES.iter().map(|(name, _)| body.get(name).tensor.clone()).collect();
        let n = stages.len();
        let mut results = vec![None; n];
        let mut last_inner = self.laterals[n - 1].forward(stages[n - 1].clone());
        results[n - 1] = Some(self.outputs[n - 1].forward(last_inner.clone()));
        for i in (0..n - 1).rev() {
            // lateral(x) + upsampled top-down, the add fused into the 1x1 lateral's epilogue
            // (conv + bias, then the add, as the references round it).
            let [_, _, h, w] = stages[i].dims();
            last_inner =
                self.laterals[i].forward_residual(stages[i].clone(), upsample_nearest(last_inner, [h, w]), false);
            results[i] = Some(self.outputs[i].forward(last_inner.clone()));
        }
        let mut levels: Vec<Tensor<4>> = results.into_iter().map(|r| r.expect("every level computed")).collect();
        let top = max_pool2d(levels[n - 1].clone(), 1, 2, 0);
        levels.push(top);
        FeatureMaps::new(&PYRAMID_LEVELS, levels)
    }
}

#[cfg(test)]
mod tests {
    use burn::tensor::module::interpolate;
    use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
    use burn::tensor::{Device, Tensor};

    use super::upsample_nearest;
    use crate::host_device::{floats, to_device};

    /// The channels-last 2x repeat is `interpolate(nearest)` to the double size, value for
    /// value, on every backend (and the general path for other sizes).
    #[test]
    fn upsampling_is_nearest_interpolation() {
        #[allow(deprecated)] // ndarray is deprecated upstream but still one of our backends
        let devices = [Device::flex(), Device::ndarray()];
        for device in devices {
            let (n, c, h, w) = (2, 5, 3, 4);
            let values: Vec<f32> = (0..n * c * h * w).map(|i| (i as f32 * 0.37).sin()).collect();
            let nchw: Tensor<4> = to_device(values.clone(), [n, c, h, w], &device);
            // The same values with channels-last memory, as a conv's output on flex has them.
            let nhwc: Tensor<4> = to_device(values, [n, h, w, c], &device).permute([0, 3, 1, 2]);
            for (memory, x) in [("NCHW", nchw), ("NHWC", nhwc)] {
                for target in [[2 * h, 2 * w], [2 * h + 1, 2 * w - 1]] {
                    let got = upsample_nearest(x.clone(), target);
                    assert_eq!(got.dims(), [n, c, target[0], target[1]]);
                    let options = InterpolateOptions::new(InterpolateMode::Nearest).with_output_size(target);
                    let want = floats(interpolate(x.clone(), options)).expect("reads back");
                    assert_eq!(floats(got).expect("reads back"), want, "{device:?}, {memory} memory, to {target:?}");
                }
            }
        }
    }
}

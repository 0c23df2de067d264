//! The standard mask head: 3x3 convs with ReLU on the 14x14 RoI features, a 2x2 stride-2
//! transposed conv with ReLU, and a 1x1 predictor giving 28x28 mask logits per class
//! (torchvision `MaskRCNNHeads` + `MaskRCNNPredictor`, detectron2 `MaskRCNNConvUpsampleHead`),
//! on features its own pooler takes from p2..p5. Names below the mask head's scope:
//! `mask_fcn{i+1}`, `deconv`, `predictor` (detectron2's; `weights` finds torchvision's
//! `mask_head.{i}.0`, `mask_predictor.conv5_mask`, `mask_predictor.mask_fcn_logits` for them).

use burn::module::Module;
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor};

use super::poolers::RoiPooler;
use crate::backbone::FeatureMaps;
use crate::config::{Flavour, ModelConfig};
use crate::error::Result;
use crate::host_device::index_tensor;
use crate::layers::conv::{Conv2dLayer, ConvSpec};
use crate::layers::conv_transpose::{ConvTranspose2dLayer, ConvTransposeSpec};
use crate::weights::WeightScope;

/// Detections per pass through the head's convs, deconv and predictor: 16 x 196 pixels per
/// conv still fill the kernels' row blocks on every thread, and the largest buffer of a pass
/// (the deconv's output) is 13 MB.
pub const BOXES_PER_PASS: usize = 16;

/// Pooler, convs, deconv, predictor.
#[derive(Module, Debug)]
pub struct StandardMaskHead {
    #[module(skip)]
    pooler: RoiPooler,
    convs: Vec<Conv2dLayer>,
    deconv: ConvTranspose2dLayer,
    predictor: Conv2dLayer,
}

/// Number of mask channels: torchvision predicts one per class including background,
/// detectron2 one per foreground class.
pub fn mask_classes(config: &ModelConfig) -> usize {
    match config.flavour {
        Flavour::Torchvision => config.num_classes,
        Flavour::Detectron2 => config.num_classes - 1,
    }
}

impl StandardMaskHead {
    /// Loads the head from `w` (the mask head's scope, `roi_heads.mask_head`) and keeps its
    /// pooler settings.
    pub fn load(w: &WeightScope<'_>, config: &ModelConfig, device: &Device) -> Result<Self> {
        let mh = &config.mask_head;
        let mut in_ch = config.fpn.out_channels;
        let mut convs = Vec::new();
        for (i, &dim) in mh.conv_dims.iter().enumerate() {
            let conv = w.pp(format!("mask_fcn{}", i + 1));
            convs.push(Conv2dLayer::load(&conv, ConvSpec::same(in_ch, dim, 3, 1), device)?);
            in_ch = dim;
        }
        let (deconv, predictor) = (w.pp("deconv"), w.pp("predictor"));
        let dim = *mh.conv_dims.last().expect("validated: conv_dims is not empty");
        let deconv = ConvTranspose2dLayer::load(
            &deconv,
            ConvTransposeSpec { in_channels: in_ch, out_channels: dim, kernel: 2 },
            device,
        )?;
        let predictor = Conv2dLayer::load(&predictor, ConvSpec::same(dim, mask_classes(config), 1, 1), device)?;
        Ok(StandardMaskHead {
            pooler: RoiPooler::new(config.flavour, mh.pooler_resolution, mh.sampling_ratio, mh.aligned),
            convs,
            deconv,
            predictor,
        })
    }

    /// The pooler of the head's RoI features.
    pub fn pooler(&self) -> &RoiPooler {
        &self.pooler
    }

    /// RoI features `[N, C, P, P]` of `boxes` (resized coordinates of an image `image_h` high).
    pub fn pooled(&self, features: &FeatureMaps, boxes: &[[f32; 4]], image_h: usize) -> Tensor<4> {
        self.pooler.forward(features, boxes, image_h)
    }

    /// Mask logits of every class, `[N, classes, 2P, 2P]`.
    pub fn logits(&self, pooled: Tensor<4>) -> Tensor<4> {
        let mut x = pooled;
        for conv in &self.convs {
            x = conv.forward_relu(x);
        }
        self.predictor.forward(self.deconv.forward_relu(x))
    }

    /// Logits of each detection's own class channel, `[N, 1, 2P, 2P]`.
    ///
    /// The detections go through the head [`BOXES_PER_PASS`] at a time: every class's 28x28
    /// logits and the deconv's 256-channel output before them exist only for one pass (at
    /// N = 100 they were 25 and 80 MB at once). Each detection's values are computed by the
    /// same sums whatever else is in its pass, so they are those of one pass over all (tested).
    pub fn class_logits(&self, pooled: Tensor<4>, channels: &[usize]) -> Tensor<4> {
        let n = pooled.dims()[0];
        // One pass needs no split and no concatenation; zero detections go this way too, since
        // `cat` of no tensors is an error.
        if n <= BOXES_PER_PASS {
            return select_class_channel(self.logits(pooled), channels);
        }
        let passes = (0..n)
            .step_by(BOXES_PER_PASS)
            .map(|start| {
                let len = BOXES_PER_PASS.min(n - start);
                select_class_channel(self.logits(pooled.clone().narrow(0, start, len)), &channels[start..start + len])
            })
            .collect();
        Tensor::cat(passes, 0)
    }

    /// Sigmoid probabilities of each detection's own class channel, `[N, 1, 2P, 2P]`.
    pub fn probabilities(&self, pooled: Tensor<4>, channels: &[usize]) -> Tensor<4> {
        sigmoid(self.class_logits(pooled, channels))
    }
}

/// Picks channel `channels[i]` of row `i`: `[N, C, H, W]` to `[N, 1, H, W]`, on the device.
pub fn select_class_channel(logits: Tensor<4>, channels: &[usize]) -> Tensor<4> {
    let [n, c, h, w] = logits.dims();
    let device = logits.device();
    let rows: Vec<i64> = channels.iter().enumerate().map(|(i, &ch)| (i * c + ch) as i64).collect();
    logits.reshape([n * c, h, w]).select(0, index_tensor(rows, &device)).reshape([n, 1, h, w])
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Device, Tensor};

    use super::{BOXES_PER_PASS, StandardMaskHead, select_class_channel};
    use crate::config::Flavour;
    use crate::host_device::{floats, to_device};
    use crate::layers::conv::{Conv2dLayer, ConvSpec};
    use crate::layers::conv_transpose::{ConvTranspose2dLayer, ConvTransposeSpec};
    use crate::roi_heads::poolers::RoiPooler;
    use crate::test_values::values;

    /// A head of two 3x3 convs, the 2x2 deconv and a 1x1 predictor, with seeded weights.
    fn head(c: usize, classes: usize, device: &Device) -> StandardMaskHead {
        let conv = |seed| {
            let spec = ConvSpec::same(c, c, 3, 1);
            Conv2dLayer::from_host(values(c * c * 9, seed), values(c, seed + 1), spec, device).expect("conv")
        };
        let deconv_spec = ConvTransposeSpec { in_channels: c, out_channels: c, kernel: 2 };
        let predictor = ConvSpec::same(c, classes, 1, 1);
        StandardMaskHead {
            pooler: RoiPooler::new(Flavour::Torchvision, 14, 2, false),
            convs: vec![conv(1), conv(3)],
            deconv: ConvTranspose2dLayer::from_host(values(c * c * 4, 5), values(c, 6), deconv_spec, device)
                .expect("deconv"),
            predictor: Conv2dLayer::from_host(values(classes * c, 7), values(classes, 8), predictor, device)
                .expect("predictor"),
        }
    }

    /// More detections than one pass holds (two full passes and a short one) give, pass by
    /// pass, each detection's own-class logits of one pass over all of them, bit for bit, on
    /// flex (the kernels; input memory NCHW, and channels-last as the host pooler writes it)
    /// and on ndarray (Burn's ops).
    #[test]
    fn passes_of_detections_give_the_logits_of_one_pass() {
        let (n, c, p, classes) = (2 * BOXES_PER_PASS + 5, 8, 14, 5);
        let labels: Vec<usize> = (0..n).map(|i| (i * 7 + 3) % classes).collect();
        let pooled = values(n * p * p * c, 11);
        #[allow(deprecated)] // ndarray is deprecated upstream but still one of our backends
        for device in [Device::flex(), Device::ndarray()] {
            let head = head(c, classes, &device);
            let inputs: [(&str, Tensor<4>); 2] = [
                ("NCHW", to_device(pooled.clone(), [n, c, p, p], &device)),
                ("channels-last", to_device(pooled.clone(), [n, p, p, c], &device).permute([0, 3, 1, 2])),
            ];
            for (memory, x) in inputs {
                let one_pass = floats(select_class_channel(head.logits(x.clone()), &labels)).expect("reads back");
                let got = head.class_logits(x, &labels);
                assert_eq!(got.dims(), [n, 1, 2 * p, 2 * p], "{device:?} {memory}");
                let got = floats(got).expect("reads back");
                assert_eq!(got.len(), one_pass.len());
                let first_diff = got.iter().zip(&one_pass).position(|(a, b)| a.to_bits() != b.to_bits());
                assert_eq!(first_diff, None, "{device:?}, {memory} memory: passes differ from one pass");
            }
        }
    }
}

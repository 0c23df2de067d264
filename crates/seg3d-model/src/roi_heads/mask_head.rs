//! The standard mask head: 3x3 convs with ReLU on the 14x14 RoI features, a 2x2 stride-2
//! transposed conv with ReLU, and a 1x1 predictor giving 28x28 mask logits per class
//! (torchvision `MaskRCNNHeads` + `MaskRCNNPredictor`, detectron2 `MaskRCNNConvUpsampleHead`),
//! on features its own pooler takes from p2..p5. Names below the RoI heads' scope: torchvision
//! `mask_head.{i}.0`, `mask_predictor.conv5_mask`, `mask_predictor.mask_fcn_logits`;
//! detectron2 `mask_head.mask_fcn{i+1}`, `mask_head.deconv`, `mask_head.predictor`.

use burn::module::Module;
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor};

use super::poolers::RoiPooler;
use crate::backbone::FeatureMaps;
use crate::config::{Flavour, ModelConfig};
use crate::error::Result;
use crate::layers::conv::{Conv2dLayer, ConvSpec};
use crate::layers::conv_transpose::{ConvTranspose2dLayer, ConvTransposeSpec};
use crate::transfer::index_tensor;
use crate::weights::WeightScope;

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
    /// Loads the head from `w` (the RoI heads' scope) and keeps its pooler settings.
    pub fn load(w: &WeightScope<'_>, config: &ModelConfig, device: &Device) -> Result<Self> {
        let mh = &config.mask_head;
        let mut in_ch = config.fpn.out_channels;
        let mut convs = Vec::new();
        for (i, &dim) in mh.conv_dims.iter().enumerate() {
            let conv = match config.flavour {
                Flavour::Torchvision => w.pp(format!("mask_head.{i}.0")),
                Flavour::Detectron2 => w.pp(format!("mask_head.mask_fcn{}", i + 1)),
            };
            convs.push(Conv2dLayer::load(&conv, ConvSpec::same(in_ch, dim, 3, 1), device)?);
            in_ch = dim;
        }
        let (deconv, predictor) = match config.flavour {
            Flavour::Torchvision => (w.pp("mask_predictor.conv5_mask"), w.pp("mask_predictor.mask_fcn_logits")),
            Flavour::Detectron2 => (w.pp("mask_head.deconv"), w.pp("mask_head.predictor")),
        };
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
    pub fn class_logits(&self, pooled: Tensor<4>, channels: &[usize]) -> Tensor<4> {
        select_class_channel(self.logits(pooled), channels)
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

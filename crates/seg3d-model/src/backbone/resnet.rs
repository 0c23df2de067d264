//! ResNet body (stem + four stages of basic or bottleneck blocks) with the frozen batch norms
//! folded into the convolutions at load time. Names below the body's scope: `stem.conv1`,
//! `res2.0.conv1`, `res2.0.conv1.norm`, `res2.0.shortcut`, `res2.0.shortcut.norm`, ...
//! (detectron2's; `weights` finds torchvision's `conv1`, `bn1`, `layer1.0.bn1`,
//! `layer1.0.downsample.0/1` for them).

use burn::module::Module;
use burn::tensor::{Device, Tensor};

use super::feature_maps::{BODY_STAGES, FeatureMaps};
use crate::config::{BlockKind, ModelConfig};
use crate::error::Result;
use crate::layers::conv::{Conv2dLayer, ConvSpec};
use crate::layers::max_pool::max_pool2d;
use crate::weights::WeightScope;

/// The scopes of a conv and of its batch norm (`norm` below it).
fn with_norm<'a>(conv: WeightScope<'a>) -> (WeightScope<'a>, WeightScope<'a>) {
    let norm = conv.pp("norm");
    (conv, norm)
}

/// The scopes of conv `k` (1-based) of a block and of its batch norm.
fn conv_bn<'a>(block: &WeightScope<'a>, k: usize) -> (WeightScope<'a>, WeightScope<'a>) {
    with_norm(block.pp(format!("conv{k}")))
}

fn conv_bn_layer(
    (conv, bn): (WeightScope<'_>, WeightScope<'_>),
    spec: ConvSpec,
    eps: f32,
    device: &Device,
) -> Result<Conv2dLayer> {
    Conv2dLayer::load_with_frozen_bn(&conv, &bn, eps, spec, device)
}

/// Widths and stride of one block.
struct BlockShape {
    in_ch: usize,
    mid_ch: usize,
    out_ch: usize,
    stride: usize,
}

/// One residual block.
#[derive(Module, Debug)]
pub struct ResidualBlock {
    /// The convs of the residual branch (2 for basic, 3 for bottleneck), in order.
    convs: Vec<Conv2dLayer>,
    /// Projection shortcut, where the shape changes.
    shortcut: Option<Conv2dLayer>,
}

impl ResidualBlock {
    fn load(w: &WeightScope<'_>, config: &ModelConfig, shape: BlockShape, device: &Device) -> Result<Self> {
        let bb = &config.backbone;
        let eps = bb.frozen_bn_eps;
        let BlockShape { in_ch, mid_ch, out_ch, stride } = shape;
        let convs = match bb.block {
            BlockKind::Basic => vec![
                conv_bn_layer(conv_bn(w, 1), ConvSpec::same(in_ch, out_ch, 3, stride), eps, device)?,
                conv_bn_layer(conv_bn(w, 2), ConvSpec::same(out_ch, out_ch, 3, 1), eps, device)?,
            ],
            BlockKind::Bottleneck => {
                let (s1, s3) = if bb.stride_in_1x1 { (stride, 1) } else { (1, stride) };
                vec![
                    conv_bn_layer(conv_bn(w, 1), ConvSpec::same(in_ch, mid_ch, 1, s1), eps, device)?,
                    conv_bn_layer(conv_bn(w, 2), ConvSpec::same(mid_ch, mid_ch, 3, s3), eps, device)?,
                    conv_bn_layer(conv_bn(w, 3), ConvSpec::same(mid_ch, out_ch, 1, 1), eps, device)?,
                ]
            }
        };
        let shortcut = if stride != 1 || in_ch != out_ch {
            Some(conv_bn_layer(with_norm(w.pp("shortcut")), ConvSpec::same(in_ch, out_ch, 1, stride), eps, device)?)
        } else {
            None
        };
        Ok(ResidualBlock { convs, shortcut })
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let identity = match &self.shortcut {
            Some(s) => s.forward(x.clone()),
            None => x.clone(),
        };
        // conv + bias + ReLU for all but the last conv; the last adds the shortcut, then ReLU,
        // all in the conv's epilogue.
        let (last, first) = self.convs.split_last().expect("a block has at least two convs");
        let y = first.iter().fold(x, |y, conv| conv.forward_relu(y));
        last.forward_residual(y, identity, true)
    }
}

/// Stem and the four stages; outputs the stages named as [`BODY_STAGES`].
#[derive(Module, Debug)]
pub struct ResNet {
    stem: Conv2dLayer,
    stages: Vec<Vec<ResidualBlock>>,
}

impl ResNet {
    /// Loads the body described by `config.backbone` from `w` (the body's scope).
    pub fn load(w: &WeightScope<'_>, config: &ModelConfig, device: &Device) -> Result<Self> {
        let bb = &config.backbone;
        let stem = conv_bn_layer(
            with_norm(w.pp("stem.conv1")),
            ConvSpec { in_channels: 3, out_channels: bb.stem_channels, kernel: 7, stride: 2, padding: 3 },
            bb.frozen_bn_eps,
            device,
        )?;
        let mut stages = Vec::with_capacity(BODY_STAGES.len());
        let mut in_ch = bb.stem_channels;
        for (s, (stage, _)) in BODY_STAGES.iter().enumerate() {
            let scope = w.pp(stage);
            let mut blocks = Vec::with_capacity(bb.layers[s]);
            for b in 0..bb.layers[s] {
                let stride = if b == 0 && s > 0 { 2 } else { 1 };
                let shape = BlockShape { in_ch, mid_ch: bb.bottleneck_channels[s], out_ch: bb.out_channels[s], stride };
                blocks.push(ResidualBlock::load(&scope.pp(b.to_string()), config, shape, device)?);
                in_ch = bb.out_channels[s];
            }
            stages.push(blocks);
        }
        Ok(ResNet { stem, stages })
    }

    /// The stage outputs `res2`..`res5`.
    pub fn forward(&self, x: Tensor<4>) -> FeatureMaps {
        let x = self.stem.forward_relu(x);
        let mut x = max_pool2d(x, 3, 2, 1);
        let mut outs = Vec::with_capacity(BODY_STAGES.len());
        for stage in &self.stages {
            for block in stage {
                x = block.forward(x);
            }
            outs.push(x.clone());
        }
        FeatureMaps::new(&BODY_STAGES, outs)
    }
}

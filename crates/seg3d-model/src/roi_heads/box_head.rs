//! The box head (torchvision `TwoMLPHead`, detectron2 `FastRCNNConvFCHead` with fc layers
//! only): pooled features flattened, then fully connected layers with ReLU. Names below the
//! head's scope: torchvision `fc6`, `fc7`, ...; detectron2 `fc1`, `fc2`, ....

use burn::module::Module;
use burn::tensor::{Device, Tensor};

use crate::config::{Flavour, ModelConfig};
use crate::error::Result;
use crate::layers::linear::LinearLayer;
use crate::weights::WeightScope;

/// The fully connected layers of the box head.
#[derive(Module, Debug)]
pub struct BoxHead {
    fcs: Vec<LinearLayer>,
}

impl BoxHead {
    /// Loads the layers of `w` for pooled features of `config.fpn.out_channels` channels.
    pub fn load(w: &WeightScope<'_>, config: &ModelConfig, device: &Device) -> Result<Self> {
        let bh = &config.box_head;
        let mut inputs = config.fpn.out_channels * bh.pooler_resolution * bh.pooler_resolution;
        let first = match config.flavour {
            Flavour::Torchvision => 6,
            Flavour::Detectron2 => 1,
        };
        let mut fcs = Vec::new();
        for i in 0..bh.num_fc {
            fcs.push(LinearLayer::load(&w.pp(format!("fc{}", first + i)), inputs, bh.fc_dim, device)?);
            inputs = bh.fc_dim;
        }
        Ok(BoxHead { fcs })
    }

    /// Width of the features [`BoxHead::forward`] gives.
    pub fn output_width(config: &ModelConfig) -> usize {
        config.box_head.fc_dim
    }

    /// Features `[N, fc_dim]` of pooled RoIs `[N, C, P, P]`.
    pub fn forward(&self, pooled: Tensor<4>) -> Tensor<2> {
        let mut x: Tensor<2> = pooled.flatten(1, 3);
        for fc in &self.fcs {
            x = fc.forward_relu(x);
        }
        x
    }
}

//! The box head (torchvision `TwoMLPHead`, detectron2 `FastRCNNConvFCHead` with fc layers
//! only): pooled features flattened, then fully connected layers with ReLU. Names below the
//! head's scope: `fc1`, `fc2`, ... (detectron2's; `weights` finds torchvision's `fc6`, `fc7`
//! for them).

use burn::module::Module;
use burn::tensor::{Device, Tensor};

use crate::config::ModelConfig;
use crate::error::Result;
use crate::layers::linear::LinearLayer;
use crate::weights::WeightScope;

/// The fully connected layers of the box head.
///
/// On flex the first layer's weight columns are stored in channel-last order, `(y, x, c)`
/// instead of PyTorch's `(c, y, x)`, so that it reads the pooled features as the host pooler
/// lays them out (`[R, P, P, C]` in memory) without transposing `R x C x P x P` values first.
/// It is the same linear map; its sums run in another order (within the GEMM's rounding bound,
/// which does not depend on the order).
#[derive(Module, Debug)]
pub struct BoxHead {
    fcs: Vec<LinearLayer>,
    #[module(skip)]
    channels_last: bool,
}

impl BoxHead {
    /// Loads the layers of `w` for pooled features of `config.fpn.out_channels` channels.
    pub fn load(w: &WeightScope<'_>, config: &ModelConfig, device: &Device) -> Result<Self> {
        let bh = &config.box_head;
        let mut inputs = config.fpn.out_channels * bh.pooler_resolution * bh.pooler_resolution;
        let channels_last = *device == Device::flex();
        let mut fcs = Vec::new();
        for i in 0..bh.num_fc {
            let scope = w.pp(format!("fc{}", i + 1));
            fcs.push(if i == 0 && channels_last {
                let weight = scope.host("weight", &[bh.fc_dim, inputs])?;
                let weight = channels_last_columns(&weight, config.fpn.out_channels, bh.pooler_resolution);
                LinearLayer::from_weights(weight, scope.host("bias", &[bh.fc_dim])?, inputs, bh.fc_dim, device)?
            } else {
                LinearLayer::load(&scope, inputs, bh.fc_dim, device)?
            });
            inputs = bh.fc_dim;
        }
        Ok(BoxHead { fcs, channels_last: channels_last && bh.num_fc > 0 })
    }

    /// Width of the features [`BoxHead::forward`] gives.
    pub fn output_width(config: &ModelConfig) -> usize {
        config.box_head.fc_dim
    }

    /// Features `[N, fc_dim]` of pooled RoIs `[N, C, P, P]`.
    pub fn forward(&self, pooled: Tensor<4>) -> Tensor<2> {
        let pooled = if self.channels_last { pooled.permute([0, 2, 3, 1]) } else { pooled };
        let mut x: Tensor<2> = pooled.flatten(1, 3);
        for fc in &self.fcs {
            x = fc.forward_relu(x);
        }
        x
    }
}

/// The columns of `weight` (`[out, C * P * P]`, each row in `(c, y, x)` order) reordered to
/// `(y, x, c)`.
fn channels_last_columns(weight: &[f32], channels: usize, side: usize) -> Vec<f32> {
    let bins = side * side;
    let inputs = channels * bins;
    let mut out = vec![0f32; weight.len()];
    for (row, new) in weight.chunks_exact(inputs).zip(out.chunks_exact_mut(inputs)) {
        for c in 0..channels {
            for b in 0..bins {
                new[b * channels + c] = row[c * bins + b];
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reordered columns give each input the weight it had: `(c, y, x)` column `c P² + b`
    /// becomes `b C + c`.
    #[test]
    fn channel_last_columns_move_each_weight_to_its_inputs_place() {
        let (c, side, out) = (3, 2, 2);
        let weight: Vec<f32> = (0..out * c * side * side).map(|i| i as f32).collect();
        let moved = channels_last_columns(&weight, c, side);
        for o in 0..out {
            for ch in 0..c {
                for b in 0..side * side {
                    assert_eq!(moved[o * 12 + b * c + ch], weight[o * 12 + ch * 4 + b]);
                }
            }
        }
    }
}

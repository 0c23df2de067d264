//! The point head (detectron2 `StandardPointHead`, `point_head.py`): an MLP over each point's
//! fine-grained features and the coarse prediction there, as kernel-size-1 `Conv1d`s. Names
//! below the head's scope: `fc{1..n}`, `predictor`.

use burn::module::Module;
use burn::tensor::{Device, Tensor};

use crate::config::PointRendConfig;
use crate::error::Result;
use crate::layers::linear::LinearLayer;
use crate::weights::WeightScope;

/// The point MLP.
#[derive(Module, Debug)]
pub struct StandardPointHead {
    fcs: Vec<LinearLayer>,
    predictor: LinearLayer,
    classes: usize,
    coarse_pred_each_layer: bool,
}

impl StandardPointHead {
    /// Loads the head of `w` for `channels`-wide fine features and `classes` mask classes.
    pub fn load(
        w: &WeightScope<'_>,
        pr: &PointRendConfig,
        channels: usize,
        classes: usize,
        device: &Device,
    ) -> Result<Self> {
        let mut fcs = Vec::new();
        let mut inputs = channels + classes;
        for i in 1..=pr.point_num_fc {
            fcs.push(LinearLayer::load_conv1d(&w.pp(format!("fc{i}")), inputs, pr.point_fc_dim, device)?);
            inputs = pr.point_fc_dim + if pr.point_coarse_pred_each_layer { classes } else { 0 };
        }
        let predictor = LinearLayer::load_conv1d(&w.pp("predictor"), inputs, classes, device)?;
        Ok(StandardPointHead { fcs, predictor, classes, coarse_pred_each_layer: pr.point_coarse_pred_each_layer })
    }

    /// Point logits `[D, K, P]` from fine-feature rows `[D * P, C]` and the coarse prediction
    /// at the points, `coarse [D, K, P]`.
    pub fn forward(&self, fine_rows: Tensor<2>, coarse: Tensor<3>) -> Tensor<3> {
        let [d, _, p] = coarse.dims();
        let k = self.classes;
        let coarse_rows = coarse.swap_dims(1, 2).reshape([d * p, k]);
        // The first layer's input is `[fine, coarse]`, and so is every later one's when
        // `coarse_pred_each_layer` (detectron2 concatenates the coarse prediction there); the
        // layers take the two parts apart instead of concatenating.
        let mut x = fine_rows;
        let mut with_coarse = true;
        for fc in &self.fcs {
            x = if with_coarse { fc.forward_concat(x, coarse_rows.clone(), true) } else { fc.forward_relu(x) };
            with_coarse = self.coarse_pred_each_layer;
        }
        let out =
            if with_coarse { self.predictor.forward_concat(x, coarse_rows, false) } else { self.predictor.forward(x) };
        out.reshape([d, p, k]).swap_dims(1, 2)
    }
}

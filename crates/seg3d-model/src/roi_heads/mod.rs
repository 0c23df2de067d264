//! The RoI heads (detectron2's `roi_heads/`): the box pooler, box head and box predictor with
//! its inference, then the mask head, standard or PointRend ([`MaskHead`]).

mod box_head;
mod fast_rcnn;
mod mask_head;
mod point_rend;
mod poolers;

pub use box_head::BoxHead;
pub use fast_rcnn::{FastRcnnOutputLayers, RawDetection};
pub use mask_head::StandardMaskHead;
pub use point_rend::{
    CoarseMaskHead, PointRendMaskHead, PointRendOutput, StandardPointHead, StepTrace, subdivision_schedule,
};
pub use poolers::RoiPooler;

use burn::module::Module;
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor};

use crate::backbone::FeatureMaps;
use crate::config::{MaskHeadKind, ModelConfig};
use crate::error::Result;
use crate::host_device;
use crate::preprocess::Preprocessed;
use crate::weights::WeightScope;

/// The mask head of a model: one of two kinds.
// One per model, built once: the variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum MaskHead {
    /// Convs and a deconv on 14x14 RoI features (28x28 masks).
    Standard(StandardMaskHead),
    /// PointRend: coarse head and point head with subdivision inference.
    PointRend(PointRendMaskHead),
}

/// Box head outputs for a set of proposals (host copies).
#[derive(Debug, Clone)]
pub struct BoxHeadOutput {
    /// `[N, num_classes]` logits, row-major.
    pub class_logits: Vec<f32>,
    /// `[N, 4 * regression classes]` deltas, row-major.
    pub box_regression: Vec<f32>,
}

/// Box pooler, box head, box predictor and mask head.
#[derive(Module, Debug)]
pub struct RoiHeads {
    #[module(skip)]
    box_pooler: RoiPooler,
    box_head: BoxHead,
    box_predictor: FastRcnnOutputLayers,
    mask_head: MaskHead,
}

impl RoiHeads {
    /// Loads the heads from `w` (the `roi_heads` scope).
    pub fn load(w: &WeightScope<'_>, config: &ModelConfig, device: &Device) -> Result<Self> {
        let bh = &config.box_head;
        let box_head = BoxHead::load(&w.pp("box_head"), config, device)?;
        let box_predictor =
            FastRcnnOutputLayers::load(&w.pp("box_predictor"), config, BoxHead::output_width(config), device)?;
        let mask_w = w.pp("mask_head");
        let mask_head = match config.mask_head.kind {
            MaskHeadKind::Standard => MaskHead::Standard(StandardMaskHead::load(&mask_w, config, device)?),
            MaskHeadKind::PointRend => MaskHead::PointRend(PointRendMaskHead::load(&mask_w, config, device)?),
        };
        Ok(RoiHeads {
            box_pooler: RoiPooler::new(config.flavour, bh.pooler_resolution, bh.sampling_ratio, bh.aligned),
            box_head,
            box_predictor,
            mask_head,
        })
    }

    /// The box pooler.
    pub fn box_pooler(&self) -> &RoiPooler {
        &self.box_pooler
    }

    /// The box predictor and its inference.
    pub fn box_predictor(&self) -> &FastRcnnOutputLayers {
        &self.box_predictor
    }

    /// The mask head.
    pub fn mask_head(&self) -> &MaskHead {
        &self.mask_head
    }

    /// Box-head RoI features `[N, C, P, P]` of `boxes` (resized coordinates of `pre`).
    pub fn box_pooled(&self, features: &FeatureMaps, boxes: &[[f32; 4]], pre: &Preprocessed) -> Tensor<4> {
        self.box_pooler.forward(features, boxes, pre.resized[0])
    }

    /// Box head and predictor on pooled features.
    pub fn box_predictions(&self, pooled: Tensor<4>) -> Result<BoxHeadOutput> {
        let (logits, deltas) = self.box_predictor.forward(self.box_head.forward(pooled));
        Ok(BoxHeadOutput { class_logits: host_device::floats(logits)?, box_regression: host_device::floats(deltas)? })
    }

    /// Detections (resized coordinates) of `proposals`.
    pub fn box_detections(
        &self,
        features: &FeatureMaps,
        proposals: &[[f32; 4]],
        pre: &Preprocessed,
    ) -> Result<Vec<RawDetection>> {
        if proposals.is_empty() {
            return Ok(Vec::new());
        }
        let out = self.box_predictions(self.box_pooled(features, proposals, pre))?;
        Ok(self.box_predictor.inference(proposals, &out.class_logits, &out.box_regression, pre.resized))
    }

    /// Mask probabilities of each detection's class: `D` masks of `side * side` values, and
    /// `side`.
    pub fn mask_probabilities(
        &self,
        features: &FeatureMaps,
        detections: &[RawDetection],
        pre: &Preprocessed,
    ) -> Result<(Vec<f32>, usize)> {
        let boxes: Vec<[f32; 4]> = detections.iter().map(|d| d.bbox).collect();
        let labels: Vec<usize> = detections.iter().map(|d| d.label).collect();
        let probs = match &self.mask_head {
            MaskHead::Standard(head) => {
                if detections.is_empty() {
                    return Ok((Vec::new(), 2 * head.pooler().output));
                }
                head.probabilities(head.pooled(features, &boxes, pre.resized[0]), &labels)
            }
            MaskHead::PointRend(head) => {
                if detections.is_empty() {
                    let (init, steps) = subdivision_schedule(head.settings());
                    return Ok((Vec::new(), init << steps));
                }
                sigmoid(head.forward(features, &boxes, &labels, pre.padded, false)?.logits)
            }
        };
        let side = probs.dims()[2];
        Ok((host_device::floats(probs)?, side))
    }
}

//! Region proposal network: the shared 3x3 conv head over every pyramid level, then proposal
//! selection (per-level top-k, decoding, clipping, small-box removal, NMS across levels with
//! the level as category, post-NMS top-k), as torchvision's `RegionProposalNetwork` and
//! detectron2's `find_top_rpn_proposals` do it. Weight names below the RPN's scope:
//! `rpn_head.conv`, `rpn_head.objectness_logits`, `rpn_head.anchor_deltas` (detectron2's;
//! `weights` finds torchvision's `head.conv.0.0`, `head.cls_logits`, `head.bbox_pred` for them).

use burn::module::Module;
use burn::tensor::{Device, Tensor};

use super::anchors::AnchorGenerator;
use super::box_coder::{clip, decode};
use crate::backbone::{FeatureMaps, PYRAMID_LEVELS};
use crate::config::{Flavour, ModelConfig, RpnConfig};
use crate::error::Result;
use crate::host_device::{self, index_tensor};
use crate::layers::conv::{Conv2dLayer, ConvSpec};
use crate::layers::nms::batched_nms;
use crate::layers::top_k::top_k_descending;
use crate::preprocess::Preprocessed;
use crate::weights::WeightScope;

/// The RPN head, shared by all levels.
#[derive(Module, Debug)]
pub struct RpnHead {
    conv: Conv2dLayer,
    objectness: Conv2dLayer,
    deltas: Conv2dLayer,
}

impl RpnHead {
    /// Loads the head from `w` (its scope) for `c`-channel levels and `a` anchors a location.
    pub fn load(w: &WeightScope<'_>, c: usize, a: usize, device: &Device) -> Result<Self> {
        Ok(RpnHead {
            conv: Conv2dLayer::load(&w.pp("conv"), ConvSpec::same(c, c, 3, 1), device)?,
            objectness: Conv2dLayer::load(&w.pp("objectness_logits"), ConvSpec::same(c, a, 1, 1), device)?,
            deltas: Conv2dLayer::load(&w.pp("anchor_deltas"), ConvSpec::same(c, 4 * a, 1, 1), device)?,
        })
    }

    /// Objectness logits `[H*W*A]` and deltas `[H*W*A, 4]` of one level, flattened in
    /// (row, column, anchor) order.
    pub fn forward(&self, feature: Tensor<4>) -> (Tensor<1>, Tensor<2>) {
        let t = self.conv.forward_relu(feature);
        let logits = self.objectness.forward(t.clone());
        let [_, a, h, w] = logits.dims();
        let logits = logits.permute([0, 2, 3, 1]).reshape([h * w * a]);
        let deltas = self.deltas.forward(t).reshape([1, a, 4, h, w]).permute([0, 3, 4, 1, 2]).reshape([h * w * a, 4]);
        (logits, deltas)
    }
}

/// Proposals of one image, in resized-image coordinates, best first.
#[derive(Debug, Clone, Default)]
pub struct Proposals {
    /// Boxes `[x0, y0, x1, y1]`.
    pub boxes: Vec<[f32; 4]>,
    /// torchvision: objectness probability; detectron2: objectness logit.
    pub scores: Vec<f32>,
}

/// The boxes that go into the RPN's NMS: per level the top-scoring anchors, decoded, clipped
/// to the image and filtered (small boxes; torchvision: low scores; detectron2: non-finite),
/// in level order and, within a level, best first. What the parity tests compare decision by
/// decision.
#[derive(Debug, Clone, Default)]
pub struct RpnCandidates {
    /// Boxes `[x0, y0, x1, y1]`, resized-image coordinates.
    pub boxes: Vec<[f32; 4]>,
    /// Scores, as in [`Proposals::scores`].
    pub scores: Vec<f32>,
    /// Index of each one's level in the RPN's levels (0 = p2), the NMS category.
    pub levels: Vec<usize>,
    /// Per level, where its top-k cut the anchors (`None` when the level has no more anchors
    /// than `pre_nms_top_n`).
    pub top_k_cut: Vec<Option<TopKCut>>,
}

/// Scores on both sides of a level's pre-NMS top-k cut.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TopKCut {
    /// The lowest score taken (the k-th).
    pub last_taken: f32,
    /// The highest score left out (the (k+1)-th).
    pub first_left_out: f32,
}

/// The RPN: head, anchors and the proposal selection settings (test time).
#[derive(Module, Debug)]
pub struct Rpn {
    head: RpnHead,
    #[module(skip)]
    anchors: AnchorGenerator,
    #[module(skip)]
    settings: RpnConfig,
    #[module(skip)]
    flavour: Flavour,
}

/// The levels the RPN reads: every pyramid level (one anchor size each).
pub(super) const IN_FEATURES: [&str; PYRAMID_LEVELS.len()] = ["p2", "p3", "p4", "p5", "p6"];

impl Rpn {
    /// Loads the head from `w` (the `proposal_generator` scope) and keeps the anchor and
    /// selection settings of `config`.
    pub fn load(w: &WeightScope<'_>, config: &ModelConfig, device: &Device) -> Result<Self> {
        let anchors = AnchorGenerator::new(config.flavour, &config.anchors);
        Ok(Rpn {
            head: RpnHead::load(&w.pp("rpn_head"), config.fpn.out_channels, anchors.per_location(), device)?,
            anchors,
            settings: config.rpn.clone(),
            flavour: config.flavour,
        })
    }

    /// The names of the levels the RPN reads, in order.
    pub fn in_features(&self) -> &'static [&'static str] {
        &IN_FEATURES
    }

    /// Proposals of the image `pre`, from its pyramid levels.
    pub fn forward(&self, features: &FeatureMaps, pre: &Preprocessed) -> Result<Proposals> {
        let candidates = self.candidates(features, pre)?;
        let keep = self.select(&candidates);
        Ok(Proposals {
            boxes: keep.iter().map(|&i| candidates.boxes[i]).collect(),
            scores: keep.iter().map(|&i| candidates.scores[i]).collect(),
        })
    }

    /// The NMS input ([`RpnCandidates`]) of the image `pre`.
    pub fn candidates(&self, features: &FeatureMaps, pre: &Preprocessed) -> Result<RpnCandidates> {
        let rpn = &self.settings;
        let score_of = |logit: f32| match self.flavour {
            Flavour::Torchvision => 1.0 / (1.0 + (-logit).exp()),
            Flavour::Detectron2 => logit,
        };
        let mut out = RpnCandidates::default();
        for (level, map) in features.select(&IN_FEATURES).into_iter().enumerate() {
            let [_, _, h, w] = map.tensor.dims();
            let (logits, deltas) = self.head.forward(map.tensor.clone());
            // Per-level top-k on the host: the logits are one value per anchor (a few hundred
            // KB even at full size), and a host partial sort is exact and fast on every
            // backend, where a device top-k is slow on some (software Vulkan). Only the deltas
            // of the selected anchors come back.
            let all_logits = host_device::floats(logits)?;
            let top_idx = top_k_descending(&all_logits, rpn.pre_nms_top_n);
            let cut = (all_logits.len() > top_idx.len()).then(|| {
                let mut taken = vec![false; all_logits.len()];
                top_idx.iter().for_each(|&i| taken[i] = true);
                let best = (0..all_logits.len()).filter(|&i| !taken[i]).map(|i| all_logits[i]).fold(f32::MIN, f32::max);
                let last = top_idx.last().map_or(f32::MAX, |&i| all_logits[i]);
                TopKCut { last_taken: score_of(last), first_left_out: score_of(best) }
            });
            out.top_k_cut.push(cut);
            let device = map.tensor.device();
            let selected = index_tensor(top_idx.iter().map(|&i| i as i64).collect(), &device);
            let top_deltas = host_device::boxes(&host_device::floats(deltas.select(0, selected))?);

            let anchors = self.anchors.anchors(level, map.stride, [h, w], pre.padded);
            for (&idx, d) in top_idx.iter().zip(&top_deltas) {
                let b = decode(anchors[idx], *d, rpn.bbox_reg_weights);
                let s = score_of(all_logits[idx]);
                if let Some(b) = self.filter_candidate(b, s, pre.resized) {
                    out.boxes.push(b);
                    out.scores.push(s);
                    out.levels.push(level);
                }
            }
        }
        Ok(out)
    }

    /// Clipping and the small-box and score filters of one decoded candidate: the clipped box,
    /// or `None` when the reference drops it.
    fn filter_candidate(&self, b: [f32; 4], s: f32, resized: [usize; 2]) -> Option<[f32; 4]> {
        let rpn = &self.settings;
        let keep_finite = match self.flavour {
            Flavour::Torchvision => true,
            Flavour::Detectron2 => b.iter().all(|v| v.is_finite()) && s.is_finite(),
        };
        if !keep_finite {
            return None;
        }
        let b = clip(b, resized);
        let (w, h) = (b[2] - b[0], b[3] - b[1]);
        let keep = match self.flavour {
            Flavour::Torchvision => w >= rpn.min_size && h >= rpn.min_size && s >= rpn.score_thresh,
            Flavour::Detectron2 => w > rpn.min_size && h > rpn.min_size,
        };
        keep.then_some(b)
    }

    /// NMS with the level as category, then the post-NMS top-k: indices into `candidates`,
    /// best first.
    pub fn select(&self, candidates: &RpnCandidates) -> Vec<usize> {
        let rpn = &self.settings;
        let mut keep = batched_nms(&candidates.boxes, &candidates.scores, &candidates.levels, rpn.nms_thresh);
        keep.truncate(rpn.post_nms_top_n);
        keep
    }

    /// The IoU threshold of the NMS.
    pub fn nms_thresh(&self) -> f64 {
        self.settings.nms_thresh
    }

    /// The number of proposals kept after the NMS, at most.
    pub fn post_nms_top_n(&self) -> usize {
        self.settings.post_nms_top_n
    }
}

//! # seg3d-eval
//!
//! COCO-style evaluation of instance predictions against the ground truth of `seg3d synth`
//! scenes: mask AP and box AP at IoU 0.5:0.05:0.95 (AP, AP50, AP75), by area (small < 32²,
//! medium < 96², large), and AR at 1, 10, 100 detections, with 101-point interpolated
//! precision and at most 100 detections per image. It reimplements pycocotools' `COCOeval`
//! step for step ([`matching`]: `evaluateImg`, [`accumulate`](mod@accumulate): `accumulate`,
//! [`coco`]: `summarize`) and is checked against pycocotools on committed predictions
//! (`tests/pycocotools.rs`). No deep-learning dependency.

#![warn(missing_docs)]

pub mod accumulate;
pub mod coco;
pub mod dataset;
pub mod error;
pub mod masks;
pub mod matching;
pub mod params;

pub use coco::{STAT_NAMES, Summary, evaluate};
pub use dataset::{CocoResult, Dataset, Detection, EvalImage, GroundTruthObject, category_id, load_scenes};
pub use error::{EvalError, Result};
pub use masks::{Mask, Rle};
pub use matching::IouType;

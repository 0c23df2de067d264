//! # seg3d-eval
//!
//! COCO-style evaluation of instance predictions against the ground truth of `seg3d synth`
//! scenes: mask AP and box AP at IoU 0.5:0.05:0.95 (AP, AP50, AP75), by area (small < 32²,
//! medium < 96², large), and AR at 1, 10, 100 detections, with 101-point interpolated
//! precision and at most 100 detections per image. It reimplements pycocotools' `COCOeval`
//! step for step ([`matching`]: `evaluateImg`, [`accumulate`](mod@accumulate): `accumulate`,
//! [`coco`]: `summarize`) and is checked against pycocotools on committed predictions
//! (`tests/pycocotools.rs`). Boundary AP ([`boundary`], Cheng et al. 2021) is the same COCO AP
//! with min(mask IoU, boundary IoU) as the IoU ([`IouType::Boundary`]), checked against the
//! boundary-iou-api's definition (`tests/boundary_reference.rs`); [`matched`](mod@matched)
//! gives the mean mask and boundary IoU of the objects found at score >= 0.5, matched one-to-one
//! by [`match_objects`], seg3d's one matching rule (`seg3d demo` matches by it too). Predictions
//! are COCO results files ([`results`]) with masks as [`seg3d_core::CocoRle`], written in
//! pycocotools' compressed form, which [`write_results`] writes and `COCO.loadRes` reads
//! (`tests/results_file.rs`); IoUs are computed on [`CroppedMask`]s, masks held as their bounding
//! rectangle's pixels. No deep-learning dependency.

#![warn(missing_docs)]

pub mod accumulate;
pub mod boundary;
pub mod coco;
pub mod dataset;
pub mod error;
pub mod masks;
pub mod matched;
pub mod matching;
pub mod params;
pub mod results;

pub use boundary::{DILATION_RATIO, boundary_iou, dilation_px, mask_to_boundary};
pub use coco::{STAT_NAMES, Summary, evaluate};
pub use dataset::{Dataset, Detection, EvalImage, GroundTruthObject, category_id, load_scenes};
pub use error::{EvalError, Result};
pub use masks::CroppedMask;
pub use matched::{Matched, match_objects, match_objects_where, matched};
pub use matching::IouType;
pub use results::{CocoResult, read_results, results_json, write_results};

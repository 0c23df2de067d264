//! Which detection is which map object: mask IoU between each detection and each object's
//! rendering, gated by class, assigned one to one at least total cost `1 - IoU` (Hungarian).

use crate::config::MapConfig;
use crate::hungarian::assign;
use crate::map_object::MapObject;
use crate::rendering::{Rendering, iou};

/// A detection as association sees it.
pub struct Candidate<'a> {
    /// Class name.
    pub class_name: &'a str,
    /// Other classes the detector gave the same mask.
    pub alternatives: &'a [(String, f32)],
    /// Its mask's cells.
    pub cells: &'a [u32],
}

/// One detection's match: the object's index in the slice given, and the IoU.
pub type Match = Option<(usize, f64)>;

/// Whether a detection of class `name` may be object `o`: its most likely class, or one with
/// at least `class_gate` of its probability.
pub fn class_allows(o: &MapObject, name: &str, config: &MapConfig) -> bool {
    o.class_name() == name || o.probability_of(name) >= config.class_gate
}

/// Matches detections to objects (their renderings in the same order). A detection may match
/// an object its class, or one of its alternatives, is allowed for.
pub fn associate(
    dets: &[Candidate<'_>],
    objects: &[MapObject],
    renders: &[Rendering],
    config: &MapConfig,
) -> Vec<Match> {
    let ious: Vec<Vec<f64>> = dets
        .iter()
        .map(|d| {
            objects
                .iter()
                .zip(renders)
                .map(|(o, r)| {
                    let allowed = class_allows(o, d.class_name, config)
                        || d.alternatives.iter().any(|(name, _)| class_allows(o, name, config));
                    if allowed { iou(d.cells, &r.cells) } else { 0.0 }
                })
                .collect()
        })
        .collect();
    let cost: Vec<Vec<Option<f64>>> =
        ious.iter().map(|row| row.iter().map(|&x| (x >= config.min_iou).then_some(1.0 - x)).collect()).collect();
    assign(&cost).into_iter().enumerate().map(|(d, o)| o.map(|o| (o, ious[d][o]))).collect()
}

//! A map scored against a synthetic sequence's ground truth (`seg3d synth --sequence`): which
//! true objects it found exactly once, fragmented into several, merged with another or missed;
//! its false objects; id switches along the sequence; and the fused sizes' error, against the
//! number of views too.
//!
//! Detections are tied to true objects frame by frame: a detection is object `g`'s when its
//! mask's IoU with `g`'s label in that frame is at least 0.5. A map object is `g`'s when most of
//! its detections are; it merged `g` with another when two true objects each hold at least a
//! quarter of them; it is false when most of its detections are no object's.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use seg3d_core::Instances;
use seg3d_map::{FrameAssociation, ObjectSummary};
use seg3d_synth::SequenceGroundTruth;
use serde::Serialize;

use crate::error::{Error, Result};

/// Least mask IoU for a detection to be a true object's.
const MATCH_IOU: f64 = 0.5;
/// A true object is "seen unoccluded" in a frame hiding at most this share of it.
const UNOCCLUDED: f64 = 0.05;
/// Views unoccluded a true object needs to count in the found-once rate.
const MIN_UNOCCLUDED_VIEWS: usize = 5;
/// An object hidden at least this much in every view it is in is "occluded in every view".
const OCCLUDED: f64 = 0.3;

/// One detection, tied to a map object and (maybe) a true object.
#[derive(Clone, Copy, Debug)]
struct Tie {
    frame: usize,
    object: Option<u64>,
    truth: Option<u16>,
    iou: f64,
}

/// Scores a map as it is built.
pub struct MapScorer {
    labels: PathBuf,
    truth: SequenceGroundTruth,
    ties: Vec<Tie>,
}

/// How one true object fared.
#[derive(Clone, Debug, Serialize)]
pub struct TruthOutcome {
    /// Its id (label value).
    pub id: u16,
    /// Its class.
    pub class_name: String,
    /// Frames it is visible in.
    pub visible_views: usize,
    /// Frames it is seen unoccluded in.
    pub unoccluded_views: usize,
    /// The least share of it hidden in any frame it is visible in.
    pub min_occlusion: f64,
    /// Seen unoccluded in 5+ frames: it counts in the found-once rate.
    pub counts_for_found_once: bool,
    /// Visible in 2+ frames and at least 30 % hidden in every one of them.
    pub hidden_in_every_view: bool,
    /// `found_once`, `fragmented`, `merged` or `missed`.
    pub outcome: &'static str,
    /// The map objects that are its.
    pub map_ids: Vec<u64>,
    /// Times the id given to its detections changed from one detected frame to the next.
    pub id_switches: usize,
    /// True width, height, depth, millimetres.
    pub true_whd_mm: [f64; 3],
    /// The fused size (found once), millimetres.
    pub fused_whd_mm: Option<[f64; 3]>,
    /// Its stated 90 % half-widths.
    pub uncertainty_mm: Option<[f64; 3]>,
    /// Views fused.
    pub views: u32,
    /// |width error|, |height error| by views fused (from the map's size history).
    pub error_by_views: Vec<(u32, f64, f64)>,
}

/// The score of one map.
#[derive(Clone, Debug, Serialize)]
pub struct MapScore {
    /// Per true object.
    pub truths: Vec<TruthOutcome>,
    /// Map objects that are no true object's.
    pub false_objects: Vec<u64>,
}

impl MapScorer {
    /// Reads `dir/ground_truth.json`; labels are read from `dir/labels/`.
    pub fn open(dir: &Path) -> Result<MapScorer> {
        let path = dir.join("ground_truth.json");
        let text = std::fs::read_to_string(&path).map_err(|e| {
            Error::input(format!(
                "sequence ground truth {}: {e}; give a `seg3d synth --sequence` folder",
                path.display()
            ))
        })?;
        let truth = SequenceGroundTruth::from_json(&text)?;
        Ok(MapScorer { labels: dir.join("labels"), truth, ties: Vec::new() })
    }

    /// Ties frame `index`'s detections to its true objects.
    pub fn add_frame(&mut self, index: usize, name: &str, instances: &Instances, a: &FrameAssociation) -> Result<()> {
        let (w, h) = instances.image_size();
        let labels = crate::demo::read_labels(&self.labels.join(format!("{name}.png")), w, h)?;
        let mut ids: Vec<u16> = labels.iter().copied().filter(|&l| l > 0).collect();
        ids.sort_unstable();
        ids.dedup();
        let masks: Vec<&[bool]> = instances.iter().map(|i| i.mask.as_slice()).collect();
        for (d, row) in crate::demo::mask_ious(&masks, &labels, &ids).iter().enumerate() {
            let best = ids.iter().zip(row).max_by(|x, y| x.1.total_cmp(y.1));
            let (truth, iou) = match best {
                Some((&g, &iou)) if iou >= MATCH_IOU => (Some(g), iou),
                _ => (None, 0.0),
            };
            self.ties.push(Tie { frame: index, object: a.object_ids.get(d).copied().flatten(), truth, iou });
        }
        Ok(())
    }

    /// Scores the final map (its reported objects).
    pub fn score(&self, objects: &[ObjectSummary]) -> MapScore {
        let final_id = final_ids(objects);
        let mut votes: BTreeMap<u64, BTreeMap<Option<u16>, usize>> = BTreeMap::new();
        for t in &self.ties {
            if let Some(o) = t.object.and_then(|o| final_id.get(&o).copied()) {
                *votes.entry(o).or_default().entry(t.truth).or_default() += 1;
            }
        }
        let mut owners: BTreeMap<u16, Vec<u64>> = BTreeMap::new();
        let mut merged: Vec<u16> = Vec::new();
        let mut false_objects = Vec::new();
        for (&o, v) in &votes {
            let total: usize = v.values().sum();
            let (top, n) = v.iter().max_by_key(|(_, n)| **n).map(|(g, n)| (*g, *n)).unwrap_or((None, 0));
            let big: Vec<u16> = v.iter().filter_map(|(g, n)| g.filter(|_| 4 * n >= total)).collect();
            if big.len() >= 2 {
                merged.extend(big);
            }
            match top {
                Some(g) if 2 * n >= total => owners.entry(g).or_default().push(o),
                _ => false_objects.push(o),
            }
        }
        let truths = self.truth.objects.iter().map(|g| self.outcome(g, &owners, &merged, objects)).collect();
        MapScore { truths, false_objects }
    }

    fn outcome(
        &self,
        g: &seg3d_synth::sequence_ground_truth::WorldObjectGt,
        owners: &BTreeMap<u16, Vec<u64>>,
        merged: &[u16],
        objects: &[ObjectSummary],
    ) -> TruthOutcome {
        let seen: Vec<_> = self.truth.frames.iter().filter_map(|f| f.objects.iter().find(|o| o.id == g.id)).collect();
        let unoccluded = seen.iter().filter(|o| o.occlusion <= UNOCCLUDED && !o.truncated).count();
        let min_occlusion = seen.iter().map(|o| o.occlusion).fold(1.0, f64::min);
        let map_ids = owners.get(&g.id).cloned().unwrap_or_default();
        let outcome = match map_ids.len() {
            _ if merged.contains(&g.id) => "merged",
            0 => "missed",
            1 => "found_once",
            _ => "fragmented",
        };
        let d = &g.dimensions_m;
        let true_whd_mm = [d.width * 1e3, d.height * 1e3, d.depth * 1e3];
        let found = (outcome == "found_once").then(|| objects.iter().find(|o| o.id == map_ids[0])).flatten();
        let size = found.and_then(|o| o.size);
        let error_by_views = found
            .map(|o| {
                o.size_history
                    .iter()
                    .map(|s| (s.views, (s.whd_mm[0] - true_whd_mm[0]).abs(), (s.whd_mm[1] - true_whd_mm[1]).abs()))
                    .collect()
            })
            .unwrap_or_default();
        TruthOutcome {
            id: g.id,
            class_name: g.class.name().to_string(),
            visible_views: seen.len(),
            unoccluded_views: unoccluded,
            min_occlusion: if seen.is_empty() { 0.0 } else { min_occlusion },
            counts_for_found_once: unoccluded >= MIN_UNOCCLUDED_VIEWS,
            hidden_in_every_view: seen.len() >= 2 && min_occlusion >= OCCLUDED,
            outcome,
            map_ids,
            id_switches: self.id_switches(g.id),
            true_whd_mm,
            fused_whd_mm: size.map(|s| s.whd_mm),
            uncertainty_mm: size.map(|s| s.uncertainty_mm),
            views: found.map_or(0, |o| o.views),
            error_by_views,
        }
    }

    /// Changes of the id its detections got, frame to frame (its best detection per frame).
    fn id_switches(&self, g: u16) -> usize {
        let mut per_frame: BTreeMap<usize, (f64, u64)> = BTreeMap::new();
        for t in self.ties.iter().filter(|t| t.truth == Some(g)) {
            if let Some(o) = t.object {
                let e = per_frame.entry(t.frame).or_insert((t.iou, o));
                if t.iou > e.0 {
                    *e = (t.iou, o);
                }
            }
        }
        let ids: Vec<u64> = per_frame.values().map(|v| v.1).collect();
        ids.windows(2).filter(|w| w[0] != w[1]).count()
    }
}

/// Every id the reported objects hold, merged ones included, to the object's final id.
fn final_ids(objects: &[ObjectSummary]) -> HashMap<u64, u64> {
    let mut m = HashMap::new();
    for o in objects {
        m.insert(o.id, o.id);
        for &a in &o.merged {
            m.insert(a, o.id);
        }
    }
    m
}

//! `seg3d demo`: synthetic scenes with known object sizes, run and lifted as `seg3d run`
//! does, and the paper's Table 2 analogue: per ground-truth object its true and measured
//! width, height and depth, the error in millimetres and in pixels at the object's distance,
//! the measurement's stated uncertainty, and the mask IoU of the detection matched to it.
//!
//! Matching: detections and ground-truth objects are paired greedily by mask IoU (largest
//! first), pairs below [`MATCH_IOU`] are not matched. A detection matched to no object is a
//! false detection ([`FalseDetection`]): listed under the table and counted in the summary
//! (precision beside recall).
//!
//! Measuring: the gravity-aligned size seg3d-lift reports on the object's support plane,
//! read as width x height x depth on the object's own axes by its shape
//! (`ObjectSize::measured`, the same numbers the viewer's labels and `report.json` show; the
//! generator's width is a box's longer horizontal side). The PCA box of the visible surface is reported beside it
//! (`visible_box_mm`, extents assigned to the true axes they are closest to, [`measured_dims`]):
//! it measures what the camera sees, not the object.

use std::path::Path;

use seg3d_core::Instances;
use seg3d_lift::{CalibrationSample, LiftedFrame};
use seg3d_synth::{GroundTruth, ObjectClass};
use serde::Serialize;

use crate::error::{Error, Result};

/// Smallest mask IoU at which a detection is matched to a ground-truth object.
pub const MATCH_IOU: f64 = 0.5;

/// One row of the table.
#[derive(Clone, Debug, Serialize)]
pub struct ObjectRow {
    /// The object's label value.
    pub id: u16,
    /// Its class.
    pub class: String,
    /// Depth (camera z) of the object's centre, metres.
    pub distance_m: f64,
    /// Pixels of its true visible mask.
    pub visible_px: usize,
    /// True width, height, depth, millimetres.
    pub true_mm: [f64; 3],
    /// The detection (instance) matched to it.
    pub instance: Option<usize>,
    /// That detection's class.
    pub detected_class: Option<String>,
    /// That detection's score.
    pub score: Option<f32>,
    /// Mask IoU of that detection with the true mask.
    pub mask_iou: Option<f64>,
    /// Share of the object hidden by other objects (ground truth).
    pub occlusion: f64,
    /// The object's visible mask touches the image border (ground truth).
    pub truncated: bool,
    /// Points of the lifted cloud.
    pub points: Option<usize>,
    /// Measured width, height, depth, millimetres: the gravity-aligned size
    /// (`ObjectSize::measured`).
    pub measured_mm: Option<[f64; 3]>,
    /// The stated uncertainty of each, millimetres: the calibrated interval with a size
    /// calibration, else `bound_mm`.
    pub uncertainty_mm: Option<[f64; 3]>,
    /// The bound on each error from the outline's localisation and the depth noise,
    /// millimetres (what a size calibration scales).
    pub bound_mm: Option<[f64; 3]>,
    /// The level of the calibrated interval `uncertainty_mm` is (with a size calibration).
    pub interval_level: Option<f64>,
    /// seg3d-lift flagged the size as a lower bound (truncated or occluded).
    pub lower_bound: Option<bool>,
    /// Measured minus true, millimetres.
    pub error_mm: Option<[f64; 3]>,
    /// The error in pixels at the object's distance: `error_m * fx / distance_m`.
    pub error_px: Option<[f64; 3]>,
    /// The visible surface's PCA box extents, millimetres, assigned to the true axes.
    pub visible_box_mm: Option<[f64; 3]>,
    /// Why no size was measured, when a matched instance has none.
    pub size_error: Option<String>,
}

impl ObjectRow {
    /// Neither occluded (at most [`UNOCCLUDED_SHARE`] hidden: antialiased edges) nor truncated.
    pub fn unoccluded(&self) -> bool {
        is_unoccluded(self.occlusion, self.truncated)
    }
}

/// At most [`UNOCCLUDED_SHARE`] hidden and not truncated.
fn is_unoccluded(occlusion: f64, truncated: bool) -> bool {
    occlusion <= UNOCCLUDED_SHARE && !truncated
}

/// Largest hidden share of an object counted as unoccluded.
pub const UNOCCLUDED_SHARE: f64 = 0.01;

/// Reads a scene's ground truth.
pub fn read_ground_truth(path: &Path) -> Result<GroundTruth> {
    crate::inputs::read_json(path, "seg3d synth ground truth", "make it with `seg3d synth`")
}

/// Reads a 16-bit label image (0 = background, `id` = object).
pub fn read_labels(path: &Path, width: u32, height: u32) -> Result<Vec<u16>> {
    crate::inputs::exists(path, "label image")?;
    let img = image::open(path).map_err(|e| Error::input(format!("label image {}: {e}", path.display())))?;
    if img.width() != width || img.height() != height {
        return Err(Error::input(format!(
            "label image {} is {}x{}, the camera {width}x{height}",
            path.display(),
            img.width(),
            img.height()
        )));
    }
    Ok(img.to_luma16().into_raw())
}

/// Mask IoU of every (mask, object id) pair: `iou[i][k]` for mask `i` and object id `ids[k]`.
pub fn mask_ious(masks: &[&[bool]], labels: &[u16], ids: &[u16]) -> Vec<Vec<f64>> {
    let max_id = ids.iter().copied().max().unwrap_or(0) as usize;
    let mut gt_area = vec![0usize; max_id + 1];
    for &l in labels {
        if (l as usize) <= max_id {
            gt_area[l as usize] += 1;
        }
    }
    masks
        .iter()
        .map(|m| {
            let mut inter = vec![0usize; max_id + 1];
            let mut area = 0usize;
            for (&inside, &l) in m.iter().zip(labels) {
                if inside {
                    area += 1;
                    if (l as usize) <= max_id {
                        inter[l as usize] += 1;
                    }
                }
            }
            ids.iter()
                .map(|&id| {
                    let i = inter[id as usize] as f64;
                    let u = (area + gt_area[id as usize]) as f64 - i;
                    if u > 0.0 { i / u } else { 0.0 }
                })
                .collect()
        })
        .collect()
}

/// The PCA box extents as (width, height, depth) of an object whose local axes (columns of
/// `rotation_camera`: width, depth, height) are given in the camera frame.
pub fn extents_on_true_axes(axes: &[[f64; 3]; 3], extents: &[f64; 3], rotation_camera: &[[f64; 3]; 3]) -> [f64; 3] {
    // true axes in output order: width (local x, column 0), height (column 2), depth (column 1)
    let true_axis = |c: usize| [rotation_camera[0][c], rotation_camera[1][c], rotation_camera[2][c]];
    let targets = [true_axis(0), true_axis(2), true_axis(1)];
    let cos = |a: &[f64; 3], b: &[f64; 3]| (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).abs();
    const PERMS: [[usize; 3]; 6] = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]];
    let mut best = (f64::NEG_INFINITY, PERMS[0]);
    for p in PERMS {
        let s: f64 = (0..3).map(|j| cos(&axes[p[j]], &targets[j])).sum();
        if s > best.0 + 1e-12 {
            best = (s, p);
        }
    }
    let p = best.1;
    [extents[p[0]], extents[p[1]], extents[p[2]]]
}

/// [`extents_on_true_axes`], except that for an object whose width equals its depth (a cup,
/// a bottle, a ball: round about the vertical) the two horizontal extents are ordered largest
/// first: which of them is called width is then arbitrary, and the larger is the diameter
/// across the view, the smaller the visible depth.
pub fn measured_dims(
    axes: &[[f64; 3]; 3],
    extents: &[f64; 3],
    rotation_camera: &[[f64; 3]; 3],
    true_width: f64,
    true_depth: f64,
) -> [f64; 3] {
    let mut m = extents_on_true_axes(axes, extents, rotation_camera);
    if (true_width - true_depth).abs() <= 1e-9 * true_width.abs().max(1.0) && m[2] > m[0] {
        m.swap(0, 2);
    }
    m
}

/// A detection matched to no ground-truth object.
#[derive(Clone, Debug, Serialize)]
pub struct FalseDetection {
    /// The detection (instance) index.
    pub instance: usize,
    /// Its class.
    pub class: String,
    /// Its score.
    pub score: f32,
    /// The object its mask overlaps most, if any: its id and class.
    pub overlaps: Option<(u16, String)>,
    /// The mask IoU with that object (below [`MATCH_IOU`], or that object matched a better
    /// detection).
    pub best_iou: f64,
    /// The size measured for it (`ObjectSize::measured`), millimetres.
    pub measured_mm: Option<[f64; 3]>,
    /// Its stated uncertainty, millimetres.
    pub uncertainty_mm: Option<[f64; 3]>,
    /// The size was flagged as a lower bound.
    pub lower_bound: Option<bool>,
}

/// Every ground-truth object of a scene with the detection matched to it, and the detections
/// matched to none.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SceneScore {
    /// One row per ground-truth object.
    pub objects: Vec<ObjectRow>,
    /// The detections matched to no object.
    pub false_detections: Vec<FalseDetection>,
}

/// Objects found and detections made over one or more scenes: recall and precision.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct DetectionCounts {
    /// Ground-truth objects.
    pub objects: usize,
    /// Of those, matched to a detection.
    pub matched: usize,
    /// Detections (instances) made.
    pub detections: usize,
    /// Of those, matched to no object.
    pub false_detections: usize,
}

impl DetectionCounts {
    /// The counts of scored scenes.
    pub fn of<'a>(scores: impl IntoIterator<Item = &'a SceneScore>) -> DetectionCounts {
        let mut c = DetectionCounts::default();
        for s in scores {
            let matched = s.objects.iter().filter(|r| r.instance.is_some()).count();
            c.objects += s.objects.len();
            c.matched += matched;
            c.false_detections += s.false_detections.len();
            c.detections += matched + s.false_detections.len();
        }
        c
    }

    /// Matched objects over objects; `None` without objects.
    pub fn recall(&self) -> Option<f64> {
        (self.objects > 0).then(|| self.matched as f64 / self.objects as f64)
    }

    /// Matched detections over detections; `None` without detections.
    pub fn precision(&self) -> Option<f64> {
        (self.detections > 0).then(|| (self.detections - self.false_detections) as f64 / self.detections as f64)
    }

    /// `matched M of N objects (recall R); F of D detections false (precision P)`.
    pub fn line(&self) -> String {
        let ratio = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{v:.2}"));
        format!(
            "matched {} of {} objects (recall {}); {} of {} detection{} false (precision {})",
            self.matched,
            self.objects,
            ratio(self.recall()),
            self.false_detections,
            self.detections,
            if self.detections == 1 { "" } else { "s" },
            ratio(self.precision())
        )
    }
}

/// Scores a scene: every ground-truth object, with the instance (`instances` `i`, lifted as
/// `lifted.instances[i]`) matched to it, and the instances matched to no object.
pub fn score(gt: &GroundTruth, labels: &[u16], instances: &Instances, lifted: &LiftedFrame) -> SceneScore {
    let ids: Vec<u16> = gt.objects.iter().map(|o| o.id).collect();
    let masks: Vec<&[bool]> = instances.iter().map(|i| i.mask.as_slice()).collect();
    let iou = mask_ious(&masks, labels, &ids);
    // The one matching rule, as `seg3d eval` matches (it gates by class and score besides).
    let matched = seg3d_eval::match_objects(&iou, ids.len(), MATCH_IOU);
    let mut used = vec![false; masks.len()];
    for (i, _) in matched.iter().flatten() {
        used[*i] = true;
    }
    let false_detections = (0..masks.len())
        .filter(|&i| !used[i])
        .map(|i| {
            let inst = &lifted.instances[i];
            let best = iou[i].iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).filter(|(_, v)| **v > 0.0);
            let measured = inst.size.as_ref().and_then(|s| s.measured());
            FalseDetection {
                instance: inst.index,
                class: inst.class_name.clone(),
                score: inst.score,
                overlaps: best.map(|(k, _)| (gt.objects[k].id, gt.objects[k].class.to_string())),
                best_iou: best.map_or(0.0, |(_, v)| *v),
                measured_mm: measured.map(|m| m.whd_mm),
                uncertainty_mm: measured.map(|m| m.uncertainty_mm),
                lower_bound: measured.map(|m| m.lower_bound),
            }
        })
        .collect();
    SceneScore { objects: object_rows(gt, &matched, lifted), false_detections }
}

fn object_rows(gt: &GroundTruth, matched: &[Option<(usize, f64)>], lifted: &LiftedFrame) -> Vec<ObjectRow> {
    let fx = gt.camera.fx;
    gt.objects
        .iter()
        .zip(matched.iter().copied())
        .map(|(o, m)| {
            let d = o.dimensions_m;
            let true_m = [d.width, d.height, d.depth];
            let z = o.pose.center_camera_m[2];
            let mut row = ObjectRow {
                id: o.id,
                class: o.class.to_string(),
                distance_m: z,
                visible_px: o.visible_px,
                true_mm: true_m.map(|v| v * 1e3),
                instance: None,
                detected_class: None,
                score: None,
                mask_iou: None,
                occlusion: o.occlusion,
                truncated: o.truncated,
                points: None,
                measured_mm: None,
                uncertainty_mm: None,
                bound_mm: None,
                interval_level: None,
                lower_bound: None,
                error_mm: None,
                error_px: None,
                visible_box_mm: None,
                size_error: None,
            };
            if let Some((i, v)) = m {
                let inst = &lifted.instances[i];
                row.instance = Some(inst.index);
                row.detected_class = Some(inst.class_name.clone());
                row.score = Some(inst.score);
                row.mask_iou = Some(v);
                row.points = Some(inst.cloud.len());
                if let Some(meas) = &inst.measurements {
                    let got = measured_dims(
                        &meas.obb.axes.map(Into::into),
                        &meas.obb.extents.into(),
                        &o.pose.rotation_camera,
                        d.width,
                        d.depth,
                    );
                    row.visible_box_mm = Some(got.map(|v| v * 1e3));
                }
                match inst.size.as_ref().map(|s| (s, s.measured())) {
                    Some((size, Some(m))) => {
                        let got = m.whd_mm;
                        let err = [0, 1, 2].map(|k| got[k] - true_m[k] * 1e3);
                        row.measured_mm = Some(got);
                        row.uncertainty_mm = Some(m.uncertainty_mm);
                        row.bound_mm = size.measured_bound().map(|b| b.uncertainty_mm);
                        row.interval_level = m.interval_level;
                        row.lower_bound = Some(m.lower_bound);
                        row.error_mm = Some(err);
                        row.error_px = Some(err.map(|v| v * 1e-3 * fx / z));
                    }
                    Some((size, None)) => {
                        row.size_error =
                            Some(format!("the {:?} size lacks its diameter or footprint", size.shape).to_lowercase());
                    }
                    None => row.size_error = inst.size_error.as_ref().map(|e| e.to_string()),
                }
            }
            row
        })
        .collect()
}

fn triple(v: &[f64; 3], decimals: usize) -> String {
    format!("{:.*} x {:.*} x {:.*}", decimals, v[0], decimals, v[1], decimals, v[2])
}

fn signed(v: &[f64; 3], decimals: usize) -> String {
    format!("{:+.*} {:+.*} {:+.*}", decimals, v[0], decimals, v[1], decimals, v[2])
}

/// The `q`-quantile (0..=1) of `v` by linear interpolation between order statistics (NumPy's
/// default); `None` when empty.
pub fn quantile(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (s.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    Some(s[lo] + (s[hi] - s[lo]) * (pos - lo as f64))
}

/// Median and 90th percentile of the |width| and |height| errors of a set of rows, in mm and
/// in pixels at each object's distance, and how many of those errors are within the stated
/// uncertainty.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct ErrorSummary {
    /// Objects with a measured size.
    pub objects: usize,
    /// Median |W, H error|, mm.
    pub median_mm: f64,
    /// 90th percentile, mm.
    pub p90_mm: f64,
    /// Median |W, H error|, pixels.
    pub median_px: f64,
    /// 90th percentile, pixels.
    pub p90_px: f64,
    /// W and H errors within the stated uncertainty.
    pub within_uncertainty: usize,
    /// W and H errors counted (twice `objects`).
    pub errors: usize,
}

impl ErrorSummary {
    /// The summary of the rows `keep` selects; `None` when none has a measured size.
    pub fn of(rows: &[ObjectRow], keep: impl Fn(&ObjectRow) -> bool) -> Option<ErrorSummary> {
        let sel: Vec<&ObjectRow> = rows.iter().filter(|r| keep(r) && r.error_mm.is_some()).collect();
        let mm: Vec<f64> = sel.iter().flat_map(|r| r.error_mm.unwrap()[..2].to_vec()).map(f64::abs).collect();
        let px: Vec<f64> = sel.iter().flat_map(|r| r.error_px.unwrap()[..2].to_vec()).map(f64::abs).collect();
        let within = sel
            .iter()
            .flat_map(|r| {
                let (e, u) = (r.error_mm.unwrap(), r.uncertainty_mm.unwrap());
                [e[0].abs() <= u[0], e[1].abs() <= u[1]]
            })
            .filter(|&b| b)
            .count();
        Some(ErrorSummary {
            objects: sel.len(),
            median_mm: quantile(&mm, 0.5)?,
            p90_mm: quantile(&mm, 0.9)?,
            median_px: quantile(&px, 0.5)?,
            p90_px: quantile(&px, 0.9)?,
            within_uncertainty: within,
            errors: mm.len(),
        })
    }

    /// One line: `label: N objects, median |W,H error| ... (... px), p90 ..., ... within the
    /// stated uncertainty`.
    pub fn line(label: &str, s: Option<ErrorSummary>) -> String {
        match s {
            None => format!("{label}: no object measured\n"),
            Some(s) => format!(
                "{label}: {} objects, median |W,H error| {:.1} mm ({:.2} px), p90 {:.1} mm ({:.2} px); {} of {} within \
                 the stated uncertainty\n",
                s.objects, s.median_mm, s.median_px, s.p90_mm, s.p90_px, s.within_uncertainty, s.errors
            ),
        }
    }
}

/// The calibration samples of `rows`: every measured dimension (width, height, depth) of the
/// unoccluded objects, keyed by the class of the detection matched to each (the class the
/// lifting sees), with its error and its bound.
pub fn calibration_samples(rows: &[ObjectRow]) -> Vec<CalibrationSample> {
    samples_of(rows.iter().map(|r| (r.unoccluded(), r.detected_class.clone(), r.error_mm, r.bound_mm)))
}

/// Of rows `(unoccluded, detected class, error, bound)`, the calibration samples.
fn samples_of(
    rows: impl Iterator<Item = (bool, Option<String>, Option<[f64; 3]>, Option<[f64; 3]>)>,
) -> Vec<CalibrationSample> {
    rows.filter(|r| r.0)
        .filter_map(|(_, class, e, b)| Some((class?, e?, b?)))
        .flat_map(|(class_name, e, b)| {
            (0..3).map(move |dimension| CalibrationSample {
                class_name: class_name.clone(),
                dimension,
                error_mm: e[dimension],
                bound_mm: b[dimension],
            })
        })
        .collect()
}

/// The calibration samples of an earlier run's `demo.json` at `path` (its `objects`, as
/// [`calibration_samples`] takes them), and what that run was.
pub fn calibration_samples_of_report(path: &Path) -> Result<(Vec<CalibrationSample>, String)> {
    #[derive(serde::Deserialize)]
    struct Row {
        detected_class: Option<String>,
        occlusion: f64,
        truncated: bool,
        error_mm: Option<[f64; 3]>,
        bound_mm: Option<[f64; 3]>,
    }
    #[derive(serde::Deserialize)]
    struct Report {
        weights: Option<String>,
        noise: bool,
        scenes: Vec<serde_json::Value>,
        objects: Vec<Row>,
    }
    let report: Report =
        crate::inputs::read_json(path, "demo.json with measurement bounds", "make it with this seg3d's `seg3d demo`")?;
    let rows = report
        .objects
        .into_iter()
        .map(|r| (is_unoccluded(r.occlusion, r.truncated), r.detected_class, r.error_mm, r.bound_mm));
    let samples = samples_of(rows);
    let what = format!(
        "{}: {} scenes of seed {}, noise {}",
        report.weights.as_deref().map_or("true masks".into(), |w| Path::new(w)
            .file_name()
            .map_or_else(|| w.to_string(), |n| n.to_string_lossy().into_owned())),
        report.scenes.len(),
        report.scenes.first().and_then(|s| s["seed"].as_u64()).map_or("?".into(), |s| s.to_string()),
        if report.noise { "on" } else { "off" }
    );
    Ok((samples, what))
}

/// Of the unoccluded objects of each (true) class, how many width and height errors fell within
/// the stated ± and how many there were.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ClassCoverage {
    /// W and H errors within the ±.
    pub within: usize,
    /// W and H errors counted.
    pub errors: usize,
}

impl ClassCoverage {
    /// Per true class name, over the unoccluded rows with a measured size.
    pub fn by_class(rows: &[ObjectRow]) -> std::collections::BTreeMap<String, ClassCoverage> {
        let mut by = std::collections::BTreeMap::<String, ClassCoverage>::new();
        for r in rows.iter().filter(|r| r.unoccluded()) {
            let (Some(e), Some(u)) = (r.error_mm, r.uncertainty_mm) else { continue };
            let c = by.entry(r.class.clone()).or_default();
            c.errors += 2;
            c.within += (0..2).filter(|&k| e[k].abs() <= u[k]).count();
        }
        by
    }

    /// `within / errors`; `None` without errors.
    pub fn share(&self) -> Option<f64> {
        (self.errors > 0).then(|| self.within as f64 / self.errors as f64)
    }
}

/// One line for a false detection: `false  #i class score: ...`.
pub fn false_detection_line(f: &FalseDetection) -> String {
    let overlap = match &f.overlaps {
        Some((id, class)) => format!("best mask IoU {:.3} with object {id} ({class})", f.best_iou),
        None => "overlaps no object".to_string(),
    };
    let size = match (f.measured_mm, f.uncertainty_mm) {
        (Some(m), Some(u)) => format!(
            "; measured {} mm ± {:.0} {:.0} {:.0}{}",
            triple(&m, 0),
            u[0],
            u[1],
            u[2],
            if f.lower_bound == Some(true) { " (lower bound)" } else { "" }
        ),
        _ => String::new(),
    };
    format!("false  #{} {} {:.2}: matched to no object; {overlap}{size}\n", f.instance, f.class, f.score)
}

/// The table as text (one line per object, a header, a line per false detection, and
/// summary lines).
pub fn table(scene: &SceneScore) -> String {
    let rows = &scene.objects;
    let mut s = String::new();
    s.push_str(&format!(
        "{:>2}  {:<6} {:>6} {:>5}  {:>17}  {:>17}  {:>13}  {:>17}  {:>17}  {:>5}  {:<12}\n",
        "id",
        "class",
        "z (m)",
        "occl",
        "true WxHxD (mm)",
        "measured (mm)",
        "± (mm)",
        "error W H D (mm)",
        "error (px)",
        "IoU",
        "detection"
    ));
    for r in rows {
        let det = match (&r.detected_class, r.score, r.instance) {
            (Some(c), Some(sc), Some(i)) => format!("#{i} {c} {sc:.2}"),
            _ => "missed".into(),
        };
        let dash = || "-".to_string();
        let flags = format!(
            "{}{}",
            if r.truncated { " truncated" } else { "" },
            if r.lower_bound == Some(true) { " (lower bound)" } else { "" }
        );
        s.push_str(&format!(
            "{:>2}  {:<6} {:>6.2} {:>4.0}%  {:>17}  {:>17}  {:>13}  {:>17}  {:>17}  {:>5}  {:<12}{flags}\n",
            r.id,
            r.class,
            r.distance_m,
            r.occlusion * 100.0,
            triple(&r.true_mm, 0),
            r.measured_mm.as_ref().map_or_else(dash, |v| triple(v, 0)),
            r.uncertainty_mm.as_ref().map_or_else(dash, |v| format!("{:.0} {:.0} {:.0}", v[0], v[1], v[2])),
            r.error_mm.as_ref().map_or_else(dash, |v| signed(v, 0)),
            r.error_px.as_ref().map_or_else(dash, |v| signed(v, 1)),
            r.mask_iou.map_or_else(dash, |v| format!("{v:.3}")),
            det
        ));
    }
    for f in &scene.false_detections {
        s.push_str(&false_detection_line(f));
    }
    s.push_str(&DetectionCounts::of([scene]).line());
    s.push('\n');
    s.push_str(&ErrorSummary::line("unoccluded", ErrorSummary::of(rows, ObjectRow::unoccluded)));
    s.push_str(&ErrorSummary::line("occluded or truncated", ErrorSummary::of(rows, |r| !r.unoccluded())));
    s
}

/// The paper's Table 2: its object, the dimension it measured, the true size and its
/// measurement, millimetres.
pub const PAPER_TABLE2: [(ObjectClass, &str, usize, f64, f64); 4] = [
    (ObjectClass::Book, "width", 0, 203.0, 200.0),
    (ObjectClass::Bottle, "height", 1, 126.0, 124.0),
    (ObjectClass::Clock, "diameter", 0, 228.0, 227.0),
    (ObjectClass::Cup, "width", 0, 76.0, 74.0),
];

/// The paper's Table 2 beside seg3d's, over the rows of many scenes: per object, the dimension
/// the paper measured (index 0 = width, 1 = height of [`ObjectRow::measured_mm`]; a clock's
/// width is its diameter), the true size, the paper's measurement and error, and seg3d's
/// median measurement, median and 90th-percentile |error| and median stated uncertainty over
/// the unoccluded objects of that class (the paper's objects stood free).
pub fn paper_table(rows: &[ObjectRow]) -> String {
    let mut s = format!(
        "{:<7} {:<9} {:>9} {:>10} {:>9}  {:>13} {:>10} {:>8} {:>8} {:>5}\n",
        "object",
        "dimension",
        "true (mm)",
        "paper (mm)",
        "paper err",
        "seg3d median",
        "median err",
        "p90 |e|",
        "± (med)",
        "n"
    );
    for (class, dim, k, true_mm, paper_mm) in PAPER_TABLE2 {
        let sel: Vec<&ObjectRow> =
            rows.iter().filter(|r| r.class == class.to_string() && r.unoccluded() && r.measured_mm.is_some()).collect();
        let got: Vec<f64> = sel.iter().map(|r| r.measured_mm.unwrap()[k]).collect();
        let err: Vec<f64> = sel.iter().map(|r| r.error_mm.unwrap()[k]).collect();
        let abs: Vec<f64> = err.iter().map(|e| e.abs()).collect();
        let unc: Vec<f64> = sel.iter().map(|r| r.uncertainty_mm.unwrap()[k]).collect();
        let f = |v: Option<f64>, signed: bool| match (v, signed) {
            (Some(x), true) => format!("{x:+.1}"),
            (Some(x), false) => format!("{x:.1}"),
            (None, _) => "-".into(),
        };
        s.push_str(&format!(
            "{:<7} {:<9} {:>9.0} {:>10.0} {:>+9.0}  {:>13} {:>10} {:>8} {:>8} {:>5}\n",
            class.to_string(),
            dim,
            true_mm,
            paper_mm,
            paper_mm - true_mm,
            f(quantile(&got, 0.5), false),
            f(quantile(&err, 0.5), true),
            f(quantile(&abs, 0.9), false),
            f(quantile(&unc, 0.5), false),
            sel.len()
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ious_count_pixels() {
        // 4 pixels: labels 1 1 2 0; mask covers pixels 0, 2, 3
        let labels = [1u16, 1, 2, 0];
        let mask = [true, false, true, true];
        let iou = mask_ious(&[&mask[..]], &labels, &[1, 2]);
        assert!((iou[0][0] - 1.0 / 4.0).abs() < 1e-12);
        assert!((iou[0][1] - 1.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn extents_follow_the_true_axes() {
        // object rotated 90 degrees about the camera y axis... box axes: camera x, y, z with
        // extents 3, 2, 1; object width axis = camera z, depth axis = camera x, height = camera y
        let axes = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let ext = [3.0, 2.0, 1.0];
        // columns: width = (0,0,1), depth = (1,0,0), height = (0,1,0)
        let r = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]];
        assert_eq!(extents_on_true_axes(&axes, &ext, &r), [1.0, 2.0, 3.0]);
        // a round object (width = depth): the larger horizontal extent is the width
        assert_eq!(measured_dims(&axes, &ext, &r, 0.1, 0.1), [3.0, 2.0, 1.0]);
        assert_eq!(measured_dims(&axes, &ext, &r, 0.1, 0.2), [1.0, 2.0, 3.0]);
    }
}

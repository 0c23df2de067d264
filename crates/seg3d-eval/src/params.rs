//! The evaluation parameters, as pycocotools' `Params` sets them for `segm` and `bbox`.

/// `np.linspace(start, stop, num)` exactly as NumPy computes it: `i * step + start` with
/// `step = (stop - start) / (num - 1)`, the last value set to `stop`.
pub fn linspace(start: f64, stop: f64, num: usize) -> Vec<f64> {
    let step = (stop - start) / (num - 1) as f64;
    let mut v: Vec<f64> = (0..num).map(|i| i as f64 * step + start).collect();
    v[num - 1] = stop;
    v
}

/// An area range (pixels², inclusive) and its label.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AreaRange {
    /// `all`, `small`, `medium` or `large`.
    pub label: &'static str,
    /// Smallest area.
    pub min: f64,
    /// Largest area.
    pub max: f64,
}

/// COCO's parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct Params {
    /// IoU thresholds: 0.5, 0.55, ..., 0.95.
    pub iou_thrs: Vec<f64>,
    /// Recall thresholds: 0, 0.01, ..., 1 (101-point interpolation).
    pub rec_thrs: Vec<f64>,
    /// Detections per image considered: 1, 10, 100.
    pub max_dets: Vec<usize>,
    /// all [0, 1e10], small [0, 32²], medium [32², 96²], large [96², 1e10].
    pub area_rngs: Vec<AreaRange>,
}

impl Default for Params {
    fn default() -> Self {
        let r = |label, min: f64, max: f64| AreaRange { label, min, max };
        Params {
            iou_thrs: linspace(0.5, 0.95, 10),
            rec_thrs: linspace(0.0, 1.0, 101),
            max_dets: vec![1, 10, 100],
            area_rngs: vec![
                r("all", 0.0, 1e10),
                r("small", 0.0, 32.0 * 32.0),
                r("medium", 32.0 * 32.0, 96.0 * 96.0),
                r("large", 96.0 * 96.0, 1e10),
            ],
        }
    }
}

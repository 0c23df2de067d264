//! COCO results files: the JSON list of detections that pycocotools' `COCO.loadRes` takes and
//! `COCOeval` scores.
//!
//! Each result is `{"image_id", "category_id", "score", "bbox": [x, y, w, h],
//! "segmentation": {"size": [h, w], "counts": "<pycocotools' compressed RLE>"}}`; `bbox` and
//! `segmentation` are each optional (at least one must be there). [`write_results`] writes
//! one result per line, compressed RLE, so that `COCO.loadRes(path)` reads the file as it is
//! (loadRes takes compressed RLE only); [`read_results`] also takes uncompressed RLE
//! (`"counts": [runs]`).
//!
//! With both fields present, `loadRes` takes each detection's area from its `bbox` (w x h).
//! For mask AP, seg3d-eval uses the mask's area, as detectron2 does: it drops the boxes before
//! handing mask results to `loadRes` ("to force COCO to use the segmentation area"). Box AP
//! uses the box area either way.

use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result};
use crate::masks::Rle;

/// One COCO result, as read and written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CocoResult {
    /// Scene index.
    pub image_id: u64,
    /// Category id.
    pub category_id: u32,
    /// Confidence.
    pub score: f64,
    /// `[x, y, w, h]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bbox: Option<[f64; 4]>,
    /// The mask (written as compressed RLE).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segmentation: Option<Rle>,
}

/// The file's text: a JSON list with one result per line, then a newline. An error names the
/// first result whose mask cannot be written (runs not covering its `size`).
pub fn results_json(results: &[CocoResult]) -> std::result::Result<String, String> {
    let mut s = String::from("[");
    for (n, r) in results.iter().enumerate() {
        s.push_str(if n == 0 { "\n" } else { ",\n" });
        s.push_str(&serde_json::to_string(r).map_err(|e| format!("result {n}: {e}"))?);
    }
    s.push_str("\n]\n");
    Ok(s)
}

/// Writes a results file; with `overwrite = false` an existing file is an
/// [`EvalError::OutputExists`] and is left untouched.
pub fn write_results(path: &Path, results: &[CocoResult], overwrite: bool) -> Result<()> {
    let text = results_json(results).map_err(|message| EvalError::Invalid { path: path.to_path_buf(), message })?;
    let mut options = std::fs::OpenOptions::new();
    options.write(true);
    if overwrite {
        options.create(true).truncate(true);
    } else {
        options.create_new(true);
    }
    let written = options.open(path).and_then(|mut f| f.write_all(text.as_bytes()));
    written.map_err(|e| match e.kind() {
        std::io::ErrorKind::AlreadyExists => EvalError::OutputExists { path: path.to_path_buf() },
        _ => EvalError::Write { path: path.to_path_buf(), message: e.to_string() },
    })
}

/// Reads a results file: a JSON list of results (see the module docs); an error names the
/// first malformed result.
pub fn read_results(path: &Path) -> Result<Vec<CocoResult>> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| EvalError::Read { path: path.to_path_buf(), message: e.to_string() })?;
    let invalid = |message: String| EvalError::Invalid { path: path.to_path_buf(), message };
    let list: Vec<serde_json::Value> =
        serde_json::from_str(&text).map_err(|e| invalid(format!("not a JSON list of COCO results ({e})")))?;
    list.into_iter()
        .enumerate()
        .map(|(n, v)| serde_json::from_value(v).map_err(|e| invalid(format!("result {n}: {e}"))))
        .collect()
}

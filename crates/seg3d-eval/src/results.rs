//! COCO results files: the JSON list of detections that pycocotools' `COCO.loadRes` takes and
//! `COCOeval` scores.
//!
//! Each result is `{"image_id", "category_id", "score", "bbox": [x, y, w, h],
//! "segmentation": {"size": [h, w], "counts": "<pycocotools' compressed RLE>"}}`; `bbox` and
//! `segmentation` are each optional (at least one must be there). [`write_results`] writes
//! one result per line, compressed RLE, so that `COCO.loadRes(path)` reads the file as it is
//! (loadRes takes compressed RLE only); [`read_results`] also takes uncompressed RLE
//! (`"counts": [runs]`, as `pycocotools.mask.frPyObjects` does), each run at most
//! pycocotools' 32 bits. Either way the mask is a [`CocoRle`].
//!
//! With both fields present, `loadRes` takes each detection's area from its `bbox` (w x h).
//! For mask AP, seg3d-eval uses the mask's area, as detectron2 does: it drops the boxes before
//! handing mask results to `loadRes` ("to force COCO to use the segmentation area"). Box AP
//! uses the box area either way.

use std::io::Write;
use std::path::Path;

use seg3d_core::CocoRle;
use serde::{Deserialize, Deserializer, Serialize};

use crate::error::{EvalError, Result};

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
    /// The mask: written as compressed RLE, read from compressed or uncompressed RLE
    /// ([`read_segmentation`]).
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "read_segmentation")]
    pub segmentation: Option<CocoRle>,
}

#[derive(Deserialize)]
#[serde(untagged, expecting = "\"counts\" as a compressed RLE string or a list of run lengths")]
enum RawCounts {
    Runs(Vec<u64>),
    Compressed(String),
}

#[derive(Deserialize)]
struct RawRle {
    size: [u32; 2],
    counts: RawCounts,
}

/// Reads a result's `segmentation` as pycocotools takes it (`frPyObjects`):
/// `{"size": [h, w], "counts": "<compressed string>"}` or `{"size": [h, w], "counts": [runs]}`
/// (`null` is no mask). The runs must cover `h * w` pixels, and each must fit pycocotools' 32-bit
/// counts, which would otherwise wrap it silently.
pub fn read_segmentation<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<Option<CocoRle>, D::Error> {
    use serde::de::Error;
    let Some(raw) = Option::<RawRle>::deserialize(d)? else { return Ok(None) };
    let [h, w] = raw.size;
    let rle = match raw.counts {
        RawCounts::Compressed(s) => CocoRle::parse(h, w, &s),
        RawCounts::Runs(runs) => {
            let runs = runs
                .iter()
                .enumerate()
                .map(|(k, &r)| {
                    u32::try_from(r).map_err(|_| {
                        D::Error::custom(format!(
                            "RLE counts: run {k} is {r} pixels, more than pycocotools' 32-bit counts hold \
                             (at most {})",
                            u32::MAX
                        ))
                    })
                })
                .collect::<std::result::Result<Vec<u32>, D::Error>>()?;
            CocoRle::from_runs(h, w, runs)
        }
    };
    rle.map(Some).map_err(D::Error::custom)
}

/// The file's text: a JSON list with one result per line, then a newline.
pub fn results_json(results: &[CocoResult]) -> String {
    let mut s = String::from("[");
    for (n, r) in results.iter().enumerate() {
        s.push_str(if n == 0 { "\n" } else { ",\n" });
        // Numbers, optional numbers and a CocoRle (always valid): nothing here can fail.
        s.push_str(&serde_json::to_string(r).expect("a COCO result serialises"));
    }
    s.push_str("\n]\n");
    s
}

/// Writes a results file; with `overwrite = false` an existing file is an
/// [`EvalError::OutputExists`] and is left untouched.
pub fn write_results(path: &Path, results: &[CocoResult], overwrite: bool) -> Result<()> {
    let text = results_json(results);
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

#[cfg(test)]
mod tests {
    use super::*;

    fn result(segmentation: &str) -> std::result::Result<CocoResult, serde_json::Error> {
        serde_json::from_str(&format!(
            r#"{{"image_id": 0, "category_id": 1, "score": 0.5, "segmentation": {segmentation}}}"#
        ))
    }

    #[test]
    fn both_counts_forms_read_into_the_same_rle_written_compressed() {
        // pycocotools' string for the runs 7, 3, 2, 3, 2, 3, 15 (a 3x3 square at x 1..4, y 2..5 in
        // 7x5): 7, 3, 2, then 3 - 3 = 0, 2 - 2 = 0, 3 - 3 = 0, 15 - 2 = 13, one character each.
        let compressed = result(r#"{"size": [5, 7], "counts": "732000="}"#).unwrap();
        let runs = result(r#"{"size": [5, 7], "counts": [7, 3, 2, 3, 2, 3, 15]}"#).unwrap();
        let want = CocoRle::from_runs(5, 7, vec![7, 3, 2, 3, 2, 3, 15]).unwrap();
        assert_eq!(compressed.segmentation.as_ref(), Some(&want));
        assert_eq!(runs, compressed);
        let json = serde_json::to_string(&runs).unwrap();
        assert!(json.ends_with(r#""segmentation":{"size":[5,7],"counts":"732000="}}"#), "{json}");
        assert_eq!(serde_json::from_str::<CocoResult>(&json).unwrap(), runs);
        // No mask: the field left out, or null.
        assert_eq!(result("null").unwrap().segmentation, None);
        let boxed: CocoResult =
            serde_json::from_str(r#"{"image_id": 0, "category_id": 1, "score": 0.5, "bbox": [0, 0, 1, 1]}"#).unwrap();
        assert_eq!(boxed.segmentation, None);
        assert!(!serde_json::to_string(&boxed).unwrap().contains("segmentation"));
    }

    #[test]
    fn malformed_counts_say_what_is_wrong() {
        let e = |s: &str| result(s).unwrap_err().to_string();
        // A run beyond pycocotools' 32 bits, in runs that do cover the 65536 x 65536 image.
        let big = e(r#"{"size": [65536, 65536], "counts": [4294967296]}"#);
        assert!(big.contains("run 0 is 4294967296 pixels") && big.contains("32-bit"), "{big}");
        let most = result(r#"{"size": [65536, 65536], "counts": [0, 4294967295, 1]}"#).unwrap();
        assert_eq!(most.segmentation.unwrap().runs(), [0, u32::MAX, 1], "runs up to u32::MAX are fine");
        assert!(e(r#"{"size": [5, 7], "counts": [7, 3]}"#).contains("add up to 10 pixels"));
        assert!(e(r#"{"size": [5, 7], "counts": "73"}"#).contains("add up to 10 pixels"));
        assert!(e(r#"{"size": [5, 7], "counts": "7~"}"#).contains("outside '0'..='o'"));
        assert!(e(r#"{"size": [5, 7], "counts": 7}"#).contains("compressed RLE string or a list"));
        assert!(e(r#"{"size": [5, 7], "counts": [7, -3]}"#).contains("compressed RLE string or a list"));
    }
}

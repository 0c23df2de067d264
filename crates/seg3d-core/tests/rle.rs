//! COCO RLE against pycocotools 2.0.11: for every mask of
//! `tests/fixtures/rle_pycocotools.json` (made by `tests/reference/rle_pycocotools.py` at the
//! repository root; the masks are stored as row-major runs, so nothing here depends on COCO's
//! column-major order), our encoding is exactly pycocotools' `mask.encode` string, our
//! decoding of that string is exactly the mask, and area and box are `mask.area` and
//! `mask.toBbox`. The expected strings come from pycocotools, not from this crate.

use std::path::PathBuf;

use seg3d_core::{CocoRle, Mask, RleError};
use serde::Deserialize;

#[derive(Deserialize)]
struct Case {
    name: String,
    size: [u32; 2],
    row_major_runs: Vec<usize>,
    pycocotools_counts: String,
    pycocotools_area: u64,
    pycocotools_bbox: [f64; 4],
}

#[derive(Deserialize)]
struct Fixture {
    pycocotools: String,
    masks: Vec<Case>,
}

fn fixture() -> Fixture {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/rle_pycocotools.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The mask from its row-major runs (outside first).
fn mask_of(c: &Case) -> Mask {
    let [h, w] = c.size;
    let mut bits = Vec::with_capacity((h * w) as usize);
    for (k, &r) in c.row_major_runs.iter().enumerate() {
        bits.extend(std::iter::repeat_n(k % 2 == 1, r));
    }
    Mask::new(w, h, bits).unwrap()
}

#[test]
fn encoding_equals_pycocotools_and_decoding_gives_the_masks() {
    let f = fixture();
    assert_eq!(f.pycocotools, "2.0.11");
    assert!(f.masks.len() >= 20, "the fixture's {} masks", f.masks.len());
    for c in &f.masks {
        let mask = mask_of(c);
        let ours = CocoRle::encode(&mask);
        assert_eq!(ours.counts(), c.pycocotools_counts, "{}: encoding", c.name);
        assert_eq!([ours.height(), ours.width()], c.size, "{}: size", c.name);
        let theirs = CocoRle::parse(c.size[0], c.size[1], &c.pycocotools_counts).unwrap();
        assert_eq!(theirs.decode(), mask, "{}: decoding pycocotools' string", c.name);
        assert_eq!(theirs.area(), c.pycocotools_area, "{}: area", c.name);
        assert_eq!(theirs.area(), mask.count() as u64);
        assert_eq!(theirs.bbox().map(f64::from), c.pycocotools_bbox, "{}: bbox", c.name);
    }
}

#[test]
fn json_form_round_trips() {
    let f = fixture();
    let c = f.masks.iter().find(|c| c.name == "blobs_101x67").unwrap();
    let rle = CocoRle::encode(&mask_of(c));
    let json = serde_json::to_string(&rle).unwrap();
    assert_eq!(json, format!("{{\"size\":[101,67],\"counts\":{:?}}}", c.pycocotools_counts));
    assert_eq!(serde_json::from_str::<CocoRle>(&json).unwrap(), rle);
}

#[test]
fn malformed_rle_is_refused_with_the_reason() {
    let f = fixture();
    let c = f.masks.iter().find(|c| c.name == "blobs_37x53").unwrap();
    let [h, w] = c.size;
    // The right string with the wrong size: the runs no longer cover the image.
    assert_eq!(
        CocoRle::parse(w, h + 1, &c.pycocotools_counts),
        Err(RleError::SumMismatch { sum: (h * w) as u64, height: w, width: h + 1 })
    );
    // Cut short: dropping the last character leaves fewer pixels (or a number cut in half).
    let cut = &c.pycocotools_counts[..c.pycocotools_counts.len() - 1];
    assert!(matches!(CocoRle::parse(h, w, cut), Err(RleError::SumMismatch { .. } | RleError::Truncated { .. })));
    // A character outside pycocotools' alphabet.
    let mut bad = c.pycocotools_counts.clone();
    bad.insert(3, '~');
    assert_eq!(CocoRle::parse(h, w, &bad), Err(RleError::BadCharacter { position: 3, character: '~' }));
    // Uncompressed runs are checked the same way.
    assert_eq!(CocoRle::from_runs(2, 2, vec![1, 2]), Err(RleError::SumMismatch { sum: 3, height: 2, width: 2 }));
    // From JSON, the reason reaches the message.
    let e = serde_json::from_str::<CocoRle>(r#"{"size": [3, 3], "counts": "5"}"#).unwrap_err().to_string();
    assert!(e.contains("add up to 5 pixels") && e.contains("[3, 3] has 9"), "{e}");
}

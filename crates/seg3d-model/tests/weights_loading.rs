//! Weights files: the full-size preset expects exactly torchvision's state dict, broken files
//! fail with errors that name the tensor, and f16 / bf16 storage loads.

use std::collections::{BTreeMap, HashMap};

use safetensors::SafeTensors;
use safetensors::tensor::TensorView;
use seg3d_model::{
    DIGEST_METADATA_KEY, MaskRcnn, ModelConfig, ModelError, WeightFile, digests_json, metadata_digest_name,
};
use seg3d_testkit::device;
use seg3d_testkit::parity::low_precision_matches;

/// The preset's expected tensors equal the reference state dict's names and shapes; returns the
/// JSON for further checks.
fn preset_matches(config: &ModelConfig, json_file: &str) -> serde_json::Value {
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(seg3d_testkit::fixture_path(json_file)).unwrap()).unwrap();
    let reference: BTreeMap<String, Vec<usize>> = json["names"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.as_array().unwrap().iter().map(|d| d.as_u64().unwrap() as usize).collect()))
        .collect();
    let expected: BTreeMap<String, Vec<usize>> = MaskRcnn::expected_tensors(config).unwrap().into_iter().collect();
    let missing: Vec<_> = reference.keys().filter(|k| !expected.contains_key(*k)).collect();
    let extra: Vec<_> = expected.keys().filter(|k| !reference.contains_key(*k)).collect();
    assert!(missing.is_empty(), "{json_file}: the preset does not load {missing:?}");
    assert!(extra.is_empty(), "{json_file}: the preset wants tensors the reference does not have: {extra:?}");
    for (name, shape) in &reference {
        assert_eq!(&expected[name], shape, "{json_file}: shape of {name}");
    }
    json
}

fn strings(v: &serde_json::Value) -> Vec<String> {
    v.as_array().unwrap().iter().map(|c| c.as_str().unwrap().to_string()).collect()
}

#[test]
fn full_size_preset_expects_exactly_torchvisions_state_dict() {
    let config = ModelConfig::torchvision_maskrcnn_resnet50_fpn_coco();
    let json = preset_matches(&config, "maskrcnn_resnet50_fpn_coco_state_dict.json");
    assert_eq!(config.class_names, strings(&json["categories"]));
}

#[test]
fn detectron2_mask_rcnn_preset_expects_exactly_its_state_dict() {
    let config = ModelConfig::detectron2_mask_rcnn_r50_fpn_3x_coco();
    let json = preset_matches(&config, "d2_mask_rcnn_R_50_FPN_3x_state_dict.json");
    assert_eq!(json["names"].as_object().unwrap().len(), 307);
    assert_eq!(config.class_names, strings(&json["class_names"]));
}

#[test]
fn detectron2_pointrend_preset_expects_exactly_its_311_tensors() {
    let config = ModelConfig::detectron2_pointrend_rcnn_r50_fpn_3x_coco();
    let json = preset_matches(&config, "d2_pointrend_rcnn_R_50_FPN_3x_coco_state_dict.json");
    assert_eq!(json["names"].as_object().unwrap().len(), 311);
    assert_eq!(config.class_names, strings(&json["class_names"]));
}

/// Rewrites the r18n fixture weights through `edit` into a temporary file, recording the
/// digests of the edited tensors as a writer would: the loader's own checks (names, shapes,
/// finite values) are then what refuse it, not the digest check.
fn edited_weights(edit: impl Fn(&mut Vec<(String, Vec<usize>, Vec<u8>)>)) -> tempfile::NamedTempFile {
    let bytes = std::fs::read(seg3d_testkit::fixture_path("tv_r18n.safetensors")).unwrap();
    let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> =
        st.tensors().into_iter().map(|(n, v)| (n, v.shape().to_vec(), v.data().to_vec())).collect();
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    edit(&mut tensors);
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .map(|(n, s, d)| (n.clone(), TensorView::new(safetensors::Dtype::F32, s.clone(), d).unwrap()))
        .collect();
    let mut metadata: HashMap<String, String> = meta.metadata().clone().unwrap_or_default();
    metadata.remove(DIGEST_METADATA_KEY);
    let digested: Vec<(String, &[u8])> = tensors
        .iter()
        .map(|(n, _, d)| (n.clone(), d.as_slice()))
        .chain(metadata.iter().map(|(k, v)| (metadata_digest_name(k), v.as_bytes())))
        .collect();
    metadata.insert(DIGEST_METADATA_KEY.to_string(), digests_json(digested.iter().map(|(n, b)| (n.as_str(), *b))));
    let out = safetensors::serialize(views, Some(metadata)).unwrap();
    let file = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(file.path(), out).unwrap();
    file
}

fn load_err(file: &tempfile::NamedTempFile) -> ModelError {
    MaskRcnn::load(file.path(), &device("flex")).expect_err("a broken file must not load")
}

const VICTIM: &str = "roi_heads.box_head.fc6.weight";

#[test]
fn a_removed_tensor_is_named() {
    let f = edited_weights(|t| t.retain(|(n, _, _)| n != VICTIM));
    let err = load_err(&f);
    assert!(matches!(&err, ModelError::MissingTensor { name, .. } if name == VICTIM), "{err}");
    assert!(err.to_string().contains(VICTIM));
}

#[test]
fn a_renamed_tensor_is_missing_and_unexpected() {
    let f = edited_weights(|t| {
        for e in t.iter_mut() {
            if e.0 == VICTIM {
                e.0 = "roi_heads.box_head.fc6.weights".into();
            }
        }
    });
    let err = load_err(&f);
    assert!(matches!(&err, ModelError::MissingTensor { name, .. } if name == VICTIM), "{err}");
}

#[test]
fn an_extra_tensor_is_unexpected() {
    let f = edited_weights(|t| t.push(("roi_heads.extra.weight".into(), vec![2], vec![0; 8])));
    let err = load_err(&f);
    assert!(
        matches!(&err, ModelError::UnexpectedTensors { names } if names == &["roi_heads.extra.weight".to_string()]),
        "{err}"
    );
}

#[test]
fn a_reshaped_tensor_names_both_shapes() {
    let f = edited_weights(|t| {
        for e in t.iter_mut() {
            if e.0 == VICTIM {
                let (a, b) = (e.1[0], e.1[1]);
                e.1 = vec![b, a];
            }
        }
    });
    let err = load_err(&f);
    match &err {
        ModelError::ShapeMismatch { name, expected, found } => {
            assert_eq!(name, VICTIM);
            assert_eq!(expected.len(), 2);
            assert_eq!(found, &vec![expected[1], expected[0]]);
        }
        other => panic!("expected a shape mismatch, got {other}"),
    }
    let msg = err.to_string();
    assert!(msg.contains(VICTIM) && msg.contains("expects"), "{msg}");
}

#[test]
fn a_truncated_file_is_a_format_error() {
    let bytes = std::fs::read(seg3d_testkit::fixture_path("tv_r18n.safetensors")).unwrap();
    let f = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(f.path(), &bytes[..bytes.len() / 2]).unwrap();
    let err = WeightFile::open(f.path()).err().expect("truncated file must fail");
    assert!(matches!(err, ModelError::WeightsFormat { .. }), "{err}");
    assert!(err.to_string().contains("truncated"), "{err}");
}

#[test]
fn a_missing_file_is_an_io_error_naming_the_path() {
    let err = WeightFile::open("/nonexistent/model.safetensors").err().unwrap();
    assert!(err.to_string().contains("/nonexistent/model.safetensors"), "{err}");
}

#[test]
fn f16_weights_load_and_match_the_reference() {
    low_precision_matches(&seg3d_testkit::fixture_path("tv_r18n_f16.safetensors"), "tv_r18n_f16_synth.safetensors");
}

#[test]
fn bf16_weights_load_and_match_the_reference() {
    low_precision_matches(&seg3d_testkit::fixture_path("tv_r18n_bf16.safetensors"), "tv_r18n_bf16_synth.safetensors");
}

#[test]
fn a_nan_or_infinite_weight_is_refused_naming_the_tensor() {
    for (value, shown) in [(f32::NAN, "NaN"), (f32::INFINITY, "inf"), (f32::NEG_INFINITY, "-inf")] {
        let f = edited_weights(|t| {
            let e = t.iter_mut().find(|e| e.0 == VICTIM).unwrap();
            e.2[4 * 17..4 * 18].copy_from_slice(&value.to_le_bytes());
        });
        let err = load_err(&f);
        assert!(matches!(&err, ModelError::NonFiniteTensor { name, index: 17, .. } if name == VICTIM), "{err}");
        let msg = err.to_string();
        assert!(msg.contains(VICTIM) && msg.contains(shown), "{msg}");
        // `seg3d inspect`'s check reads every tensor and refuses it too.
        let err = WeightFile::open(f.path()).unwrap().verify().expect_err("verify reads every value");
        assert!(matches!(&err, ModelError::NonFiniteTensor { name, .. } if name == VICTIM), "{err}");
    }
}

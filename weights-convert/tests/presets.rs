//! The full-size presets against the committed state-dict name/shape lists of the published
//! models (written by the reference scripts from torchvision and detectron2 themselves): the
//! names select the right preset, and the preset expects exactly those tensors.

use std::collections::BTreeMap;
use std::path::PathBuf;

use seg3d_convert::Preset;
use seg3d_convert::presets::detect;
use seg3d_model::MaskRcnn;

fn state_dict(json_file: &str) -> BTreeMap<String, Vec<usize>> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures").join(json_file);
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    json["names"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.as_array().unwrap().iter().map(|d| d.as_u64().unwrap() as usize).collect()))
        .collect()
}

/// The R-101 layout: res4 (torchvision layer3) with 23 blocks, blocks 6..22 shaped like 5.
fn with_resnet101(sd: &BTreeMap<String, Vec<usize>>, stage: &str) -> BTreeMap<String, Vec<usize>> {
    let mut out = sd.clone();
    let last = format!("{stage}5.");
    for (name, shape) in sd {
        if let Some(rest) = name.strip_prefix(&last) {
            for b in 6..23 {
                out.insert(format!("{stage}{b}.{rest}"), shape.clone());
            }
        }
    }
    out
}

fn check(sd: &BTreeMap<String, Vec<usize>>, preset: Preset) {
    let names: Vec<&str> = sd.keys().map(String::as_str).collect();
    assert_eq!(detect(&names), Ok(preset));
    let expected: BTreeMap<String, Vec<usize>> =
        MaskRcnn::expected_tensors(&preset.config()).unwrap().into_iter().collect();
    assert_eq!(&expected, sd, "{preset}: expected tensors");
}

#[test]
fn torchvision_coco_state_dict_is_the_torchvision_preset() {
    check(&state_dict("maskrcnn_resnet50_fpn_coco_state_dict.json"), Preset::TorchvisionMaskRcnnR50Fpn);
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/maskrcnn_resnet50_fpn_coco_state_dict.json");
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let categories: Vec<&str> = json["categories"].as_array().unwrap().iter().map(|c| c.as_str().unwrap()).collect();
    let config = Preset::TorchvisionMaskRcnnR50Fpn.config();
    assert_eq!(config.class_names, categories);
    // 91 ids: background, the 80 COCO classes and 10 unused ids.
    assert_eq!(config.num_classes, 91);
    assert_eq!(config.class_names.iter().filter(|c| *c == "N/A").count(), 10);
}

/// The block count comes from torchvision's own names (layer3, detectron2's res4): an R-101
/// torchvision state dict is told apart from the R-50 preset, and a basic-block one too.
#[test]
fn torchvision_state_dicts_of_other_depths_are_refused_by_their_layer3() {
    let r50 = state_dict("maskrcnn_resnet50_fpn_coco_state_dict.json");
    let r101 = with_resnet101(&r50, "backbone.body.layer3.");
    assert_eq!(r101.len(), 307 + 17 * 3 * 5);
    let names: Vec<&str> = r101.keys().map(String::as_str).collect();
    let err = detect(&names).unwrap_err();
    assert!(err.starts_with("a torchvision model with 23 blocks in layer3; the only torchvision preset"), "{err}");
    let basic: Vec<&str> =
        r50.keys().map(String::as_str).filter(|n| !n.contains(".conv3.") && !n.contains(".bn3.")).collect();
    let err = detect(&basic).unwrap_err();
    assert!(err.starts_with("a torchvision model with 6 blocks in layer3 and basic blocks;"), "{err}");
}

#[test]
fn detectron2_mask_rcnn_state_dicts_are_the_r50_and_r101_presets() {
    let r50 = state_dict("d2_mask_rcnn_R_50_FPN_3x_state_dict.json");
    assert_eq!(r50.len(), 307);
    check(&r50, Preset::MaskRcnnR50Fpn3x);
    let r101 = with_resnet101(&r50, "backbone.bottom_up.res4.");
    // 17 more blocks of three convs, each with a weight and four frozen batch norm tensors.
    assert_eq!(r101.len(), 307 + 17 * 3 * 5);
    check(&r101, Preset::MaskRcnnR101Fpn3x);
}

#[test]
fn detectron2_pointrend_state_dicts_are_the_pointrend_presets() {
    let r50 = state_dict("d2_pointrend_rcnn_R_50_FPN_3x_coco_state_dict.json");
    assert_eq!(r50.len(), 311);
    check(&r50, Preset::PointRendR50Fpn3x);
    // The 1x model has the same tensors and config; only its name differs.
    assert_eq!(Preset::PointRendR50Fpn1x.config(), Preset::PointRendR50Fpn3x.config());
    check(&with_resnet101(&r50, "backbone.bottom_up.res4."), Preset::PointRendR101Fpn3x);
}

#[test]
fn the_presets_class_lists_match_the_published_ones() {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/d2_mask_rcnn_R_50_FPN_3x_state_dict.json");
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let names: Vec<String> =
        json["class_names"].as_array().unwrap().iter().map(|c| c.as_str().unwrap().into()).collect();
    for p in
        [Preset::MaskRcnnR50Fpn3x, Preset::MaskRcnnR101Fpn3x, Preset::PointRendR50Fpn1x, Preset::PointRendR101Fpn3x]
    {
        assert_eq!(p.config().class_names, names, "{p}");
    }
}

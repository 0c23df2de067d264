//! How the checkpoints spell the tensors, in one place. The modules ask for every tensor by one
//! name, detectron2's (the crate follows detectron2's module tree: `backbone.bottom_up.res2.0.
//! conv1.norm.weight`); the loader looks that name up as the file spells it
//! ([`checkpoint_name`]), so that no module needs to know which reference wrote the file and
//! every error names the tensor as the user's file has it.
//!
//! Two tables hold every spelling that differs:
//!
//! * [`TORCHVISION`]: torchvision's `state_dict` keeps the same tensors under other names
//!   (`backbone.body.layer1.0.bn1.weight` is `backbone.bottom_up.res2.0.conv1.norm.weight`);
//! * [`LATER`]: detectron2's PointRend coarse head was published with `coarse_mask_fc{i}` and
//!   later renamed `fc{i}` (detectron2's own loader maps between the two). seg3d asks for and
//!   `weights-convert` writes the published name ([`published_name`]); the loader also finds
//!   the later one ([`other_spelling`]).
//!
//! A pattern is a name's beginning up to and including the dot before the parameter name
//! (`weight`, `bias`, `running_mean`, ...), which follows it unchanged and holds no dot. `{k}`
//! in a pattern stands for a number counted from `k`: `layer{1}` and `res{2}` say that `layer1`
//! is `res2`, `layer2` is `res3`, and so on. Numbers are written without leading zeros.

use crate::config::Flavour;

/// (torchvision pattern, seg3d pattern) for every tensor whose torchvision name differs; the
/// other names (`roi_heads.box_predictor.*`) are the same in both.
const TORCHVISION: &[(&str, &str)] = &[
    ("backbone.body.conv1.", "backbone.bottom_up.stem.conv1."),
    ("backbone.body.bn1.", "backbone.bottom_up.stem.conv1.norm."),
    ("backbone.body.layer{1}.{0}.conv{1}.", "backbone.bottom_up.res{2}.{0}.conv{1}."),
    ("backbone.body.layer{1}.{0}.bn{1}.", "backbone.bottom_up.res{2}.{0}.conv{1}.norm."),
    ("backbone.body.layer{1}.{0}.downsample.0.", "backbone.bottom_up.res{2}.{0}.shortcut."),
    ("backbone.body.layer{1}.{0}.downsample.1.", "backbone.bottom_up.res{2}.{0}.shortcut.norm."),
    ("backbone.fpn.inner_blocks.{0}.0.", "backbone.fpn_lateral{2}."),
    ("backbone.fpn.layer_blocks.{0}.0.", "backbone.fpn_output{2}."),
    ("rpn.head.conv.0.0.", "proposal_generator.rpn_head.conv."),
    ("rpn.head.cls_logits.", "proposal_generator.rpn_head.objectness_logits."),
    ("rpn.head.bbox_pred.", "proposal_generator.rpn_head.anchor_deltas."),
    ("roi_heads.box_head.fc{6}.", "roi_heads.box_head.fc{1}."),
    ("roi_heads.mask_head.{0}.0.", "roi_heads.mask_head.mask_fcn{1}."),
    ("roi_heads.mask_predictor.conv5_mask.", "roi_heads.mask_head.deconv."),
    ("roi_heads.mask_predictor.mask_fcn_logits.", "roi_heads.mask_head.predictor."),
];

/// (later pattern, published pattern): names detectron2 changed after publishing checkpoints
/// under the published ones.
const LATER: &[(&str, &str)] =
    &[("roi_heads.mask_head.coarse_head.fc{0}.", "roi_heads.mask_head.coarse_head.coarse_mask_fc{0}.")];

/// How a file of `flavour` spells the tensor the modules call `name` (seg3d's spelling).
pub fn checkpoint_name(flavour: Flavour, name: &str) -> String {
    match flavour {
        Flavour::Torchvision => rename(TORCHVISION, name, Direction::Backward).unwrap_or_else(|| name.to_string()),
        Flavour::Detectron2 => name.to_string(),
    }
}

/// The name the modules use for the tensor a file of `flavour` stores as `stored`: the
/// inverse of [`checkpoint_name`], and a later detectron2 spelling becomes the published one.
/// Names of no table come back as they are.
pub fn canonical_name(flavour: Flavour, stored: &str) -> String {
    let name = match flavour {
        Flavour::Torchvision => rename(TORCHVISION, stored, Direction::Forward).unwrap_or_else(|| stored.to_string()),
        Flavour::Detectron2 => stored.to_string(),
    };
    published_name(&name).unwrap_or(name)
}

/// The published spelling of a name written the later way, if it is one.
pub fn published_name(name: &str) -> Option<String> {
    rename(LATER, name, Direction::Forward)
}

/// The later spelling of a published name (as [`checkpoint_name`] gives it), if it has one:
/// the loader's second try.
pub(super) fn other_spelling(name: &str) -> Option<String> {
    rename(LATER, name, Direction::Backward)
}

/// Which way a table is read: from its first patterns to its second, or back.
#[derive(Clone, Copy)]
enum Direction {
    Forward,
    Backward,
}

/// `name` written with the other pattern of the first pair of `table` whose pattern (on the
/// side `direction` reads from) it matches.
fn rename(table: &[(&str, &str)], name: &str, direction: Direction) -> Option<String> {
    table.iter().find_map(|&(first, second)| match direction {
        Direction::Forward => rewrite(name, first, second),
        Direction::Backward => rewrite(name, second, first),
    })
}

/// `name` with the pattern `from` replaced by `to`, when `name` is `from` followed by one
/// parameter name; the numbers are carried over, each shifted from its base in `from` to its
/// base in `to`.
fn rewrite(name: &str, from: &str, to: &str) -> Option<String> {
    let (numbers, param) = match_pattern(name, from)?;
    if param.is_empty() || param.contains('.') {
        return None;
    }
    let mut out = String::with_capacity(name.len() + to.len());
    let mut numbers = numbers.into_iter();
    let mut pattern = to;
    while let Some((literal, rest)) = pattern.split_once('{') {
        let (base, rest) = rest.split_once('}')?;
        out.push_str(literal);
        out.push_str(&numbers.next()?.checked_add(base.parse::<usize>().ok()?)?.to_string());
        pattern = rest;
    }
    if numbers.next().is_some() {
        return None;
    }
    out.push_str(pattern);
    out.push_str(param);
    Some(out)
}

/// The numbers (counted from their bases) of `name` matched against `pattern`, and the rest
/// of `name` after the pattern.
fn match_pattern<'n>(name: &'n str, pattern: &str) -> Option<(Vec<usize>, &'n str)> {
    let mut numbers = Vec::new();
    let mut rest = name;
    let mut pattern = pattern;
    while let Some((literal, after)) = pattern.split_once('{') {
        let (base, after) = after.split_once('}')?;
        rest = rest.strip_prefix(literal)?;
        let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
        let (number, after_number) = rest.split_at(digits);
        if number.is_empty() || (number.len() > 1 && number.starts_with('0')) {
            return None;
        }
        numbers.push(number.parse::<usize>().ok()?.checked_sub(base.parse::<usize>().ok()?)?);
        rest = after_number;
        pattern = after;
    }
    Some((numbers, rest.strip_prefix(pattern)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    use std::collections::{BTreeMap, BTreeSet};

    /// Names and shapes of a reference state dict (`tests/fixtures/{file}`).
    fn state_dict(file: &str) -> BTreeMap<String, serde_json::Value> {
        let path = format!("{}/../../tests/fixtures/{file}", env!("CARGO_MANIFEST_DIR"));
        let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        json["names"].as_object().unwrap().clone().into_iter().collect()
    }

    /// Every tensor of torchvision's `maskrcnn_resnet50_fpn` state dict (the fixture's names).
    fn torchvision_state_dict() -> Vec<String> {
        state_dict("maskrcnn_resnet50_fpn_coco_state_dict.json").into_keys().collect()
    }

    #[test]
    fn patterns_are_well_formed_and_pair_up() {
        for (a, b) in TORCHVISION.iter().chain(LATER) {
            for p in [a, b] {
                assert!(p.ends_with('.'), "{p}");
                let bases: Vec<&str> = p.split('{').skip(1).map(|s| s.split_once('}').unwrap().0).collect();
                assert!(bases.iter().all(|b| b.parse::<usize>().is_ok()), "{p}");
            }
            assert_eq!(a.matches('{').count(), b.matches('{').count(), "{a} / {b}");
            assert_eq!(a.matches('}').count(), a.matches('{').count(), "{a}");
        }
    }

    #[test]
    fn torchvision_names_become_detectron2_ones() {
        let tv = Flavour::Torchvision;
        let cases = [
            ("backbone.body.conv1.weight", "backbone.bottom_up.stem.conv1.weight"),
            ("backbone.body.bn1.running_var", "backbone.bottom_up.stem.conv1.norm.running_var"),
            ("backbone.body.layer1.0.conv3.weight", "backbone.bottom_up.res2.0.conv3.weight"),
            ("backbone.body.layer3.22.bn2.bias", "backbone.bottom_up.res4.22.conv2.norm.bias"),
            ("backbone.body.layer4.0.downsample.0.weight", "backbone.bottom_up.res5.0.shortcut.weight"),
            (
                "backbone.body.layer2.0.downsample.1.running_mean",
                "backbone.bottom_up.res3.0.shortcut.norm.running_mean",
            ),
            ("backbone.fpn.inner_blocks.0.0.weight", "backbone.fpn_lateral2.weight"),
            ("backbone.fpn.layer_blocks.3.0.bias", "backbone.fpn_output5.bias"),
            ("rpn.head.conv.0.0.weight", "proposal_generator.rpn_head.conv.weight"),
            ("rpn.head.cls_logits.bias", "proposal_generator.rpn_head.objectness_logits.bias"),
            ("rpn.head.bbox_pred.weight", "proposal_generator.rpn_head.anchor_deltas.weight"),
            ("roi_heads.box_head.fc6.weight", "roi_heads.box_head.fc1.weight"),
            ("roi_heads.box_head.fc7.bias", "roi_heads.box_head.fc2.bias"),
            ("roi_heads.box_predictor.cls_score.weight", "roi_heads.box_predictor.cls_score.weight"),
            ("roi_heads.mask_head.3.0.weight", "roi_heads.mask_head.mask_fcn4.weight"),
            ("roi_heads.mask_predictor.conv5_mask.weight", "roi_heads.mask_head.deconv.weight"),
            ("roi_heads.mask_predictor.mask_fcn_logits.bias", "roi_heads.mask_head.predictor.bias"),
        ];
        for (stored, canonical) in cases {
            assert_eq!(canonical_name(tv, stored), canonical, "{stored}");
            assert_eq!(checkpoint_name(tv, canonical), stored, "{canonical}");
            assert_eq!(checkpoint_name(Flavour::Detectron2, canonical), canonical);
        }
    }

    #[test]
    fn near_misses_are_left_alone() {
        let tv = Flavour::Torchvision;
        // Torchvision-like names that no torchvision pattern matches.
        for name in [
            // Below a pattern's base: torchvision has no fc5.
            "roi_heads.box_head.fc5.weight",
            // Leading zeros, missing numbers, a parameter with a dot, no parameter at all.
            "backbone.body.layer01.0.conv1.weight",
            "backbone.body.layer.0.conv1.weight",
            "backbone.body.layer1.0.conv1.norm.weight",
            "backbone.body.conv1.",
            "backbone.body.conv1",
            // An index too large for a number.
            "roi_heads.mask_head.99999999999999999999999.0.weight",
            // Already spelled detectron2's way.
            "backbone.bottom_up.res2.0.conv1.weight",
        ] {
            assert_eq!(canonical_name(tv, name), name, "{name}");
        }
        // Detectron2-like names that no seg3d pattern matches.
        for name in [
            "roi_heads.box_head.fc0.weight",
            "backbone.fpn_lateral1.weight",
            "backbone.bottom_up.res1.0.conv1.weight",
            "backbone.bottom_up.res02.0.conv1.weight",
            "backbone.bottom_up.res2.0.conv1.norm.x.weight",
            "roi_heads.mask_head.mask_fcn0.weight",
            "backbone.body.layer1.0.conv1.weight",
        ] {
            assert_eq!(checkpoint_name(tv, name), name, "{name}");
        }
        // A conv and its norm differ only in the parameter's dot.
        assert_eq!(checkpoint_name(tv, "backbone.bottom_up.stem.conv1.norm.bias"), "backbone.body.bn1.bias");
        assert_eq!(checkpoint_name(tv, "backbone.bottom_up.stem.conv1.bias"), "backbone.body.conv1.bias");
        assert_eq!(checkpoint_name(tv, "roi_heads.box_head.fc5.weight"), "roi_heads.box_head.fc10.weight");
    }

    /// Every name of the real state dict is renamed by exactly one pattern (or by none, where
    /// the spellings agree), comes back as it was, and no two land on the same name; and every
    /// pattern is used by it.
    #[test]
    fn the_torchvision_state_dict_round_trips_and_uses_every_pattern() {
        let names = torchvision_state_dict();
        assert_eq!(names.len(), 307);
        let mut used = vec![0usize; TORCHVISION.len()];
        let mut canonical = std::collections::BTreeSet::new();
        for name in &names {
            let matches: Vec<usize> = (0..TORCHVISION.len())
                .filter(|&i| rewrite(name, TORCHVISION[i].0, TORCHVISION[i].1).is_some())
                .collect();
            assert!(matches.len() <= 1, "{name} matches patterns {matches:?}");
            if let [i] = matches[..] {
                used[i] += 1;
            } else {
                assert!(name.starts_with("roi_heads.box_predictor."), "{name} is renamed by no pattern");
            }
            let c = canonical_name(Flavour::Torchvision, name);
            assert_eq!(&checkpoint_name(Flavour::Torchvision, &c), name);
            assert!(canonical.insert(c), "two names become one");
        }
        for ((tv, _), n) in TORCHVISION.iter().zip(used) {
            assert!(n > 0, "the state dict has no tensor of {tv}");
        }
        assert!(canonical.iter().all(|n| !n.starts_with("backbone.body.") && !n.starts_with("rpn.")));
    }

    /// torchvision's and detectron2's R-50 FPN Mask R-CNN have the same tensors: renamed, the
    /// one state dict is the other, name for name, and every shape agrees but those that count
    /// the classes (91 and 81 of them).
    #[test]
    fn renamed_torchvision_state_dict_is_detectron2_s() {
        let tv = state_dict("maskrcnn_resnet50_fpn_coco_state_dict.json");
        let d2 = state_dict("d2_mask_rcnn_R_50_FPN_3x_state_dict.json");
        let renamed: BTreeMap<String, &serde_json::Value> =
            tv.iter().map(|(n, shape)| (canonical_name(Flavour::Torchvision, n), shape)).collect();
        assert_eq!(renamed.keys().collect::<Vec<_>>(), d2.keys().collect::<Vec<_>>());
        let class_counting = ["roi_heads.box_predictor.", "roi_heads.mask_head.predictor."];
        for (name, shape) in renamed {
            if !class_counting.iter().any(|p| name.starts_with(p)) {
                assert_eq!(shape, &d2[&name], "{name}");
            }
        }
    }

    /// Every name of detectron2's PointRend state dict, spelled torchvision's way and back, is
    /// itself: the torchvision patterns lose no detectron2 name (and leave the PointRend heads'
    /// names, which torchvision has no spelling of, as they are).
    #[test]
    fn detectron2_names_round_trip_through_torchvision_spelling() {
        let tv = Flavour::Torchvision;
        let names: BTreeSet<String> =
            state_dict("d2_pointrend_rcnn_R_50_FPN_3x_coco_state_dict.json").into_keys().collect();
        assert_eq!(names.len(), 311);
        let spelled: BTreeSet<String> = names.iter().map(|n| checkpoint_name(tv, n)).collect();
        assert_eq!(spelled.len(), names.len(), "two names are spelled alike");
        for name in &names {
            assert_eq!(&canonical_name(tv, &checkpoint_name(tv, name)), name);
            if name.starts_with("roi_heads.mask_head.coarse_head.")
                || name.starts_with("roi_heads.mask_head.point_head.")
            {
                assert_eq!(&checkpoint_name(tv, name), name);
            }
        }
    }

    #[test]
    fn the_coarse_head_layers_have_two_spellings() {
        let published = "roi_heads.mask_head.coarse_head.coarse_mask_fc2.weight";
        let later = "roi_heads.mask_head.coarse_head.fc2.weight";
        assert_eq!(published_name(later).as_deref(), Some(published));
        assert_eq!(other_spelling(published).as_deref(), Some(later));
        assert_eq!(canonical_name(Flavour::Detectron2, later), published);
        assert_eq!(checkpoint_name(Flavour::Detectron2, published), published);
        assert_eq!(published_name(published), None);
        assert_eq!(published_name("roi_heads.mask_head.coarse_head.fcx.weight"), None);
        assert_eq!(other_spelling("roi_heads.box_head.fc1.weight"), None);
    }
}

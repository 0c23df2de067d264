//! The published checkpoints the converter knows: their names, download addresses and seg3d
//! model configs, and how to tell them apart from their tensor names.

use seg3d_model::{Flavour, ModelConfig, canonical_name};

/// A published checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// torchvision `maskrcnn_resnet50_fpn`, COCO (91 ids with their `N/A` gaps).
    TorchvisionMaskRcnnR50Fpn,
    /// detectron2 `mask_rcnn_R_50_FPN_3x`.
    MaskRcnnR50Fpn3x,
    /// detectron2 `mask_rcnn_R_101_FPN_3x`.
    MaskRcnnR101Fpn3x,
    /// detectron2 `pointrend_rcnn_R_50_FPN_1x_coco`.
    PointRendR50Fpn1x,
    /// detectron2 `pointrend_rcnn_R_50_FPN_3x_coco`.
    PointRendR50Fpn3x,
    /// detectron2 `pointrend_rcnn_R_101_FPN_3x_coco`.
    PointRendR101Fpn3x,
}

impl Preset {
    /// Every preset, in the order the help lists them.
    pub const ALL: [Preset; 6] = [
        Preset::TorchvisionMaskRcnnR50Fpn,
        Preset::MaskRcnnR50Fpn3x,
        Preset::MaskRcnnR101Fpn3x,
        Preset::PointRendR50Fpn1x,
        Preset::PointRendR50Fpn3x,
        Preset::PointRendR101Fpn3x,
    ];

    /// The name used on the command line (the reference projects' own names).
    pub fn name(self) -> &'static str {
        match self {
            Preset::TorchvisionMaskRcnnR50Fpn => "maskrcnn_resnet50_fpn",
            Preset::MaskRcnnR50Fpn3x => "mask_rcnn_R_50_FPN_3x",
            Preset::MaskRcnnR101Fpn3x => "mask_rcnn_R_101_FPN_3x",
            Preset::PointRendR50Fpn1x => "pointrend_rcnn_R_50_FPN_1x_coco",
            Preset::PointRendR50Fpn3x => "pointrend_rcnn_R_50_FPN_3x_coco",
            Preset::PointRendR101Fpn3x => "pointrend_rcnn_R_101_FPN_3x_coco",
        }
    }

    /// The preset called `name` (case-insensitive).
    pub fn from_name(name: &str) -> Option<Preset> {
        Preset::ALL.into_iter().find(|p| p.name().eq_ignore_ascii_case(name))
    }

    /// Where the checkpoint is published.
    pub fn url(self) -> &'static str {
        match self {
            Preset::TorchvisionMaskRcnnR50Fpn => {
                "https://download.pytorch.org/models/maskrcnn_resnet50_fpn_coco-bf2d0c1e.pth"
            }
            Preset::MaskRcnnR50Fpn3x => {
                "https://dl.fbaipublicfiles.com/detectron2/COCO-InstanceSegmentation/mask_rcnn_R_50_FPN_3x/137849600/model_final_f10217.pkl"
            }
            Preset::MaskRcnnR101Fpn3x => {
                "https://dl.fbaipublicfiles.com/detectron2/COCO-InstanceSegmentation/mask_rcnn_R_101_FPN_3x/138205316/model_final_a3ec72.pkl"
            }
            Preset::PointRendR50Fpn1x => {
                "https://dl.fbaipublicfiles.com/detectron2/PointRend/InstanceSegmentation/pointrend_rcnn_R_50_FPN_1x_coco/164254221/model_final_736f5a.pkl"
            }
            Preset::PointRendR50Fpn3x => {
                "https://dl.fbaipublicfiles.com/detectron2/PointRend/InstanceSegmentation/pointrend_rcnn_R_50_FPN_3x_coco/164955410/model_final_edd263.pkl"
            }
            Preset::PointRendR101Fpn3x => {
                "https://dl.fbaipublicfiles.com/detectron2/PointRend/InstanceSegmentation/pointrend_rcnn_R_101_FPN_3x_coco/28119983/model_final_3f4d2a.pkl"
            }
        }
    }

    /// The seg3d model config (the 1x and 3x PointRend models differ only in training length).
    pub fn config(self) -> ModelConfig {
        match self {
            Preset::TorchvisionMaskRcnnR50Fpn => ModelConfig::torchvision_maskrcnn_resnet50_fpn_coco(),
            Preset::MaskRcnnR50Fpn3x => ModelConfig::detectron2_mask_rcnn_r50_fpn_3x_coco(),
            Preset::MaskRcnnR101Fpn3x => ModelConfig::detectron2_mask_rcnn_r50_fpn_3x_coco().with_resnet101(),
            Preset::PointRendR50Fpn1x | Preset::PointRendR50Fpn3x => {
                ModelConfig::detectron2_pointrend_rcnn_r50_fpn_3x_coco()
            }
            Preset::PointRendR101Fpn3x => ModelConfig::detectron2_pointrend_rcnn_r50_fpn_3x_coco().with_resnet101(),
        }
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The naming scheme of a state dict.
pub fn flavour_of<'n>(names: impl IntoIterator<Item = &'n str>) -> Option<Flavour> {
    let mut found = None;
    for n in names {
        if n.starts_with("backbone.body.") {
            found = Some(Flavour::Torchvision);
            break;
        }
        if n.starts_with("backbone.bottom_up.") {
            found = Some(Flavour::Detectron2);
            break;
        }
    }
    found
}

/// The flavour as the config file spells it.
pub fn flavour_name(f: Flavour) -> &'static str {
    match f {
        Flavour::Torchvision => "torchvision",
        Flavour::Detectron2 => "detectron2",
    }
}

/// How the flavours' names begin, for messages.
pub fn flavour_prefix(f: Flavour) -> &'static str {
    match f {
        Flavour::Torchvision => "torchvision names (backbone.body.*)",
        Flavour::Detectron2 => "detectron2 names (backbone.bottom_up.*)",
    }
}

/// Number of blocks of the stage whose names start with `stage` (`backbone.bottom_up.res4.`).
fn blocks(names: &[String], stage: &str) -> usize {
    names
        .iter()
        .filter_map(|n| n.strip_prefix(stage)?.split('.').next()?.parse::<usize>().ok())
        .max()
        .map_or(0, |m| m + 1)
}

/// The preset whose layout the tensor names have. For the two R-50 PointRend models, which
/// have the same tensors, this is the 3x one.
pub fn detect(names: &[&str]) -> Result<Preset, String> {
    let depth = |n4: usize| match n4 {
        6 => Some(50),
        23 => Some(101),
        _ => None,
    };
    let Some(flavour) = flavour_of(names.iter().copied()) else {
        return Err(format!(
            "the names are neither torchvision's (backbone.body.*) nor detectron2's (backbone.bottom_up.*); the first \
             is `{}`",
            names.first().copied().unwrap_or("(none)")
        ));
    };
    // The names as the model spells them (torchvision's layer3 is res4, layer1 res2).
    let names: Vec<String> = names.iter().map(|n| canonical_name(flavour, n)).collect();
    let n4 = blocks(&names, "backbone.bottom_up.res4.");
    let bottleneck = names.iter().any(|n| n.starts_with("backbone.bottom_up.res2.0.conv3."));
    match flavour {
        Flavour::Torchvision => match (depth(n4), bottleneck) {
            (Some(50), true) => Ok(Preset::TorchvisionMaskRcnnR50Fpn),
            _ => Err(format!(
                "a torchvision model with {n4} blocks in layer3{}; the only torchvision preset is \
                 maskrcnn_resnet50_fpn (ResNet-50)",
                if bottleneck { "" } else { " and basic blocks" }
            )),
        },
        Flavour::Detectron2 => {
            let point_rend = names.iter().any(|n| n.starts_with("roi_heads.mask_head.point_head."));
            match (depth(n4), point_rend, bottleneck) {
                (Some(50), false, true) => Ok(Preset::MaskRcnnR50Fpn3x),
                (Some(101), false, true) => Ok(Preset::MaskRcnnR101Fpn3x),
                (Some(50), true, true) => Ok(Preset::PointRendR50Fpn3x),
                (Some(101), true, true) => Ok(Preset::PointRendR101Fpn3x),
                _ => Err(format!(
                    "a detectron2 {} model with {n4} blocks in res4{}; the detectron2 presets are ResNet-50 and \
                     ResNet-101 FPN models",
                    if point_rend { "PointRend" } else { "Mask R-CNN" },
                    if bottleneck { "" } else { " and basic blocks" }
                )),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_urls_name_the_model() {
        for p in Preset::ALL {
            assert_eq!(Preset::from_name(p.name()), Some(p));
            assert!(p.url().starts_with("https://"), "{p}");
            let file_part = match p {
                Preset::TorchvisionMaskRcnnR50Fpn => "maskrcnn_resnet50_fpn_coco",
                other => other.name(),
            };
            assert!(p.url().contains(file_part), "{p}: {}", p.url());
            p.config().validate().unwrap();
        }
        assert_eq!(Preset::from_name("MASK_RCNN_R_50_FPN_3X"), Some(Preset::MaskRcnnR50Fpn3x));
        assert_eq!(Preset::from_name("mask_rcnn"), None);
    }

    #[test]
    fn r101_differs_from_r50_only_in_res4() {
        let a = Preset::MaskRcnnR50Fpn3x.config();
        let b = Preset::MaskRcnnR101Fpn3x.config();
        assert_eq!(b.backbone.layers, [3, 4, 23, 3]);
        assert_eq!(ModelConfig { backbone: a.backbone.clone(), ..b }, a);
    }
}

//! The model config: everything needed to build a Mask R-CNN / PointRend model from a weights
//! file. It is stored as JSON in the safetensors metadata under [`CONFIG_METADATA_KEY`], so a
//! converted weights file describes itself. The layout is documented in `docs/model-config.md`.

use serde::{Deserialize, Serialize};

use crate::error::{ModelError, Result};

/// How many levels the FPN outputs (p2..p6; their names and strides are the backbone's
/// `PYRAMID_LEVELS`, whose length is this): the config has one anchor size per level. Here
/// rather than in the backbone so that the config, which every module reads, reads none of them.
pub const PYRAMID_LEVEL_COUNT: usize = 5;

/// The safetensors metadata key that holds the JSON config.
pub const CONFIG_METADATA_KEY: &str = "seg3d_config";

/// Which reference implementation the weights (and so the exact semantics) come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Flavour {
    /// torchvision's `MaskRCNN`.
    Torchvision,
    /// detectron2's `GeneralizedRCNN` (Mask R-CNN and PointRend).
    Detectron2,
}

/// Channel order the network expects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChannelOrder {
    /// Red, green, blue (torchvision).
    Rgb,
    /// Blue, green, red (detectron2).
    Bgr,
}

/// Input normalisation and resizing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputConfig {
    /// Channel order of the network input.
    pub channel_order: ChannelOrder,
    /// 1.0: pixel values are divided by 255 first; 255.0: raw 0-255 values.
    pub value_range: f32,
    /// Per-channel mean, in `channel_order`, in units of `value_range`.
    pub pixel_mean: [f32; 3],
    /// Per-channel standard deviation, in `channel_order`.
    pub pixel_std: [f32; 3],
    /// Target length of the short side.
    pub min_size: usize,
    /// Cap on the long side.
    pub max_size: usize,
    /// The padded batch is a multiple of this in both dimensions.
    pub size_divisibility: usize,
}

/// Residual block type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BlockKind {
    /// Two 3x3 convs (ResNet-18/34).
    Basic,
    /// 1x1, 3x3, 1x1 (ResNet-50/101).
    Bottleneck,
}

/// ResNet body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BackboneConfig {
    /// Block type.
    pub block: BlockKind,
    /// Number of blocks in each of the four stages (res2..res5).
    pub layers: [usize; 4],
    /// Output channels of the stem.
    pub stem_channels: usize,
    /// Inner width of each stage's blocks (equal to `out_channels` for basic blocks).
    pub bottleneck_channels: [usize; 4],
    /// Output channels of each stage.
    pub out_channels: [usize; 4],
    /// Stride in the first 1x1 conv of a bottleneck (MSRA, detectron2) instead of the 3x3.
    pub stride_in_1x1: bool,
    /// Epsilon of the frozen batch norms folded into the convs.
    pub frozen_bn_eps: f32,
}

/// Extra FPN level above the last stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TopBlock {
    /// `max_pool2d(p5, kernel 1, stride 2)` (torchvision `LastLevelMaxPool`, detectron2 p6).
    MaxPool,
}

/// Feature pyramid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FpnConfig {
    /// Channels of every pyramid level.
    pub out_channels: usize,
    /// The extra level.
    pub top_block: TopBlock,
}

/// Anchor generator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnchorConfig {
    /// One anchor size per pyramid level.
    pub sizes: Vec<f32>,
    /// Aspect ratios (height / width), shared by all levels.
    pub aspect_ratios: Vec<f32>,
    /// Round the base anchors to integers (torchvision) or not (detectron2).
    pub round: bool,
    /// Offset of the anchor centres, in units of the stride (detectron2 `OFFSET`).
    pub offset: f32,
}

/// Region proposal network, test-time settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RpnConfig {
    /// Top-scoring anchors kept per level before NMS.
    pub pre_nms_top_n: usize,
    /// Proposals kept per image after NMS.
    pub post_nms_top_n: usize,
    /// IoU threshold of the NMS.
    pub nms_thresh: f64,
    /// Boxes with a side smaller than this (pixels) are removed.
    pub min_size: f32,
    /// Proposals with an objectness probability below this are removed (torchvision only).
    pub score_thresh: f32,
    /// Box coder weights.
    pub bbox_reg_weights: [f32; 4],
}

/// Box head and its inference.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoxHeadConfig {
    /// RoIAlign output side.
    pub pooler_resolution: usize,
    /// RoIAlign samples per bin side; 0 = adaptive.
    pub sampling_ratio: usize,
    /// RoIAlign `aligned` (half-pixel shift).
    pub aligned: bool,
    /// Number of fully connected layers.
    pub num_fc: usize,
    /// Width of the fully connected layers.
    pub fc_dim: usize,
    /// Detections scoring below this are dropped.
    pub score_thresh: f32,
    /// Per-class NMS IoU threshold.
    pub nms_thresh: f64,
    /// Detections kept per image.
    pub detections_per_img: usize,
    /// Box coder weights.
    pub bbox_reg_weights: [f32; 4],
}

/// Which mask head the model has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MaskHeadKind {
    /// Four 3x3 convs, a 2x2 transposed conv and a 1x1 predictor (28x28 masks).
    Standard,
    /// PointRend: coarse head plus point head with subdivision inference.
    PointRend,
}

/// Mask head.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaskHeadConfig {
    /// Head type.
    pub kind: MaskHeadKind,
    /// RoIAlign output side (standard head) or the coarse head's grid side (PointRend).
    pub pooler_resolution: usize,
    /// RoIAlign samples per bin side; 0 = adaptive.
    pub sampling_ratio: usize,
    /// RoIAlign `aligned`.
    pub aligned: bool,
    /// Widths of the 3x3 convs of the standard head.
    pub conv_dims: Vec<usize>,
    /// Probability above which a pixel belongs to the mask.
    pub mask_threshold: f32,
}

/// PointRend mask head (detectron2 `PointRendMaskHead`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointRendConfig {
    /// Features the coarse head samples.
    pub coarse_in_features: Vec<String>,
    /// Side of the regular point grid inside each box.
    pub coarse_pooler_resolution: usize,
    /// Channels of the 2x2 stride-2 conv.
    pub coarse_conv_dim: usize,
    /// Width of the coarse head's fully connected layers.
    pub coarse_fc_dim: usize,
    /// Number of coarse fully connected layers.
    pub coarse_num_fc: usize,
    /// Side of the coarse mask prediction.
    pub coarse_output_side: usize,
    /// Features the point head samples.
    pub point_in_features: Vec<String>,
    /// Width of the point head MLP.
    pub point_fc_dim: usize,
    /// Number of point head layers.
    pub point_num_fc: usize,
    /// Concatenate the coarse prediction at every layer.
    pub point_coarse_pred_each_layer: bool,
    /// Subdivision steps at inference.
    pub subdivision_steps: usize,
    /// Points refined per step.
    pub subdivision_num_points: usize,
}

/// The whole model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Reference implementation.
    pub flavour: Flavour,
    /// Foreground classes + 1 (background).
    pub num_classes: usize,
    /// Class names: torchvision lists background first (`num_classes` names); detectron2
    /// lists the foreground classes only (`num_classes - 1` names).
    pub class_names: Vec<String>,
    /// Input processing.
    pub input: InputConfig,
    /// ResNet body.
    pub backbone: BackboneConfig,
    /// Feature pyramid.
    pub fpn: FpnConfig,
    /// Anchors.
    pub anchors: AnchorConfig,
    /// Region proposal network.
    pub rpn: RpnConfig,
    /// Box head.
    pub box_head: BoxHeadConfig,
    /// Mask head.
    pub mask_head: MaskHeadConfig,
    /// PointRend settings, when `mask_head.kind` is `point_rend`.
    #[serde(default)]
    pub point_rend: Option<PointRendConfig>,
}

impl ModelConfig {
    /// Parses and validates a JSON config.
    pub fn from_json(json: &str) -> Result<Self> {
        let config: ModelConfig = serde_json::from_str(json).map_err(|e| ModelError::Config(e.to_string()))?;
        config.validate()?;
        Ok(config)
    }

    /// Serialises to JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a ModelConfig always serialises")
    }

    /// Checks the consistency of the fields.
    pub fn validate(&self) -> Result<()> {
        let err = |m: String| Err(ModelError::Config(m));
        if self.num_classes < 2 {
            return err(format!(
                "num_classes is {}; it counts the background, so it must be at least 2",
                self.num_classes
            ));
        }
        let expected_names = match self.flavour {
            Flavour::Torchvision => self.num_classes,
            Flavour::Detectron2 => self.num_classes - 1,
        };
        if self.class_names.len() != expected_names {
            return err(format!(
                "class_names has {} entries but a {:?} model with num_classes {} needs {}",
                self.class_names.len(),
                self.flavour,
                self.num_classes,
                expected_names
            ));
        }
        let levels = PYRAMID_LEVEL_COUNT;
        if self.anchors.sizes.len() != levels {
            return err(format!(
                "anchors.sizes needs one size per pyramid level ({levels}: p2..p6), found {}",
                self.anchors.sizes.len()
            ));
        }
        if self.anchors.aspect_ratios.is_empty() {
            return err("anchors.aspect_ratios is empty".into());
        }
        if self.input.min_size == 0 || self.input.max_size == 0 {
            return err("input.min_size and input.max_size must be positive".into());
        }
        if self.input.pixel_std.iter().any(|s| *s <= 0.0) {
            return err("input.pixel_std must be positive".into());
        }
        if self.box_head.num_fc == 0 {
            return err("box_head.num_fc must be at least 1".into());
        }
        if self.backbone.block == BlockKind::Basic && self.backbone.bottleneck_channels != self.backbone.out_channels {
            return err("basic blocks have no bottleneck: bottleneck_channels must equal out_channels".into());
        }
        match (self.mask_head.kind, &self.point_rend) {
            (MaskHeadKind::PointRend, None) => {
                return err("mask_head.kind is point_rend but the point_rend section is missing".into());
            }
            (MaskHeadKind::Standard, _) if self.mask_head.conv_dims.is_empty() => {
                return err("mask_head.conv_dims is empty".into());
            }
            _ => {}
        }
        Ok(())
    }

    /// The name of class `label` as the model outputs it.
    pub fn class_name(&self, label: usize) -> &str {
        self.class_names.get(label).map(String::as_str).unwrap_or("?")
    }

    /// Number of anchors per location.
    pub fn anchors_per_location(&self) -> usize {
        self.anchors.aspect_ratios.len()
    }

    /// torchvision's COCO `maskrcnn_resnet50_fpn` (91 class ids with `N/A` gaps).
    pub fn torchvision_maskrcnn_resnet50_fpn_coco() -> Self {
        ModelConfig {
            flavour: Flavour::Torchvision,
            num_classes: 91,
            class_names: crate::coco::TORCHVISION_COCO_CATEGORIES.iter().map(|s| s.to_string()).collect(),
            input: InputConfig {
                channel_order: ChannelOrder::Rgb,
                value_range: 1.0,
                pixel_mean: [0.485, 0.456, 0.406],
                pixel_std: [0.229, 0.224, 0.225],
                min_size: 800,
                max_size: 1333,
                size_divisibility: 32,
            },
            backbone: BackboneConfig {
                block: BlockKind::Bottleneck,
                layers: [3, 4, 6, 3],
                stem_channels: 64,
                bottleneck_channels: [64, 128, 256, 512],
                out_channels: [256, 512, 1024, 2048],
                stride_in_1x1: false,
                frozen_bn_eps: 1e-5,
            },
            fpn: FpnConfig { out_channels: 256, top_block: TopBlock::MaxPool },
            anchors: AnchorConfig {
                sizes: vec![32.0, 64.0, 128.0, 256.0, 512.0],
                aspect_ratios: vec![0.5, 1.0, 2.0],
                round: true,
                offset: 0.0,
            },
            rpn: RpnConfig {
                pre_nms_top_n: 1000,
                post_nms_top_n: 1000,
                nms_thresh: 0.7,
                min_size: 1e-3,
                score_thresh: 0.0,
                bbox_reg_weights: [1.0, 1.0, 1.0, 1.0],
            },
            box_head: BoxHeadConfig {
                pooler_resolution: 7,
                sampling_ratio: 2,
                aligned: false,
                num_fc: 2,
                fc_dim: 1024,
                score_thresh: 0.05,
                nms_thresh: 0.5,
                detections_per_img: 100,
                bbox_reg_weights: [10.0, 10.0, 5.0, 5.0],
            },
            mask_head: MaskHeadConfig {
                kind: MaskHeadKind::Standard,
                pooler_resolution: 14,
                sampling_ratio: 2,
                aligned: false,
                conv_dims: vec![256, 256, 256, 256],
                mask_threshold: 0.5,
            },
            point_rend: None,
        }
    }

    /// detectron2's `mask_rcnn_R_50_FPN_3x` (COCO, 80 classes; MSRA R-50, BGR 0-255 input).
    pub fn detectron2_mask_rcnn_r50_fpn_3x_coco() -> Self {
        ModelConfig {
            flavour: Flavour::Detectron2,
            num_classes: 81,
            class_names: crate::coco::detectron2_coco_classes(),
            input: InputConfig {
                channel_order: ChannelOrder::Bgr,
                value_range: 255.0,
                pixel_mean: [103.53, 116.28, 123.675],
                pixel_std: [1.0, 1.0, 1.0],
                min_size: 800,
                max_size: 1333,
                size_divisibility: 32,
            },
            backbone: BackboneConfig { stride_in_1x1: true, ..Self::torchvision_maskrcnn_resnet50_fpn_coco().backbone },
            anchors: AnchorConfig {
                sizes: vec![32.0, 64.0, 128.0, 256.0, 512.0],
                aspect_ratios: vec![0.5, 1.0, 2.0],
                round: false,
                offset: 0.0,
            },
            rpn: RpnConfig { min_size: 0.0, ..Self::torchvision_maskrcnn_resnet50_fpn_coco().rpn },
            box_head: BoxHeadConfig {
                sampling_ratio: 0,
                aligned: true,
                ..Self::torchvision_maskrcnn_resnet50_fpn_coco().box_head
            },
            mask_head: MaskHeadConfig {
                sampling_ratio: 0,
                aligned: true,
                ..Self::torchvision_maskrcnn_resnet50_fpn_coco().mask_head
            },
            fpn: FpnConfig { out_channels: 256, top_block: TopBlock::MaxPool },
            point_rend: None,
        }
    }

    /// detectron2's `pointrend_rcnn_R_50_FPN_3x_coco` (and `_1x_coco`, which differs only in
    /// training length): the Mask R-CNN preset with the PointRend mask head and its defaults.
    pub fn detectron2_pointrend_rcnn_r50_fpn_3x_coco() -> Self {
        let base = Self::detectron2_mask_rcnn_r50_fpn_3x_coco();
        ModelConfig {
            mask_head: MaskHeadConfig {
                kind: MaskHeadKind::PointRend,
                conv_dims: Vec::new(),
                ..base.mask_head.clone()
            },
            point_rend: Some(PointRendConfig {
                coarse_in_features: vec!["p2".into()],
                coarse_pooler_resolution: 14,
                coarse_conv_dim: 256,
                coarse_fc_dim: 1024,
                coarse_num_fc: 2,
                coarse_output_side: 7,
                point_in_features: vec!["p2".into()],
                point_fc_dim: 256,
                point_num_fc: 3,
                point_coarse_pred_each_layer: true,
                subdivision_steps: 5,
                subdivision_num_points: 784,
            }),
            ..base
        }
    }

    /// The R-101 variants: the same with 23 blocks in res4.
    pub fn with_resnet101(mut self) -> Self {
        self.backbone.layers = [3, 4, 23, 3];
        self
    }
}

//! The detector (detectron2's `GeneralizedRCNN`, torchvision's `MaskRCNN`): input transform,
//! backbone, proposal generator and RoI heads, and the mapping of the results back to the
//! image. Each part is reachable for stage-by-stage use ([`MaskRcnn::backbone`],
//! [`MaskRcnn::proposal_generator`], [`MaskRcnn::roi_heads`]).

use std::path::Path;

use burn::tensor::{Device, Tensor};

use crate::backbone::{Backbone, FeatureMaps};
use crate::config::{Flavour, ModelConfig};
use crate::detection::{Detection, InstanceMask};
use crate::error::Result;
use crate::host_device::to_device;
use crate::layers::paste_masks::{paste_mask_detectron2, paste_mask_torchvision};
use crate::preprocess::{Preprocessed, RgbImage, boxes_to_original, preprocess_detectron2, preprocess_torchvision};
use crate::proposal_generator::Rpn;
use crate::roi_heads::{RawDetection, RoiHeads};
use crate::weights::{DigestStatus, WeightFile, WeightLoader};

/// Mask R-CNN (or PointRend) with a ResNet-FPN backbone.
#[derive(Debug)]
pub struct MaskRcnn {
    config: ModelConfig,
    device: Device,
    backbone: Backbone,
    proposal_generator: Rpn,
    roi_heads: RoiHeads,
    /// What the digest check of the weights file found when it was loaded.
    weights_digests: DigestStatus,
}

impl MaskRcnn {
    /// Loads a weights file whose metadata holds the config.
    pub fn load(path: impl AsRef<Path>, device: &Device) -> Result<Self> {
        let file = WeightFile::open(path)?;
        let config = file.config()?;
        Self::from_file(&file, config, device)
    }

    /// Builds the model from an opened file with an explicit config.
    pub fn from_file(file: &WeightFile, config: ModelConfig, device: &Device) -> Result<Self> {
        config.validate()?;
        let (loader, digests) = file.checked_loader(config.flavour)?;
        let mut model = Self::build(&loader, config, device)?;
        model.weights_digests = digests;
        loader.finish()?;
        Ok(model)
    }

    fn build(loader: &WeightLoader<'_>, config: ModelConfig, device: &Device) -> Result<Self> {
        let w = loader.root();
        Ok(MaskRcnn {
            backbone: Backbone::load(&w.pp("backbone"), &config, device)?,
            proposal_generator: Rpn::load(&w.pp("proposal_generator"), &config, device)?,
            roi_heads: RoiHeads::load(&w.pp("roi_heads"), &config, device)?,
            config,
            device: device.clone(),
            weights_digests: DigestStatus::NotRecorded,
        })
    }

    /// The names and shapes of every tensor a weights file for `config` must hold, in load
    /// order and spelled as `config.flavour`'s `state_dict` spells them (listed by building the
    /// model with a recording loader on the CPU).
    pub fn expected_tensors(config: &ModelConfig) -> Result<Vec<(String, Vec<usize>)>> {
        Self::requested_tensors(config, config.flavour)
    }

    /// The tensors the modules ask for when building `config`, spelled as `spelling`'s
    /// `state_dict` spells them (detectron2's spelling is the modules' own).
    fn requested_tensors(config: &ModelConfig, spelling: Flavour) -> Result<Vec<(String, Vec<usize>)>> {
        config.validate()?;
        let loader = WeightLoader::recorder(spelling);
        Self::build(&loader, config.clone(), &Device::flex())?;
        Ok(loader.recorded())
    }

    /// The config.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// What the digest check of its weights file found: [`DigestStatus::NotRecorded`] for a
    /// file without digests, whose damage could not be detected (a caller may warn).
    pub fn weights_digests(&self) -> DigestStatus {
        self.weights_digests
    }

    /// The device the model runs on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The backbone (ResNet body and FPN).
    pub fn backbone(&self) -> &Backbone {
        &self.backbone
    }

    /// The proposal generator (RPN).
    pub fn proposal_generator(&self) -> &Rpn {
        &self.proposal_generator
    }

    /// The box and mask heads.
    pub fn roi_heads(&self) -> &RoiHeads {
        &self.roi_heads
    }

    /// Normalised, resized, padded input.
    pub fn preprocess(&self, image: RgbImage<'_>) -> Result<Preprocessed> {
        Ok(match self.config.flavour {
            Flavour::Torchvision => preprocess_torchvision(image, &self.config.input),
            Flavour::Detectron2 => preprocess_detectron2(image, &self.config.input),
        })
    }

    /// The preprocessed batch as a device tensor `[1, 3, H, W]`.
    pub fn input_tensor(&self, pre: &Preprocessed) -> Tensor<4> {
        to_device(pre.data.clone(), [1, 3, pre.padded[0], pre.padded[1]], &self.device)
    }

    /// The pyramid levels of a preprocessed image.
    pub fn features(&self, pre: &Preprocessed) -> FeatureMaps {
        self.backbone.forward(self.input_tensor(pre))
    }

    /// The whole pipeline on one image.
    pub fn detect(&self, image: RgbImage<'_>) -> Result<Vec<Detection>> {
        let pre = self.preprocess(image)?;
        let features = self.features(&pre);
        let proposals = self.proposal_generator.forward(&features, &pre)?;
        let raw = self.roi_heads.box_detections(&features, &proposals.boxes, &pre)?;
        let (masks, side) = self.roi_heads.mask_probabilities(&features, &raw, &pre)?;
        Ok(self.finish(&raw, &masks, side, &pre))
    }

    /// Maps detections back to the original image and pastes their masks.
    pub fn finish(&self, raw: &[RawDetection], masks: &[f32], side: usize, pre: &Preprocessed) -> Vec<Detection> {
        let mut boxes: Vec<[f32; 4]> = raw.iter().map(|d| d.bbox).collect();
        let keep = boxes_to_original(self.config.flavour, &mut boxes, pre.resized, pre.original);
        let threshold = self.config.mask_head.mask_threshold;
        raw.iter()
            .zip(boxes)
            .enumerate()
            .filter(|(i, _)| keep[*i])
            .map(|(i, (d, bbox))| {
                let m = &masks[i * side * side..(i + 1) * side * side];
                let mask: InstanceMask = match self.config.flavour {
                    Flavour::Torchvision => paste_mask_torchvision(m, side, bbox, pre.original, threshold),
                    Flavour::Detectron2 => paste_mask_detectron2(m, side, bbox, pre.original, threshold),
                };
                Detection {
                    bbox,
                    score: d.score,
                    label: d.label,
                    class_name: self.config.class_name(d.label).to_string(),
                    mask,
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use super::MaskRcnn;
    use crate::config::{Flavour, ModelConfig};
    use crate::weights::{canonical_name, checkpoint_name};

    fn state_dict_names(file: &str) -> BTreeSet<String> {
        let path = format!("{}/../../tests/fixtures/{file}", env!("CARGO_MANIFEST_DIR"));
        let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        json["names"].as_object().unwrap().keys().cloned().collect()
    }

    fn asked_for(config: &ModelConfig, spelling: Flavour) -> BTreeSet<String> {
        MaskRcnn::requested_tensors(config, spelling).unwrap().into_iter().map(|(name, _)| name).collect()
    }

    /// The modules of the torchvision preset ask for detectron2's names only: every tensor of
    /// torchvision's state dict is, renamed, one they ask for, and every one they ask for is,
    /// spelled torchvision's way, a tensor of the state dict.
    #[test]
    fn the_modules_ask_for_torchvision_tensors_by_detectron2_names() {
        let config = ModelConfig::torchvision_maskrcnn_resnet50_fpn_coco();
        let asked = asked_for(&config, Flavour::Detectron2);
        assert!(asked.iter().all(|n| !n.starts_with("backbone.body.") && !n.starts_with("rpn.")), "{asked:?}");
        let torchvision = state_dict_names("maskrcnn_resnet50_fpn_coco_state_dict.json");
        let renamed: BTreeSet<String> = torchvision.iter().map(|n| canonical_name(Flavour::Torchvision, n)).collect();
        assert_eq!(renamed, asked);
        let spelled: BTreeSet<String> = asked.iter().map(|n| checkpoint_name(Flavour::Torchvision, n)).collect();
        assert_eq!(spelled, torchvision);
        assert_eq!(asked_for(&config, Flavour::Torchvision), torchvision);
    }

    /// The torchvision and detectron2 presets, both ResNet-50 FPN Mask R-CNNs, ask for the same
    /// names: no module spells a name by the config's flavour.
    #[test]
    fn both_flavours_ask_for_the_same_names() {
        let torchvision = ModelConfig::torchvision_maskrcnn_resnet50_fpn_coco();
        let detectron2 = ModelConfig::detectron2_mask_rcnn_r50_fpn_3x_coco();
        assert_eq!(asked_for(&torchvision, Flavour::Detectron2), asked_for(&detectron2, Flavour::Detectron2));
    }
}

//! Mask R-CNN (ResNet-FPN, RPN, RoIAlign, box and mask heads) on Burn, loaded from safetensors
//! files with torchvision or detectron2 parameter names, matching the reference implementations
//! stage by stage. The backend is the [`burn::tensor::Device`] the model is loaded on: flex,
//! ndarray or wgpu. Every convolution goes through one backend extension op (conv + bias +
//! optional residual + optional ReLU); on flex that is seg3d-kernels' channels-last kernels on
//! weights packed at load, elsewhere Burn's `conv2d`.
//!
//! ```no_run
//! use seg3d_model::{MaskRcnn, RgbImage};
//! let device = burn::tensor::Device::flex();
//! let model = MaskRcnn::load("model.safetensors", &device)?;
//! let pixels = vec![0u8; 640 * 480 * 3];
//! let detections = model.detect(RgbImage::new(640, 480, &pixels)?)?;
//! for d in &detections {
//!     println!("{} {:.2} {:?} {} px", d.class_name, d.score, d.bbox, d.mask.area());
//! }
//! # Ok::<(), seg3d_model::ModelError>(())
//! ```

mod backbone;
mod coco;
mod config;
mod detection;
mod error;
mod host_device;
mod layers;
mod mask_rcnn;
mod preprocess;
mod proposal_generator;
mod roi_heads;
#[cfg(test)]
mod test_values;
mod weights;

pub use backbone::{BODY_STAGES, Backbone, FeatureMap, FeatureMaps, Fpn, PYRAMID_LEVELS, ResNet};
pub use coco::{TORCHVISION_COCO_CATEGORIES, detectron2_coco_classes};
pub use config::{
    AnchorConfig, BackboneConfig, BlockKind, BoxHeadConfig, CONFIG_METADATA_KEY, ChannelOrder, Flavour, FpnConfig,
    InputConfig, MaskHeadConfig, MaskHeadKind, ModelConfig, PointRendConfig, RpnConfig, TopBlock,
};
pub use detection::{Detection, InstanceMask, as_instances};
pub use error::{ModelError, Result};
pub use host_device::{floats, ints, to_device};
pub use layers::pil_resize::resize_bilinear_u8;
pub use mask_rcnn::MaskRcnn;
pub use preprocess::{Preprocessed, RgbImage, detectron2_resized_size, torchvision_resized_size};
pub use proposal_generator::{Proposals, Rpn, RpnCandidates, TopKCut};
pub use roi_heads::{
    BoxHead, BoxHeadOutput, CoarseMaskHead, FastRcnnOutputLayers, MaskHead, PointRendMaskHead, PointRendOutput,
    RawDetection, RoiHeads, RoiPooler, StandardMaskHead, StandardPointHead, StepTrace, subdivision_schedule,
};
pub use weights::{
    CONFIG_DIGEST_NAME, DIGEST_METADATA_KEY, DigestStatus, TensorInfo, WeightFile, canonical_name, checkpoint_name,
    digests_json, metadata_digest_name, published_name, sha256_hex,
};

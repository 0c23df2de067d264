//! Converts torchvision `.pth` and detectron2 `.pkl` / `.pth` checkpoints into seg3d
//! safetensors files: the tensors under the names the model expects and the model config
//! (with its class names) in the metadata, so that `MaskRcnn::load` opens the result with no
//! further information. Pickles are read by a restricted reader of our own that never
//! executes code ([`pickle`]). A seg3d file written before digests were recorded gets them
//! with [`add_digests`], its tensors unchanged.

pub mod checkpoint;
pub mod convert;
pub mod error;
pub mod pickle;
pub mod pkl;
pub mod presets;
pub mod pth;
pub mod sealed;
mod temp_file;
pub mod tensor;
pub mod zip;

pub use convert::{ModelChoice, Request, Summary, convert, read_checkpoint};
pub use error::ConvertError;
pub use presets::Preset;
pub use sealed::{SealRequest, SealSummary, add_digests, is_safetensors, sealed_bytes};
pub use tensor::OutDtype;

//! Why a conversion failed. Every message says what was wrong and, where there is one, what
//! to do about it.

use std::path::PathBuf;

use thiserror::Error;

use crate::pickle::PickleError;
use crate::tensor::TensorError;
use crate::zip::ZipError;

/// Shape of one mismatching tensor.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShapeMismatch {
    /// Tensor name (after normalisation).
    pub name: String,
    /// What the model needs.
    pub expected: Vec<usize>,
    /// What the checkpoint holds.
    pub found: Vec<usize>,
}

/// The checkpoint's tensors do not fit the model.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Mismatch {
    /// Tensors the model needs that the checkpoint lacks, with their shapes.
    pub missing: Vec<(String, Vec<usize>)>,
    /// Tensors whose shape differs.
    pub shapes: Vec<ShapeMismatch>,
    /// Tensors the model does not use (an error unless `--allow-extra`).
    pub unexpected: Vec<String>,
}

impl Mismatch {
    /// Whether everything fits.
    pub fn is_empty(&self) -> bool {
        self.missing.is_empty() && self.shapes.is_empty() && self.unexpected.is_empty()
    }

    fn describe(&self) -> String {
        const SHOWN: usize = 4;
        let list = |items: Vec<String>| {
            let n = items.len();
            let mut s = items.into_iter().take(SHOWN).collect::<Vec<_>>().join(", ");
            if n > SHOWN {
                s.push_str(&format!(", ... ({} more)", n - SHOWN));
            }
            s
        };
        let mut parts = Vec::new();
        if !self.missing.is_empty() {
            parts.push(format!(
                "{} missing ({})",
                self.missing.len(),
                list(self.missing.iter().map(|(n, s)| format!("{n} {s:?}")).collect())
            ));
        }
        if !self.shapes.is_empty() {
            parts.push(format!(
                "{} with the wrong shape ({})",
                self.shapes.len(),
                list(
                    self.shapes
                        .iter()
                        .map(|m| format!("{}: expected {:?}, found {:?}", m.name, m.expected, m.found))
                        .collect()
                )
            ));
        }
        if !self.unexpected.is_empty() {
            parts.push(format!("{} unexpected ({})", self.unexpected.len(), list(self.unexpected.clone())));
        }
        parts.join("; ")
    }
}

/// Why a conversion failed.
#[derive(Debug, Error)]
pub enum ConvertError {
    /// Reading the input or writing the output failed.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error (in the message, not a separate source, so it is said once).
        error: std::io::Error,
    },
    /// The output exists and `--force` was not given.
    #[error("{} already exists; pass --force to replace it", .0.display())]
    OutputExists(PathBuf),
    /// The input is neither a `torch.save` file nor a pickle.
    #[error("{}: not a checkpoint (neither a torch.save file nor a pickle){hint}", path.display())]
    UnknownFormat {
        /// The input.
        path: PathBuf,
        /// A guess at what it is instead, starting with "; ".
        hint: String,
    },
    /// The pickle was refused or is damaged.
    #[error(transparent)]
    Pickle(#[from] PickleError),
    /// The ZIP container is damaged.
    #[error(transparent)]
    Zip(#[from] ZipError),
    /// The file ends early.
    #[error("the file is truncated: {0}")]
    Truncated(String),
    /// The file's content is not what a checkpoint holds.
    #[error("{0}")]
    Format(String),
    /// The preset could not be determined from the tensor names.
    #[error("cannot tell which model this is: {0}; pass --preset NAME or --config FILE")]
    NoPreset(String),
    /// The checkpoint belongs to another kind of model than the one asked for.
    #[error("{model} does not fit this checkpoint: {reason}")]
    WrongModel {
        /// The preset or config named.
        model: String,
        /// What differs.
        reason: String,
    },
    /// The tensors do not fit the model.
    #[error("the checkpoint does not fit {model}: {}{hint}", mismatch.describe())]
    Mismatch {
        /// The preset or config.
        model: String,
        /// What differs.
        mismatch: Mismatch,
        /// What to do, starting with ". ".
        hint: String,
    },
    /// One tensor cannot be stored.
    #[error("tensor `{name}`: {reason}")]
    Tensor {
        /// The tensor.
        name: String,
        /// Why.
        reason: TensorError,
    },
    /// The config is invalid.
    #[error("invalid model config{}: {reason}", path.as_ref().map(|p| format!(" {}", p.display())).unwrap_or_default())]
    Config {
        /// The config file, if the config came from one.
        path: Option<PathBuf>,
        /// What is wrong.
        reason: String,
    },
    /// The model crate refused something (writing the safetensors file, checking it back).
    #[error(transparent)]
    Model(#[from] seg3d_model::ModelError),
    /// Serialising the safetensors file failed.
    #[error(transparent)]
    Safetensors(#[from] safetensors::SafeTensorError),
    /// Writing the safetensors header failed.
    #[error("cannot write the safetensors header: {0}")]
    Header(#[from] serde_json::Error),
}

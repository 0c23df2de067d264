//! What a checkpoint file holds once read: its named tensors (the state dict) and the names of
//! the other entries it carried (optimizer state, bookkeeping), whatever the file format.

use crate::pickle::Pickled;
use crate::tensor::RawTensor;

/// The file formats the converter reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceFormat {
    /// `torch.save` ZIP archive (PyTorch >= 1.6).
    TorchZip,
    /// `torch.save(..., _use_new_zipfile_serialization=False)`: the legacy stream of pickles
    /// and raw storages (PyTorch < 1.6, e.g. torchvision's published COCO Mask R-CNN).
    TorchLegacy,
    /// A pickled dict of numpy arrays (detectron2 model zoo `.pkl`).
    NumpyPickle,
}

impl std::fmt::Display for SourceFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SourceFormat::TorchZip => "torch.save archive",
            SourceFormat::TorchLegacy => "legacy torch.save stream",
            SourceFormat::NumpyPickle => "pickle of numpy arrays",
        })
    }
}

/// A checkpoint read into memory.
#[derive(Debug)]
pub struct Checkpoint {
    /// The file format.
    pub format: SourceFormat,
    /// The state dict, in file order.
    pub tensors: Vec<(String, RawTensor)>,
    /// Where the state dict was found: `None` for a bare state dict, or the top-level key
    /// (`model`, `state_dict`).
    pub state_dict_key: Option<String>,
    /// The other top-level entries, by key (`optimizer`, `scheduler`, `iteration`,
    /// `__author__`, ...): not needed for inference.
    pub other_entries: Vec<String>,
    /// Entries of the state dict that are not tensors (their names).
    pub non_tensors: Vec<String>,
}

/// Where the state dict was looked for, for the error message when it is not found.
pub const STATE_DICT_KEYS: [&str; 2] = ["model", "state_dict"];

/// Finds the state dict in the unpickled root and turns its entries into tensors with
/// `tensor` (which returns `None` for values that are not tensors). The root is either the
/// state dict itself or a dict holding it under `model` (detectron2, torchvision's reference
/// scripts) or `state_dict`.
pub fn from_root(
    format: SourceFormat,
    root: &Pickled,
    mut tensor: impl FnMut(&str, &Pickled) -> Option<Result<RawTensor, String>>,
) -> Result<Checkpoint, String> {
    let items = root.as_dict().ok_or_else(|| format!("the file holds a {}, not a dict of tensors", root.kind()))?;
    let found = items.iter().find_map(|(k, v)| {
        let k = k.as_str()?;
        if STATE_DICT_KEYS.contains(&k) { v.as_dict().map(|d| (k.to_string(), d)) } else { None }
    });
    let (sd_items, key, others) = match found {
        Some((key, sd)) => {
            let others = items.iter().map(|(k, _)| key_text(k)).filter(|k| *k != key).collect();
            (sd, Some(key), others)
        }
        None => (items, None, Vec::new()),
    };
    let mut tensors = Vec::with_capacity(sd_items.len());
    let mut non_tensors = Vec::new();
    for (k, v) in sd_items {
        let Some(name) = k.as_str() else {
            return Err(format!("the state dict has a key that is not a string ({})", k.kind()));
        };
        match tensor(name, v) {
            Some(Ok(t)) => tensors.push((name.to_string(), t)),
            Some(Err(e)) => return Err(format!("tensor `{name}`: {e}")),
            None => non_tensors.push(name.to_string()),
        }
    }
    if tensors.is_empty() {
        let keys: Vec<String> = sd_items.iter().take(8).map(|(k, _)| key_text(k)).collect();
        return Err(format!(
            "no tensors found: the dict (keys {keys:?}) is neither a state dict nor holds one under \"model\" or \"state_dict\""
        ));
    }
    Ok(Checkpoint { format, tensors, state_dict_key: key, other_entries: others, non_tensors })
}

fn key_text(k: &Pickled) -> String {
    match k {
        Pickled::Str(s) => s.clone(),
        Pickled::Int(i) => i.to_string(),
        other => other.kind(),
    }
}

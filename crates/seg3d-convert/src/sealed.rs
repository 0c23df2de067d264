//! Sealed seg3d files: a safetensors file whose metadata records the SHA-256 of every tensor's
//! stored bytes and of every metadata string (`seg3d_model::DIGEST_METADATA_KEY`), so that a
//! reader refuses a file damaged after it was written instead of running on garbage.
//!
//! [`sealed_bytes`] lays a file out deterministically: the header holds `__metadata__` first,
//! its keys sorted, then the tensors in the order of their data, and the data region is the
//! input's byte for byte (padding the header with spaces to a multiple of 8, as the
//! safetensors writer does). `tests/reference/sealed_safetensors.py` writes the same bytes,
//! so a fixture regenerated in Python equals the one sealed here.
//!
//! [`add_digests`] seals an existing file (one written before seg3d recorded digests): the
//! tensors stay bit-identical, and a file whose recorded digests no longer match is refused,
//! so damage is never sealed in.

use std::collections::BTreeMap;
use std::fmt;
use std::fs;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use safetensors::SafeTensors;
use seg3d_model::{DIGEST_METADATA_KEY, DigestStatus, WeightFile, digests_json, metadata_digest_name};

use crate::error::ConvertError;
use crate::temp_file::TempFile;

/// The bytes of `file` (a safetensors file) with `metadata` as its metadata plus the digests
/// of every tensor and of every metadata string. A digest entry already in `metadata` is
/// replaced by the one computed here.
pub fn sealed_bytes(file: &[u8], metadata: &BTreeMap<String, String>) -> Result<Vec<u8>, ConvertError> {
    let (n, header) = SafeTensors::read_metadata(file)?;
    // `read_metadata` checked that the tensors cover the data region exactly.
    let data = &file[8 + n..];
    let mut tensors: Vec<(String, &safetensors::tensor::TensorInfo)> = header.tensors().into_iter().collect();
    tensors.sort_by_key(|(_, info)| info.data_offsets);

    let mut meta: BTreeMap<String, String> = metadata
        .iter()
        .filter(|(k, _)| k.as_str() != DIGEST_METADATA_KEY)
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let meta_names: Vec<(String, &str)> = meta.iter().map(|(k, v)| (metadata_digest_name(k), v.as_str())).collect();
    let digests = digests_json(
        tensors
            .iter()
            .map(|(name, info)| (name.as_str(), &data[info.data_offsets.0..info.data_offsets.1]))
            .chain(meta_names.iter().map(|(name, value)| (name.as_str(), value.as_bytes()))),
    );
    meta.insert(DIGEST_METADATA_KEY.to_string(), digests);

    let mut head = String::from("{\"__metadata__\":");
    head.push_str(&serde_json::to_string(&meta)?);
    for (name, info) in &tensors {
        let shape: Vec<String> = info.shape.iter().map(usize::to_string).collect();
        head.push_str(&format!(
            ",{}:{{\"dtype\":{},\"shape\":[{}],\"data_offsets\":[{},{}]}}",
            serde_json::to_string(name)?,
            serde_json::to_string(&info.dtype)?,
            shape.join(","),
            info.data_offsets.0,
            info.data_offsets.1
        ));
    }
    head.push('}');
    while !head.len().is_multiple_of(8) {
        head.push(' ');
    }
    let mut out = Vec::with_capacity(8 + head.len() + data.len());
    out.extend_from_slice(&(head.len() as u64).to_le_bytes());
    out.extend_from_slice(head.as_bytes());
    out.extend_from_slice(data);
    Ok(out)
}

/// Whether `path` holds a safetensors file (an 8-byte header length that fits the file,
/// then a JSON object), as opposed to a checkpoint (ZIP or pickle).
pub fn is_safetensors(path: &Path) -> Result<bool, ConvertError> {
    let io = |error| ConvertError::Io { path: path.to_path_buf(), error };
    let mut f = fs::File::open(path).map_err(io)?;
    let len = f.metadata().map_err(io)?.len();
    let mut start = [0u8; 9];
    if len < 9 {
        return Ok(false);
    }
    f.read_exact(&mut start).map_err(io)?;
    let n = u64::from_le_bytes(start[..8].try_into().expect("8 bytes"));
    Ok(n >= 2 && n <= len - 8 && start[8] == b'{')
}

/// What [`add_digests`] does.
#[derive(Debug, Clone)]
pub struct SealRequest {
    /// An existing safetensors file.
    pub input: PathBuf,
    /// Where the sealed copy goes (may be `input` itself, with `force`).
    pub output: PathBuf,
    /// Replace `output` if it exists.
    pub force: bool,
}

/// What [`add_digests`] wrote.
#[derive(Debug, Clone)]
pub struct SealSummary {
    /// The input.
    pub input: PathBuf,
    /// The file written.
    pub output: PathBuf,
    /// Tensors covered.
    pub tensors: usize,
    /// Metadata strings covered (the digest map itself excluded).
    pub metadata: Vec<String>,
    /// Whether the input already recorded digests (they matched, and were recomputed).
    pub already_sealed: bool,
    /// Size of the file written.
    pub bytes: u64,
}

impl fmt::Display for SealSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "input:       {} (safetensors)", self.input.display())?;
        writeln!(
            f,
            "digests:     SHA-256 of {} tensors and {} metadata string{} ({}){}",
            self.tensors,
            self.metadata.len(),
            if self.metadata.len() == 1 { "" } else { "s" },
            if self.metadata.is_empty() { "none".to_string() } else { self.metadata.join(", ") },
            if self.already_sealed { "; the file recorded digests already and they matched" } else { "" }
        )?;
        writeln!(f, "tensors:     unchanged, byte for byte")?;
        write!(f, "wrote:       {} ({:.1} MB)", self.output.display(), self.bytes as f64 / 1e6)
    }
}

/// Writes a copy of `req.input` that records digests (see the module doc). Refuses an input
/// whose recorded digests do not match (it was damaged: sealing it would bless the damage),
/// an existing output without `force`, and anything that is not a safetensors file.
pub fn add_digests(req: &SealRequest) -> Result<SealSummary, ConvertError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |error| ConvertError::Io { path, error }
    };
    if !is_safetensors(&req.input)? {
        return Err(ConvertError::Format(format!("{} is not a safetensors file", req.input.display())));
    }
    if req.output.exists() && !req.force {
        return Err(ConvertError::OutputExists(req.output.clone()));
    }
    let bytes = fs::read(&req.input).map_err(io(&req.input))?;
    let (_, header) = SafeTensors::read_metadata(&bytes)?;
    SafeTensors::deserialize(&bytes)?;
    let already_sealed = match WeightFile::open(&req.input)?.verify_digests()? {
        DigestStatus::Verified { .. } => true,
        DigestStatus::NotRecorded => false,
    };
    let metadata: BTreeMap<String, String> =
        header.metadata().clone().unwrap_or_default().into_iter().filter(|(k, _)| k != DIGEST_METADATA_KEY).collect();
    let sealed = sealed_bytes(&bytes, &metadata)?;

    let mut temp = TempFile::next_to(&req.output);
    let mut file = fs::OpenOptions::new().write(true).create_new(true).open(&temp.path).map_err(io(&temp.path))?;
    file.write_all(&sealed).map_err(io(&temp.path))?;
    file.sync_all().map_err(io(&temp.path))?;
    drop(file);

    // Read it back: digests verify, and every tensor's dtype, shape and bytes are the input's.
    let written = WeightFile::open(&temp.path)?;
    let DigestStatus::Verified { tensors } = written.verify_digests()? else {
        return Err(ConvertError::Format("the written file lost its tensor digests".to_string()));
    };
    let before = SafeTensors::deserialize(&bytes)?;
    let after = SafeTensors::deserialize(&sealed)?;
    for (name, view) in before.tensors() {
        let same = after
            .tensor(&name)
            .is_ok_and(|v| v.dtype() == view.dtype() && v.shape() == view.shape() && v.data() == view.data());
        if !same {
            return Err(ConvertError::Format(format!("tensor `{name}` changed while adding digests")));
        }
    }
    if after.len() != before.len() {
        return Err(ConvertError::Format("the written file holds another number of tensors".to_string()));
    }
    drop(written);
    fs::rename(&temp.path, &req.output).map_err(io(&req.output))?;
    temp.keep = true;
    Ok(SealSummary {
        input: req.input.clone(),
        output: req.output.clone(),
        tensors,
        metadata: metadata.into_keys().collect(),
        already_sealed,
        bytes: sealed.len() as u64,
    })
}

//! Weights files: memory-mapped safetensors with torchvision / detectron2 `state_dict` names and
//! the model config in the metadata. The modules ask for tensors by detectron2's names; the
//! loader finds them as the file spells them ([`checkpoint_names`]). Tensors may be stored as
//! f32, f16 or bf16; the loader converts to f32 on the host (where the frozen batch norms are
//! folded) before upload.

use std::cell::RefCell;
use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::path::{Path, PathBuf};

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

mod checkpoint_names;
mod digest;

pub use checkpoint_names::{canonical_name, checkpoint_name, published_name};
pub use digest::{DIGEST_METADATA_KEY, digests_json, sha256_hex};

use crate::config::{CONFIG_METADATA_KEY, Flavour, ModelConfig};
use crate::error::{ModelError, Result};
use digest::DigestFault;

/// The name under which the digest map records the `seg3d_config` metadata string, so that a
/// damaged config (a digit changed in a number) is caught like damaged tensor data.
pub const CONFIG_DIGEST_NAME: &str = "__metadata__.seg3d_config";

/// What [`WeightFile::verify_digests`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DigestStatus {
    /// Every tensor (and the config) matches its recorded SHA-256.
    Verified {
        /// Number of tensors checked.
        tensors: usize,
    },
    /// The file records no digests (written before seg3d recorded them): nothing was checked.
    NotRecorded,
}

/// A weights file on disk, memory-mapped.
pub struct WeightFile {
    path: PathBuf,
    mmap: memmap2::Mmap,
}

/// Name, dtype and shape of one stored tensor.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorInfo {
    /// `state_dict` name.
    pub name: String,
    /// Storage dtype, as safetensors names it.
    pub dtype: String,
    /// Shape.
    pub shape: Vec<usize>,
}

impl WeightFile {
    /// Maps the file and checks that it parses as safetensors.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let file = File::open(&path).map_err(|source| ModelError::WeightsIo { path: path.clone(), source })?;
        // SAFETY: the map is read-only; a file truncated underneath us by another process is the
        // one hazard, as for every memory-mapped reader.
        let mmap = unsafe { memmap2::Mmap::map(&file) }
            .map_err(|source| ModelError::WeightsIo { path: path.clone(), source })?;
        let wf = WeightFile { path, mmap };
        wf.parse()?;
        Ok(wf)
    }

    /// The path it was opened from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn parse(&self) -> Result<SafeTensors<'_>> {
        SafeTensors::deserialize(&self.mmap)
            .map_err(|e| ModelError::WeightsFormat { path: self.path.clone(), reason: e.to_string() })
    }

    /// The string metadata of the file.
    pub fn metadata(&self) -> Result<BTreeMap<String, String>> {
        let (_, meta) = SafeTensors::read_metadata(&self.mmap)
            .map_err(|e| ModelError::WeightsFormat { path: self.path.clone(), reason: e.to_string() })?;
        Ok(meta.metadata().clone().map(|m| m.into_iter().collect()).unwrap_or_default())
    }

    /// The model config recorded in the file.
    pub fn config(&self) -> Result<ModelConfig> {
        let meta = self.metadata()?;
        let json =
            meta.get(CONFIG_METADATA_KEY).ok_or_else(|| ModelError::MissingConfig { path: self.path.clone() })?;
        ModelConfig::from_json(json)
    }

    /// Every tensor in the file, sorted by name.
    pub fn tensor_infos(&self) -> Result<Vec<TensorInfo>> {
        let st = self.parse()?;
        let mut out: Vec<TensorInfo> = st
            .tensors()
            .into_iter()
            .map(|(name, view)| TensorInfo { name, dtype: format!("{:?}", view.dtype()), shape: view.shape().to_vec() })
            .collect();
        out.sort_by(|a, b| a.name.cmp(&b.name));
        Ok(out)
    }

    /// Checks every tensor's stored bytes and every metadata string (the config among them)
    /// against the SHA-256 digests the writer recorded; fails with [`ModelError::CorruptTensor`]
    /// naming the first damaged one. Files without digests give [`DigestStatus::NotRecorded`].
    pub fn verify_digests(&self) -> Result<DigestStatus> {
        let meta = self.metadata()?;
        let Some(json) = meta.get(DIGEST_METADATA_KEY) else { return Ok(DigestStatus::NotRecorded) };
        let recorded = digest::parse_digests(json)
            .map_err(|reason| ModelError::WeightsFormat { path: self.path.clone(), reason })?;
        let st = self.parse()?;
        let mut items: Vec<(String, &[u8])> = st.tensors().into_iter().map(|(n, v)| (n, v.data())).collect();
        let tensors = items.len();
        items.extend(
            meta.iter()
                .filter(|(key, _)| key.as_str() != DIGEST_METADATA_KEY)
                .map(|(key, value)| (metadata_digest_name(key), value.as_bytes())),
        );
        digest::verify(&recorded, &items).map_err(|fault| {
            let (name, reason) = match fault {
                DigestFault::Mismatch(n) => (n, "its bytes do not match the SHA-256 recorded when it was written"),
                DigestFault::Unrecorded(n) => (n, "it has no recorded SHA-256 although the file records digests"),
                DigestFault::Missing(n) => (n, "a SHA-256 is recorded for it but the file does not hold it"),
            };
            ModelError::CorruptTensor { path: self.path.clone(), name, reason: reason.to_string() }
        })?;
        Ok(DigestStatus::Verified { tensors })
    }

    /// Everything [`WeightFile::verify_digests`] checks, and that every stored floating-point
    /// value is finite ([`ModelError::NonFiniteTensor`] names the first tensor that is not):
    /// what `seg3d inspect` runs, reading every tensor once. Integer and boolean tensors (the
    /// stage outputs of the test fixtures hold some) have no value to check.
    pub fn verify(&self) -> Result<DigestStatus> {
        let status = self.verify_digests()?;
        let st = self.parse()?;
        for t in self.tensor_infos()? {
            let view = || {
                st.tensor(&t.name)
                    .map_err(|e| ModelError::WeightsFormat { path: self.path.clone(), reason: e.to_string() })
            };
            match t.dtype.as_str() {
                "F32" | "F16" | "BF16" => {
                    host_values(&t.name, &view()?)?;
                }
                "F64" => {
                    let view = view()?;
                    let values = view.data().chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().unwrap()));
                    if let Some((index, value)) = values.enumerate().find(|(_, v)| !v.is_finite()) {
                        return Err(ModelError::NonFiniteTensor { name: t.name, index, value: value as f32 });
                    }
                }
                _ => {}
            }
        }
        Ok(status)
    }

    /// A loader that hands out tensors by name and remembers which were used; the file spells
    /// the names as `flavour`'s `state_dict` does. The tensor digests, where the file records
    /// them, are checked first ([`WeightFile::verify_digests`]).
    pub fn loader(&self, flavour: Flavour) -> Result<WeightLoader<'_>> {
        self.checked_loader(flavour).map(|(loader, _)| loader)
    }

    /// [`WeightFile::loader`], with what the digest check found: a caller can warn that a file
    /// without digests cannot be checked for damage.
    pub fn checked_loader(&self, flavour: Flavour) -> Result<(WeightLoader<'_>, DigestStatus)> {
        let status = self.verify_digests()?;
        let source = Source::File(self.parse()?);
        Ok((WeightLoader { source, spelling: flavour, used: RefCell::new(BTreeSet::new()) }, status))
    }
}

/// The name under which the digest map records the metadata string `key`
/// (`__metadata__.seg3d_config` for the config, [`CONFIG_DIGEST_NAME`]).
pub fn metadata_digest_name(key: &str) -> String {
    format!("__metadata__.{key}")
}

/// Hands out the tensors of one file by name, checking shapes, and at the end checks that
/// every tensor of the file was used. A recording loader instead notes every request and
/// hands out zeros: that is how [`crate::MaskRcnn::expected_tensors`] lists what a config needs.
/// Modules read through a [`WeightScope`] ([`WeightLoader::root`], then
/// [`WeightScope::pp`]), so each knows only its own names, in seg3d's (detectron2's) spelling;
/// the loader reads and reports them as the file spells them ([`checkpoint_name`]).
pub struct WeightLoader<'a> {
    source: Source<'a>,
    /// Whose `state_dict` names the file has.
    spelling: Flavour,
    /// The tensors handed out, as the file spells them.
    used: RefCell<BTreeSet<String>>,
}

enum Source<'a> {
    File(SafeTensors<'a>),
    Recorder(RefCell<Vec<(String, Vec<usize>)>>),
}

impl<'a> WeightLoader<'a> {
    /// A loader that records the requested names (spelled as `flavour`'s `state_dict` spells
    /// them) and shapes, and returns zeros.
    pub fn recorder(flavour: Flavour) -> WeightLoader<'static> {
        let source = Source::Recorder(RefCell::new(Vec::new()));
        WeightLoader { source, spelling: flavour, used: RefCell::new(BTreeSet::new()) }
    }

    /// The requests a recorder saw, in order, as the file would spell them.
    pub fn recorded(self) -> Vec<(String, Vec<usize>)> {
        match self.source {
            Source::Recorder(r) => r.into_inner(),
            Source::File(_) => Vec::new(),
        }
    }

    /// The scope of every name (no prefix).
    pub fn root(&self) -> WeightScope<'_> {
        WeightScope { loader: self, prefix: String::new() }
    }

    /// The tensor the modules call `name` as f32 host data, which must have shape `expected`.
    /// It is looked up as the file spells it ([`checkpoint_name`]), and a published name the
    /// file spells the later way under that spelling; errors name it as the file spells it.
    fn host(&self, name: &str, expected: &[usize]) -> Result<Vec<f32>> {
        let name = checkpoint_name(self.spelling, name);
        let tensors = match &self.source {
            Source::File(t) => t,
            Source::Recorder(r) => {
                r.borrow_mut().push((name, expected.to_vec()));
                return Ok(vec![0.0; expected.iter().product()]);
            }
        };
        let (stored, view) = match tensors.tensor(&name) {
            Ok(v) => (name, v),
            Err(_) => checkpoint_names::other_spelling(&name)
                .and_then(|other| tensors.tensor(&other).ok().map(|v| (other, v)))
                .ok_or_else(|| ModelError::MissingTensor { name, expected: expected.to_vec() })?,
        };
        if view.shape() != expected {
            return Err(ModelError::ShapeMismatch {
                name: stored,
                expected: expected.to_vec(),
                found: view.shape().to_vec(),
            });
        }
        let values = host_values(&stored, &view)?;
        self.used.borrow_mut().insert(stored);
        Ok(values)
    }

    /// Fails with [`ModelError::UnexpectedTensors`] when the file holds tensors nobody asked for.
    pub fn finish(self) -> Result<()> {
        let Source::File(tensors) = &self.source else { return Ok(()) };
        let used = self.used.into_inner();
        let mut extra: Vec<String> =
            tensors.names().into_iter().filter(|n| !used.contains(*n)).map(str::to_string).collect();
        extra.sort();
        if extra.is_empty() { Ok(()) } else { Err(ModelError::UnexpectedTensors { names: extra }) }
    }
}

/// The values of the stored tensor `stored` as f32, which must all be finite.
fn host_values(stored: &str, view: &TensorView<'_>) -> Result<Vec<f32>> {
    let bytes = view.data();
    let values: Vec<f32> = match view.dtype() {
        Dtype::F32 => bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect(),
        Dtype::F16 => bytes.chunks_exact(2).map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32()).collect(),
        Dtype::BF16 => bytes.chunks_exact(2).map(|b| half::bf16::from_le_bytes([b[0], b[1]]).to_f32()).collect(),
        other => {
            return Err(ModelError::UnsupportedDtype { name: stored.to_string(), dtype: format!("{other:?}") });
        }
    };
    if let Some(index) = values.iter().position(|v: &f32| !v.is_finite()) {
        return Err(ModelError::NonFiniteTensor { name: stored.to_string(), index, value: values[index] });
    }
    Ok(values)
}

/// A view of a [`WeightLoader`] under a name prefix, as candle's `VarBuilder::pp` gives: a
/// module loads `weight` and `bias` from the scope it is handed, and hands its parts the
/// scopes of their names.
#[derive(Clone)]
pub struct WeightScope<'a> {
    loader: &'a WeightLoader<'a>,
    prefix: String,
}

impl<'a> WeightScope<'a> {
    /// The scope `prefix.name` (`name` may hold dots).
    pub fn pp(&self, name: impl AsRef<str>) -> WeightScope<'a> {
        let name = name.as_ref();
        let prefix = if self.prefix.is_empty() { name.to_string() } else { format!("{}.{name}", self.prefix) };
        WeightScope { loader: self.loader, prefix }
    }

    /// The full name of `name` in this scope (seg3d's spelling, before [`checkpoint_name`]).
    pub fn name(&self, name: &str) -> String {
        if self.prefix.is_empty() { name.to_string() } else { format!("{}.{name}", self.prefix) }
    }

    /// The tensor `name` of this scope as f32 host data, which must have shape `expected`.
    pub fn host(&self, name: &str, expected: &[usize]) -> Result<Vec<f32>> {
        self.loader.host(&self.name(name), expected)
    }
}

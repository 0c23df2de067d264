//! `torch.save` files (`.pth`, `.pt`): the ZIP archive of PyTorch >= 1.6 (`<name>/data.pkl`
//! plus one `<name>/data/<key>` entry per storage) and the legacy stream of PyTorch < 1.6 (a
//! magic-number pickle, protocol version, system info, the object pickle, the storage keys and
//! then each storage's raw bytes). In both the object pickle refers to storages by persistent
//! id and builds tensors with `torch._utils._rebuild_tensor_v2`; those and a few storage and
//! container names are the only globals allowed.

use std::collections::HashMap;

use crate::checkpoint::{self, Checkpoint, SourceFormat};
use crate::error::ConvertError;
use crate::pickle::{self, Pickled, Policy};
use crate::tensor::{DType, RawTensor};
use crate::zip::Archive;

/// The globals a state dict pickled by `torch.save` may name (with the optimizer and
/// scheduler state a training checkpoint adds, which are plain data).
pub const TORCH_GLOBALS: &[&str] = &[
    "collections.OrderedDict",
    "torch._utils._rebuild_tensor_v2",
    "torch._utils._rebuild_parameter",
    "torch.FloatStorage",
    "torch.HalfStorage",
    "torch.BFloat16Storage",
    "torch.DoubleStorage",
    "torch.LongStorage",
    "torch.IntStorage",
    "torch.ShortStorage",
    "torch.CharStorage",
    "torch.ByteStorage",
    "torch.BoolStorage",
];

const POLICY: Policy<'static> = Policy { globals: TORCH_GLOBALS, persistent_ids: true };

/// The legacy format's first pickle: this integer.
const LEGACY_MAGIC: i128 = 0x1950a86a20f9469cfc6c;

/// Whether `data` starts with the legacy format's magic-number pickle.
pub fn is_legacy(data: &[u8]) -> bool {
    matches!(pickle::load(data, Policy { globals: &[], persistent_ids: false }), Ok((Pickled::Int(LEGACY_MAGIC), _)))
}

fn storage_dtype(class: &str) -> Option<DType> {
    Some(match class {
        "FloatStorage" => DType::F32,
        "HalfStorage" => DType::F16,
        "BFloat16Storage" => DType::BF16,
        "DoubleStorage" => DType::F64,
        "LongStorage" => DType::I64,
        "IntStorage" => DType::I32,
        "ShortStorage" => DType::I16,
        "CharStorage" => DType::I8,
        "ByteStorage" => DType::U8,
        "BoolStorage" => DType::Bool,
        _ => return None,
    })
}

/// A storage reference: `('storage', torch.FloatStorage, key, location, numel[, view])`.
struct StorageRef {
    key: String,
    dtype: DType,
    numel: usize,
}

fn storage_ref(pid: &Pickled) -> Result<StorageRef, String> {
    let bad = || format!("unexpected persistent id {pid:?}");
    let t = pid.as_seq().ok_or_else(bad)?;
    if t.len() < 5 || t[0].as_str() != Some("storage") {
        return Err(bad());
    }
    let Pickled::Global(class) = &t[1] else { return Err(bad()) };
    let dtype = storage_dtype(&class.name).ok_or_else(|| format!("unsupported storage type {}", class.full_name()))?;
    let key = match &t[2] {
        Pickled::Str(s) => s.clone(),
        Pickled::Int(i) => i.to_string(),
        _ => return Err(bad()),
    };
    let numel = t[4].as_int().and_then(|n| usize::try_from(n).ok()).ok_or_else(bad)?;
    if t.get(5).is_some_and(|v| *v != Pickled::None) {
        return Err("a legacy storage view (PyTorch < 0.4); re-save the checkpoint with a newer PyTorch".into());
    }
    Ok(StorageRef { key, dtype, numel })
}

/// Where the storages' bytes are.
enum Storages<'a> {
    /// Entries `<prefix>data/<key>` of the archive.
    Zip { archive: &'a Archive<'a>, prefix: String },
    /// Sliced out of the legacy stream.
    Legacy(HashMap<String, &'a [u8]>),
}

impl<'a> Storages<'a> {
    fn get(&self, s: &StorageRef) -> Result<&'a [u8], String> {
        match self {
            Storages::Zip { archive, prefix } => {
                let name = format!("{prefix}data/{}", s.key);
                let e = archive.find(&name).ok_or_else(|| format!("the archive lacks the storage entry `{name}`"))?;
                archive.read(e).map_err(|e| e.to_string())
            }
            Storages::Legacy(map) => {
                map.get(&s.key).copied().ok_or_else(|| format!("storage {} is not in the file", s.key))
            }
        }
    }
}

fn usizes(v: &Pickled) -> Option<Vec<usize>> {
    v.as_seq()?.iter().map(|x| x.as_int().and_then(|i| usize::try_from(i).ok())).collect()
}

/// The tensor a `_rebuild_tensor_v2` / `_rebuild_parameter` call describes, or `None` when
/// `v` is not one.
fn tensor_of(v: &Pickled, storages: &Storages<'_>) -> Option<Result<RawTensor, String>> {
    let Pickled::Call { func, args, .. } = v else { return None };
    if func.is_one_of(&["torch._utils._rebuild_parameter"]) {
        return match args.first() {
            Some(inner) => tensor_of(inner, storages).or_else(|| Some(Err("a parameter without a tensor".into()))),
            None => Some(Err("a parameter without a tensor".into())),
        };
    }
    if !func.is_one_of(&["torch._utils._rebuild_tensor_v2"]) {
        return None;
    }
    Some((|| {
        let [Pickled::PersistentId(pid), offset, size, stride, ..] = args.as_slice() else {
            return Err(format!("unexpected _rebuild_tensor_v2 arguments ({} of them)", args.len()));
        };
        let sref = storage_ref(pid)?;
        let offset = offset.as_int().and_then(|i| usize::try_from(i).ok()).ok_or("bad storage offset")?;
        let shape = usizes(size).ok_or("bad size")?;
        let strides = usizes(stride).ok_or("bad stride")?;
        let bytes = storages.get(&sref)?;
        if bytes.len() < sref.numel * sref.dtype.size() {
            return Err(format!(
                "storage {} holds {} bytes, fewer than its {} elements of {}",
                sref.key,
                bytes.len(),
                sref.numel,
                sref.dtype
            ));
        }
        RawTensor::from_strided(sref.dtype, bytes, offset, &shape, &strides).map_err(|e| e.to_string())
    })())
}

/// Reads a `torch.save` ZIP archive.
pub fn read_zip(data: &[u8]) -> Result<Checkpoint, ConvertError> {
    let archive = Archive::open(data)?;
    let pkl = archive
        .entries()
        .iter()
        .find(|e| e.name.ends_with("/data.pkl") && e.name.matches('/').count() == 1)
        .ok_or_else(|| ConvertError::Format("the ZIP archive has no <name>/data.pkl: not a torch.save file".into()))?;
    let prefix = pkl.name.trim_end_matches("data.pkl").to_string();
    if let Some(e) = archive.find(&format!("{prefix}byteorder")) {
        let order = archive.read(e)?;
        if order != b"little" {
            return Err(ConvertError::Format(format!(
                "the checkpoint was saved on a {} machine; only little-endian files are read",
                String::from_utf8_lossy(order)
            )));
        }
    }
    let (root, _) = pickle::load(archive.read(pkl)?, POLICY)?;
    let storages = Storages::Zip { archive: &archive, prefix };
    checkpoint::from_root(SourceFormat::TorchZip, &root, |_, v| tensor_of(v, &storages)).map_err(ConvertError::Format)
}

/// Every storage the object graph refers to, in order of first reference.
fn collect_storages(v: &Pickled, out: &mut Vec<(String, DType)>) -> Result<(), String> {
    match v {
        Pickled::PersistentId(pid) => {
            let s = storage_ref(pid)?;
            if !out.iter().any(|(k, _)| *k == s.key) {
                out.push((s.key, s.dtype));
            }
        }
        Pickled::List(x) | Pickled::Tuple(x) => x.iter().try_for_each(|e| collect_storages(e, out))?,
        Pickled::Dict(items) => items.iter().try_for_each(|(k, e)| {
            collect_storages(k, out)?;
            collect_storages(e, out)
        })?,
        Pickled::Call { args, state, items, .. } => {
            args.iter().try_for_each(|e| collect_storages(e, out))?;
            if let Some(s) = state {
                collect_storages(s, out)?;
            }
            items.iter().try_for_each(|(_, e)| collect_storages(e, out))?;
        }
        _ => {}
    }
    Ok(())
}

/// Reads the legacy `torch.save` stream.
pub fn read_legacy(data: &[u8]) -> Result<Checkpoint, ConvertError> {
    let plain = Policy { globals: &[], persistent_ids: false };
    let mut pos = 0;
    let mut next = |policy: Policy<'_>| -> Result<Pickled, ConvertError> {
        let (v, n) = pickle::load(&data[pos..], policy)?;
        pos += n;
        Ok(v)
    };
    let magic = next(plain)?;
    let version = next(plain)?;
    if magic != Pickled::Int(LEGACY_MAGIC) || version != Pickled::Int(1001) {
        return Err(ConvertError::Format(format!("not a legacy torch.save stream (protocol {version:?})")));
    }
    let sys_info = next(plain)?;
    let little = sys_info
        .as_dict()
        .and_then(|d| d.iter().find(|(k, _)| k.as_str() == Some("little_endian")))
        .map(|(_, v)| *v == Pickled::Bool(true));
    if little != Some(true) {
        return Err(ConvertError::Format("the checkpoint was not saved on a little-endian machine".into()));
    }
    let root = next(POLICY)?;
    let keys = next(plain)?;
    let keys: Vec<String> = keys
        .as_seq()
        .and_then(|k| k.iter().map(|s| s.as_str().map(str::to_string)).collect())
        .ok_or_else(|| ConvertError::Format("the storage key list is not a list of strings".into()))?;
    let mut dtypes = Vec::new();
    collect_storages(&root, &mut dtypes).map_err(ConvertError::Format)?;
    let dtypes: HashMap<String, DType> = dtypes.into_iter().collect();
    // Each storage: its element count (int64) and its bytes, in the order of the key list.
    let mut storages: HashMap<String, &[u8]> = HashMap::new();
    for key in &keys {
        let truncated = || ConvertError::Truncated(format!("the data of storage {key} ends early"));
        let dtype = dtypes.get(key).copied().unwrap_or(DType::U8);
        let head = data.get(pos..pos + 8).ok_or_else(truncated)?;
        let numel = u64::from_le_bytes(head.try_into().expect("8 bytes"));
        let len = usize::try_from(numel).ok().and_then(|n| n.checked_mul(dtype.size())).ok_or_else(truncated)?;
        let body = data.get(pos + 8..).and_then(|rest| rest.get(..len)).ok_or_else(truncated)?;
        storages.insert(key.clone(), body);
        pos += 8 + len;
    }
    let storages = Storages::Legacy(storages);
    checkpoint::from_root(SourceFormat::TorchLegacy, &root, |_, v| tensor_of(v, &storages))
        .map_err(ConvertError::Format)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture(name: &str) -> Vec<u8> {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/convert").join(name);
        std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    /// `tensors.pth` and `tensors_legacy.pth` (tests/reference/convert_reference.py) hold
    /// `base = arange(12).reshape(3, 4) * 0.5 - 2` and views and casts of it.
    fn check(ck: &Checkpoint) {
        let base: Vec<f32> = (0..12).map(|i| i as f32 * 0.5 - 2.0).collect();
        let get = |n: &str| &ck.tensors.iter().find(|(k, _)| k == n).unwrap_or_else(|| panic!("no {n}")).1;
        assert_eq!(get("base").shape, [3, 4]);
        assert_eq!(get("base").to_f32().unwrap(), base);
        let t: Vec<f32> = (0..12).map(|i| base[(i % 3) * 4 + i / 3]).collect();
        assert_eq!(get("transposed").shape, [4, 3]);
        assert_eq!(get("transposed").to_f32().unwrap(), t);
        assert_eq!(get("row").shape, [4]);
        assert_eq!(get("row").to_f32().unwrap(), base[4..8]);
        for (n, d) in [("half", DType::F16), ("bf16", DType::BF16), ("double", DType::F64), ("param", DType::F32)] {
            assert_eq!(get(n).dtype, d, "{n}");
            assert_eq!(get(n).to_f32().unwrap(), base, "{n}");
        }
        assert_eq!(get("count").dtype, DType::I64);
        assert_eq!(get("count").shape, Vec::<usize>::new());
        assert_eq!(get("count").data, 7i64.to_le_bytes());
        assert_eq!(ck.tensors.len(), 8);
        assert!(ck.state_dict_key.is_none() && ck.other_entries.is_empty());
    }

    #[test]
    fn zip_archive_tensors_views_and_dtypes() {
        let data = fixture("tensors.pth");
        assert!(crate::zip::is_zip(&data));
        check(&read_zip(&data).unwrap());
    }

    #[test]
    fn legacy_stream_tensors_views_and_dtypes() {
        let data = fixture("tensors_legacy.pth");
        assert!(is_legacy(&data));
        let ck = read_legacy(&data).unwrap();
        assert_eq!(ck.format, SourceFormat::TorchLegacy);
        check(&ck);
    }

    #[test]
    fn truncated_files_fail_cleanly() {
        for name in ["tensors.pth", "tensors_legacy.pth"] {
            let data = fixture(name);
            for cut in (0..data.len()).step_by(7) {
                let d = &data[..cut];
                let r = if crate::zip::is_zip(d) {
                    read_zip(d)
                } else if is_legacy(d) {
                    read_legacy(d)
                } else {
                    continue;
                };
                assert!(r.is_err(), "{name} cut at {cut} of {} read without error", data.len());
            }
        }
    }

    #[test]
    fn a_malicious_archive_names_the_global() {
        let err = read_zip(&fixture("malicious.pth")).unwrap_err();
        assert!(err.to_string().contains("`os.system`"), "{err}");
    }
}

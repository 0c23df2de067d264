//! detectron2 model-zoo `.pkl` files: a pickled dict `{"model": {name: numpy array}, ...}`
//! (`__author__`, `matching_heuristics` and the like beside it). numpy pickles an array as
//! `numpy.core.multiarray._reconstruct(numpy.ndarray, (0,), b'b')` followed by a `BUILD` with
//! `(version, shape, dtype, is_fortran, raw bytes)`, and with protocol 5 as
//! `numpy.core.numeric._frombuffer(buffer, dtype, shape, order)`; the dtype is
//! `numpy.dtype('f4', False, True)` with a `BUILD` state whose second item is the byte order.
//! Those globals (under `numpy.core` and numpy 2's `numpy._core`), `_codecs.encode` (how
//! protocol 2 writes bytes) and `collections.OrderedDict` are the only ones allowed.

use crate::checkpoint::{self, Checkpoint, SourceFormat};
use crate::error::ConvertError;
use crate::pickle::{self, Pickled, Policy};
use crate::tensor::{DType, RawTensor};

/// The globals a pickle of numpy arrays may name.
pub const NUMPY_GLOBALS: &[&str] = &[
    "numpy.core.multiarray._reconstruct",
    "numpy._core.multiarray._reconstruct",
    "numpy.core.numeric._frombuffer",
    "numpy._core.numeric._frombuffer",
    "numpy.ndarray",
    "numpy.dtype",
    "_codecs.encode",
    "collections.OrderedDict",
];

const POLICY: Policy<'static> = Policy { globals: NUMPY_GLOBALS, persistent_ids: false };

/// Reads a pickle of numpy arrays.
pub fn read(data: &[u8]) -> Result<Checkpoint, ConvertError> {
    let (root, _) = pickle::load(data, POLICY)?;
    checkpoint::from_root(SourceFormat::NumpyPickle, &root, |_, v| array_of(v)).map_err(ConvertError::Format)
}

/// A numpy dtype: element type and whether the bytes are big-endian.
fn dtype_of(v: &Pickled) -> Result<(DType, bool), String> {
    let Pickled::Call { func, args, state, .. } = v else {
        return Err(format!("expected a numpy dtype, found {}", v.kind()));
    };
    if !func.is_one_of(&["numpy.dtype"]) {
        return Err(format!("expected a numpy dtype, found {}", v.kind()));
    }
    let code = args.first().and_then(Pickled::as_str).ok_or("a numpy dtype without a type code")?;
    let dtype = match code {
        "f8" => DType::F64,
        "f4" => DType::F32,
        "f2" => DType::F16,
        "i8" => DType::I64,
        "i4" => DType::I32,
        "i2" => DType::I16,
        "i1" => DType::I8,
        "u1" => DType::U8,
        "b1" => DType::Bool,
        other => return Err(format!("unsupported numpy dtype '{other}'")),
    };
    // State (version, byte order, subarray, names, fields, elsize, alignment, flags).
    let order = state.as_deref().and_then(Pickled::as_seq).and_then(|s| s.get(1)).and_then(Pickled::as_str);
    let big = match order {
        Some(">") => true,
        Some("<" | "|" | "=") | None => false,
        Some(other) => return Err(format!("unknown numpy byte order {other:?}")),
    };
    Ok((dtype, big))
}

/// Raw bytes given as `bytes`, as `_codecs.encode(str, 'latin1')` (protocol 2) or as a
/// latin-1 decoded Python 2 `str`.
fn raw_bytes(v: &Pickled) -> Result<Vec<u8>, String> {
    let latin1 = |s: &str| -> Result<Vec<u8>, String> {
        s.chars().map(|c| u8::try_from(u32::from(c)).map_err(|_| "array data is not latin-1".to_string())).collect()
    };
    match v {
        Pickled::Bytes(b) => Ok(b.clone()),
        Pickled::Str(s) => latin1(s),
        Pickled::Call { func, args, .. } if func.is_one_of(&["_codecs.encode"]) => match args.as_slice() {
            [Pickled::Str(s), Pickled::Str(enc)] if enc == "latin1" || enc == "latin-1" => latin1(s),
            _ => Err("unexpected _codecs.encode arguments".into()),
        },
        Pickled::List(_) => Err("an array of Python objects (dtype=object) is not a weight tensor".into()),
        other => Err(format!("array data is a {}, not bytes", other.kind())),
    }
}

fn shape_of(v: &Pickled) -> Result<Vec<usize>, String> {
    v.as_seq()
        .and_then(|s| s.iter().map(|d| d.as_int().and_then(|i| usize::try_from(i).ok())).collect())
        .ok_or_else(|| format!("an array shape that is not a tuple of sizes ({})", v.kind()))
}

/// Builds the row-major tensor from raw bytes in C or Fortran order.
fn tensor(
    dtype: DType,
    big_endian: bool,
    shape: Vec<usize>,
    fortran: bool,
    mut data: Vec<u8>,
) -> Result<RawTensor, String> {
    let numel: usize = shape.iter().product();
    let es = dtype.size();
    if data.len() != numel * es {
        return Err(format!("{} data bytes for shape {shape:?} of {dtype} ({} expected)", data.len(), numel * es));
    }
    if big_endian && es > 1 {
        data.chunks_exact_mut(es).for_each(<[u8]>::reverse);
    }
    if !fortran || shape.len() < 2 {
        return Ok(RawTensor { dtype, shape, data });
    }
    let mut strides = vec![1usize; shape.len()];
    for d in 1..shape.len() {
        strides[d] = strides[d - 1] * shape[d - 1];
    }
    RawTensor::from_strided(dtype, &data, 0, &shape, &strides).map_err(|e| e.to_string())
}

/// The array `v` describes, or `None` when it is not an array.
fn array_of(v: &Pickled) -> Option<Result<RawTensor, String>> {
    let Pickled::Call { func, args, state, .. } = v else { return None };
    if func.is_one_of(&["numpy.core.multiarray._reconstruct", "numpy._core.multiarray._reconstruct"]) {
        return Some((|| {
            if !matches!(args.first(), Some(Pickled::Global(g)) if g.is_one_of(&["numpy.ndarray"])) {
                return Err("_reconstruct of something other than numpy.ndarray".to_string());
            }
            let state = state.as_deref().and_then(Pickled::as_seq).ok_or("an array without its BUILD state")?;
            // (version, shape, dtype, is_fortran, data); numpy < 1.0 left out the version.
            let s = match state.len() {
                5 => &state[1..],
                4 => state,
                n => return Err(format!("an array state of {n} items")),
            };
            let shape = shape_of(&s[0])?;
            let (dtype, big) = dtype_of(&s[1])?;
            let fortran = s[2].as_int().ok_or("is_fortran is not a bool")? != 0;
            tensor(dtype, big, shape, fortran, raw_bytes(&s[3])?)
        })());
    }
    if func.is_one_of(&["numpy.core.numeric._frombuffer", "numpy._core.numeric._frombuffer"]) {
        return Some((|| {
            let [buf, dtype, shape, order] = args.as_slice() else {
                return Err(format!("_frombuffer with {} arguments", args.len()));
            };
            let (dtype, big) = dtype_of(dtype)?;
            let fortran = order.as_str() == Some("F");
            tensor(dtype, big, shape_of(shape)?, fortran, raw_bytes(buf)?)
        })());
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture(name: &str) -> Vec<u8> {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/convert").join(name);
        std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    /// `tests/reference/convert_reference.py` pickles the same small dict of arrays (C and
    /// Fortran order, big-endian, float16, float64, int64) with each protocol.
    #[test]
    fn every_protocol_gives_the_same_arrays() {
        let mut results = Vec::new();
        for p in 0..=5 {
            let ck = read(&fixture(&format!("arrays_p{p}.pkl"))).unwrap_or_else(|e| panic!("protocol {p}: {e}"));
            assert_eq!(ck.state_dict_key.as_deref(), Some("model"));
            assert_eq!(ck.other_entries, ["__author__", "matching_heuristics"]);
            let names: Vec<&str> = ck.tensors.iter().map(|(n, _)| n.as_str()).collect();
            assert_eq!(names, ["c", "f", "be", "h", "d", "i"], "protocol {p}");
            results.push(ck.tensors);
        }
        let t = &results[0];
        let expected: Vec<f32> = (0..12).map(|i| i as f32 * 0.5 - 2.0).collect();
        // c: arange(12) * 0.5 - 2 as float32, shape (3, 4); f: the same in Fortran order;
        // be: the same as big-endian '>f4'.
        for (k, name) in [(0, "c"), (1, "f"), (2, "be")] {
            assert_eq!(t[k].1.shape, [3, 4], "{name}");
            assert_eq!(t[k].1.dtype, DType::F32, "{name}");
            assert_eq!(t[k].1.to_f32().unwrap(), expected, "{name}");
        }
        assert_eq!(t[3].1.dtype, DType::F16);
        assert_eq!(t[3].1.to_f32().unwrap(), expected);
        assert_eq!(t[4].1.dtype, DType::F64);
        assert_eq!(t[4].1.shape, [2, 2, 3]);
        assert_eq!(t[4].1.to_f32().unwrap(), expected);
        assert_eq!(t[5].1.dtype, DType::I64);
        assert_eq!(t[5].1.shape, Vec::<usize>::new());
        assert_eq!(t[5].1.data, 7i64.to_le_bytes());
        for (p, other) in results.iter().enumerate() {
            assert_eq!(other, t, "protocol {p} differs from protocol 0");
        }
    }

    #[test]
    fn a_malicious_pickle_names_the_global() {
        let err = read(&fixture("malicious.pkl")).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("os.system") || text.contains("posix.system"), "{text}");
    }
}

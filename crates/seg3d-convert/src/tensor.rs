//! A tensor read from a checkpoint: element type, shape and contiguous little-endian bytes,
//! and the conversions to the stored dtypes of a seg3d file.

use std::fmt;

use thiserror::Error;

/// Element types a checkpoint may hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    /// 64-bit float.
    F64,
    /// 32-bit float.
    F32,
    /// IEEE half.
    F16,
    /// bfloat16.
    BF16,
    /// Signed integers.
    I64,
    /// 32-bit signed.
    I32,
    /// 16-bit signed.
    I16,
    /// 8-bit signed.
    I8,
    /// 8-bit unsigned.
    U8,
    /// Booleans, one byte each.
    Bool,
}

impl DType {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            DType::F64 | DType::I64 => 8,
            DType::F32 | DType::I32 => 4,
            DType::F16 | DType::BF16 | DType::I16 => 2,
            DType::I8 | DType::U8 | DType::Bool => 1,
        }
    }

    /// Whether the type holds floats (weights); integer tensors are counters and indices.
    pub fn is_float(self) -> bool {
        matches!(self, DType::F64 | DType::F32 | DType::F16 | DType::BF16)
    }
}

impl fmt::Display for DType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = match self {
            DType::F64 => "float64",
            DType::F32 => "float32",
            DType::F16 => "float16",
            DType::BF16 => "bfloat16",
            DType::I64 => "int64",
            DType::I32 => "int32",
            DType::I16 => "int16",
            DType::I8 => "int8",
            DType::U8 => "uint8",
            DType::Bool => "bool",
        };
        f.write_str(s)
    }
}

/// The dtype a seg3d weights file stores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OutDtype {
    /// float32 (what the model computes in).
    #[default]
    F32,
    /// float16: half the size; values beyond +-65504 cannot be stored.
    F16,
    /// bfloat16: half the size, float32's range, 8 bits of mantissa.
    BF16,
}

impl OutDtype {
    /// The safetensors dtype.
    pub fn safetensors(self) -> safetensors::Dtype {
        match self {
            OutDtype::F32 => safetensors::Dtype::F32,
            OutDtype::F16 => safetensors::Dtype::F16,
            OutDtype::BF16 => safetensors::Dtype::BF16,
        }
    }

    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            OutDtype::F32 => 4,
            OutDtype::F16 | OutDtype::BF16 => 2,
        }
    }
}

impl fmt::Display for OutDtype {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            OutDtype::F32 => "f32",
            OutDtype::F16 => "f16",
            OutDtype::BF16 => "bf16",
        })
    }
}

/// Why a tensor could not be built or converted.
#[derive(Debug, Error, PartialEq)]
pub enum TensorError {
    /// Shape, strides and offset reach outside the stored data.
    #[error(
        "its shape {shape:?} with strides {strides:?} at offset {offset} needs more than the {available} stored elements"
    )]
    OutOfBounds {
        /// Shape.
        shape: Vec<usize>,
        /// Strides, in elements.
        strides: Vec<usize>,
        /// Offset of the first element.
        offset: usize,
        /// Elements stored.
        available: usize,
    },
    /// An integer or boolean tensor where weights are expected.
    #[error("it holds {0} values, not floats")]
    NotFloat(DType),
    /// A finite value that the target dtype cannot represent.
    #[error("{count} of its values lie beyond the float16 range (largest magnitude {max}); use --dtype bf16 or f32")]
    OutOfRange {
        /// Values that would become infinite.
        count: usize,
        /// Largest magnitude among them.
        max: f32,
    },
}

/// A dense row-major tensor with little-endian element bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct RawTensor {
    /// Element type.
    pub dtype: DType,
    /// Shape (empty for a scalar).
    pub shape: Vec<usize>,
    /// `numel * dtype.size()` bytes.
    pub data: Vec<u8>,
}

impl RawTensor {
    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }

    /// Gathers a strided view of `storage` (little-endian elements of `dtype`) into a dense
    /// row-major tensor; `offset` and `strides` count elements, as torch's do.
    pub fn from_strided(
        dtype: DType,
        storage: &[u8],
        offset: usize,
        shape: &[usize],
        strides: &[usize],
    ) -> Result<Self, TensorError> {
        let es = dtype.size();
        let available = storage.len() / es;
        let oob = || TensorError::OutOfBounds { shape: shape.to_vec(), strides: strides.to_vec(), offset, available };
        let numel = shape.iter().try_fold(1usize, |n, &d| n.checked_mul(d)).ok_or_else(oob)?;
        if shape.len() != strides.len() {
            return Err(oob());
        }
        if numel == 0 {
            return Ok(RawTensor { dtype, shape: shape.to_vec(), data: Vec::new() });
        }
        // The furthest element the view touches.
        let mut last = offset;
        for (&n, &s) in shape.iter().zip(strides) {
            last = (n - 1).checked_mul(s).and_then(|d| last.checked_add(d)).ok_or_else(oob)?;
        }
        if last >= available {
            return Err(oob());
        }
        let mut contiguous = true;
        let mut expect = 1usize;
        for (&n, &s) in shape.iter().zip(strides).rev() {
            if n != 1 && s != expect {
                contiguous = false;
            }
            expect *= n;
        }
        if contiguous {
            let start = offset * es;
            return Ok(RawTensor { dtype, shape: shape.to_vec(), data: storage[start..start + numel * es].to_vec() });
        }
        let mut data = Vec::with_capacity(numel * es);
        let mut index = vec![0usize; shape.len()];
        for _ in 0..numel {
            let e: usize = offset + index.iter().zip(strides).map(|(i, s)| i * s).sum::<usize>();
            data.extend_from_slice(&storage[e * es..(e + 1) * es]);
            for d in (0..shape.len()).rev() {
                index[d] += 1;
                if index[d] < shape[d] {
                    break;
                }
                index[d] = 0;
            }
        }
        Ok(RawTensor { dtype, shape: shape.to_vec(), data })
    }

    /// The values as f32 (floats only; f64 rounds to nearest).
    pub fn to_f32(&self) -> Result<Vec<f32>, TensorError> {
        let d = &self.data;
        Ok(match self.dtype {
            DType::F32 => d.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect(),
            DType::F64 => {
                d.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")) as f32).collect()
            }
            DType::F16 => d.chunks_exact(2).map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32()).collect(),
            DType::BF16 => d.chunks_exact(2).map(|b| half::bf16::from_le_bytes([b[0], b[1]]).to_f32()).collect(),
            other => return Err(TensorError::NotFloat(other)),
        })
    }

    /// The little-endian bytes of this tensor stored as `out`. A tensor already of that type
    /// is copied unchanged; conversions round to nearest-even.
    pub fn encode(&self, out: OutDtype) -> Result<Vec<u8>, TensorError> {
        match (self.dtype, out) {
            (DType::F32, OutDtype::F32) | (DType::F16, OutDtype::F16) | (DType::BF16, OutDtype::BF16) => {
                return Ok(self.data.clone());
            }
            _ => {}
        }
        let values = self.to_f32()?;
        Ok(match out {
            OutDtype::F32 => values.iter().flat_map(|v| v.to_le_bytes()).collect(),
            OutDtype::F16 => {
                let overflow: Vec<f32> =
                    values.iter().filter(|v| v.is_finite() && v.abs() > 65504.0).copied().collect();
                if let Some(max) = overflow.iter().map(|v| v.abs()).reduce(f32::max) {
                    return Err(TensorError::OutOfRange { count: overflow.len(), max });
                }
                values.iter().flat_map(|v| half::f16::from_f32(*v).to_le_bytes()).collect()
            }
            OutDtype::BF16 => values.iter().flat_map(|v| half::bf16::from_f32(*v).to_le_bytes()).collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f32s(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    #[test]
    fn a_transposed_view_is_gathered_in_row_major_order() {
        // storage [0..6] as 2x3, viewed transposed (3x2, strides [1, 3]).
        let storage = f32s(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        let t = RawTensor::from_strided(DType::F32, &storage, 0, &[3, 2], &[1, 3]).unwrap();
        assert_eq!(t.to_f32().unwrap(), vec![0.0, 3.0, 1.0, 4.0, 2.0, 5.0]);
        let t = RawTensor::from_strided(DType::F32, &storage, 2, &[2, 2], &[2, 1]).unwrap();
        assert_eq!(t.to_f32().unwrap(), vec![2.0, 3.0, 4.0, 5.0]);
    }

    #[test]
    fn a_view_past_the_storage_is_an_error() {
        let storage = f32s(&[0.0; 6]);
        let err = RawTensor::from_strided(DType::F32, &storage, 1, &[2, 3], &[3, 1]).unwrap_err();
        assert!(matches!(err, TensorError::OutOfBounds { available: 6, .. }), "{err}");
        assert!(RawTensor::from_strided(DType::F32, &storage, 0, &[usize::MAX, 2], &[2, 1]).is_err());
    }

    #[test]
    fn conversions_round_and_refuse_f16_overflow() {
        let t = RawTensor { dtype: DType::F32, shape: vec![3], data: f32s(&[1.0, -0.5, 1.0 + 1.0 / 4096.0]) };
        let h = t.encode(OutDtype::F16).unwrap();
        let back = RawTensor { dtype: DType::F16, shape: vec![3], data: h }.to_f32().unwrap();
        assert_eq!(back, vec![1.0, -0.5, 1.0]); // 2^-12 is a quarter of f16's step at 1.
        let big = RawTensor { dtype: DType::F32, shape: vec![2], data: f32s(&[70000.0, 1.0]) };
        assert_eq!(big.encode(OutDtype::F16).unwrap_err(), TensorError::OutOfRange { count: 1, max: 70000.0 });
        let b = big.encode(OutDtype::BF16).unwrap();
        assert_eq!(RawTensor { dtype: DType::BF16, shape: vec![2], data: b }.to_f32().unwrap(), vec![70144.0, 1.0]);
        let ints = RawTensor { dtype: DType::I64, shape: vec![], data: 5i64.to_le_bytes().to_vec() };
        assert_eq!(ints.encode(OutDtype::F32).unwrap_err(), TensorError::NotFloat(DType::I64));
    }
}

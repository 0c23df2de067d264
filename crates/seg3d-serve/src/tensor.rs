//! Tensors of the Open Inference Protocol: the datatypes, and the values of one input decoded
//! from either encoding, JSON `data` (flat or nested, row-major) or the binary tensor extension
//! (little-endian elements; BYTES elements each a 4-byte little-endian length and the bytes).

use std::fmt;

use serde::Deserialize;
use serde::de::{self, DeserializeSeed, Deserializer, SeqAccess, Visitor};

use crate::request_error::RequestError;

/// A tensor datatype, as the protocol spells it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Datatype {
    /// `BOOL`.
    Bool,
    /// `UINT8`.
    Uint8,
    /// `UINT16`.
    Uint16,
    /// `INT64`.
    Int64,
    /// `FP32`.
    Fp32,
    /// `FP64`.
    Fp64,
    /// `BYTES`: each element a byte string.
    Bytes,
}

/// Every datatype the protocol names; those seg3d takes are [`Datatype`]s.
const PROTOCOL_DATATYPES: [&str; 14] = [
    "BOOL", "UINT8", "UINT16", "UINT32", "UINT64", "INT8", "INT16", "INT32", "INT64", "FP16", "FP32", "FP64", "BF16",
    "BYTES",
];

impl Datatype {
    /// Its protocol name.
    pub fn name(self) -> &'static str {
        match self {
            Datatype::Bool => "BOOL",
            Datatype::Uint8 => "UINT8",
            Datatype::Uint16 => "UINT16",
            Datatype::Int64 => "INT64",
            Datatype::Fp32 => "FP32",
            Datatype::Fp64 => "FP64",
            Datatype::Bytes => "BYTES",
        }
    }

    /// Bytes per element in the binary encoding (`None` for BYTES, whose elements vary).
    pub fn element_size(self) -> Option<usize> {
        match self {
            Datatype::Bool | Datatype::Uint8 => Some(1),
            Datatype::Uint16 => Some(2),
            Datatype::Fp32 => Some(4),
            Datatype::Int64 | Datatype::Fp64 => Some(8),
            Datatype::Bytes => None,
        }
    }

    /// The datatype named `name`, or an error for `input` that says whether the protocol
    /// knows it and what seg3d takes instead.
    fn parse(name: &str, input: &str, accepted: &[Datatype]) -> Result<Datatype, RequestError> {
        let known = [Datatype::Uint8, Datatype::Uint16, Datatype::Fp32, Datatype::Fp64, Datatype::Bytes];
        let found = known.into_iter().find(|d| d.name() == name).filter(|d| accepted.contains(d));
        found.ok_or_else(|| {
            let what =
                if PROTOCOL_DATATYPES.contains(&name) { "is not taken here" } else { "is not a protocol datatype" };
            RequestError::bad_request(format!(
                "input `{input}`: datatype {name} {what}; `{input}` takes {}",
                accepted.iter().map(|d| d.name()).collect::<Vec<_>>().join(" or ")
            ))
        })
    }
}

impl fmt::Display for Datatype {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The values of one input tensor, in its datatype.
#[derive(Clone, Debug, PartialEq)]
pub enum Values {
    /// UINT8.
    U8(Vec<u8>),
    /// UINT16.
    U16(Vec<u16>),
    /// FP32.
    F32(Vec<f32>),
    /// FP64.
    F64(Vec<f64>),
    /// BYTES.
    Bytes(Vec<Vec<u8>>),
}

impl Values {
    /// Number of elements.
    pub fn len(&self) -> usize {
        match self {
            Values::U8(v) => v.len(),
            Values::U16(v) => v.len(),
            Values::F32(v) => v.len(),
            Values::F64(v) => v.len(),
            Values::Bytes(v) => v.len(),
        }
    }

    /// The values as f64 (FP32 and FP64 inputs), for small tensors such as intrinsics.
    pub fn as_f64(&self) -> Option<Vec<f64>> {
        match self {
            Values::F32(v) => Some(v.iter().map(|&x| x as f64).collect()),
            Values::F64(v) => Some(v.clone()),
            _ => None,
        }
    }
}

/// One input tensor: its name, shape and values, checked against each other.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    /// Its name.
    pub name: String,
    /// Its shape.
    pub shape: Vec<usize>,
    /// Its values, row-major.
    pub values: Values,
}

/// The `data` of a JSON-encoded tensor, flattened row-major. Numbers are read as f64, which
/// holds every UINT8, UINT16 and FP32 value exactly.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JsonData {
    numbers: Vec<f64>,
    strings: Vec<String>,
    bools: usize,
}

impl<'de> Deserialize<'de> for JsonData {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<JsonData, D::Error> {
        let mut data = JsonData::default();
        Flatten(&mut data).deserialize(deserializer)?;
        let kinds = [!data.numbers.is_empty(), !data.strings.is_empty(), data.bools > 0];
        if kinds.iter().filter(|&&k| k).count() > 1 {
            return Err(de::Error::custom("`data` mixes numbers, strings and booleans; a tensor holds one kind"));
        }
        Ok(data)
    }
}

/// Appends the elements of a (possibly nested) JSON array to a [`JsonData`].
struct Flatten<'a>(&'a mut JsonData);

impl<'de> DeserializeSeed<'de> for Flatten<'_> {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<(), D::Error> {
        deserializer.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Flatten<'_> {
    type Value = ();
    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("an array of numbers, strings or booleans (flat or nested)")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        while seq.next_element_seed(Flatten(&mut *self.0))?.is_some() {}
        Ok(())
    }
    fn visit_u64<E: de::Error>(self, v: u64) -> Result<(), E> {
        self.0.numbers.push(v as f64);
        Ok(())
    }
    fn visit_i64<E: de::Error>(self, v: i64) -> Result<(), E> {
        self.0.numbers.push(v as f64);
        Ok(())
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<(), E> {
        self.0.numbers.push(v);
        Ok(())
    }
    fn visit_str<E: de::Error>(self, v: &str) -> Result<(), E> {
        self.0.strings.push(v.to_string());
        Ok(())
    }
    fn visit_bool<E: de::Error>(self, _: bool) -> Result<(), E> {
        self.0.bools += 1;
        Ok(())
    }
}

/// How an input's values arrived.
pub enum Encoded<'a> {
    /// JSON `data`.
    Json(&'a JsonData),
    /// Bytes of the binary tensor extension.
    Binary(&'a [u8]),
}

/// The shape `shape` of input `name`, checked: no negative dimension, an element count that
/// fits in memory.
fn checked_shape(name: &str, shape: &[i64]) -> Result<(Vec<usize>, usize), RequestError> {
    let bad = |why: &str| RequestError::bad_request(format!("input `{name}`: shape {shape:?} {why}"));
    let dims: Vec<usize> = shape
        .iter()
        .map(|&d| usize::try_from(d).map_err(|_| bad("has a negative dimension")))
        .collect::<Result<_, _>>()?;
    let count = dims.iter().try_fold(1usize, |n, &d| n.checked_mul(d)).ok_or_else(|| bad("is too large"))?;
    Ok((dims, count))
}

/// Decodes input `name` of protocol datatype `datatype` and `shape`, taking only the
/// datatypes in `accepted`.
pub fn decode(
    name: &str,
    datatype: &str,
    shape: &[i64],
    encoded: Encoded<'_>,
    accepted: &[Datatype],
) -> Result<Tensor, RequestError> {
    let dt = Datatype::parse(datatype, name, accepted)?;
    let (shape, count) = checked_shape(name, shape)?;
    let bad = |why: String| RequestError::bad_request(format!("input `{name}` ({dt} {shape:?}): {why}"));
    let values = match encoded {
        Encoded::Binary(bytes) => from_binary(dt, bytes, count).map_err(bad)?,
        Encoded::Json(data) => from_json(dt, data).map_err(bad)?,
    };
    if values.len() != count {
        return Err(bad(format!("{} values were sent but the shape holds {count}", values.len())));
    }
    Ok(Tensor { name: name.to_string(), shape, values })
}

fn from_binary(dt: Datatype, bytes: &[u8], count: usize) -> Result<Values, String> {
    if let Some(size) = dt.element_size()
        && count.checked_mul(size) != Some(bytes.len())
    {
        return Err(format!(
            "binary_data_size is {} bytes but {count} {dt} elements take {}",
            bytes.len(),
            count.saturating_mul(size)
        ));
    }
    Ok(match dt {
        Datatype::Uint8 => Values::U8(bytes.to_vec()),
        Datatype::Uint16 => Values::U16(bytes.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])).collect()),
        Datatype::Fp32 => {
            Values::F32(bytes.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect())
        }
        Datatype::Fp64 => {
            Values::F64(bytes.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect())
        }
        Datatype::Bytes => Values::Bytes(byte_strings(bytes)?),
        Datatype::Bool | Datatype::Int64 => unreachable!("not an input datatype: Datatype::parse refuses it"),
    })
}

/// The elements of a binary BYTES tensor: each a 4-byte little-endian length, then the bytes.
fn byte_strings(mut bytes: &[u8]) -> Result<Vec<Vec<u8>>, String> {
    let mut out = Vec::new();
    while !bytes.is_empty() {
        let Some((len, rest)) = bytes.split_first_chunk::<4>() else {
            return Err(format!(
                "BYTES element {} starts with {} bytes, too few for its 4-byte length",
                out.len(),
                bytes.len()
            ));
        };
        let len = u32::from_le_bytes(*len) as usize;
        if rest.len() < len {
            return Err(format!("BYTES element {} says {len} bytes but only {} remain", out.len(), rest.len()));
        }
        out.push(rest[..len].to_vec());
        bytes = &rest[len..];
    }
    Ok(out)
}

fn from_json(dt: Datatype, data: &JsonData) -> Result<Values, String> {
    if data.bools > 0 {
        return Err(format!("`data` holds booleans, not {dt} values"));
    }
    if dt == Datatype::Bytes {
        if !data.numbers.is_empty() {
            return Err("`data` holds numbers; BYTES elements are strings".into());
        }
        return Ok(Values::Bytes(data.strings.iter().map(|s| s.as_bytes().to_vec()).collect()));
    }
    if !data.strings.is_empty() {
        return Err(format!("`data` holds strings, not {dt} numbers"));
    }
    let n = &data.numbers;
    let integers = |max: f64| {
        n.iter()
            .position(|&x| !(x.fract() == 0.0 && (0.0..=max).contains(&x)))
            .map_or(Ok(()), |i| Err(format!("element {i} is {}, not a {dt} (a whole number from 0 to {max})", n[i])))
    };
    Ok(match dt {
        Datatype::Uint8 => {
            integers(u8::MAX as f64)?;
            Values::U8(n.iter().map(|&x| x as u8).collect())
        }
        Datatype::Uint16 => {
            integers(u16::MAX as f64)?;
            Values::U16(n.iter().map(|&x| x as u16).collect())
        }
        Datatype::Fp32 => Values::F32(n.iter().map(|&x| x as f32).collect()),
        Datatype::Fp64 => Values::F64(n.clone()),
        Datatype::Bool | Datatype::Int64 | Datatype::Bytes => {
            unreachable!("handled above or refused by Datatype::parse")
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn json(text: &str) -> JsonData {
        serde_json::from_str(text).unwrap()
    }

    const IMAGE: &[Datatype] = &[Datatype::Uint8, Datatype::Bytes];

    #[test]
    fn json_data_is_read_flat_or_nested_and_checked_against_its_datatype() {
        let flat = decode("image", "UINT8", &[1, 2, 3], Encoded::Json(&json("[1, 2, 3, 4, 5, 255]")), IMAGE).unwrap();
        let nested =
            decode("image", "UINT8", &[1, 2, 3], Encoded::Json(&json("[[[1, 2, 3], [4, 5, 255]]]")), IMAGE).unwrap();
        assert_eq!(flat, nested);
        assert_eq!(flat.values, Values::U8(vec![1, 2, 3, 4, 5, 255]));
        let err = decode("image", "UINT8", &[1, 1, 3], Encoded::Json(&json("[1, 256, 3]")), IMAGE).unwrap_err();
        assert!(err.message().contains("element 1 is 256, not a UINT8"), "{}", err.message());
        let err = decode("image", "UINT8", &[1, 1, 3], Encoded::Json(&json("[1.5, 2, 3]")), IMAGE).unwrap_err();
        assert!(err.message().contains("element 0 is 1.5"), "{}", err.message());
        let err = decode("image", "UINT8", &[1, 2, 3], Encoded::Json(&json("[1, 2, 3]")), IMAGE).unwrap_err();
        assert!(err.message().contains("3 values were sent but the shape holds 6"), "{}", err.message());
        assert!(serde_json::from_str::<JsonData>("[1, \"a\"]").is_err());
    }

    #[test]
    fn datatypes_outside_what_an_input_takes_are_named_with_what_it_takes() {
        let err = decode("image", "FP32", &[1], Encoded::Json(&json("[1.0]")), IMAGE).unwrap_err();
        assert_eq!(err.message(), "input `image`: datatype FP32 is not taken here; `image` takes UINT8 or BYTES");
        let err = decode("image", "FLOAT", &[1], Encoded::Json(&json("[1.0]")), IMAGE).unwrap_err();
        assert!(err.message().contains("FLOAT is not a protocol datatype"), "{}", err.message());
        let err = decode("image", "UINT8", &[-1, 3], Encoded::Json(&json("[]")), IMAGE).unwrap_err();
        assert!(err.message().contains("has a negative dimension"), "{}", err.message());
    }

    #[test]
    fn binary_elements_are_little_endian_and_bytes_carry_their_lengths() {
        let depth = [Datatype::Uint16, Datatype::Fp32];
        let t = decode("depth", "UINT16", &[2], Encoded::Binary(&[1, 0, 0, 1]), &depth).unwrap();
        assert_eq!(t.values, Values::U16(vec![1, 256]));
        let t = decode("depth", "FP32", &[1], Encoded::Binary(&1.5f32.to_le_bytes()), &depth).unwrap();
        assert_eq!(t.values, Values::F32(vec![1.5]));
        let err = decode("depth", "FP32", &[2], Encoded::Binary(&[0; 4]), &depth).unwrap_err();
        assert!(err.message().contains("binary_data_size is 4 bytes but 2 FP32 elements take 8"), "{}", err.message());
        let mut bytes = 3u32.to_le_bytes().to_vec();
        bytes.extend_from_slice(b"png");
        let t = decode("image", "BYTES", &[1], Encoded::Binary(&bytes), IMAGE).unwrap();
        assert_eq!(t.values, Values::Bytes(vec![b"png".to_vec()]));
        bytes.truncate(5);
        let err = decode("image", "BYTES", &[1], Encoded::Binary(&bytes), IMAGE).unwrap_err();
        assert!(err.message().contains("says 3 bytes but only 1 remain"), "{}", err.message());
    }
}

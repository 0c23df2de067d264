//! Tensor digests: the SHA-256 of every tensor's stored bytes, recorded in the safetensors
//! metadata by the writer (`weights-convert`, the reference and training scripts) and checked
//! when a file is opened for loading, so that a file whose tensor data was damaged on disk or in
//! transfer (flipped or zeroed bytes, which the safetensors header cannot notice) is refused
//! with the name of the damaged tensor instead of giving garbage detections.
//!
//! Metadata key [`DIGEST_METADATA_KEY`]; its value is a JSON object mapping every tensor name
//! to the lowercase hex SHA-256 of its little-endian bytes exactly as stored (so
//! `hashlib.sha256(tensor_bytes).hexdigest()` in Python), and `__metadata__.KEY` to the SHA-256
//! of every other metadata string (the config among them), with the keys sorted. Files written
//! before digests existed carry no such key: they load (the command warns), `seg3d inspect`
//! says that nothing could be checked, and `weights-convert FILE FILE --force` adds them.

use std::collections::BTreeMap;

use rayon::prelude::*;
use sha2::{Digest, Sha256};

/// The metadata key holding the tensor digests.
pub const DIGEST_METADATA_KEY: &str = "seg3d_tensor_sha256";

/// Lowercase hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    let mut s = String::with_capacity(64);
    for b in digest {
        s.push_str(&format!("{b:02x}"));
    }
    s
}

/// The metadata value for tensors given as (name, stored bytes): a JSON object with sorted keys.
pub fn digests_json<'a>(tensors: impl IntoIterator<Item = (&'a str, &'a [u8])>) -> String {
    let items: Vec<(&str, &[u8])> = tensors.into_iter().collect();
    let map: BTreeMap<&str, String> = items.par_iter().map(|(n, b)| (*n, sha256_hex(b))).collect();
    serde_json::to_string(&map).expect("a map of strings serialises")
}

/// Parses the metadata value into name -> hex digest.
pub(crate) fn parse_digests(json: &str) -> Result<BTreeMap<String, String>, String> {
    let map: BTreeMap<String, String> = serde_json::from_str(json)
        .map_err(|e| format!("`{DIGEST_METADATA_KEY}` is not a JSON object of strings: {e}"))?;
    if let Some((name, d)) = map.iter().find(|(_, d)| d.len() != 64 || !d.bytes().all(|c| c.is_ascii_hexdigit())) {
        return Err(format!("`{DIGEST_METADATA_KEY}` holds `{d}` for `{name}`, not a SHA-256 hex digest"));
    }
    Ok(map)
}

/// Why a file's tensors do not match their digests.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum DigestFault {
    /// The bytes of this tensor hash to another value than recorded.
    Mismatch(String),
    /// This tensor is in the file but has no recorded digest.
    Unrecorded(String),
    /// A digest is recorded for a tensor the file does not hold.
    Missing(String),
}

/// Checks every tensor against `recorded`, hashing in parallel; the first fault by name order.
pub(crate) fn verify(recorded: &BTreeMap<String, String>, tensors: &[(String, &[u8])]) -> Result<(), DigestFault> {
    let mut faults: Vec<(String, DigestFault)> = tensors
        .par_iter()
        .filter_map(|(name, bytes)| match recorded.get(name) {
            None => Some((name.clone(), DigestFault::Unrecorded(name.clone()))),
            Some(d) if !d.eq_ignore_ascii_case(&sha256_hex(bytes)) => {
                Some((name.clone(), DigestFault::Mismatch(name.clone())))
            }
            Some(_) => None,
        })
        .collect();
    let held: std::collections::BTreeSet<&str> = tensors.iter().map(|(n, _)| n.as_str()).collect();
    faults.extend(
        recorded.keys().filter(|n| !held.contains(n.as_str())).map(|n| (n.clone(), DigestFault::Missing(n.clone()))),
    );
    faults.sort_by(|a, b| a.0.cmp(&b.0));
    match faults.into_iter().next() {
        Some((_, f)) => Err(f),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sha256_of_known_inputs() {
        // FIPS 180-2 test vectors.
        assert_eq!(sha256_hex(b"abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
        assert_eq!(sha256_hex(b""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
    }

    #[test]
    fn verify_names_the_first_faulty_tensor() {
        let a = vec![1u8, 2, 3];
        let b = vec![4u8; 10];
        let json = digests_json([("a", a.as_slice()), ("b", b.as_slice())]);
        let recorded = parse_digests(&json).unwrap();
        assert_eq!(verify(&recorded, &[("a".into(), &a), ("b".into(), &b)]), Ok(()));
        let mut b2 = b.clone();
        b2[7] ^= 0x10;
        assert_eq!(verify(&recorded, &[("a".into(), &a), ("b".into(), &b2)]), Err(DigestFault::Mismatch("b".into())));
        assert_eq!(
            verify(&recorded, &[("a".into(), &a), ("b".into(), &b), ("c".into(), &a)]),
            Err(DigestFault::Unrecorded("c".into()))
        );
        assert_eq!(verify(&recorded, &[("a".into(), &a)]), Err(DigestFault::Missing("b".into())));
    }

    #[test]
    fn malformed_digest_metadata_is_refused() {
        assert!(parse_digests("[1, 2]").unwrap_err().contains("not a JSON object"));
        assert!(parse_digests(r#"{"a": "xyz"}"#).unwrap_err().contains("not a SHA-256"));
    }
}

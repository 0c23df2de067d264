//! A minimal reader for NumPy `.npy` files holding a 2-D float image.
//!
//! Format (NumPy's `format.py`): the magic `\x93NUMPY`, a major and minor
//! version byte, a little-endian header length (u16 for version 1, u32 for
//! 2 and 3), then a Python dict literal with `descr`, `fortran_order` and
//! `shape`, then the raw data.

pub(crate) struct NpyImage {
    pub width: u32,
    pub height: u32,
    pub values: Vec<f32>,
}

pub(crate) fn parse_f32_image(bytes: &[u8]) -> Result<NpyImage, String> {
    const MAGIC: &[u8] = b"\x93NUMPY";
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err("not a NumPy .npy file (bad magic)".to_string());
    }
    let major = bytes[6];
    let (header_len, header_start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err("truncated .npy header".to_string());
            }
            (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12)
        }
        v => {
            return Err(format!(".npy format version {v} is not supported (1, 2 or 3 are)"));
        }
    };
    let data_start = header_start + header_len;
    if bytes.len() < data_start {
        return Err("truncated .npy header".to_string());
    }
    let header =
        std::str::from_utf8(&bytes[header_start..data_start]).map_err(|_| "the .npy header is not text".to_string())?;

    let descr = dict_value(header, "descr")
        .and_then(|v| v.strip_prefix('\'').or_else(|| v.strip_prefix('"')))
        .and_then(|v| v.split(['\'', '"']).next())
        .ok_or("the .npy header has no descr")?;
    let fortran = dict_value(header, "fortran_order").ok_or("the .npy header has no fortran_order")?;
    if fortran.starts_with("True") {
        return Err("Fortran-ordered .npy arrays are not supported; save with np.ascontiguousarray".to_string());
    }
    let shape_text = dict_value(header, "shape").ok_or("the .npy header has no shape")?;
    let inner =
        shape_text.strip_prefix('(').and_then(|s| s.split(')').next()).ok_or("the .npy shape is not a tuple")?;
    let dims: Vec<usize> = inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| format!("bad .npy shape entry `{s}`")))
        .collect::<Result<_, _>>()?;
    let (height, width) = match dims.as_slice() {
        [h, w] | [h, w, 1] => (*h, *w),
        _ => {
            return Err(format!(
                "a depth .npy must have shape (height, width) or (height, width, 1), this one is {dims:?}"
            ));
        }
    };
    let count = height * width;
    let data = &bytes[data_start..];
    let values: Vec<f32> = match descr {
        "<f4" | "=f4" => {
            check_len(data.len(), count, 4)?;
            data.chunks_exact(4).take(count).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
        }
        "<f8" | "=f8" => {
            check_len(data.len(), count, 8)?;
            data.chunks_exact(8)
                .take(count)
                .map(|c| f64::from_le_bytes(c.try_into().expect("8-byte chunk")) as f32)
                .collect()
        }
        other => {
            return Err(format!(
                "a depth .npy must be little-endian float32 or float64 metres, this one is `{other}`; \
                 convert integer depth with depth / depth_scale first"
            ));
        }
    };
    let to_u32 = |n: usize| u32::try_from(n).map_err(|_| format!("image dimension {n} is too large"));
    Ok(NpyImage { width: to_u32(width)?, height: to_u32(height)?, values })
}

fn check_len(have: usize, count: usize, size: usize) -> Result<(), String> {
    if have < count * size {
        Err(format!("the .npy data is truncated: {have} bytes for {count} values of {size} bytes"))
    } else {
        Ok(())
    }
}

/// The text after `'key':` in a Python dict literal, trimmed.
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    for quote in ['\'', '"'] {
        let pat = format!("{quote}{key}{quote}");
        if let Some(i) = header.find(&pat) {
            let rest = &header[i + pat.len()..];
            let rest = rest.trim_start().strip_prefix(':')?;
            return Some(rest.trim_start());
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn npy(header: &str, data: &[u8]) -> Vec<u8> {
        let mut h = header.to_string();
        while !(10 + h.len() + 1).is_multiple_of(64) {
            h.push(' ');
        }
        h.push('\n');
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(h.len() as u16).to_le_bytes());
        out.extend_from_slice(h.as_bytes());
        out.extend_from_slice(data);
        out
    }

    #[test]
    fn rejects_truncated_data() {
        let b = npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }", &[0; 20]);
        let e = parse_f32_image(&b).err().unwrap();
        assert!(e.contains("truncated"), "{e}");
    }

    #[test]
    fn rejects_integer_dtype() {
        let b = npy("{'descr': '<u2', 'fortran_order': False, 'shape': (1, 1), }", &[0; 2]);
        let e = parse_f32_image(&b).err().unwrap();
        assert!(e.contains("`<u2`"), "{e}");
    }

    #[test]
    fn rejects_three_channel_shape() {
        let b = npy("{'descr': '<f4', 'fortran_order': False, 'shape': (1, 1, 3), }", &[0; 12]);
        let e = parse_f32_image(&b).err().unwrap();
        assert!(e.contains("shape"), "{e}");
    }

    #[test]
    fn rejects_bad_magic() {
        assert!(parse_f32_image(b"PK\x03\x04 not npy").is_err());
    }
}

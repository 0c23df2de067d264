//! COCO run-length encoding in the compressed string form pycocotools writes:
//! `{"size": [height, width], "counts": "..."}`.
//!
//! A mask's pixels are read column by column (Fortran order: down the first
//! column, then the second, ...) and cut into runs that alternate between
//! outside and inside, starting with outside (so a mask whose first pixel is
//! inside starts with a run of length 0). The string holds the runs as
//! pycocotools' `rleToString` writes them (`maskApi.c`): from the fourth run
//! on, each run is stored as its difference from the run two places before
//! (the previous run of the same kind); each number is written as
//! little-endian groups of 5 bits, one character per group (`'0' + group`,
//! with `0x20` set on every group but the last), the last group's `0x10` bit
//! being the sign, so every character is in `'0'..='o'` (ASCII 48 to 111).

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::mask::Mask;
use crate::rle_error::{MAX_GROUPS, RleError};

/// A binary mask as COCO RLE: its size and its column-major runs (always
/// valid: the runs add up to `height * width`).
///
/// Serialises as `{"size": [height, width], "counts": "<string>"}`, the
/// compressed form `pycocotools.mask.encode` returns (with `counts`
/// decoded from bytes to text, as COCO results files hold it), and reads
/// the same form back, rejecting malformed strings and sizes with an
/// [`RleError`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CocoRle {
    height: u32,
    width: u32,
    runs: Vec<u32>,
}

impl CocoRle {
    /// Encodes a mask exactly as `pycocotools.mask.encode` does. Only the rectangle of rows
    /// and columns that hold the mask is walked pixel by pixel; the background around it is
    /// counted in bulk (a detection's mask covers a few percent of the image).
    pub fn encode(mask: &Mask) -> CocoRle {
        let (w, h) = (mask.width() as usize, mask.height() as usize);
        let data = mask.as_slice();
        let (mut u0, mut u1, mut v0, mut v1) = (w, 0, h, 0);
        for (v, row) in data.chunks_exact(w.max(1)).enumerate() {
            if let (Some(first), Some(last)) = (row.iter().position(|&b| b), row.iter().rposition(|&b| b)) {
                (u0, u1, v0, v1) = (u0.min(first), u1.max(last + 1), v0.min(v), v + 1);
            }
        }
        let mut runs = Vec::new();
        let (mut value, mut run) = (false, 0u32);
        let mut add = |pixel: bool, count: usize| {
            if count == 0 {
                return;
            }
            if pixel == value {
                run += count as u32;
            } else {
                runs.push(run);
                value = pixel;
                run = count as u32;
            }
        };
        for u in 0..w {
            if !(u0..u1).contains(&u) {
                add(false, h);
                continue;
            }
            add(false, v0);
            for v in v0..v1 {
                add(data[v * w + u], 1);
            }
            add(false, h - v1);
        }
        runs.push(run);
        CocoRle { height: h as u32, width: w as u32, runs }
    }

    /// From uncompressed runs (COCO's `{"size": [h, w], "counts": [...]}` with
    /// a list): they must add up to `height * width`.
    pub fn from_runs(height: u32, width: u32, runs: Vec<u32>) -> Result<CocoRle, RleError> {
        let sum: u64 = runs.iter().map(|&r| r as u64).sum();
        if sum != height as u64 * width as u64 {
            return Err(RleError::SumMismatch { sum, height, width });
        }
        Ok(CocoRle { height, width, runs })
    }

    /// Parses a compressed `counts` string for a mask of `height` x `width`
    /// (pycocotools' `rleFrString`, plus the checks it omits).
    pub fn parse(height: u32, width: u32, counts: &str) -> Result<CocoRle, RleError> {
        CocoRle::from_runs(height, width, decode_counts(counts)?)
    }

    /// Decodes to the mask.
    pub fn decode(&self) -> Mask {
        let (h, w) = (self.height as usize, self.width as usize);
        let mut col_major = vec![false; h * w];
        let mut pos = 0usize;
        for (k, &r) in self.runs.iter().enumerate() {
            if k % 2 == 1 {
                col_major[pos..pos + r as usize].fill(true);
            }
            pos += r as usize;
        }
        Mask::from_fn(self.width, self.height, |u, v| col_major[u as usize * h + v as usize])
    }

    /// The compressed `counts` string.
    pub fn counts(&self) -> String {
        encode_counts(&self.runs)
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// The runs (outside first), column-major.
    pub fn runs(&self) -> &[u32] {
        &self.runs
    }

    /// Pixels inside (`pycocotools.mask.area`).
    pub fn area(&self) -> u64 {
        self.runs.iter().skip(1).step_by(2).map(|&r| r as u64).sum()
    }

    /// The tight box `[x, y, w, h]` of the inside pixels, pixel edges;
    /// `[0, 0, 0, 0]` for an empty mask (`pycocotools.mask.toBbox`).
    pub fn bbox(&self) -> [u32; 4] {
        let h = self.height as u64;
        let (mut x0, mut y0, mut x1, mut y1) = (u64::MAX, u64::MAX, 0u64, 0u64);
        let mut start = 0u64;
        for (k, &r) in self.runs.iter().enumerate() {
            let end = start + r as u64;
            if k % 2 == 1 && r > 0 {
                let (xa, ya) = (start / h, start % h);
                let (xb, yb) = ((end - 1) / h, (end - 1) % h);
                x0 = x0.min(xa);
                x1 = x1.max(xb);
                if xa == xb {
                    y0 = y0.min(ya);
                    y1 = y1.max(yb);
                } else {
                    // The run wraps from one column's bottom into the next one's top.
                    y0 = 0;
                    y1 = h - 1;
                }
            }
            start = end;
        }
        if x0 == u64::MAX {
            return [0; 4];
        }
        [x0 as u32, y0 as u32, (x1 - x0 + 1) as u32, (y1 - y0 + 1) as u32]
    }
}

/// Runs to pycocotools' compressed string (`rleToString`).
pub fn encode_counts(runs: &[u32]) -> String {
    let mut s = String::with_capacity(runs.len() * 2);
    for (i, &r) in runs.iter().enumerate() {
        let mut x = r as i64;
        if i > 2 {
            x -= runs[i - 2] as i64;
        }
        loop {
            let mut c = (x & 0x1f) as u8;
            x >>= 5;
            let more = if c & 0x10 != 0 { x != -1 } else { x != 0 };
            if more {
                c |= 0x20;
            }
            s.push((c + 48) as char);
            if !more {
                break;
            }
        }
    }
    s
}

/// pycocotools' compressed string to runs (`rleFrString`), rejecting
/// characters outside its alphabet, cut-off numbers and runs that are
/// negative or exceed 32 bits (which pycocotools would wrap silently).
pub fn decode_counts(counts: &str) -> Result<Vec<u32>, RleError> {
    let bytes = counts.as_bytes();
    let mut runs: Vec<u32> = Vec::with_capacity(bytes.len());
    let mut p = 0;
    while p < bytes.len() {
        let first = p;
        let (mut x, mut k) = (0i64, 0usize);
        loop {
            if p == bytes.len() {
                return Err(RleError::Truncated { position: p });
            }
            if k == MAX_GROUPS {
                return Err(RleError::NumberTooLong { position: first });
            }
            let b = bytes[p];
            if !(48..=111).contains(&b) {
                let character = counts[p..].chars().next().unwrap_or('\u{fffd}');
                return Err(RleError::BadCharacter { position: p, character });
            }
            let c = (b - 48) as i64;
            x |= (c & 0x1f) << (5 * k);
            p += 1;
            k += 1;
            if c & 0x20 == 0 {
                if c & 0x10 != 0 {
                    x |= -1i64 << (5 * k);
                }
                break;
            }
        }
        let m = runs.len();
        if m > 2 {
            x += runs[m - 2] as i64;
        }
        let run = u32::try_from(x).map_err(|_| RleError::RunOutOfRange { index: m, value: x })?;
        runs.push(run);
    }
    Ok(runs)
}

#[derive(Serialize, Deserialize)]
struct CompressedRle<'a> {
    size: [u32; 2],
    #[serde(borrow)]
    counts: std::borrow::Cow<'a, str>,
}

impl Serialize for CocoRle {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        CompressedRle { size: [self.height, self.width], counts: self.counts().into() }.serialize(s)
    }
}

impl<'de> Deserialize<'de> for CocoRle {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<CocoRle, D::Error> {
        let raw = CompressedRle::deserialize(d)?;
        CocoRle::parse(raw.size[0], raw.size[1], &raw.counts).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_strings() {
        // pycocotools.mask.encode of np.zeros((2, 3)): one run of 6 -> '6'.
        let empty = Mask::from_fn(3, 2, |_, _| false);
        assert_eq!(CocoRle::encode(&empty).counts(), "6");
        // np.ones((2, 3)): runs [0, 6] -> '06'.
        let full = Mask::from_fn(3, 2, |_, _| true);
        assert_eq!(CocoRle::encode(&full).counts(), "06");
        assert_eq!(CocoRle::parse(2, 3, "06").unwrap().decode(), full);
        // 16 = 0b1_0000 would read as negative in one group (0x10 is the sign), so it takes
        // two: 16 | 0x20 (more follows) -> '0' + 48 = '`', then 0 -> '0'.
        assert_eq!(encode_counts(&[16]), "`0");
        assert_eq!(decode_counts("`0").unwrap(), vec![16]);
        // From the fourth run on, the difference from two runs before: [1, 2, 3, 1] ->
        // 1, 2, 3, then 1 - 2 = -1 -> 0x1f -> 'O'.
        assert_eq!(encode_counts(&[1, 2, 3, 1]), "123O");
        assert_eq!(decode_counts("123O").unwrap(), vec![1, 2, 3, 1]);
    }

    /// The column-major walk over every pixel, as pycocotools does it.
    fn encode_every_pixel(mask: &Mask) -> Vec<u32> {
        let mut runs = Vec::new();
        let (mut value, mut run) = (false, 0u32);
        for u in 0..mask.width() {
            for v in 0..mask.height() {
                if mask.get(u, v) == value {
                    run += 1;
                } else {
                    runs.push(run);
                    value = !value;
                    run = 1;
                }
            }
        }
        runs.push(run);
        runs
    }

    #[test]
    fn walking_only_the_masks_rectangle_gives_the_runs_of_every_pixel() {
        // Blobs, lines, single pixels, the image's corners and edges, empty and full masks.
        let mut state = 12345u64;
        let mut next = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 33) as u32
        };
        for case in 0..300 {
            let (w, h) = (1 + next() % 23, 1 + next() % 17);
            let (cu, cv, r) = (next() % w, next() % h, next() % 8);
            let density = next() % 4;
            let mask = Mask::from_fn(w, h, |u, v| match case % 4 {
                0 => false,
                1 => true,
                2 => u.abs_diff(cu) + v.abs_diff(cv) <= r,
                _ => (u * 31 + v * 17 + case) % 4 < density,
            });
            let rle = CocoRle::encode(&mask);
            assert_eq!(rle.runs, encode_every_pixel(&mask), "case {case}: {w}x{h}");
            assert_eq!(rle.decode(), mask);
        }
    }

    #[test]
    fn malformed_strings_are_typed_errors() {
        assert_eq!(decode_counts("1 2"), Err(RleError::BadCharacter { position: 1, character: ' ' }));
        assert_eq!(decode_counts("1p"), Err(RleError::BadCharacter { position: 1, character: 'p' }));
        assert!(matches!(decode_counts("1é"), Err(RleError::BadCharacter { position: 1, character: 'é' })));
        // 'P' = 0x20: a continuation with nothing after it.
        assert_eq!(decode_counts("1P"), Err(RleError::Truncated { position: 2 }));
        assert_eq!(decode_counts(&"P".repeat(13)), Err(RleError::NumberTooLong { position: 0 }));
        // 'O' alone is -1.
        assert_eq!(decode_counts("O"), Err(RleError::RunOutOfRange { index: 0, value: -1 }));
        assert_eq!(CocoRle::parse(2, 3, "5"), Err(RleError::SumMismatch { sum: 5, height: 2, width: 3 }));
        let e: Result<CocoRle, _> = serde_json::from_str(r#"{"size": [2, 3], "counts": "1p"}"#);
        assert!(e.unwrap_err().to_string().contains("outside '0'..='o'"));
    }
}

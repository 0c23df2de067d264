//! Instance masks stored as their bounding rectangle's pixels, COCO's run-length encoding
//! (column-major runs, starting with background), and the two IoUs COCOeval uses.

use seg3d_core::CocoRle;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A binary mask: the pixels of its bounding rectangle (row-major), in an image of `width` x
/// `height`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mask {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Bounding rectangle `[x0, y0, x1, y1)` (empty mask: all zero).
    pub rect: [u32; 4],
    bits: Vec<bool>,
    area: u64,
}

/// COCO's RLE: `size` is `[height, width]`; `counts` alternate runs of 0s and 1s over the
/// column-major (Fortran order) pixels, starting with 0s.
///
/// Held as the runs; written in pycocotools' compressed form (`"counts": "<string>"`, what
/// `pycocotools.mask.encode` returns and `COCO.loadRes` takes), read from either that or the
/// uncompressed form (`"counts": [runs]`). A compressed string must cover the declared size.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rle {
    /// `[height, width]`.
    pub size: [u32; 2],
    /// Run lengths.
    pub counts: Vec<u64>,
}

impl Rle {
    /// The compressed form ([`CocoRle`]); an error when the runs do not cover `size` or a run
    /// exceeds pycocotools' 32 bits.
    pub fn compressed(&self) -> Result<CocoRle, String> {
        let [h, w] = self.size;
        let runs = self
            .counts
            .iter()
            .map(|&c| u32::try_from(c).map_err(|_| format!("run of {c} pixels exceeds pycocotools' 32-bit counts")))
            .collect::<Result<Vec<u32>, String>>()?;
        CocoRle::from_runs(h, w, runs).map_err(|e| e.to_string())
    }
}

impl Serialize for Rle {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.compressed().map_err(serde::ser::Error::custom)?.serialize(s)
    }
}

#[derive(Deserialize)]
#[serde(untagged, expecting = "\"counts\" as a compressed RLE string or a list of run lengths")]
enum RawCounts {
    Runs(Vec<u64>),
    Compressed(String),
}

#[derive(Deserialize)]
struct RawRle {
    size: [u32; 2],
    counts: RawCounts,
}

impl<'de> Deserialize<'de> for Rle {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Rle, D::Error> {
        let raw = RawRle::deserialize(d)?;
        let counts = match raw.counts {
            RawCounts::Runs(runs) => runs,
            RawCounts::Compressed(s) => CocoRle::parse(raw.size[0], raw.size[1], &s)
                .map_err(serde::de::Error::custom)?
                .runs()
                .iter()
                .map(|&r| r as u64)
                .collect(),
        };
        Ok(Rle { size: raw.size, counts })
    }
}

impl Mask {
    /// From a row-major image of `width * height` values.
    pub fn from_fn(width: u32, height: u32, inside: impl Fn(u32, u32) -> bool) -> Mask {
        Mask::tight(width, height, [0, 0, width, height], inside)
    }

    /// From the pixels of a window `[x0, y0, w, h]` of the image (row-major, `w * h` values;
    /// everything outside the window is outside the mask), shrunk to the tight rectangle.
    pub fn from_window(width: u32, height: u32, window: [u32; 4], bits: &[bool]) -> Mask {
        let [_, _, ww, wh] = window;
        assert_eq!(bits.len(), (ww * wh) as usize, "one value per window pixel");
        Mask::tight(width, height, window, |x, y| bits[(y * ww + x) as usize])
    }

    /// The mask whose pixels inside `window` (`[x0, y0, w, h]`) are `inside(x - x0, y - y0)`,
    /// stored as its tight rectangle.
    fn tight(width: u32, height: u32, window: [u32; 4], inside: impl Fn(u32, u32) -> bool) -> Mask {
        let [wx, wy, ww, wh] = window;
        assert!(wx + ww <= width && wy + wh <= height, "window inside the image");
        let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
        for y in 0..wh {
            for x in 0..ww {
                if inside(x, y) {
                    x0 = x0.min(x);
                    y0 = y0.min(y);
                    x1 = x1.max(x + 1);
                    y1 = y1.max(y + 1);
                }
            }
        }
        if x0 == u32::MAX {
            return Mask { width, height, rect: [0; 4], bits: Vec::new(), area: 0 };
        }
        let mut bits = Vec::with_capacity(((x1 - x0) * (y1 - y0)) as usize);
        for y in y0..y1 {
            for x in x0..x1 {
                bits.push(inside(x, y));
            }
        }
        let area = bits.iter().filter(|&&b| b).count() as u64;
        Mask { width, height, rect: [wx + x0, wy + y0, wx + x1, wy + y1], bits, area }
    }

    /// Pixels inside.
    pub fn area(&self) -> u64 {
        self.area
    }

    /// Whether pixel `(x, y)` is inside.
    pub fn get(&self, x: u32, y: u32) -> bool {
        let [x0, y0, x1, y1] = self.rect;
        x >= x0 && x < x1 && y >= y0 && y < y1 && self.bits[((y - y0) * (x1 - x0) + (x - x0)) as usize]
    }

    /// The tight box `[x, y, w, h]` (pycocotools' `toBbox`).
    pub fn bbox_xywh(&self) -> [f64; 4] {
        let [x0, y0, x1, y1] = self.rect;
        [x0 as f64, y0 as f64, (x1 - x0) as f64, (y1 - y0) as f64]
    }

    /// Decodes an uncompressed RLE.
    pub fn from_rle(rle: &Rle) -> Result<Mask, String> {
        let [h, w] = rle.size;
        let n = h as u64 * w as u64;
        let total: u64 = rle.counts.iter().sum();
        if total != n {
            return Err(format!("RLE counts sum to {total} but a {w}x{h} mask has {n} pixels"));
        }
        let mut col_major = vec![false; n as usize];
        let mut pos = 0usize;
        for (k, &c) in rle.counts.iter().enumerate() {
            if k % 2 == 1 {
                col_major[pos..pos + c as usize].fill(true);
            }
            pos += c as usize;
        }
        Ok(Mask::from_fn(w, h, |x, y| col_major[(x * h + y) as usize]))
    }

    /// Encodes as uncompressed RLE.
    pub fn to_rle(&self) -> Rle {
        let mut counts = Vec::new();
        let (mut value, mut run) = (false, 0u64);
        for x in 0..self.width {
            for y in 0..self.height {
                if self.get(x, y) == value {
                    run += 1;
                } else {
                    counts.push(run);
                    value = !value;
                    run = 1;
                }
            }
        }
        counts.push(run);
        Rle { size: [self.height, self.width], counts }
    }

    /// Pixels inside both.
    pub fn intersection(&self, o: &Mask) -> u64 {
        let x0 = self.rect[0].max(o.rect[0]);
        let y0 = self.rect[1].max(o.rect[1]);
        let x1 = self.rect[2].min(o.rect[2]);
        let y1 = self.rect[3].min(o.rect[3]);
        let mut n = 0;
        for y in y0..y1 {
            for x in x0..x1 {
                n += (self.get(x, y) && o.get(x, y)) as u64;
            }
        }
        n
    }
}

/// Mask IoU as pycocotools computes it for non-crowd ground truth: |A ∩ B| / |A ∪ B|, 0 when
/// both are empty.
pub fn mask_iou(d: &Mask, g: &Mask) -> f64 {
    let i = d.intersection(g) as f64;
    let u = d.area() as f64 + g.area() as f64 - i;
    if u > 0.0 { i / u } else { 0.0 }
}

/// Box IoU of `[x, y, w, h]` boxes as pycocotools' `bbIou` computes it (non-crowd).
pub fn box_iou(d: &[f64; 4], g: &[f64; 4]) -> f64 {
    let w = (d[0] + d[2]).min(g[0] + g[2]) - d[0].max(g[0]);
    if w <= 0.0 {
        return 0.0;
    }
    let h = (d[1] + d[3]).min(g[1] + g[3]) - d[1].max(g[1]);
    if h <= 0.0 {
        return 0.0;
    }
    let i = w * h;
    i / (d[2] * d[3] + g[2] * g[3] - i)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rle_round_trips_and_ious() {
        let a = Mask::from_fn(7, 5, |x, y| (1..4).contains(&x) && (2..5).contains(&y));
        assert_eq!(a.area(), 9);
        assert_eq!(a.bbox_xywh(), [1.0, 2.0, 3.0, 3.0]);
        let rle = a.to_rle();
        // Column 0 empty (5 zeros), then per column x = 1..3 two zeros and three ones, then 3 empty columns.
        assert_eq!(rle.counts, vec![7, 3, 2, 3, 2, 3, 15]);
        assert_eq!(Mask::from_rle(&rle).unwrap(), a);
        let b = Mask::from_fn(7, 5, |x, y| (2..5).contains(&x) && (2..5).contains(&y));
        assert!((mask_iou(&a, &b) - 6.0 / 12.0).abs() < 1e-15);
        assert!((box_iou(&a.bbox_xywh(), &b.bbox_xywh()) - 6.0 / 12.0).abs() < 1e-15);
        assert_eq!(box_iou(&[0.0, 0.0, 1.0, 1.0], &[2.0, 2.0, 1.0, 1.0]), 0.0);
        assert!(Mask::from_rle(&Rle { size: [2, 2], counts: vec![1, 2] }).is_err());
        let empty = Mask::from_fn(3, 3, |_, _| false);
        assert_eq!(empty.to_rle().counts, vec![9]);
        // Written compressed (pycocotools' string for these runs: 7, 3, 2, then 3 - 3 = 0, 2 - 2 = 0,
        // 3 - 3 = 0, 15 - 2 = 13, one character each), read from either form.
        let json = serde_json::to_string(&rle).unwrap();
        assert_eq!(json, r#"{"size":[5,7],"counts":"732000="}"#);
        assert_eq!(serde_json::from_str::<Rle>(&json).unwrap(), rle);
        assert_eq!(serde_json::from_str::<Rle>(r#"{"size":[5,7],"counts":[7,3,2,3,2,3,15]}"#).unwrap(), rle);
        let e = serde_json::from_str::<Rle>(r#"{"size":[5,7],"counts":"73"}"#).unwrap_err().to_string();
        assert!(e.contains("add up to 10 pixels"), "{e}");
        let e = serde_json::from_str::<Rle>(r#"{"size":[5,7],"counts":7}"#).unwrap_err().to_string();
        assert!(e.contains("compressed RLE string or a list"), "{e}");
        assert_eq!(mask_iou(&empty, &empty), 0.0);
    }
}

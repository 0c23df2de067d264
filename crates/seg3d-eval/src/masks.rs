//! Instance masks cropped to their bounding rectangle ([`CroppedMask`], what the IoUs are
//! computed on) and the two IoUs COCOeval uses. A mask over the whole image is
//! [`seg3d_core::Mask`]; a mask as COCO RLE is [`seg3d_core::CocoRle`].

use seg3d_core::{CocoRle, Mask};

/// A binary mask held as the pixels of its bounding rectangle (row-major), in an image of
/// `width` x `height`: the form the mask and boundary IoUs are computed on, so that a pair of
/// masks costs the overlap of their rectangles, not the image. Made from a whole-image
/// [`Mask`] or a [`CocoRle`] (`From`), or from a predicate ([`CroppedMask::from_fn`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CroppedMask {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Bounding rectangle `[x0, y0, x1, y1)` (empty mask: all zero).
    pub rect: [u32; 4],
    bits: Vec<bool>,
    area: u64,
}

impl From<&Mask> for CroppedMask {
    fn from(mask: &Mask) -> CroppedMask {
        CroppedMask::from_fn(mask.width(), mask.height(), |x, y| mask.get(x, y))
    }
}

impl From<&CocoRle> for CroppedMask {
    /// Decodes the RLE (its size is the image's).
    fn from(rle: &CocoRle) -> CroppedMask {
        CroppedMask::from(&rle.decode())
    }
}

impl CroppedMask {
    /// The pixels `(x, y)` of a `width` x `height` image for which `inside` holds.
    pub fn from_fn(width: u32, height: u32, inside: impl Fn(u32, u32) -> bool) -> CroppedMask {
        CroppedMask::tight(width, height, [0, 0, width, height], inside)
    }

    /// From the pixels of a window `[x0, y0, w, h]` of the image (row-major, `w * h` values;
    /// everything outside the window is outside the mask), shrunk to the tight rectangle.
    pub fn from_window(width: u32, height: u32, window: [u32; 4], bits: &[bool]) -> CroppedMask {
        let [_, _, ww, wh] = window;
        assert_eq!(bits.len(), (ww * wh) as usize, "one value per window pixel");
        CroppedMask::tight(width, height, window, |x, y| bits[(y * ww + x) as usize])
    }

    /// The mask whose pixels inside `window` (`[x0, y0, w, h]`) are `inside(x - x0, y - y0)`,
    /// stored as its tight rectangle.
    fn tight(width: u32, height: u32, window: [u32; 4], inside: impl Fn(u32, u32) -> bool) -> CroppedMask {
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
            return CroppedMask { width, height, rect: [0; 4], bits: Vec::new(), area: 0 };
        }
        let mut bits = Vec::with_capacity(((x1 - x0) * (y1 - y0)) as usize);
        for y in y0..y1 {
            for x in x0..x1 {
                bits.push(inside(x, y));
            }
        }
        let area = bits.iter().filter(|&&b| b).count() as u64;
        CroppedMask { width, height, rect: [wx + x0, wy + y0, wx + x1, wy + y1], bits, area }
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

    /// The whole-image mask (to encode it: `CocoRle::encode(&m.to_mask())`).
    pub fn to_mask(&self) -> Mask {
        Mask::from_fn(self.width, self.height, |x, y| self.get(x, y))
    }

    /// Pixels inside both.
    pub fn intersection(&self, o: &CroppedMask) -> u64 {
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
pub fn mask_iou(d: &CroppedMask, g: &CroppedMask) -> f64 {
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
    fn made_from_whole_masks_and_rle_and_ious() {
        let a = CroppedMask::from_fn(7, 5, |x, y| (1..4).contains(&x) && (2..5).contains(&y));
        assert_eq!(a.area(), 9);
        assert_eq!((a.rect, a.bbox_xywh()), ([1, 2, 4, 5], [1.0, 2.0, 3.0, 3.0]));
        let whole = a.to_mask();
        assert_eq!((whole.width(), whole.height(), whole.count()), (7, 5, 9));
        assert_eq!(CroppedMask::from(&whole), a);
        let rle = CocoRle::encode(&whole);
        // Column 0 empty (5 zeros), then per column x = 1..3 two zeros and three ones, then 3 empty columns.
        assert_eq!(rle.runs(), [7, 3, 2, 3, 2, 3, 15]);
        assert_eq!(CroppedMask::from(&rle), a);
        let b = CroppedMask::from_fn(7, 5, |x, y| (2..5).contains(&x) && (2..5).contains(&y));
        assert!((mask_iou(&a, &b) - 6.0 / 12.0).abs() < 1e-15);
        assert!((box_iou(&a.bbox_xywh(), &b.bbox_xywh()) - 6.0 / 12.0).abs() < 1e-15);
        assert_eq!(box_iou(&[0.0, 0.0, 1.0, 1.0], &[2.0, 2.0, 1.0, 1.0]), 0.0);
        let empty = CroppedMask::from_fn(3, 3, |_, _| false);
        assert_eq!((empty.rect, empty.area()), ([0; 4], 0));
        assert_eq!(CocoRle::encode(&empty.to_mask()).runs(), [9]);
        assert_eq!(CroppedMask::from(&CocoRle::from_runs(3, 3, vec![9]).unwrap()), empty);
        assert_eq!(mask_iou(&empty, &empty), 0.0);
    }
}

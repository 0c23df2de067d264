//! Boundary IoU (Cheng, Girshick, Dollár, Berg, Kirillov, *Boundary IoU: Improving
//! Object-Centric Image Segmentation Evaluation*, CVPR 2021), as their reference implementation
//! (`boundary-iou-api`, `boundary_iou/utils/boundary_utils.py`, `mask_to_boundary`) computes it.
//!
//! A mask's boundary is the mask minus its erosion: the mask is padded by one pixel of zeros
//! (so that where the image border cuts an object, the cut is boundary too), eroded `d` times
//! with a 3x3 square of ones (`cv2.erode(..., iterations=d)`), the padding cropped, and the
//! eroded mask subtracted. With `d = max(1, round(0.02 * image diagonal))` the boundary is the
//! band of mask pixels within `d` pixels (chessboard distance) of the outside of the mask or
//! of the image. Boundary IoU of masks G and P is `|Gb ∩ Pb| / |Gb ∪ Pb|` for their
//! boundaries `Gb`, `Pb` (0 when both are empty, as pycocotools' IoU says).
//!
//! OpenCV's erosion treats pixels beyond the padded image as foreground, and the padding
//! (zeros) stays zero, so eroding `d` times keeps exactly the pixels whose
//! `(2d + 1) x (2d + 1)` square lies inside the mask and inside the image; [`erode`] computes
//! that square erosion directly, as a row pass then a column pass.

use std::sync::OnceLock;

use crate::masks::{CroppedMask, mask_iou};

/// The reference's `dilation_ratio`: the boundary width as a fraction of the image diagonal.
pub const DILATION_RATIO: f64 = 0.02;

/// The boundary width in pixels for an image of `width` x `height`:
/// `max(1, round(dilation_ratio * sqrt(width² + height²)))`, rounding halves to even as
/// Python's `round` does (a 100x75 image, diagonal 125, gives 2, not 3).
pub fn dilation_px(width: u32, height: u32, dilation_ratio: f64) -> u32 {
    let diag = ((width as f64).powi(2) + (height as f64).powi(2)).sqrt();
    ((dilation_ratio * diag).round_ties_even() as u32).max(1)
}

/// The pixels of `mask` whose `(2d + 1) x (2d + 1)` square (chessboard radius `d`) lies wholly
/// inside the mask, pixels outside the image counting as outside the mask: `d` erosions with a
/// 3x3 square of ones, with a zero border.
pub fn erode(mask: &CroppedMask, d: u32) -> CroppedMask {
    let [x0, y0, x1, y1] = mask.rect;
    let (w, h) = ((x1 - x0) as usize, (y1 - y0) as usize);
    let bits: Vec<bool> = (y0..y1).flat_map(|y| (x0..x1).map(move |x| (x, y))).map(|(x, y)| mask.get(x, y)).collect();
    // Outside the mask's rectangle the mask is empty, so the erosion stays inside it too.
    let rows = erode_lines(&bits, w, h, 1, w, d as usize);
    let eroded = erode_lines(&rows, h, w, w, 1, d as usize);
    CroppedMask::from_window(mask.width, mask.height, [x0, y0, w as u32, h as u32], &eroded)
}

/// One pass of the square erosion along lines of `len` values `step` apart, `lines` lines
/// `stride` apart: a value survives when the `d` values on each side of it along its line are
/// set and inside the line.
fn erode_lines(bits: &[bool], len: usize, lines: usize, step: usize, stride: usize, d: usize) -> Vec<bool> {
    let mut out = vec![false; bits.len()];
    for line in 0..lines {
        let at = |i: usize| line * stride + i * step;
        // Length of the run of set values starting at i, computed from the end of the line.
        let mut run_right = vec![0usize; len + 1];
        for i in (0..len).rev() {
            run_right[i] = if bits[at(i)] { run_right[i + 1] + 1 } else { 0 };
        }
        let mut run_left = 0usize;
        for i in 0..len {
            run_left = if bits[at(i)] { run_left + 1 } else { 0 };
            out[at(i)] = run_left > d && run_right[i] > d;
        }
    }
    out
}

/// The boundary of `mask` as `mask_to_boundary(mask, dilation_ratio)` gives it: the mask
/// minus its erosion by [`dilation_px`] of the image's size.
pub fn mask_to_boundary(mask: &CroppedMask, dilation_ratio: f64) -> CroppedMask {
    let eroded = erode(mask, dilation_px(mask.width, mask.height, dilation_ratio));
    let [x0, y0, x1, y1] = mask.rect;
    let bits: Vec<bool> = (y0..y1)
        .flat_map(|y| (x0..x1).map(move |x| (x, y)))
        .map(|(x, y)| mask.get(x, y) && !eroded.get(x, y))
        .collect();
    CroppedMask::from_window(mask.width, mask.height, [x0, y0, x1 - x0, y1 - y0], &bits)
}

/// Boundary IoU of two masks of the same image: the IoU of their boundaries at
/// `dilation_ratio` (0 when both boundaries are empty).
pub fn boundary_iou(g: &CroppedMask, p: &CroppedMask, dilation_ratio: f64) -> f64 {
    assert_eq!((g.width, g.height), (p.width, p.height), "masks of one image");
    mask_iou(&mask_to_boundary(g, dilation_ratio), &mask_to_boundary(p, dilation_ratio))
}

/// A mask's boundary at a dilation ratio ([`DILATION_RATIO`] unless set), made on first use
/// and made again after the ratio changes: ground truth and detections each keep one.
#[derive(Clone, Debug)]
pub struct BoundaryCache {
    dilation_ratio: f64,
    boundary: OnceLock<CroppedMask>,
}

impl Default for BoundaryCache {
    fn default() -> Self {
        BoundaryCache { dilation_ratio: DILATION_RATIO, boundary: OnceLock::new() }
    }
}

impl BoundaryCache {
    /// The boundary of `mask` (always the same mask for one cache).
    pub fn get(&self, mask: &CroppedMask) -> &CroppedMask {
        self.boundary.get_or_init(|| mask_to_boundary(mask, self.dilation_ratio))
    }

    /// Uses another dilation ratio from now on.
    pub fn set_dilation_ratio(&mut self, dilation_ratio: f64) {
        self.dilation_ratio = dilation_ratio;
        self.boundary = OnceLock::new();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(w: u32, h: u32, x0: u32, y0: u32, side: u32) -> CroppedMask {
        CroppedMask::from_fn(w, h, |x, y| (x0..x0 + side).contains(&x) && (y0..y0 + side).contains(&y))
    }

    /// The reference erosion written out naively: `d` times a 3x3 minimum over the image padded
    /// with one zero pixel (pixels beyond the padding count as set, as OpenCV's border does).
    fn naive_boundary(mask: &CroppedMask, d: u32) -> Vec<bool> {
        let (w, h) = (mask.width as i64 + 2, mask.height as i64 + 2);
        let mut img: Vec<bool> = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| x > 0 && y > 0 && x < w - 1 && y < h - 1 && mask.get(x as u32 - 1, y as u32 - 1))
            .collect();
        for _ in 0..d {
            let prev = img.clone();
            for y in 0..h {
                for x in 0..w {
                    let mut v = true;
                    for (dx, dy) in (-1..=1).flat_map(|dx| (-1..=1).map(move |dy| (dx, dy))) {
                        let (u, t) = (x + dx, y + dy);
                        if u >= 0 && t >= 0 && u < w && t < h {
                            v &= prev[(t * w + u) as usize];
                        }
                    }
                    img[(y * w + x) as usize] = v;
                }
            }
        }
        let mut out = Vec::new();
        for y in 0..mask.height {
            for x in 0..mask.width {
                out.push(mask.get(x, y) && !img[((y as i64 + 1) * w + x as i64 + 1) as usize]);
            }
        }
        out
    }

    #[test]
    fn dilation_follows_the_diagonal_and_python_rounding() {
        assert_eq!(dilation_px(20, 20, DILATION_RATIO), 1, "0.02 * 28.28 = 0.57 rounds to 1");
        assert_eq!(dilation_px(10, 10, DILATION_RATIO), 1, "0.02 * 14.1 = 0.28 rounds to 0, at least 1");
        assert_eq!(dilation_px(320, 240, DILATION_RATIO), 8, "diagonal 400");
        assert_eq!(dilation_px(640, 480, DILATION_RATIO), 16, "diagonal 800");
        assert_eq!(dilation_px(100, 75, DILATION_RATIO), 2, "diagonal 125: round(2.5) is 2 in Python");
        assert_eq!(dilation_px(1000, 750, DILATION_RATIO), 25, "diagonal 1250");
        assert_eq!(dilation_px(320, 240, 0.05), 20);
    }

    #[test]
    fn square_boundary_is_its_outer_ring() {
        // 10x10 square in a 20x20 image: d = 1, the boundary is the 1 px ring, 100 - 64 = 36 px.
        let a = square(20, 20, 5, 5, 10);
        let b = mask_to_boundary(&a, DILATION_RATIO);
        assert_eq!(b.area(), 36);
        assert!(b.get(5, 5) && b.get(14, 9) && b.get(9, 14) && !b.get(6, 6) && !b.get(13, 13) && !b.get(4, 5));
        // In a 320x240 image d = 8: a 30x30 square keeps a 14x14 core, 900 - 196 = 704 px.
        let big = square(320, 240, 100, 50, 30);
        assert_eq!(mask_to_boundary(&big, DILATION_RATIO).area(), 900 - 14 * 14);
        // A square narrower than 2d + 1 = 17 px is all boundary.
        let small = square(320, 240, 100, 50, 16);
        assert_eq!(mask_to_boundary(&small, DILATION_RATIO), small);
        let just = square(320, 240, 100, 50, 17);
        assert_eq!(mask_to_boundary(&just, DILATION_RATIO).area(), 17 * 17 - 1);
    }

    #[test]
    fn the_image_border_counts_as_boundary() {
        // The whole 20x20 image: the 1 px padding makes its outer ring boundary, 400 - 324.
        let all = CroppedMask::from_fn(20, 20, |_, _| true);
        assert_eq!(mask_to_boundary(&all, DILATION_RATIO).area(), 400 - 18 * 18);
        // A 10x10 square in the top-left corner: its ring, including the rows on the border.
        let corner = square(20, 20, 0, 0, 10);
        let b = mask_to_boundary(&corner, DILATION_RATIO);
        assert_eq!(b.area(), 36);
        assert!(b.get(0, 0) && b.get(0, 5) && b.get(5, 0) && !b.get(1, 1));
    }

    #[test]
    fn boundary_iou_of_a_one_pixel_shift() {
        // Squares [5, 15) and [6, 16) in x, [5, 15) in y, in a 20x20 image (d = 1): the rings
        // share the top and bottom rows over x = 6..14 (2 x 9 = 18 px); their sides are
        // x = 5, 14 and x = 6, 15, disjoint. Boundary IoU 18 / (36 + 36 - 18) = 1/3, while the
        // mask IoU is 90 / 110.
        let a = square(20, 20, 5, 5, 10);
        let b = CroppedMask::from_fn(20, 20, |x, y| (6..16).contains(&x) && (5..15).contains(&y));
        assert!((boundary_iou(&a, &b, DILATION_RATIO) - 1.0 / 3.0).abs() < 1e-15);
        assert!((mask_iou(&a, &b) - 9.0 / 11.0).abs() < 1e-15);
        // Shifted by (1, 1): the rings meet inside [6, 15)² where ring A is x = 14 or y = 14
        // and ring C is x = 6 or y = 6, at (14, 6) and (6, 14) only: 2 / (36 + 36 - 2).
        let c = square(20, 20, 6, 6, 10);
        assert!((boundary_iou(&a, &c, DILATION_RATIO) - 1.0 / 35.0).abs() < 1e-15);
    }

    #[test]
    fn identical_masks_give_one_and_disjoint_zero() {
        let a = square(320, 240, 40, 40, 50);
        assert_eq!(boundary_iou(&a, &a.clone(), DILATION_RATIO), 1.0);
        let far = square(320, 240, 200, 100, 50);
        assert_eq!(boundary_iou(&a, &far, DILATION_RATIO), 0.0);
        let empty = CroppedMask::from_fn(320, 240, |_, _| false);
        assert_eq!(mask_to_boundary(&empty, DILATION_RATIO).area(), 0);
        assert_eq!(boundary_iou(&empty, &empty, DILATION_RATIO), 0.0);
        assert_eq!(boundary_iou(&a, &empty, DILATION_RATIO), 0.0);
    }

    #[test]
    fn square_erosion_equals_repeated_3x3_erosion_with_a_zero_border() {
        // Irregular shapes with holes, touching the border, at several d.
        let shapes = [
            CroppedMask::from_fn(37, 23, |x, y| (x * 7 + y * 3) % 11 < 8 && (x + 2 * y) % 13 != 0),
            CroppedMask::from_fn(37, 23, |x, y| {
                let (dx, dy) = (x as i64 - 18, y as i64 - 11);
                dx * dx + 2 * dy * dy < 200 && !(dx.abs() < 3 && dy.abs() < 2)
            }),
            CroppedMask::from_fn(37, 23, |x, y| x < 30 && y > 2),
        ];
        for m in &shapes {
            for d in [1, 2, 3, 5] {
                let want = naive_boundary(m, d);
                let eroded = erode(m, d);
                let got: Vec<bool> = (0..m.height)
                    .flat_map(|y| (0..m.width).map(move |x| (x, y)))
                    .map(|(x, y)| m.get(x, y) && !eroded.get(x, y))
                    .collect();
                assert_eq!(got, want, "d = {d}");
            }
        }
    }
}

//! Binary mask operations on 0/1 byte buffers: bounding box, hole filling,
//! and square erosion / dilation. All work in place on caller-owned
//! buffers, so lifting allocates nothing per pixel and, once the buffers
//! have grown, nothing per frame.

/// A pixel rectangle `[x0, x1) x [y0, y1)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Rect {
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
}

impl Rect {
    pub fn width(&self) -> usize {
        self.x1 - self.x0
    }
    pub fn height(&self) -> usize {
        self.y1 - self.y0
    }
    /// Grown by `pad` on every side, clipped to a `width x height` image.
    pub fn padded(&self, pad: usize, width: usize, height: usize) -> Rect {
        Rect {
            x0: self.x0.saturating_sub(pad),
            y0: self.y0.saturating_sub(pad),
            x1: (self.x1 + pad).min(width),
            y1: (self.y1 + pad).min(height),
        }
    }
}

/// The tightest rectangle holding every `true` of a row-major mask.
pub(crate) fn bounding_rect(data: &[bool], width: usize, height: usize) -> Option<Rect> {
    let mut y0 = usize::MAX;
    let mut y1 = 0;
    let mut x0 = usize::MAX;
    let mut x1 = 0;
    for y in 0..height {
        let row = &data[y * width..(y + 1) * width];
        // Branch-free OR over the row vectorises; only rows with pixels are searched.
        if !row.iter().fold(false, |a, &b| a | b) {
            continue;
        }
        y0 = y0.min(y);
        y1 = y + 1;
        let first = row.iter().position(|&b| b).unwrap_or(0);
        let last = row.iter().rposition(|&b| b).unwrap_or(0);
        x0 = x0.min(first);
        x1 = x1.max(last + 1);
    }
    (y0 != usize::MAX).then_some(Rect { x0, y0, x1, y1 })
}

/// Fills the holes of a 0/1 `w x h` buffer: every 0 pixel that is not
/// 4-connected to the buffer's border becomes 1. This is the region inside
/// the mask's outer contour (8-connected foreground), as OpenCV's
/// `findContours(RETR_EXTERNAL)` + filled `drawContours` gives. Returns the
/// number of pixels filled. `stack` is scratch space.
pub(crate) fn fill_holes(buf: &mut [u8], w: usize, h: usize, stack: &mut Vec<u32>) -> usize {
    const OUTSIDE: u8 = 2;
    stack.clear();
    let seed = |i: usize, buf: &mut [u8], stack: &mut Vec<u32>| {
        if buf[i] == 0 {
            buf[i] = OUTSIDE;
            stack.push(i as u32);
        }
    };
    for x in 0..w {
        seed(x, buf, stack);
        seed((h - 1) * w + x, buf, stack);
    }
    for y in 0..h {
        seed(y * w, buf, stack);
        seed(y * w + w - 1, buf, stack);
    }
    while let Some(i) = stack.pop() {
        let i = i as usize;
        let (x, y) = (i % w, i / w);
        if x > 0 {
            seed(i - 1, buf, stack);
        }
        if x + 1 < w {
            seed(i + 1, buf, stack);
        }
        if y > 0 {
            seed(i - w, buf, stack);
        }
        if y + 1 < h {
            seed(i + w, buf, stack);
        }
    }
    let mut filled = 0;
    for b in buf.iter_mut() {
        match *b {
            0 => {
                *b = 1;
                filled += 1;
            }
            OUTSIDE => *b = 0,
            _ => {}
        }
    }
    filled
}

/// Square (Chebyshev radius `r`) erosion of a 0/1 `w x h` buffer in place.
/// Pixels outside the buffer are ignored, so the buffer's own border does
/// not erode (OpenCV's default); callers pad the buffer by `r` wherever it
/// does not end at the image border. Returns the number of pixels removed.
pub(crate) fn erode(buf: &mut [u8], w: usize, h: usize, r: usize, tmp: &mut Scratch) -> usize {
    if r == 0 {
        return 0;
    }
    let before = count_ones(buf);
    separable(buf, w, h, r, |a, b| a & b, tmp);
    before - count_ones(buf)
}

/// Square (Chebyshev radius `r`) dilation of a 0/1 `w x h` buffer in place.
pub(crate) fn dilate(buf: &mut [u8], w: usize, h: usize, r: usize, tmp: &mut Scratch) {
    if r > 0 {
        separable(buf, w, h, r, |a, b| a | b, tmp);
    }
}

/// Number of 1s in a 0/1 buffer.
pub(crate) fn count_ones(buf: &[u8]) -> usize {
    buf.iter().map(|&b| b as usize).sum()
}

/// Scratch space for the separable passes.
#[derive(Default, Debug, Clone)]
pub(crate) struct Scratch {
    copy: Vec<u8>,
}

/// Combines every pixel with its neighbours up to `r` away along rows, then
/// along columns, with `op` (AND erodes, OR dilates). Each step is a
/// byte-wise operation on two shifted slices, which the compiler
/// vectorises: (4r) passes over the buffer, far cheaper than per-pixel
/// window bookkeeping for the small radii masks need.
#[inline(always)]
fn separable(buf: &mut [u8], w: usize, h: usize, r: usize, op: impl Fn(u8, u8) -> u8 + Copy, s: &mut Scratch) {
    s.copy.clear();
    s.copy.extend_from_slice(buf);
    // Rows: buf[x] = op over copy[x - r ..= x + r] within the row.
    for (row, src) in buf.chunks_exact_mut(w).zip(s.copy.chunks_exact(w)) {
        for k in 1..=r.min(w - 1) {
            for (d, &b) in row[..w - k].iter_mut().zip(&src[k..]) {
                *d = op(*d, b);
            }
            for (d, &b) in row[k..].iter_mut().zip(&src[..w - k]) {
                *d = op(*d, b);
            }
        }
    }
    // Columns, from a copy of the row result.
    s.copy.copy_from_slice(buf);
    for y in 0..h {
        let row = &mut buf[y * w..(y + 1) * w];
        for k in 1..=r {
            if y >= k {
                for (d, &b) in row.iter_mut().zip(&s.copy[(y - k) * w..(y - k + 1) * w]) {
                    *d = op(*d, b);
                }
            }
            if y + k < h {
                for (d, &b) in row.iter_mut().zip(&s.copy[(y + k) * w..(y + k + 1) * w]) {
                    *d = op(*d, b);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(rows: &[&str]) -> (Vec<u8>, usize, usize) {
        let h = rows.len();
        let w = rows[0].len();
        let buf = rows.iter().flat_map(|r| r.bytes().map(|c| (c == b'#') as u8)).collect();
        (buf, w, h)
    }

    fn show(buf: &[u8], w: usize) -> Vec<String> {
        buf.chunks(w).map(|r| r.iter().map(|&b| if b != 0 { '#' } else { '.' }).collect()).collect()
    }

    /// Brute-force square erosion / dilation, ignoring out-of-buffer pixels.
    fn brute(buf: &[u8], w: usize, h: usize, r: usize, erode: bool) -> Vec<u8> {
        let mut out = vec![0; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut all = true;
                let mut any = false;
                for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                    for xx in x.saturating_sub(r)..(x + r + 1).min(w) {
                        all &= buf[yy * w + xx] != 0;
                        any |= buf[yy * w + xx] != 0;
                    }
                }
                out[y * w + x] = if erode { all as u8 } else { any as u8 };
            }
        }
        out
    }

    #[test]
    fn fills_enclosed_holes_only() {
        let (mut b, w, h) = grid(&[
            ".......", //
            ".#####.", //
            ".#..#..", // open to the right: not a hole
            ".#.##..", //
            ".#####.", //
            ".......",
        ]);
        let filled = fill_holes(&mut b, w, h, &mut Vec::new());
        assert_eq!(show(&b, w), [".......", ".#####.", ".####..", ".####..", ".#####.", "......."]);
        assert_eq!(filled, 3);
    }

    #[test]
    fn diagonal_gap_still_closes_contour() {
        // 8-connected foreground closes the contour; the 4-connected
        // background cannot leak through a diagonal step.
        let (mut b, w, h) = grid(&[".....", "..#..", ".#.#.", "..#..", "....."]);
        assert_eq!(fill_holes(&mut b, w, h, &mut Vec::new()), 1);
        assert_eq!(b[2 * w + 2], 1);
    }

    #[test]
    fn erosion_and_dilation_match_brute_force() {
        // A fixed pseudo-random pattern with blobs, lines and single pixels.
        let (w, h) = (23, 17);
        let mut state = 0x2545F491u32;
        let buf: Vec<u8> = (0..w * h)
            .map(|i| {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                let (x, y) = (i % w, i / w);
                let blob = (x as i32 - 8).pow(2) + (y as i32 - 8).pow(2) < 30;
                (blob || state % 5 < 2) as u8
            })
            .collect();
        let mut s = Scratch::default();
        for r in 0..5 {
            let mut e = buf.clone();
            erode(&mut e, w, h, r, &mut s);
            assert_eq!(e, brute(&buf, w, h, r, true), "erode r={r}");
            let mut d = buf.clone();
            dilate(&mut d, w, h, r, &mut s);
            assert_eq!(d, brute(&buf, w, h, r, false), "dilate r={r}");
        }
    }

    #[test]
    fn erosion_counts_removed_pixels() {
        let (mut b, w, h) = grid(&[".....", ".###.", ".###.", ".###.", "....."]);
        let removed = erode(&mut b, w, h, 1, &mut Scratch::default());
        assert_eq!(removed, 8);
        assert_eq!(show(&b, w), [".....", ".....", "..#..", ".....", "....."]);
    }

    #[test]
    fn bounding_rect_finds_extremes() {
        let (b, w, h) = grid(&["......", "...#..", ".#....", "......"]);
        let bools: Vec<bool> = b.iter().map(|&x| x != 0).collect();
        assert_eq!(bounding_rect(&bools, w, h), Some(Rect { x0: 1, y0: 1, x1: 4, y1: 3 }));
        assert_eq!(bounding_rect(&[false; 6], 3, 2), None);
    }
}

//! The images seg3d writes: the detection overlay, the colour-mapped depth and an oblique
//! software rendering of the lifted points.

use image::RgbImage;
use seg3d_core::{DepthImage, Instances, Mask};
use seg3d_lift::LiftedFrame;

use crate::font;

/// The colour of instance `i`: seg3d-lift's palette, so that the overlay, `view.png` and
/// `viewer.html` colour each instance alike.
pub use seg3d_viewer::instance_color as palette;

/// `view.png` is this many times the colour image's size in each direction.
pub const VIEW_SCALE: u32 = 2;

/// `view.png`'s background colour: light, so that the saturated instance colours stand out.
const VIEW_CLEAR: [u8; 3] = [236, 238, 242];

/// One instance to draw on the overlay.
pub struct OverlayItem<'a> {
    /// Full-size mask.
    pub mask: &'a Mask,
    /// Box `[x0, y0, x1, y1]`, if known.
    pub bbox: Option<[f32; 4]>,
    /// The label text.
    pub label: String,
}

/// The overlay's items for `instances`: each labelled by its position and class, and its score
/// when `with_scores` (a model found it; masks a user gave have none).
pub fn overlay_items(instances: &Instances, with_scores: bool) -> Vec<OverlayItem<'_>> {
    instances
        .iter()
        .enumerate()
        .map(|(i, inst)| OverlayItem {
            mask: &inst.mask,
            bbox: inst.bbox,
            label: if with_scores {
                format!("{i} {} {:.2}", inst.class_name, inst.score)
            } else {
                format!("{i} {}", inst.class_name)
            },
        })
        .collect()
}

fn blend(a: [u8; 3], b: [u8; 3], alpha: f32) -> [u8; 3] {
    let m = |x: u8, y: u8| seg3d_core::channel_u8((x as f32 * (1.0 - alpha) + y as f32 * alpha) as f64);
    [m(a[0], b[0]), m(a[1], b[1]), m(a[2], b[2])]
}

/// The colour image with every mask tinted in its instance's colour, outlined, its box drawn
/// and its label written above the box.
pub fn overlay(width: u32, height: u32, rgb: &[u8], items: &[OverlayItem<'_>]) -> RgbImage {
    let (w, h) = (width as usize, height as usize);
    let mut img = RgbImage::from_raw(width, height, rgb.to_vec()).expect("rgb buffer matches its size");
    for (i, item) in items.iter().enumerate() {
        let c = palette(i);
        let mask = item.mask.as_slice();
        for y in 0..h {
            for x in 0..w {
                if !mask[y * w + x] {
                    continue;
                }
                let edge = x == 0
                    || y == 0
                    || x + 1 == w
                    || y + 1 == h
                    || !mask[y * w + x - 1]
                    || !mask[y * w + x + 1]
                    || !mask[(y - 1) * w + x]
                    || !mask[(y + 1) * w + x];
                let p = img.get_pixel_mut(x as u32, y as u32);
                p.0 = if edge { c } else { blend(p.0, c, 0.45) };
            }
        }
        if let Some(b) = item.bbox {
            let x0 = (b[0].floor().max(0.0) as usize).min(w - 1);
            let y0 = (b[1].floor().max(0.0) as usize).min(h - 1);
            let x1 = (b[2].ceil().max(0.0) as usize).min(w - 1);
            let y1 = (b[3].ceil().max(0.0) as usize).min(h - 1);
            for x in x0..=x1 {
                img.get_pixel_mut(x as u32, y0 as u32).0 = c;
                img.get_pixel_mut(x as u32, y1 as u32).0 = c;
            }
            for y in y0..=y1 {
                img.get_pixel_mut(x0 as u32, y as u32).0 = c;
                img.get_pixel_mut(x1 as u32, y as u32).0 = c;
            }
        }
        let (lx, ly) = label_anchor(item, w, h);
        draw_label(&mut img, &item.label, lx, ly, c);
    }
    img
}

fn label_anchor(item: &OverlayItem<'_>, w: usize, h: usize) -> (i64, i64) {
    if let Some(b) = item.bbox {
        return (b[0].max(0.0) as i64, b[1] as i64 - 10);
    }
    // No box: above the mask's top-left pixel.
    let first = item.mask.as_slice().iter().position(|&m| m).unwrap_or(0);
    ((first % w) as i64, (first / w).min(h) as i64 - 10)
}

/// Writes `text` in white on a box of colour `bg`, kept inside the image.
pub fn draw_label(img: &mut RgbImage, text: &str, x: i64, y: i64, bg: [u8; 3]) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let tw = font::text_width(text, 1) as i64 + 2;
    let th = font::GLYPH_H as i64 + 2;
    let x = x.clamp(0, (w - tw).max(0));
    let y = y.clamp(0, (h - th).max(0));
    for yy in y..(y + th).min(h) {
        for xx in x..(x + tw).min(w) {
            img.get_pixel_mut(xx as u32, yy as u32).0 = bg;
        }
    }
    let luma = 0.299 * bg[0] as f32 + 0.587 * bg[1] as f32 + 0.114 * bg[2] as f32;
    let fg = if luma > 150.0 { [0, 0, 0] } else { [255, 255, 255] };
    font::draw_text(text, x + 1, y + 1, 1, |px, py| {
        if px >= 0 && py >= 0 && px < w && py < h {
            img.get_pixel_mut(px as u32, py as u32).0 = fg;
        }
    });
}

/// A perceptual colour map (a polynomial fit of "turbo") for `t` in [0, 1].
pub fn turbo(t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0) as f64;
    let r =
        0.13572138 + t * (4.61539260 + t * (-42.66032258 + t * (132.13108234 + t * (-152.94239396 + t * 59.28637943))));
    let g = 0.09140261 + t * (2.19418839 + t * (4.84296658 + t * (-14.18503333 + t * (4.27729857 + t * 2.82956604))));
    let b =
        0.10667330 + t * (12.64194608 + t * (-60.58204836 + t * (110.36276771 + t * (-89.90310912 + t * 27.34824973))));
    let c = |v: f64| seg3d_core::channel_u8(v.clamp(0.0, 1.0) * 255.0);
    [c(r), c(g), c(b)]
}

/// The depth image colour-mapped from near (blue) to far (red) between its 1st and 99th
/// percentile of valid depths; invalid pixels black.
pub fn depth_colormap(depth: &DepthImage) -> RgbImage {
    let vals = depth.as_slice();
    let mut valid: Vec<f32> = vals.iter().copied().filter(|d| d.is_finite() && *d > 0.0).collect();
    let (lo, hi) = if valid.is_empty() {
        (0.0, 1.0)
    } else {
        // The two order statistics by selection, not a sort of every depth: the same values.
        let rank = |f: f64| ((valid.len() - 1) as f64 * f).round() as usize;
        let (k_lo, k_hi) = (rank(0.01), rank(0.99));
        let (_, &mut hi, _) = valid.select_nth_unstable_by(k_hi, |a, b| a.total_cmp(b));
        let (_, &mut lo, _) = valid[..=k_hi].select_nth_unstable_by(k_lo, |a, b| a.total_cmp(b));
        (lo, hi.max(lo + 1e-3))
    };
    let mut img = RgbImage::new(depth.width(), depth.height());
    for (p, &d) in img.pixels_mut().zip(vals) {
        p.0 = if d.is_finite() && d > 0.0 { turbo((d - lo) / (hi - lo)) } else { [0, 0, 0] };
    }
    img
}

/// Points, their colours, and the instance tint (`None` for the background).
type Layer<'a> = (&'a [[f32; 3]], Option<&'a [[u8; 3]]>, Option<[u8; 3]>);

/// An oblique view of the lifted points, orthographic, turned 35 degrees about the vertical and
/// tilted 25 degrees down, its central 92% fitted into a `width` x `height` image on a light
/// ground: objects in their instance colour shaded by the point's brightness and drawn 3 px
/// wide in front of the background at equal depth, the background in its own colour faded
/// towards the ground colour and drawn 2 px wide.
pub fn oblique_view(frame: &LiftedFrame, width: u32, height: u32) -> RgbImage {
    let mut layers: Vec<Layer<'_>> = vec![(frame.background.points(), frame.background.colors(), None)];
    for (i, inst) in frame.instances.iter().enumerate() {
        layers.push((inst.cloud.points(), inst.cloud.colors(), Some(palette(i))));
    }
    let mut img = RgbImage::from_pixel(width, height, image::Rgb(VIEW_CLEAR));
    let n: usize = layers.iter().map(|l| l.0.len()).sum();
    if n == 0 {
        return img;
    }
    let rot = ObliqueRotation::about_centroid(&layers, n);
    let fit = ViewFit::of(&layers, &rot, n, width, height);
    splat(&mut img, &layers, &rot, &fit, frame.camera.fx);
    img
}

/// The view's turn about the points' centroid: 35 degrees about the vertical, then 25 down.
struct ObliqueRotation {
    c: [f64; 3],
    /// Cosine and sine of the turn about the vertical, then of the tilt.
    yaw: (f64, f64),
    pitch: (f64, f64),
}

impl ObliqueRotation {
    fn about_centroid(layers: &[Layer<'_>], n: usize) -> ObliqueRotation {
        let mut c = [0.0f64; 3];
        for l in layers {
            for p in l.0 {
                for k in 0..3 {
                    c[k] += p[k] as f64;
                }
            }
        }
        let c = c.map(|v| v / n as f64);
        let (yaw, pitch) = (35f64.to_radians(), 25f64.to_radians());
        ObliqueRotation { c, yaw: (yaw.cos(), yaw.sin()), pitch: (pitch.cos(), pitch.sin()) }
    }

    /// Camera frame: x right, y down, z forward. Turn about y, then tilt about x.
    fn apply(&self, p: &[f32; 3]) -> [f64; 3] {
        let (c, (cy, sy), (cp, sp)) = (self.c, self.yaw, self.pitch);
        let (x, y, z) = (p[0] as f64 - c[0], p[1] as f64 - c[1], p[2] as f64 - c[2]);
        let (x1, z1) = (x * cy - z * sy, x * sy + z * cy);
        let (y2, z2) = (y * cp - z1 * sp, y * sp + z1 * cp);
        [x1, y2, z2]
    }
}

/// Where a turned point lands in the image: `s` px per metre from `lo`, offset by `(ox, oy)`.
#[derive(Clone, Copy)]
struct ViewFit {
    lo: [f64; 2],
    s: f64,
    ox: f64,
    oy: f64,
}

impl ViewFit {
    /// Fits the 4th-96th percentile of the projected object points, widened by half their span
    /// on each side so that the table around them shows (all points when there are no objects),
    /// so that a few far outliers (depth noise, a window) do not shrink the scene to a corner and
    /// the objects fill the picture.
    fn of(layers: &[Layer<'_>], rot: &ObliqueRotation, n: usize, width: u32, height: u32) -> ViewFit {
        let objects: usize = layers[1..].iter().map(|l| l.0.len()).sum();
        let fitted = if objects > 0 { &layers[1..] } else { layers };
        let (mut xs, mut ys) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for l in fitted {
            for p in l.0 {
                let q = rot.apply(p);
                xs.push(q[0]);
                ys.push(q[1]);
            }
        }
        let quantile = |v: &mut Vec<f64>, f: f64| {
            let k = ((v.len() - 1) as f64 * f).round() as usize;
            *v.select_nth_unstable_by(k, |a, b| a.total_cmp(b)).1
        };
        let (mut lo, mut hi) =
            ([quantile(&mut xs, 0.04), quantile(&mut ys, 0.04)], [quantile(&mut xs, 0.96), quantile(&mut ys, 0.96)]);
        if objects > 0 {
            for k in 0..2 {
                let span = (hi[k] - lo[k]).max(0.05);
                lo[k] -= 0.5 * span;
                hi[k] += 0.5 * span;
            }
        }
        let margin = 0.05;
        let s = ((width as f64 * (1.0 - 2.0 * margin)) / (hi[0] - lo[0]).max(1e-6))
            .min((height as f64 * (1.0 - 2.0 * margin)) / (hi[1] - lo[1]).max(1e-6));
        let ox = (width as f64 - s * (hi[0] - lo[0])) / 2.0;
        let oy = (height as f64 - s * (hi[1] - lo[1])) / 2.0;
        ViewFit { lo, s, ox, oy }
    }
}

/// A point's colour in the view (grey 200 without colours): an object's tint shaded by the
/// point's brightness, a background point faded towards the ground.
fn point_colour(base: Option<[u8; 3]>, tint: Option<[u8; 3]>) -> [u8; 3] {
    let base = base.unwrap_or([200, 200, 200]);
    match tint {
        Some(t) => {
            let l = (0.299 * base[0] as f32 + 0.587 * base[1] as f32 + 0.114 * base[2] as f32) / 255.0;
            let f = 0.55 + 0.45 * l;
            [(t[0] as f32 * f) as u8, (t[1] as f32 * f) as u8, (t[2] as f32 * f) as u8]
        }
        None => blend(base, VIEW_CLEAR, 0.6),
    }
}

/// Draws every point as a square splat, nearest first, objects in their tint.
fn splat(img: &mut RgbImage, layers: &[Layer<'_>], rot: &ObliqueRotation, fit: &ViewFit, fx: f64) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let ViewFit { lo, s, ox, oy } = *fit;
    let mut zbuf = vec![f64::INFINITY; w * h];
    let pixels: &mut [u8] = img;
    for (pts, cols, tint) in layers {
        for (j, p) in pts.iter().enumerate() {
            let q = rot.apply(p);
            let u = (ox + s * (q[0] - lo[0])) as i64;
            let v = (oy + s * (q[1] - lo[1])) as i64;
            // A square splat as wide as the point's pixel footprint at this magnification
            // (`s` px per metre, a pixel `z / fx` metres wide) so that surfaces close up;
            // objects' one pixel wider on each side so that their outline reads at a glance.
            let footprint = s * p[2].max(0.0) as f64 / fx;
            let r = ((0.6 * footprint).ceil() as i64).clamp(1, 6) + i64::from(tint.is_some());
            // The splat's columns and rows `u - r + 1 ..= u + r`, clipped to the image.
            let clip = |c: i64, n: usize| {
                (
                    c.saturating_sub(r - 1).clamp(0, n as i64) as usize,
                    c.saturating_add(r + 1).clamp(0, n as i64) as usize,
                )
            };
            let ((x0, x1), (y0, y1)) = (clip(u, w), clip(v, h));
            if x0 >= x1 || y0 >= y1 {
                continue;
            }
            let colour = point_colour(cols.map(|c| c[j]), *tint);
            // Objects win over background points up to 2 cm behind them.
            let depth = if tint.is_some() { q[2] - 0.02 } else { q[2] };
            for y in y0..y1 {
                let row = y * w;
                let (zrow, prow) = (&mut zbuf[row + x0..row + x1], &mut pixels[3 * (row + x0)..3 * (row + x1)]);
                for (z, px) in zrow.iter_mut().zip(prow.chunks_exact_mut(3)) {
                    if depth < *z {
                        *z = depth;
                        px.copy_from_slice(&colour);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The splat as first written: every pixel of every point's square, in column order, each
    /// checked against the image's bounds. The clipped row-by-row splat must draw the same
    /// image, pixel for pixel.
    fn plain_splat(img: &mut RgbImage, layers: &[Layer<'_>], rot: &ObliqueRotation, fit: &ViewFit, fx: f64) {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let ViewFit { lo, s, ox, oy } = *fit;
        let mut zbuf = vec![f64::INFINITY; w * h];
        for (pts, cols, tint) in layers {
            for (j, p) in pts.iter().enumerate() {
                let q = rot.apply(p);
                let u = (ox + s * (q[0] - lo[0])) as i64;
                let v = (oy + s * (q[1] - lo[1])) as i64;
                let colour = point_colour(cols.map(|c| c[j]), *tint);
                let footprint = s * p[2].max(0.0) as f64 / fx;
                let r = ((0.6 * footprint).ceil() as i64).clamp(1, 6) + i64::from(tint.is_some());
                let depth = if tint.is_some() { q[2] - 0.02 } else { q[2] };
                for (du, dv) in (-r + 1..=r).flat_map(|du| (-r + 1..=r).map(move |dv| (du, dv))) {
                    let (x, y) = (u + du, v + dv);
                    if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
                        continue;
                    }
                    let k = y as usize * w + x as usize;
                    if depth < zbuf[k] {
                        zbuf[k] = depth;
                        img.get_pixel_mut(x as u32, y as u32).0 = colour;
                    }
                }
            }
        }
    }

    /// A wall of coloured background points, two overlapping objects (one coloured, one not)
    /// and points far outside the picture on every side, at depths that make splats of every
    /// radius; fitted as the view fits them, then splatted both ways.
    #[test]
    fn the_clipped_splat_draws_the_plain_splats_image() {
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut point = |spread: f64, z: (f64, f64)| {
            let z = z.0 + (z.1 - z.0) * next();
            [((next() - 0.5) * spread * z) as f32, ((next() - 0.5) * spread * z) as f32, z as f32]
        };
        let wall: Vec<[f32; 3]> = (0..6000).map(|_| point(1.2, (0.3, 4.0))).collect();
        let wall_colours: Vec<[u8; 3]> =
            (0..6000u32).map(|i| [(i * 7) as u8, (i * 13) as u8, (i * 29) as u8]).collect();
        let cup: Vec<[f32; 3]> = (0..1500).map(|_| point(0.2, (0.9, 1.1))).collect();
        let cup_colours: Vec<[u8; 3]> = (0..1500u32).map(|i| [(i * 3) as u8, 90, (i * 5) as u8]).collect();
        let book: Vec<[f32; 3]> = (0..1500).map(|_| point(0.3, (1.0, 1.3))).collect();
        let far: Vec<[f32; 3]> =
            [[-40.0, 0.0, 1.0], [40.0, 0.0, 1.0], [0.0, -40.0, 1.0], [0.0, 40.0, 1.0], [0.1, 0.1, 0.0]]
                .into_iter()
                .chain((0..200).map(|_| point(6.0, (0.5, 1.0))))
                .collect();
        let layers: Vec<Layer<'_>> = vec![
            (&wall, Some(&wall_colours), None),
            (&far, None, None),
            (&cup, Some(&cup_colours), Some(palette(0))),
            (&book, None, Some(palette(1))),
        ];
        let n = layers.iter().map(|l| l.0.len()).sum();
        for (width, height, fx) in [(320, 240, 525.0), (97, 61, 60.0), (640, 480, 2000.0)] {
            let rot = ObliqueRotation::about_centroid(&layers, n);
            let fit = ViewFit::of(&layers, &rot, n, width, height);
            let mut fast = RgbImage::from_pixel(width, height, image::Rgb(VIEW_CLEAR));
            let mut plain = fast.clone();
            splat(&mut fast, &layers, &rot, &fit, fx);
            plain_splat(&mut plain, &layers, &rot, &fit, fx);
            let drawn = plain.pixels().filter(|p| p.0 != VIEW_CLEAR).count();
            assert!(drawn > (width * height / 10) as usize, "{width} x {height}: only {drawn} pixels drawn");
            let differ = fast.pixels().zip(plain.pixels()).filter(|(a, b)| a != b).count();
            assert_eq!(differ, 0, "{width} x {height}, fx {fx}: {differ} pixels differ");
        }
    }
}

//! The object's outline in the image, at sub-pixel precision where the
//! segmenter gives probabilities.
//!
//! The outline is a set of points, one per *boundary edge* of the mask: each
//! pair of 4-neighbouring pixels with the first inside the mask and the second
//! outside. Where the mask carries a [`ProbabilityMap`] whose values straddle
//! 0.5 across that pair, the point is the 0.5 crossing by linear
//! interpolation between the two pixel centres: these are exactly the
//! vertices marching squares puts on the 0.5 iso-contour (which it then joins
//! into polylines; sizes need only the vertices, so they are not joined).
//! Otherwise the point is the middle of the shared pixel edge, half a pixel
//! from the inside centre: the outline runs along pixel *edges*, not centres.
//!
//! Each point is localised along its pair's axis (`normal`, pointing out of
//! the object) to within [`OutlinePoint::localisation_px`]:
//! - a pixel edge: ±0.5 px. The true boundary crosses the segment between
//!   the two centres somewhere; the edge is its middle. This is a hard bound,
//!   and no better one exists for a binary mask: an axis-aligned straight
//!   boundary anywhere between two pixel centres gives the same mask.
//! - a probability crossing: `0.0858 + probability_sigma / slope + bend` px,
//!   with `slope = p_inside - p_outside` the probability's slope per pixel
//!   along the axis. The first term is the worst error of linear interpolation over the
//!   sharpest calibrated map there is, an area-coverage (box-filtered) step
//!   edge: with the inside centre a distance `s` in [0, 0.5] inside the edge,
//!   coverages are `0.5 + s` and 0, interpolation puts the edge `s / (0.5 + s)`
//!   out instead of `s`, and `max_s (s / (0.5 + s) - s) = 1.5 - √2 = 0.0858`
//!   (at `s = √½ - ½`); smoother maps (PointRend's bilinear upsampling) err
//!   less. The second term is how far an error of `probability_sigma` in the
//!   probabilities moves the crossing. The first term assumes a straight
//!   edge; `bend` is how far the crossing lies off the chord of its two
//!   neighbours along the edge (half their second difference: a curved
//!   contour), and where a neighbour has no crossing within 2 px the contour
//!   turns inside the pixel (a corner) and the point is localised like a
//!   pixel edge, 0.5 px. A pair at 0 and 1 within 8-bit
//!   quantisation (`slope >= 1 - 2/255`) is a hard step and carries no
//!   sub-pixel information: it is localised like a pixel edge.
//! - the image border: where a mask pixel touches it, the outline point is on
//!   the border (exact, localisation 0), and the object may continue beyond:
//!   [`Outline::touches_border`].

use serde::{Deserialize, Serialize};

use crate::lifter::mask_ops::Rect;
use seg3d_core::Mask;
use seg3d_core::ProbabilityMap;

/// Localisation of a pixel-edge outline point, pixels (see the module docs).
pub(crate) const PIXEL_EDGE_PX: f64 = 0.5;
/// Worst error of linear interpolation across an area-coverage step edge, pixels.
pub(crate) const INTERPOLATION_PX: f64 = 1.5 - std::f64::consts::SQRT_2;
/// A probability step at least this steep (0 to 1 within 8-bit quantisation) is a hard step.
const HARD_STEP: f32 = 1.0 - 2.0 / 255.0;

/// How an outline point was placed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutlineSource {
    /// The middle of a pixel edge of the binary mask.
    PixelEdge,
    /// The 0.5 crossing of the probability map, linearly interpolated.
    Probability,
    /// The image border (the object may continue beyond it).
    ImageBorder,
    /// A pixel edge where the mask was pulled in to a depth edge (see `depth_edges`).
    DepthEdge,
}

/// One point of the outline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutlinePoint {
    /// Column, pixels (pixel centres at integers, as on [`Camera`](crate::Camera)).
    pub u: f64,
    /// Row, pixels.
    pub v: f64,
    /// Unit direction out of the object along which the point was placed:
    /// `(±1, 0)` or `(0, ±1)`.
    pub normal: [f64; 2],
    /// Half-width of the point's uncertainty along `normal`, pixels.
    pub localisation_px: f64,
    /// `|∇p|` at the crossing, per pixel (probability crossings only): the
    /// along-axis slope `p_inside - p_outside` combined with the interpolated
    /// central difference across the axis.
    pub gradient_per_px: Option<f64>,
    /// The mask pixel `(u, v)` on the inside.
    pub inside: [u32; 2],
    /// The pixel on the outside; `None` at the image border.
    pub outside: Option<[u32; 2]>,
    /// How the point was placed.
    pub source: OutlineSource,
}

/// A mask's outline.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Outline {
    /// One point per boundary pixel edge, in row-major order of the inside pixel.
    pub points: Vec<OutlinePoint>,
    /// Whether the mask touches the image border (the object may be truncated).
    pub touches_border: bool,
}

/// Traces the outline of `mask` (every boundary edge, holes included: fill
/// them first if they are not the object's), at sub-pixel precision where the
/// mask carries probabilities. `probability_sigma` is the error of a
/// probability value near 0.5 (see the module docs); it must be finite and >= 0.
pub fn trace_outline(mask: &Mask, probability_sigma: f64) -> Outline {
    let (w, h) = (mask.width() as usize, mask.height() as usize);
    let buf: Vec<u8> = mask.as_slice().iter().map(|&b| b as u8).collect();
    let win = Rect { x0: 0, y0: 0, x1: w, y1: h };
    trace_window(&buf, win, w, h, mask.probability(), probability_sigma)
}

/// The outline of a 0/1 window `win` of a `width x height` image (pixels
/// outside the window are outside the mask).
pub(crate) fn trace_window(
    buf: &[u8],
    win: Rect,
    width: usize,
    height: usize,
    probability: Option<&ProbabilityMap>,
    probability_sigma: f64,
) -> Outline {
    let (ww, wh) = (win.width(), win.height());
    let at = |x: isize, y: isize| -> bool {
        x >= 0 && y >= 0 && (x as usize) < ww && (y as usize) < wh && buf[y as usize * ww + x as usize] != 0
    };
    let mut out = Outline::default();
    for y in 0..wh {
        for x in 0..ww {
            if buf[y * ww + x] == 0 {
                continue;
            }
            let (u, v) = (win.x0 + x, win.y0 + y);
            for (du, dv) in [(1isize, 0isize), (-1, 0), (0, 1), (0, -1)] {
                let (nu, nv) = (u as isize + du, v as isize + dv);
                let normal = [du as f64, dv as f64];
                let inside = [u as u32, v as u32];
                if nu < 0 || nv < 0 || nu as usize >= width || nv as usize >= height {
                    out.touches_border = true;
                    out.points.push(OutlinePoint {
                        u: u as f64 + 0.5 * normal[0],
                        v: v as f64 + 0.5 * normal[1],
                        normal,
                        localisation_px: 0.0,
                        gradient_per_px: None,
                        inside,
                        outside: None,
                        source: OutlineSource::ImageBorder,
                    });
                    continue;
                }
                if at(x as isize + du, y as isize + dv) {
                    continue;
                }
                let outside = [nu as u32, nv as u32];
                let edge = OutlinePoint {
                    u: u as f64 + 0.5 * normal[0],
                    v: v as f64 + 0.5 * normal[1],
                    normal,
                    localisation_px: PIXEL_EDGE_PX,
                    gradient_per_px: None,
                    inside,
                    outside: Some(outside),
                    source: OutlineSource::PixelEdge,
                };
                out.points.push(match probability {
                    Some(p) => crossing(p, inside, outside, normal, probability_sigma).unwrap_or(edge),
                    None => edge,
                });
            }
        }
    }
    out
}

/// The 0.5 crossing between two neighbouring pixels, if the probabilities straddle it.
fn crossing(
    p: &ProbabilityMap,
    inside: [u32; 2],
    outside: [u32; 2],
    normal: [f64; 2],
    sigma: f64,
) -> Option<OutlinePoint> {
    let (pi, po) = (p.get(inside[0], inside[1]), p.get(outside[0], outside[1]));
    if !(pi >= 0.5 && po < 0.5) {
        return None;
    }
    let slope = pi - po;
    let t = ((pi - 0.5) / slope) as f64;
    // Central difference across the axis at both pixels, interpolated to the crossing.
    let across = |q: [u32; 2]| -> f64 {
        let (w, h) = (p.width() as i64, p.height() as i64);
        let (dx, dy) = if normal[0] != 0.0 { (0i64, 1i64) } else { (1, 0) };
        let a = [(q[0] as i64 + dx).min(w - 1), (q[1] as i64 + dy).min(h - 1)];
        let b = [(q[0] as i64 - dx).max(0), (q[1] as i64 - dy).max(0)];
        let span = ((a[0] - b[0]) + (a[1] - b[1])) as f64;
        if span == 0.0 {
            return 0.0;
        }
        (p.get(a[0] as u32, a[1] as u32) - p.get(b[0] as u32, b[1] as u32)) as f64 / span
    };
    let g_across = (1.0 - t) * across(inside) + t * across(outside);
    let localisation_px = if slope >= HARD_STEP {
        PIXEL_EDGE_PX
    } else {
        match bend(p, inside, normal, t) {
            Some(b) => INTERPOLATION_PX + sigma / slope as f64 + b,
            None => PIXEL_EDGE_PX.max(INTERPOLATION_PX + sigma / slope as f64),
        }
    };
    Some(OutlinePoint {
        u: inside[0] as f64 + t * normal[0],
        v: inside[1] as f64 + t * normal[1],
        normal,
        localisation_px,
        gradient_per_px: Some(((slope as f64).powi(2) + g_across * g_across).sqrt()),
        inside,
        outside: Some(outside),
        source: OutlineSource::Probability,
    })
}

/// How far the crossing at `t` (along `normal` from `inside`) is off the
/// chord of the crossings one pixel either side along the edge (half their
/// second difference), pixels; `None` when a side has no crossing within 2 px
/// (the contour ends or turns within the pixel: a corner).
fn bend(p: &ProbabilityMap, inside: [u32; 2], normal: [f64; 2], t: f64) -> Option<f64> {
    let a = [normal[0] as i64, normal[1] as i64];
    let e = [a[1].abs(), a[0].abs()];
    let (w, h) = (p.width() as i64, p.height() as i64);
    let at = |x: i64, y: i64| (x >= 0 && y >= 0 && x < w && y < h).then(|| p.get(x as u32, y as u32));
    let side = |s: i64| -> Option<f64> {
        let mut best: Option<f64> = None;
        for k in [0i64, -1, 1, -2, 2] {
            let (x, y) = (inside[0] as i64 + k * a[0] + s * e[0], inside[1] as i64 + k * a[1] + s * e[1]);
            if let (Some(pi), Some(po)) = (at(x, y), at(x + a[0], y + a[1]))
                && pi >= 0.5
                && po < 0.5
            {
                best = Some(k as f64 + ((pi - 0.5) / (pi - po)) as f64);
                break;
            }
        }
        best
    };
    let (lo, hi) = (side(-1)?, side(1)?);
    Some((lo - 2.0 * t + hi).abs() / 2.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_edges_of_a_rectangle_span_its_full_width() {
        // Columns 2..=5, rows 1..=2 of an 8x4 image: edges at u = 1.5 and 5.5.
        let m = Mask::from_fn(8, 4, |u, v| (2..6).contains(&u) && (1..3).contains(&v));
        let o = trace_outline(&m, 0.02);
        assert!(!o.touches_border);
        assert_eq!(o.points.len(), 2 * 4 + 2 * 2);
        let umin = o.points.iter().map(|p| p.u).fold(f64::INFINITY, f64::min);
        let umax = o.points.iter().map(|p| p.u).fold(f64::NEG_INFINITY, f64::max);
        let vmin = o.points.iter().map(|p| p.v).fold(f64::INFINITY, f64::min);
        let vmax = o.points.iter().map(|p| p.v).fold(f64::NEG_INFINITY, f64::max);
        assert_eq!((umin, umax, vmin, vmax), (1.5, 5.5, 0.5, 2.5));
        assert!(o.points.iter().all(|p| p.localisation_px == 0.5 && p.source == OutlineSource::PixelEdge));
    }

    #[test]
    fn border_pixels_give_border_points_and_the_flag() {
        let m = Mask::from_fn(6, 4, |u, _| u < 2);
        let o = trace_outline(&m, 0.02);
        assert!(o.touches_border);
        let border: Vec<_> = o.points.iter().filter(|p| p.source == OutlineSource::ImageBorder).collect();
        // Left column (4 rows), top and bottom rows (2 columns each).
        assert_eq!(border.len(), 4 + 2 + 2);
        assert!(border.iter().all(|p| p.outside.is_none() && p.localisation_px == 0.0));
    }

    #[test]
    fn probability_crossing_is_the_linear_interpolation_with_its_slope() {
        // A vertical edge: p falls linearly by 0.3 per column, 0.5 at u = 3.25.
        let map = ProbabilityMap::from_fn(8, 5, |u, _| (0.5 - 0.3 * (u as f32 - 3.25)).clamp(0.0, 1.0)).unwrap();
        let m = Mask::from_probability(map);
        let o = trace_outline(&m, 0.03);
        let right: Vec<_> = o.points.iter().filter(|p| p.normal == [1.0, 0.0]).collect();
        assert_eq!(right.len(), 5);
        for p in right {
            assert_eq!(p.source, OutlineSource::Probability);
            assert!((p.u - 3.25).abs() < 1e-6, "{}", p.u);
            // Along the axis 0.3 per px, nothing across it.
            assert!((p.gradient_per_px.unwrap() - 0.3).abs() < 1e-6);
            // A straight edge: no bend; rows 0 and 4 have no row beyond the
            // image to check straightness against, so count as corners.
            let want = if p.v == 0.0 || p.v == 4.0 { PIXEL_EDGE_PX } else { INTERPOLATION_PX + 0.03 / 0.3 };
            assert!((p.localisation_px - want).abs() < 1e-6, "row {}: {}", p.v, p.localisation_px);
        }
    }

    #[test]
    fn corners_and_bends_widen_the_localisation() {
        // Area coverage of the square [2.3, 6.6] x [1.4, 5.8] (pixel [u-0.5, u+0.5]).
        let cover = |lo: f64, hi: f64, c: f64| ((c + 0.5).min(hi) - (c - 0.5).max(lo)).clamp(0.0, 1.0);
        let map = ProbabilityMap::from_fn(10, 8, |u, v| (cover(2.3, 6.6, u as f64) * cover(1.4, 5.8, v as f64)) as f32)
            .unwrap();
        let o = trace_outline(&Mask::from_probability(map), 0.0);
        // The right edge at u = 6.6: rows 2..=5 inside; rows 3 and 4 have
        // straight neighbours, rows 2 and 5 are next to a corner row.
        for p in o.points.iter().filter(|p| p.normal == [1.0, 0.0]) {
            // Coverages 1 and 0.1: interpolation gives 6 + 0.5 / 0.9 = 6.556
            // for the true 6.6, within the 0.0858 px bound.
            assert!((p.u - (6.0 + 0.5 / 0.9)).abs() < 1e-6, "{}", p.u);
            assert!((p.u - 6.6).abs() <= INTERPOLATION_PX);
            if p.v == 3.0 || p.v == 4.0 {
                assert!((p.localisation_px - INTERPOLATION_PX).abs() < 1e-9, "{p:?}");
            }
        }
        // The corner pixel rows' crossings see the corner: the top edge's
        // crossing at the left column has no left neighbour crossing.
        let corner = o.points.iter().find(|p| p.normal == [0.0, -1.0] && p.u == 3.0).unwrap();
        assert_eq!(corner.localisation_px, PIXEL_EDGE_PX);
        // A bend: crossings at 3.0, 3.25, 4.0 along three rows are 0.25 px off their chord.
        let map = ProbabilityMap::from_fn(8, 3, |u, v| {
            let edge = [3.0f32, 3.25, 4.0][v as usize];
            (0.5 - 0.4 * (u as f32 - edge)).clamp(0.0, 1.0)
        })
        .unwrap();
        let o = trace_outline(&Mask::from_probability(map), 0.0);
        let mid = o.points.iter().find(|p| p.normal == [1.0, 0.0] && p.v == 1.0).unwrap();
        assert!((mid.localisation_px - (INTERPOLATION_PX + 0.25)).abs() < 1e-6, "{mid:?}");
    }

    #[test]
    fn a_hard_probability_step_is_localised_like_a_pixel_edge() {
        let map = ProbabilityMap::from_fn(6, 3, |u, _| if u < 3 { 1.0 } else { 0.0 }).unwrap();
        let o = trace_outline(&Mask::from_probability(map), 0.02);
        let p = o.points.iter().find(|p| p.normal == [1.0, 0.0]).unwrap();
        assert_eq!(p.source, OutlineSource::Probability);
        assert_eq!((p.u, p.localisation_px), (2.5, 0.5));
    }

    #[test]
    fn disagreeing_probabilities_fall_back_to_the_pixel_edge() {
        // The mask says column 3 is inside, the map says it is not.
        let map = ProbabilityMap::from_fn(6, 1, |u, _| if u < 3 { 0.9 } else { 0.1 }).unwrap();
        let m = Mask::from_fn(6, 1, |u, _| u < 4).with_probability(map).unwrap();
        let o = trace_outline(&m, 0.02);
        let p = o.points.iter().find(|p| p.normal == [1.0, 0.0]).unwrap();
        assert_eq!((p.u, p.source), (3.5, OutlineSource::PixelEdge));
    }

    /// Derives the interpolation bound: over every straight edge direction and
    /// offset, linear interpolation of the exact area coverage (integrated on a
    /// fine sub-grid) errs along the axis by at most 1.5 - √2 px.
    #[test]
    fn interpolation_over_area_coverage_errs_at_most_the_stated_bound() {
        // Coverage of pixel [-0.5, 0.5]^2 + (cx, 0) by the half-plane n . x <= k.
        let coverage = |cx: f64, n: [f64; 2], k: f64| -> f64 {
            let s = 64;
            let mut inside = 0;
            for i in 0..s {
                for j in 0..s {
                    let x = cx - 0.5 + (i as f64 + 0.5) / s as f64;
                    let y = -0.5 + (j as f64 + 0.5) / s as f64;
                    if n[0] * x + n[1] * y <= k {
                        inside += 1;
                    }
                }
            }
            inside as f64 / (s * s) as f64
        };
        let mut worst: f64 = 0.0;
        for deg in [0.0f64, 10.0, 20.0, 30.0, 40.0, 45.0] {
            let n = [deg.to_radians().cos(), deg.to_radians().sin()];
            // The edge crosses the x axis at x = k / n0; scan it over [0, 1).
            for step in 0..50 {
                let e = step as f64 / 50.0;
                let k = e * n[0];
                let (c0, c1) = (coverage(0.0, n, k), coverage(1.0, n, k));
                if !(c0 >= 0.5 && c1 < 0.5) {
                    continue;
                }
                let t = (c0 - 0.5) / (c0 - c1);
                worst = worst.max((t - e).abs());
            }
        }
        eprintln!("worst interpolation error over area coverage: {worst:.4} px (bound {INTERPOLATION_PX:.4})");
        // The sub-grid integrates coverage to 1/64 of a pixel row: 1/64 px slack.
        assert!(worst <= INTERPOLATION_PX + 1.0 / 64.0, "{worst}");
        assert!(worst >= INTERPOLATION_PX - 1.0 / 64.0, "the bound is attained at 0 degrees: {worst}");
    }
}

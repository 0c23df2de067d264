//! The minimum-area enclosing rectangle of 2D points: convex hull (Andrew's
//! monotone chain), then rotating calipers. The optimal rectangle has a side
//! collinear with a hull edge (Freeman & Shapira, 1975), so trying every hull
//! edge's direction finds it; OpenCV's `minAreaRect` does the same.

use serde::{Deserialize, Serialize};

/// A rectangle in the plane.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MinAreaRect {
    /// Centre.
    pub center: [f64; 2],
    /// Unit direction of the longer side.
    pub axis: [f64; 2],
    /// Side length along `axis` (>= `width`).
    pub length: f64,
    /// Side length across `axis`.
    pub width: f64,
}

impl MinAreaRect {
    /// The four corners, counter-clockwise from `center - axis * length/2 - perp * width/2`.
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let a = self.axis;
        let p = [-a[1], a[0]];
        let (hl, hw) = (self.length / 2.0, self.width / 2.0);
        let c = self.center;
        let at = |s: f64, t: f64| [c[0] + s * hl * a[0] + t * hw * p[0], c[1] + s * hl * a[1] + t * hw * p[1]];
        [at(-1.0, -1.0), at(1.0, -1.0), at(1.0, 1.0), at(-1.0, 1.0)]
    }
}

fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// The convex hull, counter-clockwise, without collinear points; fewer than
/// three points (or all collinear) give the distinct extreme points.
pub fn convex_hull(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut p: Vec<[f64; 2]> = points.iter().copied().filter(|q| q[0].is_finite() && q[1].is_finite()).collect();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> =
            if pass == 0 { Box::new(p.iter()) } else { Box::new(p.iter().rev()) };
        for &q in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    hull
}

/// The minimum-area rectangle holding every point; `None` without points.
/// Degenerate inputs give zero-width (collinear) or zero-size (one point) rectangles.
pub fn min_area_rect(points: &[[f64; 2]]) -> Option<MinAreaRect> {
    let hull = convex_hull(points);
    match hull.len() {
        0 => return None,
        1 => return Some(MinAreaRect { center: hull[0], axis: [1.0, 0.0], length: 0.0, width: 0.0 }),
        _ => {}
    }
    let mut best: Option<(f64, MinAreaRect)> = None;
    for i in 0..hull.len() {
        let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = (dx * dx + dy * dy).sqrt();
        if len == 0.0 {
            continue;
        }
        let e = [dx / len, dy / len];
        let p = [-e[1], e[0]];
        let (mut lo, mut hi, mut plo, mut phi) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for q in &hull {
            let s = q[0] * e[0] + q[1] * e[1];
            let t = q[0] * p[0] + q[1] * p[1];
            lo = lo.min(s);
            hi = hi.max(s);
            plo = plo.min(t);
            phi = phi.max(t);
        }
        let area = (hi - lo) * (phi - plo);
        if best.as_ref().is_none_or(|(a, _)| area < *a) {
            let (sm, tm) = ((lo + hi) / 2.0, (plo + phi) / 2.0);
            let center = [sm * e[0] + tm * p[0], sm * e[1] + tm * p[1]];
            let rect = if hi - lo >= phi - plo {
                MinAreaRect { center, axis: e, length: hi - lo, width: phi - plo }
            } else {
                MinAreaRect { center, axis: p, length: phi - plo, width: hi - lo }
            };
            best = Some((area, rect));
        }
    }
    let (_, mut rect) = best?;
    // One sign per direction: the axis points into the half-plane x > 0 (or y > 0 on the y axis).
    if rect.axis[0] < 0.0 || (rect.axis[0] == 0.0 && rect.axis[1] < 0.0) {
        rect.axis = [-rect.axis[0], -rect.axis[1]];
    }
    Some(rect)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rotated_rect_points(c: [f64; 2], angle: f64, l: f64, w: f64) -> Vec<[f64; 2]> {
        let (s, co) = angle.sin_cos();
        let mut pts = Vec::new();
        for i in 0..=20 {
            for j in 0..=10 {
                let x = -l / 2.0 + l * i as f64 / 20.0;
                let y = -w / 2.0 + w * j as f64 / 10.0;
                pts.push([c[0] + co * x - s * y, c[1] + s * x + co * y]);
            }
        }
        pts
    }

    #[test]
    fn recovers_a_rotated_rectangle() {
        for angle in [0.0f64, 0.3, std::f64::consts::FRAC_PI_4, 1.2, 2.5] {
            let r = min_area_rect(&rotated_rect_points([1.0, -2.0], angle, 3.0, 1.25)).unwrap();
            assert!((r.length - 3.0).abs() < 1e-9 && (r.width - 1.25).abs() < 1e-9, "{angle}: {r:?}");
            assert!((r.center[0] - 1.0).abs() < 1e-9 && (r.center[1] + 2.0).abs() < 1e-9);
            let cos = (r.axis[0] * angle.cos() + r.axis[1] * angle.sin()).abs();
            assert!((cos - 1.0).abs() < 1e-9, "{angle}: axis {:?}", r.axis);
        }
    }

    #[test]
    fn is_no_larger_than_any_rectangle_of_a_brute_force_angle_scan() {
        // An irregular point set; the brute force tries 3600 directions.
        let pts: Vec<[f64; 2]> = (0..40)
            .map(|i| {
                let t = i as f64 * 2.399;
                [(t.cos() * (1.0 + 0.3 * (3.0 * t).sin())) * 2.0, t.sin() * (1.0 + 0.2 * (5.0 * t).cos())]
            })
            .collect();
        let r = min_area_rect(&pts).unwrap();
        let mut brute = f64::INFINITY;
        for k in 0..3600 {
            let a = k as f64 * std::f64::consts::PI / 3600.0;
            let (e, p) = ([a.cos(), a.sin()], [-a.sin(), a.cos()]);
            let span = |d: [f64; 2]| {
                let v: Vec<f64> = pts.iter().map(|q| q[0] * d[0] + q[1] * d[1]).collect();
                v.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - v.iter().cloned().fold(f64::INFINITY, f64::min)
            };
            brute = brute.min(span(e) * span(p));
        }
        let area = r.length * r.width;
        assert!(area <= brute + 1e-12, "{area} > {brute}");
        // And every point is inside it.
        let p = [-r.axis[1], r.axis[0]];
        for q in &pts {
            let d = [q[0] - r.center[0], q[1] - r.center[1]];
            assert!((d[0] * r.axis[0] + d[1] * r.axis[1]).abs() <= r.length / 2.0 + 1e-9);
            assert!((d[0] * p[0] + d[1] * p[1]).abs() <= r.width / 2.0 + 1e-9);
        }
    }

    #[test]
    fn hull_drops_interior_and_collinear_points() {
        let pts = [[0.0, 0.0], [2.0, 0.0], [1.0, 0.0], [2.0, 2.0], [0.0, 2.0], [1.0, 1.0], [1.0, 2.0]];
        let h = convex_hull(&pts);
        assert_eq!(h, vec![[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]);
        assert!(min_area_rect(&[]).is_none());
        let line = min_area_rect(&[[0.0, 0.0], [3.0, 4.0]]).unwrap();
        assert!((line.length - 5.0).abs() < 1e-12 && line.width.abs() < 1e-12, "{line:?}");
    }
}

//! An object's gravity-aligned size measured on its fused geometry: the height of its top
//! above its fused support plane and the minimum-area rectangle of its points projected onto
//! that plane (seg3d-lift's [`min_area_rect`]), read as width x height x depth by the class's
//! [`ShapeHint`] as single frames are. The uncertainty combines the spread of the views'
//! single-frame sizes, shrinking as `1 / sqrt(views)`, with the voxel's resolution.

use nalgebra::Vector3;
use seg3d_lift::{MeasuredSize, Obb, ShapeHint, convex_hull, min_area_rect};
use serde::{Deserialize, Serialize};

use crate::support_plane_sum::WorldPlane;

/// Points lower than this above the plane are the plane's (the surface the object stands on,
/// where a mask bled onto it), not the object's footprint, metres.
const FOOTPRINT_MIN_HEIGHT_M: f64 = 0.004;

/// The standard deviation of a fused size that more views do not reduce, in voxels. Calibrated
/// on held-out sequences with true masks and sensor noise (seed 9100 of benches/map_figures.py;
/// its figures come from other seeds): their fused sizes' p90 error was 2.4 mm = 1.645 x 0.75
/// x 2 mm.
const RESOLUTION_VOXELS: f64 = 0.75;

/// z of the 90 % two-sided interval of a normal distribution.
const Z90: f64 = 1.645;

/// A fused size: width x height x depth with a 90 % interval each.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FusedSize {
    /// Width, height, depth, millimetres (as [`seg3d_lift::MeasuredSize::whd_mm`]).
    pub whd_mm: [f64; 3],
    /// Half-width of the nominal 90 % interval of each, millimetres.
    pub uncertainty_mm: [f64; 3],
    /// The views together may not cover the object: each size may be too small.
    pub lower_bound: bool,
    /// Views fused.
    pub views: u32,
    /// The footprint rectangle on the plane, world frame: centre (on the plane), the length
    /// and width axes, metres.
    #[serde(with = "seg3d_core::vec3_serde::rows3")]
    pub frame: [Vector3<f64>; 3],
    /// The plane's upward normal, world frame.
    #[serde(with = "seg3d_core::vec3_serde")]
    pub up: Vector3<f64>,
    /// Footprint length and width and the height, metres.
    pub lwh_m: [f64; 3],
}

impl FusedSize {
    /// The box the size spans, standing on the plane: axes length, width, up; world frame.
    pub fn support_box(&self) -> Obb {
        let [center, length_axis, width_axis] = self.frame;
        let [l, w, h] = self.lwh_m;
        Obb {
            center: center + self.up * (h / 2.0),
            axes: [length_axis, width_axis, self.up],
            extents: Vector3::new(l, w, h),
        }
    }

    /// As seg3d-lift's measured size (what the viewer's label shows).
    pub fn measured(&self) -> MeasuredSize {
        MeasuredSize {
            whd_mm: self.whd_mm,
            uncertainty_mm: self.uncertainty_mm,
            interval_level: None,
            lower_bound: self.lower_bound,
        }
    }
}

/// The running spread of the views' single-frame sizes (Welford), per dimension.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ViewSpread {
    n: u32,
    mean: [f64; 3],
    m2: [f64; 3],
    stated: [f64; 3],
}

impl ViewSpread {
    /// Adds one view's width, height and depth with their stated uncertainties, millimetres.
    pub fn add(&mut self, whd_mm: [f64; 3], stated_mm: [f64; 3]) {
        self.n += 1;
        for i in 0..3 {
            let d = whd_mm[i] - self.mean[i];
            self.mean[i] += d / self.n as f64;
            self.m2[i] += d * (whd_mm[i] - self.mean[i]);
            self.stated[i] += stated_mm[i];
        }
    }

    /// Standard deviation of one view's size, millimetres: the sample's once three views are
    /// in, before that half the mean stated bound (single-frame bounds are about two
    /// standard deviations).
    fn sigma(&self, i: usize) -> Option<f64> {
        match self.n {
            0 => None,
            1 | 2 => Some(self.stated[i] / self.n as f64 / 2.0),
            n => Some((self.m2[i] / (n - 1) as f64).sqrt()),
        }
    }
}

/// What the size is measured from.
pub struct SizeInput<'a> {
    /// Occupied voxel means, world frame, metres.
    pub points: &'a [Vector3<f64>],
    /// The fused support plane.
    pub plane: WorldPlane,
    /// How the class is read.
    pub shape: ShapeHint,
    /// Voxel side, metres.
    pub voxel_m: f64,
    /// Views fused.
    pub views: u32,
    /// The views' single-frame sizes (those not flagged as lower bounds).
    pub spread: &'a ViewSpread,
    /// The views may not cover the object.
    pub lower_bound: bool,
}

/// Measures the fused size; `None` with fewer than 3 points above the plane.
pub fn measure(input: &SizeInput<'_>) -> Option<FusedSize> {
    let up = input.plane.normal;
    let heights: Vec<f64> = input.points.iter().map(|p| up.dot(p) + input.plane.offset_m).collect();
    let height = top(&heights);
    if height.is_nan() || height <= FOOTPRINT_MIN_HEIGHT_M {
        return None;
    }
    let (e1, e2) = plane_axes(&up);
    let flat: Vec<[f64; 2]> = input
        .points
        .iter()
        .zip(&heights)
        .filter(|(_, h)| **h > FOOTPRINT_MIN_HEIGHT_M)
        .map(|(p, _)| [e1.dot(p), e2.dot(p)])
        .collect();
    if flat.len() < 3 {
        return None;
    }
    let mut rect = min_area_rect(&convex_hull(&flat))?;
    trim(&mut rect, &flat);
    let (l, w) = (rect.length, rect.width);
    let whd_m = match input.shape {
        ShapeHint::BoxLike => [l, height, w],
        // A disc standing on its edge spans its diameter both along the footprint and up; the
        // height is the better measure (its extremes along the footprint hold few points).
        ShapeHint::Disc => [l.max(height), height, w],
        ShapeHint::UprightCylinder | ShapeHint::Sphere => [l, height, l],
    };
    let length_axis = e1 * rect.axis[0] + e2 * rect.axis[1];
    let on_plane = e1 * rect.center[0] + e2 * rect.center[1];
    let center = on_plane - up * (up.dot(&on_plane) + input.plane.offset_m);
    Some(FusedSize {
        whd_mm: whd_m.map(|x| x * 1e3),
        uncertainty_mm: uncertainty(input),
        lower_bound: input.lower_bound,
        views: input.views,
        frame: [center, length_axis, up.cross(&length_axis)],
        up,
        lwh_m: [l, w, height],
    })
}

/// The object's top: the `1 - TOP_TRIM` quantile of its points' heights.
fn top(heights: &[f64]) -> f64 {
    let mut v: Vec<f64> = heights.iter().copied().filter(|h| h.is_finite()).collect();
    if v.is_empty() {
        return f64::NEG_INFINITY;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * (1.0 - TOP_TRIM)).round() as usize]
}

/// Share of the footprint's points left out at each end of each side of the rectangle
/// (`trim`). Tuned on held-out sequences with true masks (benches/map_figures.py): 0.3 % left
/// widths 2-4 mm too large, 1 % about 1 mm.
const TRIM: f64 = 0.01;

/// Share of the points above the object's measured top (`top`): a box's top face holds many
/// points, a bottle's cap few, so less is left out than of the footprint.
const TOP_TRIM: f64 = 0.003;

/// Narrows the rectangle (kept on its axes) to the `TRIM` and `1 - TRIM` quantiles of the
/// points along each axis: the hull's extremes are the extremes of every voxel's noise, which
/// grow with the number of voxels on an edge; the quantiles do not.
fn trim(rect: &mut seg3d_lift::MinAreaRect, flat: &[[f64; 2]]) {
    let a = rect.axis;
    let along = |f: &dyn Fn(&[f64; 2]) -> f64| {
        let mut v: Vec<f64> = flat.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
        (at(TRIM), at(1.0 - TRIM))
    };
    let (s0, s1) = along(&|p| p[0] * a[0] + p[1] * a[1]);
    let (t0, t1) = along(&|p| -p[0] * a[1] + p[1] * a[0]);
    let (l, w) = (s1 - s0, t1 - t0);
    let (cs, ct) = ((s0 + s1) / 2.0, (t0 + t1) / 2.0);
    rect.center = [cs * a[0] - ct * a[1], cs * a[1] + ct * a[0]];
    if l >= w {
        (rect.length, rect.width) = (l, w);
    } else {
        (rect.length, rect.width, rect.axis) = (w, l, [-a[1], a[0]]);
    }
}

/// `Z90 * sqrt(s^2 / n + q^2)`: `s` one view's spread, `n` the views, `q` what fusing does
/// not average away: `RESOLUTION_VOXELS` voxels (the two edges' quantisation and the depth
/// noise's pull on the extremes).
fn uncertainty(input: &SizeInput<'_>) -> [f64; 3] {
    let q = input.voxel_m * 1e3 * RESOLUTION_VOXELS;
    let n = input.views.max(1) as f64;
    std::array::from_fn(|i| {
        let s = input.spread.sigma(i).unwrap_or(q * 3.0);
        Z90 * (s * s / n + q * q).sqrt()
    })
}

/// Two unit vectors spanning the plane with normal `up`.
pub fn plane_axes(up: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let seed = if up.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let e1 = (seed - up * up.dot(&seed)).normalize();
    (e1, up.cross(&e1))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The surface of an axis-aligned box `l x w x h` standing on z = 0 (top and four walls),
    /// sampled every `step` metres.
    fn box_surface(l: f64, w: f64, h: f64, step: f64) -> Vec<Vector3<f64>> {
        let mut pts = Vec::new();
        let n = |x: f64| (x / step).round() as i32;
        for i in 0..=n(l) {
            for j in 0..=n(w) {
                pts.push(Vector3::new(i as f64 * step - l / 2.0, j as f64 * step - w / 2.0, h));
            }
            for k in 0..=n(h) {
                pts.push(Vector3::new(i as f64 * step - l / 2.0, -w / 2.0, k as f64 * step));
                pts.push(Vector3::new(i as f64 * step - l / 2.0, w / 2.0, k as f64 * step));
            }
        }
        for j in 0..=n(w) {
            for k in 0..=n(h) {
                pts.push(Vector3::new(-l / 2.0, j as f64 * step - w / 2.0, k as f64 * step));
                pts.push(Vector3::new(l / 2.0, j as f64 * step - w / 2.0, k as f64 * step));
            }
        }
        pts
    }

    /// A box-like object's input on the plane z = 0 with 2 mm voxels.
    fn input<'a>(points: &'a [Vector3<f64>], spread: &'a ViewSpread, views: u32) -> SizeInput<'a> {
        let plane = WorldPlane { normal: Vector3::z(), offset_m: 0.0 };
        SizeInput { points, plane, shape: ShapeHint::BoxLike, voxel_m: 0.002, views, spread, lower_bound: false }
    }

    #[test]
    fn a_box_reads_as_its_length_height_and_width_and_table_points_are_not_its_footprint() {
        let mut pts = box_surface(0.20, 0.15, 0.03, 0.002);
        // A mask that bled onto the table: points on the plane beside the box.
        pts.extend((0..50).map(|i| Vector3::new(0.2, -0.1 + i as f64 * 0.004, 0.001)));
        let spread = ViewSpread::default();
        let input = input(&pts, &spread, 4);
        let s = measure(&input).unwrap();
        for (got, want) in s.whd_mm.iter().zip([200.0, 30.0, 150.0]) {
            assert!((got - want).abs() < 1e-6, "{:?}", s.whd_mm);
        }
        assert!(s.frame[0].norm() < 1e-9, "centred on the origin: {}", s.frame[0]);
        // A cup of the same footprint reads its diameter as width and depth.
        let s = measure(&SizeInput { shape: ShapeHint::UprightCylinder, ..input }).unwrap();
        assert!((s.whd_mm[2] - 200.0).abs() < 1e-6);
    }

    #[test]
    fn the_interval_shrinks_with_views_down_to_the_voxels_resolution() {
        let mut spread = ViewSpread::default();
        for (i, w) in [100.0, 102.0, 98.0, 101.0, 99.0].iter().enumerate() {
            spread.add([*w, 50.0 + i as f64 * 0.0, 20.0], [4.0; 3]);
        }
        let pts = box_surface(0.1, 0.02, 0.05, 0.002);
        let at = |views| measure(&input(&pts, &spread, views)).unwrap().uncertainty_mm[0];
        let s = (10.0f64 / 4.0).sqrt(); // sample sd of the five widths
        let q = 2.0 * RESOLUTION_VOXELS;
        assert!((at(5) - Z90 * (s * s / 5.0 + q * q).sqrt()).abs() < 1e-9);
        assert!(at(40) < at(10) && at(10) < at(5));
        assert!(at(100_000) >= Z90 * q && at(100_000) < Z90 * q * 1.01);
    }

    #[test]
    fn nothing_above_the_plane_has_no_size() {
        let pts = vec![Vector3::new(0.0, 0.0, 0.001); 10];
        let spread = ViewSpread::default();
        assert!(measure(&input(&pts, &spread, 1)).is_none());
    }
}

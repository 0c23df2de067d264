//! Diameters of round objects from their silhouette: the rays through the
//! outline are tangent to the object, so the angle they span and the range
//! to the object's axis give the radius, without lifting the outline to a
//! depth (at a round object's rim the surface grazes the ray and no depth
//! there is reliable).
//!
//! Geometry. A circle of radius `r` seen from a point at distance `D` from
//! its centre, in its plane: the two tangent rays make the half-angle `α`
//! with the line to the centre, and the tangent points, the centre and the
//! eye form right triangles, so `r = D sin α`. The visible surface point on
//! the line to the centre is `D - r` away, so with that range `d`,
//! `D = d / (1 - sin α)` and `r = d sin α / (1 - sin α)`. `d` enters only
//! through `sin α / (1 - sin α)` (0.04 for a 76 mm cup at 1 m): depth noise
//! barely matters, the angle does.
//!
//! - **Sphere** (ball): the silhouette is the tangent cone, axis through the
//!   centre, half-angle `α`. In gnomonic coordinates about its axis
//!   (`(r·e1, r·e2) / (r·a)` for a ray `r`) the cone is the circle of radius
//!   `tan α`. The axis is found by fitting a circle to the outline rays in
//!   those coordinates and moving the axis to its centre until it is
//!   centred; `tan α` is then the mean distance of the outline rays from it
//!   (every outline point votes, so localisation errors average). The
//!   centre's range `D` is the median over the object's points near the axis
//!   of the `D` that puts each on the sphere of radius `D sin α`.
//! - **Upright cylinder** (cup, bottle; a disc lying flat): every horizontal
//!   cross-section is a circle about the vertical axis `n` (the support
//!   plane's normal). Projected along `n` onto the horizontal plane through
//!   the eye, the object is a disc of radius `r` whose centre is `D⊥` from
//!   the eye; the outline rays' azimuths about `n` span exactly `2α` with
//!   `r = D⊥ sin α` (the extremes are the tangent rulings, the silhouette's
//!   sides). Every outline ray of a side lies on its ruling, so a side's
//!   azimuth is the median of the rays within a pixel of its outermost
//!   (`straight_edge`), not the outermost alone, which is the most outward
//!   of many quantised rows (a binary mask's diameter came out about a pixel
//!   too wide on every cup and bottle). `d` = the least horizontal range, along the bisecting azimuth,
//!   of the object's points within 2 px of that azimuth: the front ruling's
//!   `D⊥ - r` (a cap's front edge has the same range).
//! - **Disc standing on its edge** (a clock): its rim touches the support
//!   plane one diameter below its top, so the diameter is the height of its
//!   top above the plane, with that height's bounds; its footprint (the
//!   minimum-area rectangle of its points and outline on the plane) places
//!   its centre and axis. A disc stands when that height exceeds half the
//!   footprint's length; else it lies flat and is measured as an upright
//!   cylinder. The face's own width is not the measure: seen within some
//!   60° of edge-on the face is a sliver and a plane fitted to the points
//!   takes the rim, whose width is the thickness (a 228 mm clock was
//!   measured 45-80 mm so, or taken for lying flat where the fit took the
//!   rim's top, and 260 mm where the rim's side widened an oblique face).
//!
//! Uncertainty: each outline point's ray is also taken at its position moved
//! by its localisation along its normal; how much that moves the quantity
//! (tangent, azimuth, lifted position) is its pixel bound, combined as the
//! extremes or means are. Depth noise enters through `d` (or the face
//! plane's offset).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::size::uncertain_maximum::{Candidate, Extreme, extreme, straight_edge};

/// How a diameter was measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DiameterMethod {
    /// The tangent cone of a sphere.
    SphereCone,
    /// The tangent planes about the vertical axis (upright cylinder, disc lying flat).
    VerticalAxis,
    /// The height of the top of a disc standing on its edge.
    DiscHeight,
}

/// An outline ray and the same ray with the point moved by its localisation.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Ray {
    pub r: Vector3<f64>,
    pub moved: Vector3<f64>,
}

/// A diameter in metres with its uncertainty parts, before flags.
#[derive(Clone, Copy, Debug)]
pub(crate) struct DiameterFit {
    pub method: DiameterMethod,
    pub value: f64,
    pub pixel: f64,
    pub depth: f64,
    /// Sphere centre; axis point on the support plane; disc centre.
    pub center: Vector3<f64>,
    /// Cylinder/disc axis; for a sphere the direction from the camera to its centre.
    pub axis: Vector3<f64>,
    /// The top's height above the support plane from the fitted shape (a
    /// sphere: centre height + radius), with its pixel and depth bounds;
    /// `None` where the object's points give the top.
    pub height: Option<(f64, f64, f64)>,
}

fn basis(a: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let x = Vector3::x();
    let e1 = x - a * a.dot(&x);
    let e1 = if e1.norm() > 1e-6 { e1.normalize() } else { (Vector3::y() - a * a.y).normalize() };
    (e1, a.cross(&e1))
}

/// Algebraic (Kåsa) circle fit: centre and radius.
fn circle_fit(g: &[[f64; 2]]) -> Option<([f64; 2], f64)> {
    // Minimise sum (x² + y² + D x + E y + F)².
    let mut m = nalgebra::Matrix3::<f64>::zeros();
    let mut b = Vector3::zeros();
    for p in g {
        let row = Vector3::new(p[0], p[1], 1.0);
        let rhs = -(p[0] * p[0] + p[1] * p[1]);
        m += row * row.transpose();
        b += row * rhs;
    }
    let s = m.lu().solve(&b)?;
    let c = [-s[0] / 2.0, -s[1] / 2.0];
    let r2 = c[0] * c[0] + c[1] * c[1] - s[2];
    (r2 > 0.0).then(|| (c, r2.sqrt()))
}

/// Sphere. `points` are the object's points (as measured, not smoothed:
/// smoothing a curved cap moves it) with the standard error of their depth;
/// `n`, `offset` the support plane.
pub(crate) fn sphere(
    rays: &[Ray],
    n: &Vector3<f64>,
    offset: f64,
    points: &[(Vector3<f64>, f64)],
) -> Option<DiameterFit> {
    if rays.len() < 8 {
        return None;
    }
    let mut a = rays.iter().map(|r| r.r).sum::<Vector3<f64>>().normalize();
    let gnomonic = |a: &Vector3<f64>, e1: &Vector3<f64>, e2: &Vector3<f64>, r: &Vector3<f64>| {
        let t = r.dot(a);
        [r.dot(e1) / t, r.dot(e2) / t]
    };
    for _ in 0..50 {
        let (e1, e2) = basis(&a);
        let g: Vec<[f64; 2]> = rays.iter().map(|r| gnomonic(&a, &e1, &e2, &r.r)).collect();
        let (c, _) = circle_fit(&g)?;
        a = (a + e1 * c[0] + e2 * c[1]).normalize();
        if c[0].hypot(c[1]) < 1e-13 {
            break;
        }
    }
    let (e1, e2) = basis(&a);
    let count = rays.len() as f64;
    let (mut rho, mut bound) = (0.0, 0.0);
    for r in rays {
        let g = gnomonic(&a, &e1, &e2, &r.r);
        let gm = gnomonic(&a, &e1, &e2, &r.moved);
        let (d, dm) = (g[0].hypot(g[1]), gm[0].hypot(gm[1]));
        rho += d / count;
        bound += (dm - d).abs() / count;
    }
    let s = rho / (1.0 + rho * rho).sqrt();
    // Range to the centre: a point x on the sphere satisfies
    // |x|² - 2 D (a.x) + D² cos²α = 0 (with r = D sin α); the root for the
    // near side is D = (a.x + sqrt((a.x)² - cos²α |x|²)) / cos²α. Each point
    // within half the cone's angle of the axis (well away from the grazing
    // rim) gives one; their median is D.
    let c2 = 1.0 - s * s;
    let cos_half = (rho / 2.0).atan().cos();
    let mut ds = Vec::new();
    let mut sig = Vec::new();
    for (x, sz) in points {
        let ax = a.dot(x);
        let norm = x.norm();
        if ax < cos_half * norm {
            continue;
        }
        let disc = ax * ax - c2 * norm * norm;
        if disc >= 0.0 {
            ds.push((ax + disc.sqrt()) / c2);
            sig.push(sz * norm / x.z);
        }
    }
    if ds.len() < 5 {
        return None;
    }
    ds.sort_by(f64::total_cmp);
    sig.sort_by(f64::total_cmp);
    let dist = ds[ds.len() / 2];
    // At the cap a range error moves D by 1 / (1 - s); the median of N
    // normal values has standard error sqrt(pi / 2) sigma / sqrt(N).
    let sigma_dist = (std::f64::consts::PI / 2.0).sqrt() * sig[sig.len() / 2] / (1.0 - s) / (ds.len() as f64).sqrt();
    let (d, sigma_d) = (dist * (1.0 - s), sigma_dist * (1.0 - s));
    let value = 2.0 * d * s / (1.0 - s);
    let d_rho = 2.0 * d * (1.0 + rho * rho).powf(-1.5) / (1.0 - s).powi(2);
    let (pixel, depth) = (d_rho * bound, 2.0 * s / (1.0 - s) * 3.0 * sigma_d);
    // Top: h = D (n . a) + offset + r with D = d / (1 - s), r = d s / (1 - s).
    // In s both D and r move by d / (1 - s)^2 ds, the diameter by twice that,
    // so h moves by (1 + n . a) / 2 of the diameter's move; in d by (n . a + s) / (1 - s).
    let na = n.dot(&a);
    let center = a * (d / (1.0 - s));
    let top = n.dot(&center) + offset + value / 2.0;
    let height = Some((top, (1.0 + na).abs() / 2.0 * pixel, ((na + s) / (1.0 - s)).abs() * 3.0 * sigma_d));
    Some(DiameterFit { method: DiameterMethod::SphereCone, value, pixel, depth, center, axis: a, height })
}

/// Upright cylinder about the support normal `n` (plane `n·x + offset = 0`).
/// `points` are the object's (smoothed) points with their depth standard
/// errors; `band` is the lateral half-width, metres per metre of range, of the
/// strip about the bisecting azimuth whose points give the front range;
/// `pixel_angle` the angle of a pixel (radians, `1 / f`), how far below a side's
/// outermost ray the rays of that side are taken.
pub(crate) fn vertical_axis(
    rays: &[Ray],
    n: &Vector3<f64>,
    offset: f64,
    points: &[(Vector3<f64>, f64)],
    band: f64,
    pixel_angle: f64,
) -> Option<DiameterFit> {
    if rays.len() < 4 {
        return None;
    }
    let horizontal = |r: &Vector3<f64>| r - n * n.dot(r);
    let e1 = rays.iter().map(|r| horizontal(&r.r)).sum::<Vector3<f64>>();
    if e1.norm() < 1e-9 {
        return None; // looking straight down the axis
    }
    let e1 = e1.normalize();
    let e2 = n.cross(&e1);
    let azimuth = |r: &Vector3<f64>| {
        let h = horizontal(r);
        h.dot(&e2).atan2(h.dot(&e1))
    };
    let cand = |sign: f64| -> Vec<Candidate> {
        rays.iter()
            .map(|r| {
                let (p, pm) = (azimuth(&r.r), azimuth(&r.moved));
                Candidate { value: sign * p, pixel: (pm - p).abs(), sigma: 0.0 }
            })
            .collect()
    };
    // Each side is a tangent ruling: every outline ray of it has its azimuth (see `straight_edge`).
    let side = |sign: f64| {
        let c = cand(sign);
        extreme(&c).map(|top| straight_edge(&top, c.iter().map(|c| c.value), pixel_angle))
    };
    let (hi, lo) = (side(1.0)?, side(-1.0)?);
    let alpha = (hi.value + lo.value) / 2.0;
    let mid = (hi.value - lo.value) / 2.0;
    let b = e1 * mid.cos() + e2 * mid.sin();
    let lateral = n.cross(&b);
    // Front range: least range along b among points within the band about the bisector.
    let front: Vec<Candidate> = points
        .iter()
        .filter(|(x, _)| x.dot(&lateral).abs() <= band * x.dot(&b).max(0.0))
        .map(|(x, sz)| Candidate { value: -x.dot(&b), pixel: 0.0, sigma: sz * (x.dot(&b) / x.z).abs() })
        .collect();
    let Extreme { value: neg_d, noise: d_noise, .. } = extreme(&front)?;
    let d = -neg_d;
    let s = alpha.sin();
    if !(s > 0.0 && s < 1.0 && d > 0.0) {
        return None;
    }
    let value = 2.0 * d * s / (1.0 - s);
    // d value / d alpha = 2 d cos(alpha) / (1 - s)², and alpha moves by half of each extreme's bound.
    let d_alpha = 2.0 * d * alpha.cos() / (1.0 - s).powi(2);
    let dist = d / (1.0 - s);
    Some(DiameterFit {
        method: DiameterMethod::VerticalAxis,
        value,
        pixel: d_alpha * (hi.pixel + lo.pixel) / 2.0,
        depth: 2.0 * s / (1.0 - s) * d_noise,
        center: b * dist - n * offset,
        axis: *n,
        height: None,
    })
}

/// Disc standing on its edge, of the height `[value, pixel, depth]` (metres)
/// of its top above the support plane (upward normal `n`): that height is its
/// diameter. Its footprint's centre `base` (on the plane) and width direction
/// `axis` (across the face) place it.
pub(crate) fn standing_disc(
    base: Vector3<f64>,
    axis: Vector3<f64>,
    n: &Vector3<f64>,
    [value, pixel, depth]: [f64; 3],
) -> DiameterFit {
    DiameterFit {
        method: DiameterMethod::DiscHeight,
        value,
        pixel,
        depth,
        center: base + n * (value / 2.0),
        axis,
        height: None,
    }
}

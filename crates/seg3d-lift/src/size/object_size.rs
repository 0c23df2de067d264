//! Gravity-aligned object sizes on the support plane, each with what it
//! measures and an uncertainty.
//!
//! What is measured, for an object with points (after erosion and the depth
//! filter: those decide which depths are the object's) and an outline (from
//! the hole-filled mask *before* erosion, at sub-pixel precision where the
//! mask has probabilities, see [`trace_outline`](crate::trace_outline)):
//!
//! 1. The support plane ([`fit_support_plane`](crate::fit_support_plane)) from
//!    the background around the object; `n` its upward normal.
//! 2. Depth noise σ(z): [`SizeConfig::depth_noise`](crate::SizeConfig).
//! 3. The object's surface: the filtered points, plus the eroded-mask pixels
//!    the depth filter dropped that continue their surface (see
//!    `surface_continuity`: the far part of a face seen near grazing); each
//!    point's depth re-estimated from the local planar fit of Chebyshev
//!    radius `size.surface_fit_radius_px` around it (see `surface_depth`),
//!    or kept where that neighbourhood is not planar (a crease, a rim).
//! 4. The outline, lifted at the object's own surface depth: each outline
//!    point's ray is intersected with the local planar fit of the object's
//!    points within `erosion_px + surface_fit_radius_px + 1` px of it. It is
//!    lifted only when there is an object point within `erosion_px + 2` px
//!    (closer cannot be: erosion removed the band in between), the fit is
//!    planar, and the eroded band between agrees with the fitted plane
//!    (`band_agrees`: a face narrower than the erosion hides there). So a
//!    box's edges are lifted on the face they bound, exactly; a rim, where
//!    the surface grazes the ray and no plane extrapolates it, is not lifted.
//! 5. Sizes, by [`ShapeHint::for_class`]:
//!    - **height**: the largest `n·x + offset` over the points and (box-like
//!      objects and discs) the lifted outline; for a flat top (box-like, an
//!      upright cylinder, a disc lying flat) the median of those near the
//!      largest ([`straight_edge`]: the largest alone overshoots by the
//!      largest noise of many); for a sphere, the fitted sphere's top (centre
//!      height + radius: seen from low down, its top is in the eroded band);
//!    - **footprint** (box-like objects and a disc standing on its edge; a
//!      round object's is its diameter's circle): the minimum-area rectangle
//!      of the points and lifted outline projected onto the plane
//!      ([`min_area_rect`](crate::min_area_rect)), `length >= width`, each
//!      side the median of the lifted outline near its outermost candidate;
//!    - **diameter** (round classes): from the silhouette's tangent rays
//!      (see `diameter`).
//!
//! Uncertainty of each size (`uncertainty_mm = pixel_mm + depth_mm`):
//! - `pixel_mm`, outline localisation: each lifted outline point is lifted
//!   again at its position moved by its localisation (±0.5 px along its
//!   normal for a pixel edge, the slope-based bound for a probability
//!   crossing), and the move of the measured coordinate is its bound. This
//!   is the pixel size at that depth (`z/f` per px) times the localisation,
//!   times how the surface turns it into the coordinate (a footprint edge on
//!   a top face seen 30° from grazing moves 2x as far as the image point). A
//!   size spans two extremes, whose bounds add (see `extreme`): a binary mask
//!   gives up to 1 px on a size, never better in the worst case, because an
//!   axis-aligned edge anywhere between two pixel centres gives the same mask.
//!   A top sampled at pixel centres adds half the drop to its lower
//!   neighbours (a curved top may peak between samples).
//! - `depth_mm`, depth noise: each point's depth standard error (σ(z), times
//!   √leverage for a fitted one), moved along its ray, at `√(2 ln N) + 2`
//!   standard deviations for the extreme of `N` candidates, plus 3 standard
//!   errors of the support plane for the height.
//!
//! Noise-free, `pixel_mm` bounds the error; with noise the sum is a bound at
//! about two to three standard deviations. Neither covers a model error: a
//! class measured with the wrong shape hint, a mask that is not the object,
//! or a face narrower in the image than the erosion (it has no points; near
//! a silhouette vertex where two faces meet at a narrow angle, or a face
//! seen within a few degrees of grazing, the outline beside it is lifted on
//! the neighbouring face and the size can be off by up to `erosion_px + 1`
//! pixels on that face). A truncated or occluded object's sizes are lower
//! bounds: every estimate then says `lower_bound: true`.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::lifter::surface_depth::Samples;
use crate::size::depth_noise::NoiseModel;
use crate::size::diameter::{self, DiameterFit, DiameterMethod, Ray};
use crate::size::min_area_rect::min_area_rect;
use crate::size::outline::{Outline, OutlinePoint, OutlineSource};
use crate::size::plane_fit::PlaneFit;
use crate::size::shape_hint::ShapeHint;
use crate::size::size_config::SizeConfig;
use crate::size::size_error::SizeError;
use crate::size::support_plane::{self, SupportPlane};
use crate::size::uncertain_maximum::{Candidate, Extreme, extreme, straight_edge};
use crate::size::visibility::{MIN_OCCLUDED_POINTS, occluded_points};
use seg3d_core::Camera;

/// One measured size.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SizeEstimate {
    /// The size, millimetres.
    pub value_mm: f64,
    /// Bound on its error, millimetres: `pixel_mm + depth_mm`.
    pub uncertainty_mm: f64,
    /// The part from the outline's localisation in the image.
    pub pixel_mm: f64,
    /// The part from depth noise (and, for the height, the support plane).
    pub depth_mm: f64,
    /// The object is truncated or occluded: the true size may be larger.
    pub lower_bound: bool,
}

impl SizeEstimate {
    fn is_finite(&self) -> bool {
        self.value_mm.is_finite() && self.uncertainty_mm.is_finite()
    }

    fn new(value_m: f64, pixel_m: f64, depth_m: f64, lower_bound: bool) -> SizeEstimate {
        SizeEstimate {
            value_mm: value_m * 1e3,
            uncertainty_mm: (pixel_m + depth_m) * 1e3,
            pixel_mm: pixel_m * 1e3,
            depth_mm: depth_m * 1e3,
            lower_bound,
        }
    }
}

/// The footprint: the minimum-area rectangle of the object projected onto
/// its support plane.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Footprint {
    /// The longer side.
    pub length: SizeEstimate,
    /// The shorter side.
    pub width: SizeEstimate,
    /// Centre of the rectangle, on the plane, camera frame, metres.
    #[serde(with = "seg3d_core::vec3_serde")]
    pub center_m: Vector3<f64>,
    /// Unit direction of the length, in the plane.
    #[serde(with = "seg3d_core::vec3_serde")]
    pub length_axis: Vector3<f64>,
    /// Unit direction of the width, in the plane (`normal x length_axis`).
    #[serde(with = "seg3d_core::vec3_serde")]
    pub width_axis: Vector3<f64>,
    /// The corners, on the plane, counter-clockwise seen from above.
    #[serde(with = "seg3d_core::vec3_serde::rows4")]
    pub corners_m: [Vector3<f64>; 4],
}

/// The diameter of a round object.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Diameter {
    /// The diameter.
    pub value: SizeEstimate,
    /// How it was measured.
    pub method: DiameterMethod,
    /// The sphere's centre; the cylinder's axis on the support plane; the disc's centre. Camera frame, metres.
    #[serde(with = "seg3d_core::vec3_serde")]
    pub center_m: Vector3<f64>,
    /// The cylinder's or disc's axis; for a sphere the direction from the camera to its centre.
    #[serde(with = "seg3d_core::vec3_serde")]
    pub axis: Vector3<f64>,
}

/// Where σ(z) came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoiseSource {
    /// `size.depth_noise` gave it.
    Config,
    /// Estimated from the support plane's residuals.
    PlaneResiduals,
}

/// What the outline contributed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OutlineSummary {
    /// Outline points (one per boundary pixel edge).
    pub points: usize,
    /// Of those, placed on the probability map's 0.5 crossing.
    pub from_probability: usize,
    /// Of those, on the image border.
    pub on_image_border: usize,
    /// Lifted at the object's surface depth (the rest had no planar surface near them).
    pub lifted: usize,
    /// Median localisation, pixels.
    pub median_localisation_px: f64,
    /// Outline points with something nearer just outside (see `occluded`).
    pub occluded_points: usize,
}

/// An object's gravity-aligned size. Field names say what each number
/// measures; all sizes are in millimetres, positions in metres (camera frame).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectSize {
    /// The shape it was measured as ([`ShapeHint::for_class`] of the class name).
    pub shape: ShapeHint,
    /// Height of the object's top above the support plane.
    pub height: SizeEstimate,
    /// Footprint on the plane (box-like objects and discs standing on their edge).
    pub footprint: Option<Footprint>,
    /// Diameter (round classes).
    pub diameter: Option<Diameter>,
    /// The plane it stands on.
    pub support_plane: SupportPlane,
    /// The mask touches the image border: the object may continue beyond it.
    pub truncated: bool,
    /// Something nearer borders part of the outline: part of the object may be hidden.
    pub occluded: bool,
    /// `truncated || occluded`: every size is a lower bound.
    pub lower_bound: bool,
    /// One pixel at the object's median depth, millimetres (`z / fx`).
    pub pixel_size_mm: f64,
    /// σ(z) of the depth at the object's median depth, millimetres.
    pub depth_sigma_mm: f64,
    /// Where that σ came from.
    pub depth_sigma_source: NoiseSource,
    /// Object points the sizes were measured from: those the depth filter
    /// kept, and `reclaimed_points` more it had dropped that continue their
    /// surface (the far part of a face seen near grazing).
    pub surface_points: usize,
    /// Of `surface_points`, those taken back from the depth filter.
    pub reclaimed_points: usize,
    /// What the outline contributed.
    pub outline: OutlineSummary,
    /// With a size calibration ([`SizeConfig::calibration`]), what turns each stated bound
    /// into a calibrated interval: see [`ObjectSize::measured`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interval: Option<IntervalFactors>,
}

/// The calibrated interval of an object's width, height and depth: `factors[k]` times the
/// stated bound holds the true size with probability `level` on scenes like the calibration's
/// (`None` for a dimension the calibration has no factor for: that one keeps its bound).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct IntervalFactors {
    /// The calibrated share, e.g. 0.9.
    pub level: f64,
    /// Width, height, depth.
    pub factors: [Option<f64>; 3],
}

/// Everything [`measure_size`] needs about one instance.
pub(crate) struct SizeInput<'a> {
    pub camera: &'a Camera,
    pub config: &'a SizeConfig,
    pub erosion_px: u32,
    pub class_name: &'a str,
    pub outline: &'a Outline,
    pub samples: &'a Samples,
    pub ring: &'a [Vector3<f64>],
    pub median_depth: f64,
    /// The camera-frame point of a pixel with valid depth.
    pub point_at: &'a dyn Fn(u32, u32) -> Option<Vector3<f64>>,
    /// Whether a pixel belongs to another instance nearer than this one.
    pub nearer_instance: &'a dyn Fn(u32, u32) -> bool,
    /// How many of `samples` the depth filter had dropped (see `surface_continuity`).
    pub reclaimed: usize,
}

/// A point that may bound a size: position, its move under outline
/// localisation, and the standard error of its depth.
#[derive(Clone, Copy, Debug)]
struct Bounded {
    x: Vector3<f64>,
    moved: Vector3<f64>,
    sigma_z: f64,
}

impl Bounded {
    fn along(&self, dir: &Vector3<f64>, base: f64) -> Candidate {
        Candidate {
            value: dir.dot(&self.x) + base,
            pixel: dir.dot(&(self.moved - self.x)).abs(),
            sigma: self.sigma_z * (dir.dot(&self.x) / self.x.z).abs(),
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 { v[m] } else { (v[m - 1] + v[m]) / 2.0 }
}

/// Measures one object's size (see the module docs).
pub(crate) fn measure_size(input: &SizeInput<'_>) -> Result<ObjectSize, SizeError> {
    let cfg = input.config;
    let samples = input.samples;
    if samples.points.is_empty() {
        return Err(SizeError::NoPoints);
    }
    let shape = ShapeHint::for_class(input.class_name);
    let (plane, fit) = fit_plane(input)?;
    let (noise, depth_sigma_source) = depth_noise(input, &fit);
    let points = surface_points(samples, &noise, cfg.surface_fit_radius_px as f64);
    let outline = lift_outline(input, &noise);

    let truncated = input.outline.touches_border;
    let occluded_count = occluded_outline_points(input, &outline, &plane, &noise);
    let occluded = occluded_count >= MIN_OCCLUDED_POINTS;
    let lower_bound = truncated || occluded;

    // Candidates for the height and the footprint.
    let use_outline = matches!(shape, ShapeHint::BoxLike | ShapeHint::Disc);
    let candidates: Vec<Bounded> =
        if use_outline { points.iter().chain(&outline.lifted).copied().collect() } else { points.clone() };

    let Tops { highest, flat: flat_top, plane_term } = tops(&candidates, points.len(), samples, &fit, lower_bound)?;
    // The footprint: box-like objects and a disc standing on its edge (its length the
    // diameter's direction, its width the thickness); a disc lying flat or another round
    // object has its diameter's circle. A disc stands when its top is higher than half the
    // footprint's length (standing, the height is the diameter and the length at most that;
    // lying flat, the height is its thickness and the length its diameter).
    let rect = match shape {
        ShapeHint::BoxLike | ShapeHint::Disc => {
            footprint(&candidates, points.len(), &fit.normal, fit.offset, lower_bound)
        }
        _ => None,
    };
    let standing = rect.filter(|f| shape == ShapeHint::Disc && highest.value_mm > 0.5 * f.length.value_mm);
    // Flat tops: a box's (the shape box-like measures), a cylinder's rim or cap, a disc lying
    // flat; a standing disc's rim and a ball are round on top.
    let flat = match shape {
        ShapeHint::BoxLike | ShapeHint::UprightCylinder => true,
        ShapeHint::Disc => standing.is_none(),
        ShapeHint::Sphere => false,
    };
    let top = if flat { flat_top } else { highest };
    let fit_d = fit_diameter(shape, input, &noise, &points, &outline.rays, &fit, standing.map(|f| (f, top)));
    // A sphere's top is in the eroded band when seen from low down: the fitted sphere gives it.
    let height = match fit_d.and_then(|d| d.height) {
        Some((value, pixel, depth)) => SizeEstimate::new(value, pixel, depth + plane_term, lower_bound),
        None => top,
    };
    let footprint = if shape == ShapeHint::BoxLike { rect } else { standing };
    let diameter = fit_d.map(|d| Diameter {
        value: SizeEstimate::new(d.value, d.pixel, d.depth, lower_bound),
        method: d.method,
        center_m: d.center,
        axis: d.axis,
    });

    // Degenerate geometry (a plane through the camera, a silhouette of a
    // few pixels) must not put a NaN in the report: such a part is dropped.
    if !height.is_finite() {
        return Err(SizeError::Degenerate { what: "height".to_string() });
    }
    let footprint = footprint.filter(|f| f.length.is_finite() && f.width.is_finite());
    let diameter = diameter.filter(|d| d.value.is_finite() && d.center_m.iter().all(|c| c.is_finite()));
    Ok(ObjectSize {
        shape,
        height,
        footprint,
        diameter,
        support_plane: plane,
        truncated,
        occluded,
        lower_bound,
        pixel_size_mm: input.median_depth / input.camera.fx * 1e3,
        depth_sigma_mm: noise.sigma(input.median_depth) * 1e3,
        depth_sigma_source,
        surface_points: samples.points.len(),
        reclaimed_points: input.reclaimed,
        outline: outline_summary(input.outline, outline.lifted.len(), occluded_count),
        interval: cfg
            .calibration
            .as_ref()
            .map(|c| IntervalFactors { level: c.level, factors: c.factors(input.class_name) }),
    })
}

/// The support plane under the object; a known noisy sensor widens the
/// inlier distance to 3σ at the ring's median depth.
fn fit_plane(input: &SizeInput<'_>) -> Result<(SupportPlane, PlaneFit), SizeError> {
    let cfg = input.config;
    let ring_z = median(input.ring.iter().map(|p| p.z).collect());
    let step_at_1m = cfg.depth_noise.step_at_1m_m;
    let threshold = match cfg.depth_noise.sigma_at_1m_m {
        Some(at_1m) => cfg.plane_threshold_m.max(3.0 * NoiseModel { at_1m, step_at_1m }.sigma(ring_z)),
        None => cfg.plane_threshold_m,
    };
    support_plane::fit(input.ring, &input.samples.points, threshold, cfg)
}

/// Depth noise σ(z): the configured model, or else one estimated from the
/// support plane's residuals.
fn depth_noise(input: &SizeInput<'_>, fit: &PlaneFit) -> (NoiseModel, NoiseSource) {
    let cfg = input.config;
    let n = fit.normal;
    let step_at_1m = cfg.depth_noise.step_at_1m_m;
    match cfg.depth_noise.sigma_at_1m_m {
        Some(at_1m) => (NoiseModel { at_1m, step_at_1m }, NoiseSource::Config),
        None => {
            let inl = &fit.inliers;
            let gain =
                inl.iter().map(|&i| (n.dot(&(input.ring[i] / input.ring[i].z))).abs()).sum::<f64>() / inl.len() as f64;
            let z = median(inl.iter().map(|&i| input.ring[i].z).collect());
            // The residuals hold the quantisation's q²/12 too; σ is the rest.
            let q = step_at_1m * z * z;
            let sigma_z = if gain > 0.0 { ((fit.rms / gain).powi(2) - q * q / 12.0).max(0.0).sqrt() } else { 0.0 };
            let at_1m = if z > 0.0 { sigma_z / (z * z) } else { 0.0 };
            (NoiseModel { at_1m, step_at_1m }, NoiseSource::PlaneResiduals)
        }
    }
}

/// The object's points, each re-estimated by the local planar fit of radius
/// `r_fit` around it where that neighbourhood is planar.
fn surface_points(samples: &Samples, noise: &NoiseModel, r_fit: f64) -> Vec<Bounded> {
    samples
        .points
        .iter()
        .zip(&samples.pixels)
        .map(|(x, px)| {
            let s = noise.sigma(x.z);
            let (xn, yn) = (x.x / x.z, x.y / x.z);
            match samples.fit(px[0] as f64, px[1] as f64, r_fit) {
                Some(lp) if lp.is_planar(s) => match lp.z_at(xn, yn) {
                    Some(z) => {
                        let p = Vector3::new(xn * z, yn * z, z);
                        Bounded { x: p, moved: p, sigma_z: noise.fitted(z, lp.leverage(xn, yn)) }
                    }
                    None => Bounded { x: *x, moved: *x, sigma_z: s },
                },
                _ => Bounded { x: *x, moved: *x, sigma_z: s },
            }
        })
        .collect()
}

/// The outline's rays, and the outline lifted at the object's surface depth
/// (see the module docs, step 4).
struct LiftedOutline {
    /// The outline points the camera unprojects (the others are skipped).
    kept: Vec<OutlinePoint>,
    /// Their rays, through the point and through it moved by its localisation.
    rays: Vec<Ray>,
    /// Each kept point's surface depth: the local fit's where it was lifted,
    /// else the nearest object point's, if one is near.
    surface_z: Vec<Option<f64>>,
    /// The outline points lifted.
    lifted: Vec<Bounded>,
}

fn lift_outline(input: &SizeInput<'_>, noise: &NoiseModel) -> LiftedOutline {
    let samples = input.samples;
    let r_fit = input.config.surface_fit_radius_px as f64;
    let e = input.erosion_px as f64;
    let mut rays: Vec<Ray> = Vec::with_capacity(input.outline.points.len());
    let mut lifted: Vec<Bounded> = Vec::new();
    let mut surface_z: Vec<Option<f64>> = Vec::with_capacity(input.outline.points.len());
    let mut kept_points = Vec::with_capacity(input.outline.points.len());
    for p in &input.outline.points {
        let d = p.localisation_px;
        let (Some((xn, yn)), Some((xm, ym))) =
            (input.camera.normalized(p.u, p.v), input.camera.normalized(p.u + d * p.normal[0], p.v + d * p.normal[1]))
        else {
            continue;
        };
        kept_points.push(*p);
        let (r, rm) = (Vector3::new(xn, yn, 1.0), Vector3::new(xm, ym, 1.0));
        rays.push(Ray { r: r.normalize(), moved: rm.normalize() });
        let near = samples.nearest(p.u, p.v, e + 2.0);
        let mut z_here = near.map(|(k, _)| samples.points[k].z);
        if let Some((k, _)) = near {
            let s = noise.sigma(samples.points[k].z);
            if let Some(lp) = samples.fit(p.u, p.v, e + r_fit + 1.0).filter(|lp| lp.is_planar(s))
                && let (Some(z), Some(zm)) = (lp.z_at(xn, yn), lp.z_at(xm, ym))
                && band_agrees(p, input.erosion_px, &lp, s, input.point_at)
            {
                lifted.push(Bounded { x: r * z, moved: rm * zm, sigma_z: noise.fitted(z, lp.leverage(xn, yn)) });
                z_here = Some(z);
            }
        }
        surface_z.push(z_here);
    }
    LiftedOutline { kept: kept_points, rays, surface_z, lifted }
}

/// How many outline points another instance or the image border hides (see
/// `occluded_points`).
fn occluded_outline_points(
    input: &SizeInput<'_>,
    outline: &LiftedOutline,
    plane: &SupportPlane,
    noise: &NoiseModel,
) -> usize {
    let cfg = input.config;
    occluded_points(
        &outline.kept,
        &outline.surface_z,
        plane,
        |z| cfg.occlusion_margin_m + 3.0 * std::f64::consts::SQRT_2 * noise.sigma(z),
        (input.camera.width, input.camera.height),
        input.point_at,
        input.nearer_instance,
    )
}

/// The diameter of a round object from the silhouette's tangent `rays` (none
/// for a box-like one); a disc standing on its edge from its footprint and its
/// top's height (`standing`).
fn fit_diameter(
    shape: ShapeHint,
    input: &SizeInput<'_>,
    noise: &NoiseModel,
    points: &[Bounded],
    rays: &[Ray],
    fit: &PlaneFit,
    standing: Option<(Footprint, SizeEstimate)>,
) -> Option<DiameterFit> {
    let (n, offset) = (fit.normal, fit.offset);
    let smoothed: Vec<(Vector3<f64>, f64)> = points.iter().map(|b| (b.x, b.sigma_z)).collect();
    let band = 2.0 / input.camera.fx;
    let pixel_angle = 1.0 / input.camera.fx;
    match shape {
        ShapeHint::BoxLike => None,
        ShapeHint::Sphere => {
            let raw: Vec<(Vector3<f64>, f64)> = input.samples.points.iter().map(|x| (*x, noise.sigma(x.z))).collect();
            diameter::sphere(rays, &n, offset, &raw)
        }
        ShapeHint::UprightCylinder => diameter::vertical_axis(rays, &n, offset, &smoothed, band, pixel_angle),
        ShapeHint::Disc => match standing {
            Some((f, top)) => {
                let height_m = [top.value_mm, top.pixel_mm, top.depth_mm].map(|v| v * 1e-3);
                Some(diameter::standing_disc(f.center_m, f.width_axis, &n, height_m))
            }
            None => diameter::vertical_axis(rays, &n, offset, &smoothed, band, pixel_angle),
        },
    }
}

/// The heights above the support plane of the object's top from `candidates` (the first
/// `surface` of them the object's points, in `samples` order), each with the plane's own
/// uncertainty at its top point.
struct Tops {
    /// The highest candidate.
    highest: SizeEstimate,
    /// A flat top, which every candidate near the highest lies on: their median (see
    /// `straight_edge`; the highest alone overshoots by the largest noise of them).
    flat: SizeEstimate,
    /// The highest's plane term, metres (for a fitted shape's top, see [`measure_size`]).
    plane_term: f64,
}

fn tops(
    candidates: &[Bounded],
    surface: usize,
    samples: &Samples,
    fit: &PlaneFit,
    lower_bound: bool,
) -> Result<Tops, SizeError> {
    let (n, offset) = (fit.normal, fit.offset);
    let hc: Vec<Candidate> = candidates.iter().map(|c| c.along(&n, offset)).collect();
    let highest = extreme(&hc).ok_or(SizeError::NoPoints)?;
    let flat = straight_edge(&highest, hc.iter().map(|c| c.value), 2.0 * highest.pixel + 4.0 * hc[highest.index].sigma);
    let estimate = |e: Extreme| {
        let Extreme { value: h, pixel: h_pixel, noise: h_noise, index: top } = e;
        let sampling = if top < surface { top_sampling(samples, &hc, top, h) } else { 0.0 };
        let d = candidates[top].x - fit.centroid;
        let lateral = (d - n * n.dot(&d)).norm();
        let plane_term = 3.0 * (fit.offset_sigma + fit.tilt_sigma * lateral);
        (SizeEstimate::new(h, h_pixel + sampling, h_noise + plane_term, lower_bound), plane_term)
    };
    let ((highest, plane_term), (flat, _)) = (estimate(highest), estimate(flat));
    Ok(Tops { highest, flat, plane_term })
}

/// A top point samples a curved top at pixel centres; the top between them is
/// higher by at most half the drop to the lower neighbour along each image
/// axis (the tent, the sharpest concave top, attains it). `top` indexes the
/// object's points, `h` its height, `hc` every point's.
fn top_sampling(samples: &Samples, hc: &[Candidate], top: usize, h: f64) -> f64 {
    let [u, v] = samples.pixels[top];
    let h_at = |du: i64, dv: i64| {
        let (uu, vv) = (u as i64 + du, v as i64 + dv);
        (uu >= 0 && vv >= 0).then(|| samples.index_at(uu as u32, vv as u32)).flatten().map(|k| hc[k].value)
    };
    let drop = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) => (h - a.min(b)).max(0.0),
        (Some(x), None) | (None, Some(x)) => (h - x).max(0.0),
        (None, None) => 0.0,
    };
    (drop(h_at(-1, 0), h_at(1, 0)) + drop(h_at(0, -1), h_at(0, 1))) / 2.0
}

fn outline_summary(outline: &Outline, lifted: usize, occluded_points: usize) -> OutlineSummary {
    let outline_points = &outline.points;
    OutlineSummary {
        points: outline_points.len(),
        from_probability: outline_points.iter().filter(|p| p.source == OutlineSource::Probability).count(),
        on_image_border: outline_points.iter().filter(|p| p.source == OutlineSource::ImageBorder).count(),
        lifted,
        median_localisation_px: median(outline_points.iter().map(|p| p.localisation_px).collect()),
        occluded_points,
    }
}

/// Whether the eroded band between an outline point and the object's points
/// agrees with the plane fitted beyond it: each band pixel along the normal,
/// from the second inside the outline (the first may mix object and
/// background) to the last eroded one, within `3√2 σ + BAND_FLOOR_M` of the
/// plane where it has depth. A face narrower than the erosion (seen within a
/// few degrees of grazing) hides in the band; lifting the outline on the
/// neighbouring face's plane would put it where no surface is. The band's
/// depths only veto; they are never measured from.
fn band_agrees(
    p: &crate::size::outline::OutlinePoint,
    erosion_px: u32,
    plane: &crate::lifter::surface_depth::LocalPlane,
    sigma: f64,
    point_at: &dyn Fn(u32, u32) -> Option<Vector3<f64>>,
) -> bool {
    let tol = 3.0 * std::f64::consts::SQRT_2 * sigma + BAND_FLOOR_M;
    (BAND_FIRST..erosion_px as i64).all(|k| {
        let (u, v) = (p.inside[0] as i64 - k * p.normal[0] as i64, p.inside[1] as i64 - k * p.normal[1] as i64);
        if u < 0 || v < 0 {
            return true;
        }
        match point_at(u as u32, v as u32) {
            Some(x) => plane.z_at(x.x / x.z, x.y / x.z).is_some_and(|z| (z - x.z).abs() <= tol),
            None => true,
        }
    })
}

/// Depth disagreement, metres, beyond 3√2 σ(z) that vetoes lifting an outline
/// point across its eroded band: 0.5 mm, a hidden face 1 px wide seen at 30°
/// from grazing at 0.5 m already differs by more.
const BAND_FLOOR_M: f64 = 5e-4;
/// The first band pixel checked, counted inward from the outline's own
/// inside pixel (0): that one is not, because on a real sensor it mixes
/// object and background depth, and in an anti-aliased mask it may be a
/// pixel whose centre sees the background.
const BAND_FIRST: i64 = 1;

/// The footprint rectangle of `candidates` (the object's points, then from `surface` on its
/// lifted outline) on the plane `n·x + offset = 0`.
fn footprint(
    candidates: &[Bounded],
    surface: usize,
    n: &Vector3<f64>,
    offset: f64,
    lower_bound: bool,
) -> Option<Footprint> {
    let x = Vector3::x();
    let e1 = x - n * n.dot(&x);
    let e1 = if e1.norm() > 1e-6 { e1.normalize() } else { Vector3::y().cross(n).normalize() };
    let e2 = n.cross(&e1);
    let flat: Vec<[f64; 2]> = candidates.iter().map(|c| [e1.dot(&c.x), e2.dot(&c.x)]).collect();
    let rect = min_area_rect(&flat)?;
    let along = e1 * rect.axis[0] + e2 * rect.axis[1];
    let across = n.cross(&along);
    // Each side is a straight edge of the outline (a face's edge, or a vertical face whose
    // outline projects onto it): the median of the lifted outline's candidates within twice
    // the outermost's bounds of it, not the most outward of them (see `straight_edge`). A top
    // face's points near its far edge approach it continuously, so they are not taken; without
    // an outline point there, the outermost candidate.
    let side = |dir: &Vector3<f64>| {
        let c: Vec<Candidate> = candidates.iter().map(|c| c.along(dir, 0.0)).collect();
        let top = extreme(&c)?;
        let width = 2.0 * top.pixel + 4.0 * c[top.index].sigma;
        Some(straight_edge(&top, c[surface.min(c.len())..].iter().map(|e| e.value), width))
    };
    let (l_hi, l_lo, w_hi, w_lo) = (side(&along)?, side(&-along)?, side(&across)?, side(&-across)?);
    let on_plane = |p: [f64; 2]| e1 * p[0] + e2 * p[1] - n * offset;
    let corners = rect.corners().map(on_plane);
    Some(Footprint {
        length: SizeEstimate::new(
            l_hi.value + l_lo.value,
            l_hi.pixel + l_lo.pixel,
            l_hi.noise + l_lo.noise,
            lower_bound,
        ),
        width: SizeEstimate::new(
            w_hi.value + w_lo.value,
            w_hi.pixel + w_lo.pixel,
            w_hi.noise + w_lo.noise,
            lower_bound,
        ),
        center_m: on_plane(rect.center),
        length_axis: along,
        width_axis: across,
        corners_m: corners,
    })
}

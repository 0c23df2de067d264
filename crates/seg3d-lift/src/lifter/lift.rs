//! Lifting a frame: instance masks through the depth image to one cloud per
//! object and one for the background.

use serde::{Deserialize, Serialize};

use crate::config::LiftConfig;
use crate::error::Result;
use crate::lifter::mask_ops::{self, Rect};
use crate::lifter::measure::{Measurements, measure_points};
use crate::lifter::outlier_filter::DepthBand;
use crate::lifter::ray_table::RayTable;
use crate::lifter::surface_continuity::reclaim;
use crate::lifter::surface_depth::Samples;
use crate::size::depth_edges::pull_in_to_depth_edges;
use crate::size::object_size::{ObjectSize, SizeInput, measure_size};
use crate::size::outline::trace_window;
use crate::size::size_error::SizeError;
use seg3d_core::CoreError;
use seg3d_core::DepthImage;
use seg3d_core::Instance;
use seg3d_core::PointCloud;
use seg3d_core::RgbView;
use seg3d_core::{Camera, DepthKind};

/// What each step did to one instance's pixels. Always
/// `mask_pixels + filled_pixels - eroded_pixels - invalid_depth - outliers == points`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StepCounts {
    /// Pixels in the mask as given.
    pub mask_pixels: usize,
    /// Pixels added by filling holes inside the outer contour.
    pub filled_pixels: usize,
    /// Pixels removed by erosion.
    pub eroded_pixels: usize,
    /// Remaining pixels dropped for invalid depth (0, NaN, out of range, or
    /// outside the distortion model's valid field).
    pub invalid_depth: usize,
    /// Valid pixels dropped by the outlier filter.
    pub outliers: usize,
    /// Points kept.
    pub points: usize,
}

/// Why an instance has no points.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EmptyReason {
    /// The mask has no pixels.
    EmptyMask,
    /// Erosion removed every pixel (the mask is thinner than `2 * erosion_px + 1`).
    ErodedAway,
    /// No pixel under the mask has valid depth.
    NoValidDepth,
    /// The outlier filter dropped every point (only possible with a zero-width band).
    AllOutliers,
}

/// One instance after lifting.
#[derive(Clone, Debug)]
pub struct LiftedInstance {
    /// Position in the input slice.
    pub index: usize,
    /// Class label, as given.
    pub class_name: String,
    /// Detection score, as given.
    pub score: f32,
    /// The detector's 2D box, as given.
    pub bbox: Option<[f32; 4]>,
    /// The object's points, in row-major pixel order.
    pub cloud: PointCloud,
    /// What each step dropped.
    pub counts: StepCounts,
    /// The depth band the filter kept; `None` when no pixel had valid depth.
    pub band: Option<DepthBand>,
    /// Why the cloud is empty, if it is.
    pub empty: Option<EmptyReason>,
    /// Measurements of the visible surface; `None` for an empty instance.
    pub measurements: Option<Measurements>,
    /// Gravity-aligned size on the support plane ([`LiftConfig::size`]);
    /// `None` when size measurement is off or failed (then `size_error` says why).
    pub size: Option<ObjectSize>,
    /// Why `size` is `None` although size measurement is on.
    pub size_error: Option<SizeError>,
}

/// What happened to the pixels outside the instances.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct BackgroundCounts {
    /// All pixels of the frame.
    pub image_pixels: usize,
    /// Pixels covered by a (hole-filled, dilated) instance mask.
    pub masked_pixels: usize,
    /// Uncovered pixels without valid depth.
    pub invalid_depth: usize,
    /// Points in the background cloud.
    pub points: usize,
}

/// A lifted frame.
#[derive(Clone, Debug)]
pub struct LiftedFrame {
    /// One entry per input instance, in input order (empty ones included).
    pub instances: Vec<LiftedInstance>,
    /// Every valid pixel in no instance mask, in row-major pixel order.
    pub background: PointCloud,
    /// How the background was formed.
    pub background_counts: BackgroundCounts,
    /// The camera used.
    pub camera: Camera,
    /// The configuration used.
    pub config: LiftConfig,
    /// The depth kind used (config, else camera, else `z`).
    pub depth_kind: DepthKind,
}

/// Lifts frames for one camera and configuration, keeping the per-pixel ray
/// table and all working buffers between frames. Use this for video; use
/// [`lift_frame`] for a single frame.
#[derive(Debug)]
pub struct Lifter {
    camera: Camera,
    config: LiftConfig,
    kind: DepthKind,
    rays: RayTable,
    window: Vec<u8>,
    union: Vec<u8>,
    ops: mask_ops::Scratch,
    stack: Vec<u32>,
    cand_pixel: Vec<u32>,
    cand_z: Vec<f32>,
    scratch: Vec<f32>,
    /// Per instance of the frame being lifted: its window and hole-filled mask there.
    filled: Vec<Option<(Rect, Vec<u8>)>>,
}

impl Lifter {
    /// Validates the camera and configuration and precomputes the rays.
    pub fn new(camera: Camera, config: LiftConfig) -> Result<Lifter> {
        camera.validate()?;
        config.validate()?;
        let kind = config.depth_kind.or(camera.depth_kind).unwrap_or_default();
        let rays = RayTable::new(&camera);
        Ok(Lifter {
            camera,
            config,
            kind,
            rays,
            window: Vec::new(),
            union: Vec::new(),
            ops: mask_ops::Scratch::default(),
            stack: Vec::new(),
            cand_pixel: Vec::new(),
            cand_z: Vec::new(),
            scratch: Vec::new(),
            filled: Vec::new(),
        })
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The configuration.
    pub fn config(&self) -> &LiftConfig {
        &self.config
    }

    /// The depth kind in force.
    pub fn depth_kind(&self) -> DepthKind {
        self.kind
    }

    /// Lifts one frame. `depth` must have the camera's size; `color`, if
    /// given, and every instance mask must have the depth image's size.
    pub fn lift(
        &mut self,
        depth: &DepthImage,
        color: Option<RgbView<'_>>,
        instances: &[Instance],
    ) -> Result<LiftedFrame> {
        self.camera.check_size("the depth image", depth.width(), depth.height())?;
        let (w, h) = (depth.width(), depth.height());
        if let Some(c) = &color
            && (c.width(), c.height()) != (w, h)
        {
            return Err(CoreError::SizeMismatch {
                what: "the colour image".to_string(),
                found: (c.width(), c.height()),
                reference: "the depth image".to_string(),
                expected: (w, h),
                hint: "register the colour image to the depth camera so both have the same \
                       resolution"
                    .to_string(),
            }
            .into());
        }
        for (i, inst) in instances.iter().enumerate() {
            if (inst.mask.width(), inst.mask.height()) != (w, h) {
                return Err(CoreError::SizeMismatch {
                    what: format!("the mask of instance {i} ({})", inst.class_name),
                    found: (inst.mask.width(), inst.mask.height()),
                    reference: "the depth image".to_string(),
                    expected: (w, h),
                    hint: "resize masks to the depth image (segment the registered colour image)".to_string(),
                }
                .into());
            }
        }
        let n = w as usize * h as usize;
        self.union.clear();
        self.union.resize(n, 0);
        self.filled.clear();
        let mut lifted: Vec<LiftedInstance> =
            instances.iter().enumerate().map(|(i, inst)| self.lift_instance(i, inst, depth, color)).collect();
        let (background, background_counts) = self.background(depth, color);
        if self.config.size.enabled {
            for i in 0..lifted.len() {
                match self.measure_size(i, &lifted, &instances[i], depth) {
                    Ok(size) => lifted[i].size = Some(size),
                    Err(e) => lifted[i].size_error = Some(e),
                }
            }
        }
        Ok(LiftedFrame {
            instances: lifted,
            background,
            background_counts,
            camera: self.camera.clone(),
            config: self.config.clone(),
            depth_kind: self.kind,
        })
    }

    /// `z` for a stored depth `d` at pixel `(u, v)`, with the pixel's ray
    /// coordinates; NaN rays (undistortion failed) give NaN.
    #[inline(always)]
    fn z_of(&self, d: f32, u: usize, v: usize) -> (f32, f64, f64) {
        let (xn, yn) = self.rays.get(u, v);
        let z = match self.kind {
            DepthKind::Z => {
                if xn.is_nan() {
                    f32::NAN
                } else {
                    d
                }
            }
            DepthKind::Ray => (d as f64 / (1.0 + xn * xn + yn * yn).sqrt()) as f32,
        };
        (z, xn, yn)
    }

    fn lift_instance(
        &mut self,
        index: usize,
        inst: &Instance,
        depth: &DepthImage,
        color: Option<RgbView<'_>>,
    ) -> LiftedInstance {
        let (w, h) = (depth.width() as usize, depth.height() as usize);
        let mut counts = StepCounts::default();
        let mut out = LiftedInstance {
            index,
            class_name: inst.class_name.clone(),
            score: inst.score,
            bbox: inst.bbox,
            cloud: PointCloud::with_capacity(0, color.is_some()),
            counts,
            band: None,
            empty: Some(EmptyReason::EmptyMask),
            measurements: None,
            size: None,
            size_error: None,
        };
        self.filled.push(None);
        let mask = inst.mask.as_slice();
        let Some(rect) = mask_ops::bounding_rect(mask, w, h) else {
            return out;
        };
        let win = self.mask_window(index, mask, rect, w, h, &mut counts);
        self.candidates(win, depth, &mut counts);
        let remaining = counts.mask_pixels + counts.filled_pixels - counts.eroded_pixels;
        if remaining == 0 {
            out.counts = counts;
            out.empty = Some(EmptyReason::ErodedAway);
            return out;
        }
        let Some(band) = self.config.filter.band(&self.cand_z, &mut self.scratch) else {
            out.counts = counts;
            out.empty = Some(EmptyReason::NoValidDepth);
            return out;
        };
        let (cloud, kept) = self.cloud_in(&band, w, color);
        counts.points = kept;
        counts.outliers = self.cand_z.len() - kept;
        out.measurements = measure_points(cloud.points(), &mut self.scratch);
        out.empty = (kept == 0).then_some(EmptyReason::AllOutliers);
        out.cloud = cloud;
        out.counts = counts;
        out.band = Some(band);
        out
    }

    /// Copies the mask's bounding `rect`, padded, into `self.window`; fills
    /// its holes, adds it to the union of masks (and keeps the filled mask
    /// for sizes), then erodes it. The window, with its pixel counts.
    fn mask_window(
        &mut self,
        index: usize,
        mask: &[bool],
        rect: Rect,
        w: usize,
        h: usize,
        counts: &mut StepCounts,
    ) -> Rect {
        let erosion = self.config.erosion_px as usize;
        let win: Rect = rect.padded(erosion.max(1), w, h);
        let (ww, wh) = (win.width(), win.height());
        self.window.clear();
        self.window.resize(ww * wh, 0);
        for y in 0..wh {
            let src = &mask[(win.y0 + y) * w + win.x0..(win.y0 + y) * w + win.x1];
            for (dst, &b) in self.window[y * ww..(y + 1) * ww].iter_mut().zip(src) {
                *dst = b as u8;
            }
        }
        counts.mask_pixels = mask_ops::count_ones(&self.window);
        if self.config.fill_holes {
            counts.filled_pixels = mask_ops::fill_holes(&mut self.window, ww, wh, &mut self.stack);
        }
        for y in 0..wh {
            let row = &mut self.union[(win.y0 + y) * w + win.x0..(win.y0 + y) * w + win.x1];
            for (u, &b) in row.iter_mut().zip(&self.window[y * ww..(y + 1) * ww]) {
                *u |= b;
            }
        }
        if self.config.size.enabled {
            self.filled[index] = Some((win, self.window.clone()));
        }
        counts.eroded_pixels = mask_ops::erode(&mut self.window, ww, wh, erosion, &mut self.ops);
        win
    }

    /// The eroded window's pixels with valid depth, into `self.cand_pixel`
    /// (image index) and `self.cand_z`; the others counted as invalid.
    fn candidates(&mut self, win: Rect, depth: &DepthImage, counts: &mut StepCounts) {
        let w = depth.width() as usize;
        let (ww, wh) = (win.width(), win.height());
        let range = self.config.depth_range;
        let values = depth.as_slice();
        self.cand_pixel.clear();
        self.cand_z.clear();
        for y in 0..wh {
            let v = win.y0 + y;
            for x in 0..ww {
                if self.window[y * ww + x] == 0 {
                    continue;
                }
                let u = win.x0 + x;
                let i = v * w + u;
                let d = values[i];
                let z = if range.is_valid(d) { self.z_of(d, u, v).0 } else { f32::NAN };
                if z.is_nan() {
                    counts.invalid_depth += 1;
                } else {
                    self.cand_pixel.push(i as u32);
                    self.cand_z.push(z);
                }
            }
        }
    }

    /// The candidates within `band`, as a cloud, and how many they are.
    fn cloud_in(&self, band: &DepthBand, w: usize, color: Option<RgbView<'_>>) -> (PointCloud, usize) {
        let kept = self.cand_z.iter().filter(|&&z| band.contains(z)).count();
        let mut cloud = PointCloud::with_capacity(kept, color.is_some());
        for (&i, &z) in self.cand_pixel.iter().zip(&self.cand_z) {
            if !band.contains(z) {
                continue;
            }
            let i = i as usize;
            let (u, v) = (i % w, i / w);
            let (xn, yn) = self.rays.get(u, v);
            let zf = z as f64;
            cloud.push([(xn * zf) as f32, (yn * zf) as f32, z], color.map(|c| c.at(i)), [u as u32, v as u32]);
        }
        (cloud, kept)
    }

    /// The size of instance `i` (see [`ObjectSize`]), after the background
    /// has been taken (its dilated union of masks decides the ring).
    fn measure_size(
        &mut self,
        i: usize,
        lifted: &[LiftedInstance],
        inst: &Instance,
        depth: &DepthImage,
    ) -> std::result::Result<ObjectSize, SizeError> {
        let obj = &lifted[i];
        let (Some((win, filled)), Some(m)) = (&self.filled[i], &obj.measurements) else {
            return Err(SizeError::NoPoints);
        };
        let cfg = &self.config.size;
        let (w, h) = (depth.width() as usize, depth.height() as usize);
        let range = self.config.depth_range;
        let values = depth.as_slice();
        let (ring_win, ring_mask) = dilated_window(*win, filled, cfg.ring_px as usize, w, h, &mut self.ops);
        // The eroded mask again, as lift_instance made it.
        let mut eroded = filled.clone();
        mask_ops::erode(&mut eroded, win.width(), win.height(), self.config.erosion_px as usize, &mut self.ops);
        let point_at = |u: u32, v: u32| -> Option<nalgebra::Vector3<f64>> {
            let (u, v) = (u as usize, v as usize);
            if u >= w || v >= h {
                return None;
            }
            let d = values[v * w + u];
            if !range.is_valid(d) {
                return None;
            }
            let (z, xn, yn) = self.z_of(d, u, v);
            let z = z as f64;
            (!z.is_nan()).then(|| nalgebra::Vector3::new(xn * z, yn * z, z))
        };
        // The ring: within ring_px of the filled mask, outside every dilated mask.
        let mut ring = ring_points(ring_win, &ring_mask, &self.union, w, &point_at);
        // Only the ring near the object in 3D.
        let c = m.centroid;
        let radius = obj
            .cloud
            .points()
            .iter()
            .map(|p| (nalgebra::Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) - c).norm())
            .fold(0.0, f64::max);
        let reach = radius + cfg.ring_max_distance_m;
        ring.retain(|p| (p - c).norm() <= reach);
        let own_depth = m.median_depth_m;
        let nearer_instance = |u: u32, v: u32| -> bool {
            let (u, v) = (u as usize, v as usize);
            lifted.iter().zip(&self.filled).enumerate().any(|(j, (o, f))| {
                j != i
                    && o.measurements.is_some_and(|mj| mj.median_depth_m < own_depth)
                    && f.as_ref().is_some_and(|(r, buf)| {
                        (r.x0..r.x1).contains(&u)
                            && (r.y0..r.y1).contains(&v)
                            && buf[(v - r.y0) * r.width() + (u - r.x0)] != 0
                    })
            })
        };
        let mut outline = trace_window(filled, *win, w, h, inst.mask.probability(), cfg.probability_sigma);
        let z_at = |u: i64, v: i64| -> Option<f64> {
            (u >= 0 && v >= 0).then(|| point_at(u as u32, v as u32)).flatten().map(|x| x.z)
        };
        pull_in_to_depth_edges(&mut outline, z_at);
        // The pixels the depth filter dropped that continue the kept surface.
        let (mut pixels, mut points) =
            reclaim(*win, &eroded, obj.cloud.pixels(), obj.cloud.points(), self.camera.fx, &point_at);
        let reclaimed = pixels.len();
        pixels.extend_from_slice(obj.cloud.pixels());
        points.extend_from_slice(obj.cloud.points());
        let samples = Samples::new(*win, &points, &pixels);
        measure_size(&SizeInput {
            camera: &self.camera,
            config: cfg,
            erosion_px: self.config.erosion_px,
            class_name: &obj.class_name,
            outline: &outline,
            samples: &samples,
            ring: &ring,
            median_depth: own_depth,
            point_at: &point_at,
            nearer_instance: &nearer_instance,
            reclaimed,
        })
    }

    fn background(&mut self, depth: &DepthImage, color: Option<RgbView<'_>>) -> (PointCloud, BackgroundCounts) {
        let (w, h) = (depth.width() as usize, depth.height() as usize);
        mask_ops::dilate(&mut self.union, w, h, self.config.background_dilation_px as usize, &mut self.ops);
        let range = self.config.depth_range;
        let values = depth.as_slice();
        let mut counts = BackgroundCounts { image_pixels: w * h, ..Default::default() };
        let masked = mask_ops::count_ones(&self.union);
        counts.masked_pixels = masked;
        let mut cloud = PointCloud::with_capacity(w * h - masked, color.is_some());
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                if self.union[i] != 0 {
                    continue;
                }
                let d = values[i];
                if !range.is_valid(d) {
                    counts.invalid_depth += 1;
                    continue;
                }
                let (z, xn, yn) = self.z_of(d, u, v);
                if z.is_nan() {
                    counts.invalid_depth += 1;
                    continue;
                }
                let zf = z as f64;
                cloud.push([(xn * zf) as f32, (yn * zf) as f32, z], color.map(|c| c.at(i)), [u as u32, v as u32]);
            }
        }
        counts.points = cloud.len();
        (cloud, counts)
    }
}

/// Lifts one frame: see [`Lifter::lift`]. For a stream of frames from one
/// camera, keep a [`Lifter`] instead, which reuses its ray table and buffers.
pub fn lift_frame(
    camera: &Camera,
    depth: &DepthImage,
    color: Option<RgbView<'_>>,
    instances: &[Instance],
    config: &LiftConfig,
) -> Result<LiftedFrame> {
    Lifter::new(camera.clone(), config.clone())?.lift(depth, color, instances)
}

/// `win` padded by `pad` (within the `w` x `h` image), holding the mask
/// `filled` of `win` dilated by `pad`.
fn dilated_window(
    win: Rect,
    filled: &[u8],
    pad: usize,
    w: usize,
    h: usize,
    ops: &mut mask_ops::Scratch,
) -> (Rect, Vec<u8>) {
    let ring_win = Rect {
        x0: win.x0.saturating_sub(pad),
        y0: win.y0.saturating_sub(pad),
        x1: (win.x1 + pad).min(w),
        y1: (win.y1 + pad).min(h),
    };
    let (rw, rh) = (ring_win.width(), ring_win.height());
    let mut ring_mask = vec![0u8; rw * rh];
    for y in 0..win.height() {
        let dst = (win.y0 + y - ring_win.y0) * rw + (win.x0 - ring_win.x0);
        ring_mask[dst..dst + win.width()].copy_from_slice(&filled[y * win.width()..(y + 1) * win.width()]);
    }
    mask_ops::dilate(&mut ring_mask, rw, rh, pad, ops);
    (ring_win, ring_mask)
}

/// The points of the pixels of `ring_win` inside `ring_mask` and outside
/// `union` (a `w`-wide image) that have one.
fn ring_points(
    ring_win: Rect,
    ring_mask: &[u8],
    union: &[u8],
    w: usize,
    point_at: &impl Fn(u32, u32) -> Option<nalgebra::Vector3<f64>>,
) -> Vec<nalgebra::Vector3<f64>> {
    let (rw, rh) = (ring_win.width(), ring_win.height());
    let mut ring = Vec::new();
    for y in 0..rh {
        for x in 0..rw {
            let (u, v) = (ring_win.x0 + x, ring_win.y0 + y);
            if ring_mask[y * rw + x] != 0
                && union[v * w + u] == 0
                && let Some(p) = point_at(u as u32, v as u32)
            {
                ring.push(p);
            }
        }
    }
    ring
}

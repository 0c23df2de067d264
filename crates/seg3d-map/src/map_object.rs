//! One object of the map: its fused surface (a voxel grid sized to it), class evidence, how
//! often it was seen and expected, its support plane and the views' single-frame sizes.

use nalgebra::Vector3;
use seg3d_core::{PointCloud, RigidTransform};
use seg3d_lift::{LiftedInstance, ShapeHint};
use serde::{Deserialize, Serialize};

use crate::config::MapConfig;
use crate::fused_size::{self, FusedSize, SizeInput, ViewSpread, plane_axes};
use crate::support_plane_sum::{PlaneSum, WorldPlane};
use crate::voxel_grid::VoxelGrid;

/// Every this many views, an object's grid drops the voxels noise made ([`MapConfig::min_voxel_share`]).
const PRUNE_EVERY: u32 = 50;

/// Azimuth bins of the directions an object was seen from, around its plane's normal.
pub const DIRECTION_BINS: usize = 24;

/// Views after which the fused size is recorded in [`MapObject::size_history`].
pub const SIZE_MILESTONES: [u32; 10] = [1, 2, 3, 5, 10, 15, 20, 30, 40, 60];

/// The views' directions must span at least this many bins (of [`DIRECTION_BINS`]) for the
/// fused size of an object hidden in part in every view to count as whole: 120 degrees.
const COVERING_BINS: usize = DIRECTION_BINS / 3;

/// One object.
#[derive(Clone, Debug)]
pub struct MapObject {
    /// Stable id (never reused).
    pub id: u64,
    /// Sum of detection scores per class name.
    pub class_scores: Vec<(String, f64)>,
    /// Views that detected it.
    pub views: u32,
    /// Views that expected it visible but detected nothing there.
    pub missed: u32,
    /// First and last frame that detected it.
    pub first_frame: usize,
    /// See `first_frame`.
    pub last_frame: usize,
    /// Its fused surface.
    pub grid: VoxelGrid,
    /// Its fused support plane.
    pub plane: PlaneSum,
    /// The views' single-frame sizes that were not lower bounds.
    pub spread: ViewSpread,
    /// Views whose single-frame size was not a lower bound (the object whole in them).
    pub whole_views: u32,
    /// Directions seen from (camera minus object centre, around the plane's normal).
    pub directions: [u32; DIRECTION_BINS],
    /// The fused size after [`SIZE_MILESTONES`] views.
    pub size_history: Vec<FusedSize>,
    /// Ids of objects merged into this one.
    pub merged: Vec<u64>,
}

/// The evidence one view adds.
pub struct ViewEvidence<'a> {
    /// The frame's index.
    pub frame: usize,
    /// The lifted detection (camera-frame points and single-frame size).
    pub lifted: &'a LiftedInstance,
    /// The camera's pose.
    pub camera_to_world: &'a RigidTransform,
    /// Other classes the detector gave the same mask (lower-scored detections it overlaps),
    /// with their scores: class evidence too.
    pub alternatives: &'a [(String, f32)],
}

impl MapObject {
    /// A new object from its first view.
    pub fn new(id: u64, config: &MapConfig, view: &ViewEvidence<'_>) -> MapObject {
        let mut o = MapObject {
            id,
            class_scores: Vec::new(),
            views: 0,
            missed: 0,
            first_frame: view.frame,
            last_frame: view.frame,
            grid: VoxelGrid::new(config.voxel_m, config.max_voxels_per_object),
            plane: PlaneSum::default(),
            spread: ViewSpread::default(),
            whole_views: 0,
            directions: [0; DIRECTION_BINS],
            size_history: Vec::new(),
            merged: Vec::new(),
        };
        o.add_view(config, view);
        o
    }

    /// The most likely class.
    pub fn class_name(&self) -> &str {
        self.class_scores.iter().max_by(|a, b| a.1.total_cmp(&b.1)).map_or("", |c| c.0.as_str())
    }

    /// Class probabilities: each class's share of the score sum, largest first.
    pub fn class_probabilities(&self) -> Vec<(String, f64)> {
        let total: f64 = self.class_scores.iter().map(|c| c.1).sum();
        let mut p: Vec<_> =
            self.class_scores.iter().map(|(n, s)| (n.clone(), if total > 0.0 { s / total } else { 0.0 })).collect();
        p.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        p
    }

    /// The probability of class `name`.
    pub fn probability_of(&self, name: &str) -> f64 {
        let total: f64 = self.class_scores.iter().map(|c| c.1).sum();
        let s = self.class_scores.iter().find(|c| c.0 == name).map_or(0.0, |c| c.1);
        if total > 0.0 { s / total } else { 0.0 }
    }

    /// Existence: the share of the views expecting it that detected it.
    pub fn existence(&self) -> f64 {
        self.views as f64 / (self.views + self.missed).max(1) as f64
    }

    /// Views a voxel needs to count as the object's.
    pub fn voxel_views(&self, config: &MapConfig) -> u16 {
        let share = (config.min_voxel_share * self.views as f64).ceil() as u32;
        config.min_voxel_views.min(self.views).max(share).clamp(1, u16::MAX as u32) as u16
    }

    /// Drops voxels with under half the views' share `min_voxel_share` that no view has hit in
    /// the last `PRUNE_EVERY` views (noise beside the surface).
    fn prune_voxels(&mut self, config: &MapConfig, frame: usize) {
        let least = config.min_voxel_share / 2.0 * self.views as f64;
        let since = (frame as u32 + 1).saturating_sub(PRUNE_EVERY);
        self.grid.retain(|v| v.views as f64 >= least || v.last_view > since);
    }

    /// The occupied voxels' means, world frame.
    pub fn points(&self, config: &MapConfig) -> Vec<Vector3<f64>> {
        self.grid.occupied(self.voxel_views(config)).map(|(_, p, _)| p).collect()
    }

    /// The occupied voxels' keys and means, world frame.
    pub fn occupied(&self, config: &MapConfig) -> Vec<(crate::voxel_grid::VoxelKey, Vector3<f64>)> {
        self.grid.occupied(self.voxel_views(config)).map(|(k, p, _)| (k, p)).collect()
    }

    /// The occupied voxels as a coloured cloud, world frame.
    pub fn cloud(&self, config: &MapConfig) -> PointCloud {
        let mut cloud = PointCloud::with_capacity(self.grid.len(), true);
        for (_, p, c) in self.grid.occupied(self.voxel_views(config)) {
            cloud.push([p.x as f32, p.y as f32, p.z as f32], Some(c), [0, 0]);
        }
        cloud
    }

    /// Adds one view: its points into the grid, its class, plane, size and direction.
    pub fn add_view(&mut self, config: &MapConfig, view: &ViewEvidence<'_>) {
        let l = view.lifted;
        let t = view.camera_to_world;
        let colors = l.cloud.colors();
        let mut centre = Vector3::zeros();
        for (i, p) in l.cloud.points().iter().enumerate() {
            let w = t.apply_point(Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            centre += w;
            self.grid.add(&w, colors.map(|c| c[i]), view.frame as u32);
        }
        self.add_class(&l.class_name, l.score as f64);
        for (name, score) in view.alternatives {
            self.add_class(name, *score as f64);
        }
        if let Some(size) = &l.size {
            self.plane.add(&size.support_plane, t);
            // The single-frame bound, not a calibrated interval: the spread's first views take
            // half of it as one view's standard deviation.
            if let Some(m) = size.measured_bound().filter(|m| !m.lower_bound) {
                self.spread.add(m.whd_mm, m.uncertainty_mm);
                self.whole_views += 1;
            }
        }
        if !l.cloud.is_empty() {
            self.add_direction(t.translation() - centre / l.cloud.len() as f64);
        }
        self.views += 1;
        self.last_frame = view.frame;
        if self.views.is_multiple_of(PRUNE_EVERY) {
            self.prune_voxels(config, view.frame);
        }
        if SIZE_MILESTONES.contains(&self.views)
            && let Some(s) = self.size(config)
        {
            self.size_history.push(s);
        }
    }

    fn add_class(&mut self, name: &str, score: f64) {
        match self.class_scores.iter_mut().find(|c| c.0 == name) {
            Some(c) => c.1 += score,
            None => self.class_scores.push((name.to_string(), score)),
        }
    }

    fn add_direction(&mut self, towards_camera: Vector3<f64>) {
        let Some(plane) = self.plane.plane() else { return };
        let (e1, e2) = plane_axes(&plane.normal);
        let az = e2.dot(&towards_camera).atan2(e1.dot(&towards_camera));
        let bin = ((az / std::f64::consts::TAU + 0.5) * DIRECTION_BINS as f64) as usize % DIRECTION_BINS;
        self.directions[bin] += 1;
    }

    /// The longest run of azimuth bins between the two nearest seen directions' complement:
    /// how many bins of the circle the views span.
    pub fn covered_bins(&self) -> usize {
        let seen: Vec<usize> = (0..DIRECTION_BINS).filter(|&b| self.directions[b] > 0).collect();
        if seen.len() < 2 {
            return seen.len();
        }
        let largest_gap = seen
            .windows(2)
            .map(|w| w[1] - w[0])
            .chain([seen[0] + DIRECTION_BINS - seen[seen.len() - 1]])
            .max()
            .unwrap_or(0);
        DIRECTION_BINS - largest_gap + 1
    }

    /// The fused size now; `None` without a support plane or points above it.
    pub fn size(&self, config: &MapConfig) -> Option<FusedSize> {
        let plane: WorldPlane = self.plane.plane()?;
        let points = self.points(config);
        let lower_bound = self.whole_views == 0 && self.covered_bins() < COVERING_BINS;
        let input = SizeInput {
            points: &points,
            plane,
            shape: ShapeHint::for_class(self.class_name()),
            voxel_m: config.voxel_m,
            views: self.views,
            spread: &self.spread,
            lower_bound,
        };
        fused_size::measure(&input)
    }

    /// Takes in a duplicate: its voxels, classes, views, plane and sizes.
    pub fn absorb(&mut self, other: MapObject) {
        self.grid.absorb(other.grid);
        for (name, s) in other.class_scores {
            match self.class_scores.iter_mut().find(|c| c.0 == name) {
                Some(c) => c.1 += s,
                None => self.class_scores.push((name, s)),
            }
        }
        self.views += other.views;
        self.missed += other.missed;
        self.first_frame = self.first_frame.min(other.first_frame);
        self.last_frame = self.last_frame.max(other.last_frame);
        self.plane.absorb(&other.plane);
        self.whole_views += other.whole_views;
        for (a, b) in self.directions.iter_mut().zip(other.directions) {
            *a += b;
        }
        self.merged.push(other.id);
        self.merged.extend(other.merged);
    }
}

/// What `objects.json` says of one object.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectSummary {
    /// Stable id.
    pub id: u64,
    /// Most likely class.
    pub class_name: String,
    /// Class probabilities, largest first.
    pub class_probabilities: Vec<(String, f64)>,
    /// Views that detected it.
    pub views: u32,
    /// Views that expected it but did not detect it.
    pub missed: u32,
    /// `views / (views + missed)`.
    pub existence: f64,
    /// First frame that detected it.
    pub first_frame: usize,
    /// Last frame that detected it.
    pub last_frame: usize,
    /// Occupied voxels (points in its cloud).
    pub points: usize,
    /// Mean of its points, world frame, metres.
    #[serde(with = "seg3d_core::vec3_serde")]
    pub centroid_m: Vector3<f64>,
    /// Axis-aligned bounds of its points, world frame, metres: min then max.
    pub bounds_m: [[f64; 3]; 2],
    /// Its fused size; `None` without a support plane.
    pub size: Option<FusedSize>,
    /// The fused size after 1, 2, 3, 5, 10, ... views.
    pub size_history: Vec<FusedSize>,
    /// Ids merged into it.
    pub merged: Vec<u64>,
}

impl MapObject {
    /// Its summary.
    pub fn summary(&self, config: &MapConfig) -> ObjectSummary {
        let points = self.points(config);
        let n = points.len().max(1) as f64;
        let centroid = points.iter().sum::<Vector3<f64>>() / n;
        let lo = points.iter().fold(Vector3::repeat(f64::INFINITY), |a, p| a.inf(p));
        let hi = points.iter().fold(Vector3::repeat(f64::NEG_INFINITY), |a, p| a.sup(p));
        ObjectSummary {
            id: self.id,
            class_name: self.class_name().to_string(),
            class_probabilities: self.class_probabilities(),
            views: self.views,
            missed: self.missed,
            existence: self.existence(),
            first_frame: self.first_frame,
            last_frame: self.last_frame,
            points: points.len(),
            centroid_m: centroid,
            bounds_m: if points.is_empty() { [[0.0; 3]; 2] } else { [lo.into(), hi.into()] },
            size: self.size(config),
            size_history: self.size_history.clone(),
            merged: self.merged.clone(),
        }
    }
}

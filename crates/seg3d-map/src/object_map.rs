//! The object map: one frame at a time, detections are associated with the objects the map
//! already holds, fused into them or start new ones; objects expected but not detected lose
//! existence; duplicates merge. The background is fused into a coarse grid of its own.

use nalgebra::Vector3;
use seg3d_core::{Camera, DepthImage, DepthKind, Instance, PointCloud, RigidTransform};
use seg3d_lift::LiftedFrame;
use serde::{Deserialize, Serialize};

use crate::association::{Candidate, associate};
use crate::config::MapConfig;
use crate::error::{MapError, Result};
use crate::map_object::{MapObject, ObjectSummary, ViewEvidence};
use crate::merging::merge_duplicates;
use crate::rendering::{Cells, View, iou, render};
use crate::voxel_grid::{KeyMap, VoxelGrid, VoxelKey};

/// Background pixels fused: one in this many along each image axis (the background grid's
/// voxels are far larger than a pixel's footprint).
const BACKGROUND_STRIDE: u32 = 4;

/// Per detection, the classes and scores of the left-out detections whose mask it overlaps
/// most (by at least `max_overlap`): the detector's other guesses for the same object.
fn alternatives_of(
    instances: &[Instance],
    cells: &[Vec<u32>],
    ignored: &[usize],
    max_overlap: f64,
) -> Vec<Vec<(String, f32)>> {
    let mut out = vec![Vec::new(); instances.len()];
    for &d in ignored {
        let best = (0..instances.len())
            .filter(|k| !ignored.contains(k))
            .map(|k| (k, iou(&cells[k], &cells[d])))
            .max_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((k, _)) = best.filter(|b| b.1 >= max_overlap) {
            out[k].push((instances[d].class_name.clone(), instances[d].score));
        }
    }
    out
}

/// The rendering for association projects one point per block of this many voxels a side
/// (their mean): cells are several pixels wide, so finer points only cost time.
const RENDER_COARSENING: i32 = 4;

/// The means of `points` (with their voxel keys) per block of `n` voxels a side.
fn coarse_means(points: &[(VoxelKey, Vector3<f64>)], n: i32) -> Vec<Vector3<f64>> {
    let mut sums: KeyMap<(Vector3<f64>, u32)> = KeyMap::default();
    for (k, p) in points {
        let e = sums.entry(k.map(|x| x.div_euclid(n))).or_insert((Vector3::zeros(), 0));
        e.0 += p;
        e.1 += 1;
    }
    sums.into_values().map(|(s, c)| s / c as f64).collect()
}

/// A miss is counted only where the mask is absent this many pixels around the voxel's pixel
/// too: an outline a pixel or two off is not evidence against a voxel.
const MISS_MARGIN_PX: i64 = 3;

/// A voxel seen outside the mask counts as seen when the frame's depth is within this of it.
const MISS_DEPTH_M: f64 = 0.01;

/// One frame for the map.
pub struct MapFrame<'a> {
    /// Its index in the sequence (frames come in increasing order).
    pub index: usize,
    /// Intrinsics.
    pub camera: &'a Camera,
    /// Depth, metres.
    pub depth: &'a DepthImage,
    /// Its kind.
    pub depth_kind: DepthKind,
    /// The camera's pose in the world frame.
    pub camera_to_world: &'a RigidTransform,
    /// The detections, masks the frame's size.
    pub instances: &'a [Instance],
    /// The same detections lifted (same order), with the background.
    pub lifted: &'a LiftedFrame,
}

/// What one frame did to the map.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameAssociation {
    /// The frame's index.
    pub frame: usize,
    /// Per detection, in order: the object it was fused into (`None`: it had no points).
    pub object_ids: Vec<Option<u64>>,
    /// Per detection: the IoU of its match (`None`: it started an object, had no points or was
    /// left out).
    pub ious: Vec<Option<f64>>,
    /// Detections left out: below `min_score`, or the same object as a higher-scoring one.
    pub ignored: Vec<usize>,
    /// Objects it started.
    pub created: Vec<u64>,
    /// Objects expected visible that nothing detected.
    pub missed: Vec<u64>,
    /// Objects removed for lack of existence.
    pub removed: Vec<u64>,
    /// Duplicates merged: `(absorbed, into)`.
    pub merged: Vec<(u64, u64)>,
}

/// The map.
#[derive(Clone, Debug)]
pub struct ObjectMap {
    config: MapConfig,
    objects: Vec<MapObject>,
    next_id: u64,
    background: VoxelGrid,
    frames: usize,
}

impl ObjectMap {
    /// An empty map.
    pub fn new(config: MapConfig) -> Result<ObjectMap> {
        config.validate()?;
        let background = VoxelGrid::new(config.background_voxel_m, config.max_background_voxels);
        Ok(ObjectMap { config, objects: Vec::new(), next_id: 1, background, frames: 0 })
    }

    /// Its configuration.
    pub fn config(&self) -> &MapConfig {
        &self.config
    }

    /// The objects it holds (those below `min_views` included), oldest first.
    pub fn objects(&self) -> &[MapObject] {
        &self.objects
    }

    /// Frames integrated.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The objects reported: seen in at least `min_views` views.
    pub fn reported(&self) -> impl Iterator<Item = &MapObject> {
        self.objects.iter().filter(|o| o.views >= self.config.min_views)
    }

    /// Summaries of the reported objects.
    pub fn summaries(&self) -> Vec<ObjectSummary> {
        self.reported().map(|o| o.summary(&self.config)).collect()
    }

    /// The fused background, world frame, coloured.
    pub fn background_cloud(&self) -> PointCloud {
        let mut cloud = PointCloud::with_capacity(self.background.len(), true);
        for (_, p, c) in self.background.occupied(1) {
            cloud.push([p.x as f32, p.y as f32, p.z as f32], Some(c), [0, 0]);
        }
        cloud
    }

    /// Heap bytes held by the objects' and the background's grids.
    pub fn memory_bytes(&self) -> usize {
        self.background.memory_bytes() + self.objects.iter().map(|o| o.grid.memory_bytes()).sum::<usize>()
    }

    /// Integrates one frame.
    pub fn integrate(&mut self, f: &MapFrame<'_>) -> Result<FrameAssociation> {
        check_frame(f)?;
        let world_to_camera = f.camera_to_world.inverse();
        let view = View {
            camera: f.camera,
            depth: f.depth,
            depth_kind: f.depth_kind,
            world_to_camera: &world_to_camera,
            depth_tolerance_m: self.config.depth_tolerance_m,
        };
        let cells = Cells::new(f.camera.width, f.camera.height, self.config.render_cell_px);
        let occupied: Vec<Vec<(VoxelKey, Vector3<f64>)>> =
            self.objects.iter().map(|o| o.occupied(&self.config)).collect();
        let coarse: Vec<Vec<Vector3<f64>>> = occupied.iter().map(|v| coarse_means(v, RENDER_COARSENING)).collect();
        let renders = render(&coarse, self.config.voxel_m * RENDER_COARSENING as f64, &view, &cells);
        let det_cells: Vec<Vec<u32>> = f.instances.iter().map(|i| cells.of_mask(&i.mask, i.bbox)).collect();
        let ignored = self.left_out(f.instances, &det_cells);
        let kept: Vec<usize> = (0..f.instances.len()).filter(|d| !ignored.contains(d)).collect();
        let alternatives = alternatives_of(f.instances, &det_cells, &ignored, self.config.max_mask_overlap);
        let cands: Vec<Candidate<'_>> = kept
            .iter()
            .map(|&d| Candidate {
                class_name: &f.instances[d].class_name,
                alternatives: &alternatives[d],
                cells: &det_cells[d],
            })
            .collect();
        let mut matches = vec![None; f.instances.len()];
        for (&d, m) in kept.iter().zip(associate(&cands, &self.objects, &renders, &self.config)) {
            matches[d] = m;
        }
        let mut out = FrameAssociation { frame: f.index, ignored, ..FrameAssociation::default() };
        let mut matched = vec![false; self.objects.len()];
        for (d, m) in matches.iter().enumerate() {
            if out.ignored.contains(&d) {
                out.object_ids.push(None);
                out.ious.push(None);
                continue;
            }
            let seen = m.map(|(o, _)| occupied[o].as_slice()).unwrap_or(&[]);
            let (id, iou) =
                self.fuse_detection(f, (d, &alternatives[d]), *m, (&view, seen), &mut out.created, &mut matched);
            out.object_ids.push(id);
            out.ious.push(iou);
        }
        // Objects created this frame come after the rendered ones, so the zip leaves them out.
        for ((o, r), &m) in self.objects.iter_mut().zip(&renders).zip(&matched) {
            if !m && r.pixels >= self.config.min_visible_px {
                o.missed += 1;
                out.missed.push(o.id);
            }
        }
        out.removed = self.prune();
        let touched: Vec<u64> = out.object_ids.iter().flatten().copied().collect();
        out.merged = merge_duplicates(&mut self.objects, &self.config, &touched);
        for (a, into) in &out.merged {
            for id in out.object_ids.iter_mut().flatten() {
                if id == a {
                    *id = *into;
                }
            }
        }
        self.fuse_background(f);
        self.frames += 1;
        Ok(out)
    }

    /// Fuses detection `d` into its match or a new object; returns its object id and IoU.
    fn fuse_detection(
        &mut self,
        f: &MapFrame<'_>,
        (d, alternatives): (usize, &[(String, f32)]),
        m: Option<(usize, f64)>,
        (view, occupied): (&View<'_>, &[(VoxelKey, Vector3<f64>)]),
        created: &mut Vec<u64>,
        matched: &mut [bool],
    ) -> (Option<u64>, Option<f64>) {
        let lifted = &f.lifted.instances[d];
        if lifted.cloud.is_empty() {
            return (None, None);
        }
        let evidence = ViewEvidence { frame: f.index, lifted, camera_to_world: f.camera_to_world, alternatives };
        match m {
            Some((o, iou)) => {
                matched[o] = true;
                let obj = &mut self.objects[o];
                count_misses(obj, occupied, &f.instances[d], view);
                obj.add_view(&self.config, &evidence);
                (Some(obj.id), Some(iou))
            }
            None => {
                let id = self.next_id;
                self.next_id += 1;
                self.objects.push(MapObject::new(id, &self.config, &evidence));
                created.push(id);
                (Some(id), None)
            }
        }
    }

    /// The detections left out: below `min_score`, or overlapping a higher-scoring kept one by
    /// `max_mask_overlap` (on the association cells).
    fn left_out(&self, instances: &[Instance], cells: &[Vec<u32>]) -> Vec<usize> {
        let mut order: Vec<usize> = (0..instances.len()).collect();
        order.sort_by(|&a, &b| instances[b].score.total_cmp(&instances[a].score));
        let (mut kept, mut out): (Vec<usize>, Vec<usize>) = (Vec::new(), Vec::new());
        for d in order {
            let low = (instances[d].score as f64) < self.config.min_score;
            if low || kept.iter().any(|&k| iou(&cells[k], &cells[d]) >= self.config.max_mask_overlap) {
                out.push(d);
            } else {
                kept.push(d);
            }
        }
        out.sort_unstable();
        out
    }

    /// Removes objects expected often enough whose existence fell below the threshold.
    fn prune(&mut self) -> Vec<u64> {
        let c = &self.config;
        let (keep, gone): (Vec<_>, Vec<_>) = std::mem::take(&mut self.objects)
            .into_iter()
            .partition(|o| o.views + o.missed < c.min_expected || o.existence() >= c.min_existence);
        self.objects = keep;
        gone.into_iter().map(|o| o.id).collect()
    }

    fn fuse_background(&mut self, f: &MapFrame<'_>) {
        let bg = &f.lifted.background;
        let colors = bg.colors();
        for (i, (p, px)) in bg.points().iter().zip(bg.pixels()).enumerate() {
            if px[0] % BACKGROUND_STRIDE == 0 && px[1] % BACKGROUND_STRIDE == 0 {
                let w = f.camera_to_world.apply_point(Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64));
                self.background.add(&w, colors.map(|c| c[i]), f.index as u32);
            }
        }
    }
}

/// Counts, for each voxel of `obj` the frame sees (its depth agrees), whether the detection's
/// mask leaves it out (also `MISS_MARGIN_PX` around it).
fn count_misses(obj: &mut MapObject, occupied: &[(VoxelKey, Vector3<f64>)], det: &Instance, view: &View<'_>) {
    let mask = &det.mask;
    let (w, h) = (mask.width() as i64, mask.height() as i64);
    let inside = |u: i64, v: i64| u >= 0 && v >= 0 && u < w && v < h && mask.get(u as u32, v as u32);
    let keys: Vec<_> = occupied
        .iter()
        .filter_map(|&(k, p)| {
            let (u, v, q, d) = view.locate(&p)?;
            let seen = d > 0.0 && (d - view.measure(&q)).abs() < MISS_DEPTH_M;
            let (u, v) = (u as i64, v as i64);
            let m = MISS_MARGIN_PX;
            let outside =
                !inside(u, v) && !inside(u - m, v) && !inside(u + m, v) && !inside(u, v - m) && !inside(u, v + m);
            (seen && outside).then_some(k)
        })
        .collect();
    for k in keys {
        obj.grid.add_miss(&k);
    }
}

fn check_frame(f: &MapFrame<'_>) -> Result<()> {
    let bad = |message: String| Err(MapError::Frame { frame: f.index, message });
    let (w, h) = (f.camera.width, f.camera.height);
    if (f.depth.width(), f.depth.height()) != (w, h) {
        return bad(format!(
            "the depth image is {}x{} but the camera {w}x{h}; give the camera of these frames",
            f.depth.width(),
            f.depth.height()
        ));
    }
    if f.instances.len() != f.lifted.instances.len() {
        return bad(format!(
            "{} detections but {} lifted instances; lift the same detections",
            f.instances.len(),
            f.lifted.instances.len()
        ));
    }
    if let Some(i) = f.instances.iter().position(|i| (i.mask.width(), i.mask.height()) != (w, h)) {
        return bad(format!(
            "detection {i}'s mask is {}x{} but the camera {w}x{h}",
            f.instances[i].mask.width(),
            f.instances[i].mask.height()
        ));
    }
    Ok(())
}

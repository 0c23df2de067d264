//! The files of an object map: `objects.json`, `objects/object_<id>_<class>.ply` (world
//! frame), `background.ply`, `scene.ply` (per-point `instance` = the object's id, `class` its
//! category), `detections3d.json` (one `Detection3D` per object, `id` its id) and `viewer.html`.

use nalgebra::Vector3;
use seg3d_core::PointCloud;
use seg3d_io::{Detection3DArray, Object3D, ScenePart, Time, WORLD_FRAME_ID, write_scene_ply};
use seg3d_lift::{Obb, OrientedBox};
use seg3d_map::{MapConfig, ObjectMap, ObjectSummary};
use seg3d_viewer::{ViewPoint, ViewerObject, ViewerOptions, ViewerScene, instance_color, write_viewer_html};
use serde::Serialize;

use crate::categories::Categories;
use crate::error::{Error, Result};
use crate::map_options::{MapOptions, MapTimings};
use crate::outputs::{self, CloudOptions, file_safe};

/// `objects.json`'s format name.
pub const MAP_FORMAT: &str = "seg3d-object-map/1";

/// What `objects.json` holds.
#[derive(Debug, Serialize)]
pub struct MapSummary {
    /// [`MAP_FORMAT`].
    pub format: &'static str,
    /// The frame every position is in.
    pub frame_id: &'static str,
    /// Frames fused.
    pub frames: usize,
    /// The objects seen in at least `config.min_views` views, oldest first.
    pub objects: Vec<ObjectSummary>,
    /// Objects held but seen in fewer views (left out of every file).
    pub tentative_objects: usize,
    /// Heap bytes of the map's voxel grids at the end.
    pub memory_bytes: usize,
    /// Median milliseconds per frame of each stage.
    pub median_timings_ms: MapTimings,
    /// The map's options.
    pub config: MapConfig,
    /// Files written, relative to the output folder.
    pub files: Vec<String>,
}

/// Writes the map's files into `options.out` (already prepared).
pub fn write_map(
    map: &ObjectMap,
    options: &MapOptions,
    categories: &Categories,
    timings: &[MapTimings],
) -> Result<MapSummary> {
    let out = &options.out;
    let config = map.config();
    let objects_dir = out.join("objects");
    outputs::prepare_dir(&objects_dir, options.force, |n| n.starts_with("object_"))?;
    let mut files = vec!["frames.jsonl".to_string()];
    let summaries = map.summaries();
    let clouds: Vec<PointCloud> = map.reported().map(|o| o.cloud(config)).collect();
    let ext = options.cloud.format.extension();
    for (s, cloud) in summaries.iter().zip(&clouds) {
        let name = format!("objects/object_{}_{}.{ext}", s.id, file_safe(&s.class_name));
        outputs::write_cloud(&out.join(&name), cloud, options.cloud, WORLD_FRAME_ID)?;
        files.push(name);
    }
    let background = map.background_cloud();
    let bg_name = format!("background.{ext}");
    outputs::write_cloud(&out.join(&bg_name), &background, options.cloud, WORLD_FRAME_ID)?;
    files.push(bg_name);
    write_scene(out, &summaries, &clouds, &background, categories, options.cloud)?;
    files.push("scene.ply".into());
    boxes(&summaries).write(out.join("detections3d.json"), false)?;
    files.push("detections3d.json".into());
    write_viewer(out, &summaries, &clouds, &background, config)?;
    files.push("viewer.html".into());
    files.push("objects.json".into());
    let summary = MapSummary {
        format: MAP_FORMAT,
        frame_id: WORLD_FRAME_ID,
        frames: map.frames(),
        tentative_objects: map.objects().len() - summaries.len(),
        objects: summaries,
        memory_bytes: map.memory_bytes(),
        median_timings_ms: median_timings(timings),
        config: config.clone(),
        files,
    };
    let path = out.join("objects.json");
    let text = serde_json::to_string_pretty(&summary)
        .map_err(|e| Error::Write { path: path.clone(), message: e.to_string() })?;
    seg3d_io::write_output_file(&path, format!("{text}\n").as_bytes(), false)?;
    Ok(summary)
}

fn write_scene(
    out: &std::path::Path,
    summaries: &[ObjectSummary],
    clouds: &[PointCloud],
    background: &PointCloud,
    categories: &Categories,
    cloud: CloudOptions,
) -> Result<()> {
    let mut parts = vec![ScenePart { cloud: background, instance: 0, class: 0 }];
    for (s, c) in summaries.iter().zip(clouds) {
        parts.push(ScenePart { cloud: c, instance: s.id as i32, class: categories.id(&s.class_name) as i32 });
    }
    Ok(write_scene_ply(out.join("scene.ply"), &parts, WORLD_FRAME_ID, outputs::ply_format(cloud), false)?)
}

/// The box of an object: its fused size's, else the axis-aligned bounds of its points.
fn object_box(s: &ObjectSummary) -> Obb {
    match &s.size {
        Some(size) => size.support_box(),
        None => {
            let [lo, hi] = s.bounds_m.map(Vector3::from);
            Obb { center: (lo + hi) / 2.0, axes: [Vector3::x(), Vector3::y(), Vector3::z()], extents: hi - lo }
        }
    }
}

/// One `Detection3D` per object, `id` its stable id, score its class probability.
pub fn boxes(summaries: &[ObjectSummary]) -> Detection3DArray {
    let objects: Vec<Object3D> = summaries
        .iter()
        .filter_map(|s| {
            let bbox = OrientedBox::from_obb(&object_box(s)).ok()?;
            let score = s.class_probabilities.first().map_or(0.0, |c| c.1);
            Some(Object3D { id: s.id.to_string(), class_id: s.class_name.clone(), score, bbox })
        })
        .collect();
    Detection3DArray::new(Time { sec: 0, nanosec: 0 }, WORLD_FRAME_ID, &objects)
}

fn write_viewer(
    out: &std::path::Path,
    summaries: &[ObjectSummary],
    clouds: &[PointCloud],
    background: &PointCloud,
    config: &MapConfig,
) -> Result<()> {
    let objects: Vec<ViewerObject<'_>> = summaries
        .iter()
        .zip(clouds)
        .enumerate()
        .map(|(i, (s, cloud))| ViewerObject {
            index: s.id as usize,
            class_name: s.class_name.clone(),
            score: s.class_probabilities.first().map_or(0.0, |c| c.1) as f32,
            cloud,
            obb: Some(object_box(s)),
            size: s.size.map(|z| z.measured()),
            color: instance_color(i),
        })
        .collect();
    let viewpoint = overview(summaries);
    let scene = ViewerScene {
        objects,
        background: Some(background),
        frame_id: WORLD_FRAME_ID.into(),
        viewpoint,
        point_angle_rad: 1.5 * config.voxel_m,
    };
    let options =
        ViewerOptions { title: format!("seg3d object map: {} objects", summaries.len()), ..ViewerOptions::default() };
    write_viewer_html(out.join("viewer.html"), &scene, &options, false)?;
    Ok(())
}

/// A view from above and in front of the objects: up is their support planes' mean normal.
fn overview(summaries: &[ObjectSummary]) -> ViewPoint {
    let n = summaries.len().max(1) as f64;
    let target = summaries.iter().map(|s| s.centroid_m).sum::<Vector3<f64>>() / n;
    let up = summaries.iter().filter_map(|s| s.size.map(|z| z.up)).sum::<Vector3<f64>>();
    let up = if up.norm() > 1e-9 { up.normalize() } else { Vector3::z() };
    let side = if up.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let side = (side - up * up.dot(&side)).normalize();
    let eye = target + up * 1.0 - side.cross(&up) * 1.5;
    let forward = target - eye;
    ViewPoint { eye: eye.into(), forward: forward.into(), up: up.into(), vertical_fov_deg: 50.0 }
}

fn median_timings(t: &[MapTimings]) -> MapTimings {
    let med = |f: fn(&MapTimings) -> f64| {
        let mut v: Vec<f64> = t.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    MapTimings {
        detect_ms: med(|t| t.detect_ms),
        lift_ms: med(|t| t.lift_ms),
        map_ms: med(|t| t.map_ms),
        write_ms: med(|t| t.write_ms),
    }
}

//! How a seed becomes a [`Scene`]: the room, the table and the camera drawn from the
//! generator's stream, then objects placed on the table until every one shows at least
//! `min_visible_px` pixels (measured by rendering, so this is the one place the scene's
//! definition and its renderer meet; `scene.rs` and `render.rs` do not import each other).

use seg3d_core::nalgebra::Vector3;

use crate::classes::ObjectClass;
use crate::error::{Result, SynthError};
use crate::exact::sin_cos_deg;
use crate::render;
use crate::rng::Rng;
use crate::scene::{CameraPose, Light, Object, Room, Scene, SceneConfig, Table, make_table};
use crate::texture::{Material, Pattern, hsv, random_object_material};

/// The room's and table's default-looking materials from the generator's stream.
fn room_and_table(rng: &mut Rng, half: [f64; 2], ceiling: f64, table_size: [f64; 2], table_h: f64) -> (Room, Table) {
    let wall = hsv(rng.range(0.0, 6.0), rng.range(0.05, 0.3), rng.range(0.6, 0.9));
    let floor_a = hsv(rng.range(0.3, 1.0), rng.range(0.2, 0.5), rng.range(0.3, 0.6));
    let floor_b = floor_a.map(|c| c * rng.range(0.6, 0.85));
    let floor_pattern = if rng.chance(0.5) {
        Pattern::Checker { period: rng.range(0.3, 0.6) }
    } else {
        Pattern::Stripes { axis: 1, period: rng.range(0.2, 0.4) }
    };
    let room = Room {
        min: Vector3::new(-half[0], -half[1], 0.0),
        max: Vector3::new(half[0], half[1], ceiling),
        floor: Material { base: floor_a, second: floor_b, pattern: floor_pattern, grain: 0.05 },
        walls: Material::solid(wall, 0.03),
        ceiling: Material::solid([0.9, 0.9, 0.88], 0.01),
    };
    let wood = hsv(rng.range(0.2, 0.7), rng.range(0.3, 0.7), rng.range(0.35, 0.8));
    let top = Material {
        base: wood,
        second: wood.map(|c| c * 0.85),
        pattern: Pattern::Stripes { axis: 1, period: rng.range(0.02, 0.06) },
        grain: 0.04,
    };
    let legs = Material::solid(wood.map(|c| c * 0.6), 0.02);
    (room, make_table(table_size, table_h, top, legs))
}

impl Scene {
    /// Generates scene `index` of the sequence for `seed`: same seed and index, same scene.
    ///
    /// Objects whose visible area is below [`SceneConfig::min_visible_px`] are removed (and
    /// the rest renumbered); a layout left with fewer than the minimum object count is drawn
    /// again, up to 50 times.
    pub fn generate(config: &SceneConfig, seed: u64, index: u64) -> Result<Scene> {
        config.validate()?;
        let mut rng = Rng::new(seed, 2 * index);
        let camera = config.camera();
        let table_size = [rng.range(1.0, 1.6), rng.range(0.7, 1.0)];
        let table_h = rng.range(0.72, 0.78);
        let distance_m = rng.range(config.distance_m[0], config.distance_m[1]);
        let azimuth_deg = rng.range(config.azimuth_deg[0], config.azimuth_deg[1]);
        let elevation_deg = rng.range(config.elevation_deg[0], config.elevation_deg[1]);
        let target = Vector3::new(rng.range(-0.1, 0.1) * table_size[0], rng.range(-0.1, 0.1) * table_size[1], table_h);
        let (se, ce) = sin_cos_deg(elevation_deg);
        let (sa, ca) = sin_cos_deg(azimuth_deg);
        let eye = target + Vector3::new(sa * ce, -ca * ce, se) * distance_m;
        let pose = CameraPose::look_at(eye, target);
        // The room holds the camera with at least 0.8 m to spare on every side.
        let half = [
            (eye.x.abs() + 0.8).max(table_size[0] / 2.0 + 1.0) + rng.range(0.0, 1.5),
            (eye.y.abs() + 0.8).max(table_size[1] / 2.0 + 1.0) + rng.range(0.0, 1.5),
        ];
        let ceiling = (eye.z + 0.4).max(2.5) + rng.range(0.0, 0.5);
        let (room, table) = room_and_table(&mut rng, half, ceiling, table_size, table_h);
        let light = Light {
            position: Vector3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), ceiling - 0.1),
            ambient: rng.range(0.25, 0.4),
            diffuse: 0.0,
        };
        let light = Light { diffuse: 1.0 - light.ambient, ..light };
        let mut scene = Scene {
            camera,
            pose,
            distance_m,
            azimuth_deg,
            elevation_deg,
            target,
            room,
            table,
            light,
            objects: Vec::new(),
        };
        for _attempt in 0..50 {
            scene.objects = place_objects(config, &scene, &mut rng)?;
            loop {
                let stats = render::visibility(&scene);
                let keep: Vec<bool> = stats.iter().map(|&n| n >= config.min_visible_px).collect();
                if keep.iter().all(|&k| k) {
                    break;
                }
                let mut k = keep.iter();
                scene.objects.retain(|_| *k.next().unwrap());
                for (i, o) in scene.objects.iter_mut().enumerate() {
                    o.id = i as u16 + 1;
                }
            }
            if scene.objects.len() >= config.objects[0] as usize {
                return Ok(scene);
            }
        }
        Err(SynthError::Layout(format!(
            "no layout with at least {} visible objects in 50 tries at {distance_m:.2} m (seed {seed}, scene {index}); \
             lower the minimum object count or the distance",
            config.objects[0]
        )))
    }
}

/// Draws the objects: count, classes, sizes, colours, and non-overlapping positions on the
/// part of the table top near the target (so that they are in view).
fn place_objects(config: &SceneConfig, scene: &Scene, rng: &mut Rng) -> Result<Vec<Object>> {
    let n = rng.int_in(config.objects[0], config.objects[1]);
    let cam = &scene.camera;
    // Half the field of view at the target's distance, shrunk so objects stay inside it.
    let view_x = 0.8 * scene.distance_m * (cam.width as f64 / 2.0) / cam.fx;
    let view_y = 0.8 * scene.distance_m * (cam.height as f64 / 2.0) / cam.fy;
    let (hx, hy) = (scene.table.size[0] / 2.0, scene.table.size[1] / 2.0);
    let mut placed: Vec<(Vector3<f64>, f64)> = Vec::new();
    let mut objects = Vec::new();
    for _ in 0..n {
        for _try in 0..200 {
            let class = config.classes[rng.below(config.classes.len() as u32) as usize];
            let (dims, primitives) = class.build_sized(config.sizes, rng).ok_or_else(|| {
                SynthError::InvalidConfig(format!("sizes = {:?}: no size for the class `{class}`", config.sizes))
            })?;
            let r = ObjectClass::footprint_radius(&dims);
            let yaw = rng.range(0.0, 360.0);
            let material = random_object_material(rng);
            let x = scene.target.x + rng.range(-1.0, 1.0) * view_x;
            let y = scene.target.y + rng.range(-1.0, 1.0) * view_y;
            let on_table = x.abs() + r + 0.01 <= hx && y.abs() + r + 0.01 <= hy;
            let in_view = (x - scene.target.x).abs() + r <= view_x && (y - scene.target.y).abs() + r <= view_y;
            let free = placed.iter().all(|(p, pr)| {
                let (dx, dy) = (p.x - x, p.y - y);
                dx * dx + dy * dy >= (r + pr + 0.01) * (r + pr + 0.01)
            });
            if on_table && in_view && free {
                let position = Vector3::new(x, y, scene.table.height);
                placed.push((position, r));
                objects.push(Object::new(objects.len() as u16 + 1, class, dims, primitives, position, yaw, material));
                break;
            }
        }
    }
    Ok(objects)
}

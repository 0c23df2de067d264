//! A scene: the camera (intrinsics and pose), the room, the table, the light and the objects
//! (`layout.rs` makes one from a seed).
//!
//! World frame: z up, the floor at z = 0, the table centred on the origin with its top at
//! z = `table.height`. The camera looks at a point on the table top from `distance` metres, from
//! an azimuth around the table's front (-y) side and an elevation above the table plane.

use seg3d_core::nalgebra::{Matrix3, Vector3};
use seg3d_core::{Camera, DepthKind};
use serde::{Deserialize, Serialize};

use crate::classes::{Dimensions, ObjectClass, SizeMode};
use crate::error::{Result, SynthError};
use crate::exact::{apply, normalized, rot_z, sin_cos_deg};
use crate::shapes::Primitive;
use crate::texture::Material;

/// What to generate. Every field has a default ([`SceneConfig::default`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneConfig {
    /// Image width, pixels (default 640).
    pub width: u32,
    /// Image height, pixels (default 480).
    pub height: u32,
    /// Focal length, pixels (default `525 * width / 640`, a Kinect's field of view).
    pub focal_px: Option<f64>,
    /// Camera-to-target distance range, metres (default 0.5 to 4; the paper tests 2 to 4).
    pub distance_m: [f64; 2],
    /// Camera elevation above the table plane, degrees (default 15 to 45).
    pub elevation_deg: [f64; 2],
    /// Camera azimuth around the table's front, degrees (default -40 to 40).
    pub azimuth_deg: [f64; 2],
    /// Number of objects, inclusive (default 1 to 8).
    pub objects: [u32; 2],
    /// Classes to draw from (default [`ObjectClass::STANDARD`]: all but the clock).
    pub classes: Vec<ObjectClass>,
    /// How object sizes are chosen (default [`SizeMode::Random`]: the class ranges; left out
    /// of the JSON then, so that default configurations serialise as they did before it).
    #[serde(skip_serializing_if = "SizeMode::is_random")]
    pub sizes: SizeMode,
    /// An object with fewer visible pixels is removed from the scene (default 20).
    pub min_visible_px: usize,
    /// Depth PNG units per metre (default 1000: millimetres).
    pub depth_scale: f64,
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig {
            width: 640,
            height: 480,
            focal_px: None,
            distance_m: [0.5, 4.0],
            elevation_deg: [15.0, 45.0],
            azimuth_deg: [-40.0, 40.0],
            objects: [1, 8],
            classes: ObjectClass::STANDARD.to_vec(),
            sizes: SizeMode::Random,
            min_visible_px: 20,
            depth_scale: 1000.0,
        }
    }
}

/// The paper's setting, [`SceneConfig::paper`]: a Kinect-class camera (640x480, f = 525 px)
/// 0.5-1.2 m from the table, looking down at it from 30-60 degrees above the table plane, as
/// a person or a robot at a table does (eyes or camera 0.25-1 m above the table top), within 30
/// degrees of the table's front.
pub mod paper {
    /// Image width, pixels.
    pub const WIDTH: u32 = 640;
    /// Image height, pixels.
    pub const HEIGHT: u32 = 480;
    /// Focal length, pixels.
    pub const FOCAL_PX: f64 = 525.0;
    /// Camera-to-target distance range, metres.
    pub const DISTANCE_M: [f64; 2] = [0.5, 1.2];
    /// Elevation above the table plane, degrees.
    pub const ELEVATION_DEG: [f64; 2] = [30.0, 60.0];
    /// Azimuth around the table's front, degrees.
    pub const AZIMUTH_DEG: [f64; 2] = [-30.0, 30.0];
    /// Objects per scene: one to the paper's four.
    pub const OBJECTS: [u32; 2] = [1, 4];
}

impl SceneConfig {
    /// The paper's setting ([`paper`]): its four objects ([`ObjectClass::PAPER`]) at random
    /// sizes from their class ranges; set [`SceneConfig::sizes`] to [`SizeMode::Paper`] for the
    /// paper's own sizes. Pair it with [`crate::NoiseConfig::kinect`] for the sensor.
    pub fn paper() -> SceneConfig {
        SceneConfig {
            width: paper::WIDTH,
            height: paper::HEIGHT,
            focal_px: Some(paper::FOCAL_PX),
            distance_m: paper::DISTANCE_M,
            elevation_deg: paper::ELEVATION_DEG,
            azimuth_deg: paper::AZIMUTH_DEG,
            objects: paper::OBJECTS,
            classes: ObjectClass::PAPER.to_vec(),
            ..SceneConfig::default()
        }
    }
}

impl SceneConfig {
    /// Rejects values that cannot make a scene, naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(SynthError::InvalidConfig(m));
        if self.width < 16 || self.height < 16 || self.width > 8192 || self.height > 8192 {
            return bad(format!("image size {}x{} must be between 16 and 8192 pixels a side", self.width, self.height));
        }
        if let Some(f) = self.focal_px
            && !(f.is_finite() && f > 0.0)
        {
            return bad(format!("focal length {f} px must be finite and positive"));
        }
        let [d0, d1] = self.distance_m;
        if !(d0.is_finite() && d1.is_finite() && 0.3 <= d0 && d0 <= d1 && d1 <= 10.0) {
            return bad(format!("distance range {d0}..{d1} m must satisfy 0.3 <= min <= max <= 10"));
        }
        let [e0, e1] = self.elevation_deg;
        if !(0.0 <= e0 && e0 <= e1 && e1 <= 80.0) {
            return bad(format!("elevation range {e0}..{e1} degrees must satisfy 0 <= min <= max <= 80"));
        }
        let [a0, a1] = self.azimuth_deg;
        if !(a0.is_finite() && a1.is_finite() && a0 <= a1) {
            return bad(format!("azimuth range {a0}..{a1} degrees must be finite with min <= max"));
        }
        let [n0, n1] = self.objects;
        if !(1 <= n0 && n0 <= n1 && n1 <= 64) {
            return bad(format!("object count range {n0}..{n1} must satisfy 1 <= min <= max <= 64"));
        }
        if self.classes.is_empty() {
            return bad("the class list is empty".into());
        }
        if self.sizes == SizeMode::Paper
            && let Some(c) = self.classes.iter().find(|c| !ObjectClass::PAPER.contains(c))
        {
            return bad(format!(
                "sizes = paper: the paper gives no size for the class `{c}`; draw only {} (classes) or use random sizes",
                ObjectClass::PAPER.map(|c| c.name()).join(", ")
            ));
        }
        if !(self.depth_scale.is_finite() && self.depth_scale > 0.0) {
            return bad(format!("depth scale {} must be finite and positive", self.depth_scale));
        }
        Ok(())
    }

    /// The camera intrinsics in seg3d's own layout (z depth, this depth scale).
    pub fn camera(&self) -> Camera {
        let f = self.focal_px.unwrap_or(525.0 * self.width as f64 / 640.0);
        let mut c = Camera::pinhole(
            self.width,
            self.height,
            f,
            f,
            (self.width as f64 - 1.0) / 2.0,
            (self.height as f64 - 1.0) / 2.0,
        );
        c.depth_scale = Some(self.depth_scale);
        c.depth_kind = Some(DepthKind::Z);
        c
    }
}

/// Where the camera is: `rotation` maps world directions to camera directions (its rows are
/// the camera's x right, y down and z forward axes in the world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraPose {
    /// Centre of projection, world frame, metres.
    pub position: Vector3<f64>,
    /// World-to-camera rotation.
    pub rotation: Matrix3<f64>,
}

impl CameraPose {
    /// A camera at `eye` looking at `target`, with world z up (the image's "up").
    pub fn look_at(eye: Vector3<f64>, target: Vector3<f64>) -> CameraPose {
        let forward = normalized(&(target - eye));
        let right = normalized(&forward.cross(&Vector3::new(0.0, 0.0, 1.0)));
        let down = forward.cross(&right);
        CameraPose {
            position: eye,
            rotation: Matrix3::from_rows(&[right.transpose(), down.transpose(), forward.transpose()]),
        }
    }

    /// A world point in the camera frame.
    pub fn to_camera(&self, p: Vector3<f64>) -> Vector3<f64> {
        apply(&self.rotation, &(p - self.position))
    }
}

/// A piece of static scenery: a cuboid in world coordinates with a material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Slab {
    /// The cuboid (world frame).
    pub shape: Primitive,
    /// Its surface.
    pub material: Material,
}

/// The room the table stands in: the inside of an axis-aligned box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Room {
    /// Floor corner, world frame.
    pub min: Vector3<f64>,
    /// Ceiling corner, world frame.
    pub max: Vector3<f64>,
    /// Floor surface.
    pub floor: Material,
    /// Wall surface.
    pub walls: Material,
    /// Ceiling surface.
    pub ceiling: Material,
}

/// The table: a top slab on four legs.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    /// Height of the top surface above the floor, metres.
    pub height: f64,
    /// Size of the top (x, y), metres.
    pub size: [f64; 2],
    /// The top and the legs.
    pub parts: Vec<Slab>,
}

/// A point light with ambient fill.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    /// World position.
    pub position: Vector3<f64>,
    /// Ambient share of the brightness.
    pub ambient: f64,
    /// Diffuse share (at normal incidence).
    pub diffuse: f64,
}

/// One object on the table.
#[derive(Clone, Debug, PartialEq)]
pub struct Object {
    /// Label value (1-based, in scene order).
    pub id: u16,
    /// Class.
    pub class: ObjectClass,
    /// Full dimensions.
    pub dims: Dimensions,
    /// Centre of the base (on the table top), world frame.
    pub position: Vector3<f64>,
    /// Rotation about the vertical axis, degrees.
    pub yaw_deg: f64,
    /// Local-to-world rotation.
    pub rotation: Matrix3<f64>,
    /// The shape, local frame.
    pub primitives: Vec<Primitive>,
    /// Surface.
    pub material: Material,
    /// Bounding sphere in the local frame: centre height and radius (for ray culling).
    pub bound: (f64, f64),
}

impl Object {
    /// An object of `class` with `dims` and `primitives` resting at `position` turned by `yaw_deg`.
    pub fn new(
        id: u16,
        class: ObjectClass,
        dims: Dimensions,
        primitives: Vec<Primitive>,
        position: Vector3<f64>,
        yaw_deg: f64,
        material: Material,
    ) -> Object {
        let (s, c) = sin_cos_deg(yaw_deg);
        let half = Vector3::new(dims.width, dims.depth, dims.height) * 0.5;
        Object {
            id,
            class,
            dims,
            position,
            yaw_deg,
            rotation: rot_z(c, s),
            primitives,
            material,
            bound: (dims.height / 2.0, half.norm() * (1.0 + 1e-9) + 1e-9),
        }
    }

    /// The centre of the object's full bounding box, world frame.
    pub fn center(&self) -> Vector3<f64> {
        self.position + apply(&self.rotation, &Vector3::new(0.0, 0.0, self.dims.height / 2.0))
    }
}

/// A whole scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Intrinsics (seg3d's camera JSON layout).
    pub camera: Camera,
    /// Extrinsics.
    pub pose: CameraPose,
    /// Camera-to-target distance, metres.
    pub distance_m: f64,
    /// Azimuth, degrees (0: from the table's front).
    pub azimuth_deg: f64,
    /// Elevation above the table plane, degrees.
    pub elevation_deg: f64,
    /// The point looked at, world frame.
    pub target: Vector3<f64>,
    /// The room.
    pub room: Room,
    /// The table.
    pub table: Table,
    /// The light.
    pub light: Light,
    /// The objects, `objects[i].id == i + 1`.
    pub objects: Vec<Object>,
}

/// A table of the given top size and height, top `thickness` thick, with legs 5 cm square.
pub fn make_table(size: [f64; 2], height: f64, top: Material, legs: Material) -> Table {
    let (hx, hy) = (size[0] / 2.0, size[1] / 2.0);
    let thickness = 0.03;
    let mut parts = vec![Slab {
        shape: Primitive::Cuboid { min: [-hx, -hy, height - thickness], max: [hx, hy, height] },
        material: top,
    }];
    for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
        let (cx, cy) = (sx * (hx - 0.08), sy * (hy - 0.08));
        parts.push(Slab {
            shape: Primitive::Cuboid {
                min: [cx - 0.025, cy - 0.025, 0.0],
                max: [cx + 0.025, cy + 0.025, height - thickness],
            },
            material: legs,
        });
    }
    Table { height, size, parts }
}

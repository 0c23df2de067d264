//! `detections3d.json`: 3D boxes in the field layout of ROS 2
//! `vision_msgs/msg/Detection3DArray` (vision_msgs 4.x, the ROS 2 branch),
//! so a node can fill the message field by field, or a bridge can
//! deserialise it directly. The messages, as defined there:
//!
//! ```text
//! Detection3DArray:          std_msgs/Header header; Detection3D[] detections
//! Detection3D:               std_msgs/Header header; ObjectHypothesisWithPose[] results;
//!                            BoundingBox3D bbox; string id
//! ObjectHypothesisWithPose:  ObjectHypothesis hypothesis; geometry_msgs/PoseWithCovariance pose
//! ObjectHypothesis:          string class_id; float64 score
//! BoundingBox3D:             geometry_msgs/Pose center; geometry_msgs/Vector3 size
//! std_msgs/Header:           builtin_interfaces/Time stamp {int32 sec, uint32 nanosec}; string frame_id
//! geometry_msgs/PoseWithCovariance: Pose pose; float64[36] covariance
//! geometry_msgs/Pose:        Point position {x, y, z}; Quaternion orientation {x, y, z, w}
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{IoError, Result};
use seg3d_lift::OrientedBox;

/// `builtin_interfaces/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds, `0..1_000_000_000`.
    pub nanosec: u32,
}

impl Time {
    /// From seconds (e.g. a TUM timestamp), rounded to the nearest
    /// nanosecond; an error outside what `int32 sec` holds, or for NaN.
    pub fn from_seconds(seconds: f64) -> Result<Time> {
        let whole = seconds.floor();
        if !(i32::MIN as f64..=i32::MAX as f64).contains(&whole) {
            return Err(IoError::Unrepresentable(format!(
                "timestamp {seconds} s does not fit builtin_interfaces/Time (int32 seconds: 1901-12-13 to 2038-01-19)"
            )));
        }
        // `seconds - whole` is exact (both within a factor 2^31 of each other's ulp).
        let nanosec = ((seconds - whole) * 1e9).round();
        Ok(if nanosec >= 1e9 {
            Time { sec: whole as i32 + 1, nanosec: 0 }
        } else {
            Time { sec: whole as i32, nanosec: nanosec as u32 }
        })
    }
}

/// `std_msgs/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Capture time.
    pub stamp: Time,
    /// The frame the poses are in.
    pub frame_id: String,
}

/// `geometry_msgs/Point` and `Vector3`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Xyz {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

/// `geometry_msgs/Pose`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position, metres.
    pub position: Xyz,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/PoseWithCovariance`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Row-major 6x6 covariance of (x, y, z, rot x, rot y, rot z), 36 values.
    pub covariance: Vec<f64>,
}

/// `vision_msgs/ObjectHypothesis`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectHypothesis {
    /// The class (its name).
    pub class_id: String,
    /// Confidence.
    pub score: f64,
}

/// `vision_msgs/ObjectHypothesisWithPose`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectHypothesisWithPose {
    /// Class and score.
    pub hypothesis: ObjectHypothesis,
    /// The object's pose.
    pub pose: PoseWithCovariance,
}

/// `vision_msgs/BoundingBox3D`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoundingBox3D {
    /// Centre and orientation.
    pub center: Pose,
    /// Side lengths along the box's own axes, metres.
    pub size: Xyz,
}

/// `vision_msgs/Detection3D`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detection3D {
    /// The array's header (same stamp and frame).
    pub header: Header,
    /// One hypothesis: the detector's class and score.
    pub results: Vec<ObjectHypothesisWithPose>,
    /// The box.
    pub bbox: BoundingBox3D,
    /// The instance's id.
    pub id: String,
}

/// `vision_msgs/Detection3DArray`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detection3DArray {
    /// Stamp and frame of every box.
    pub header: Header,
    /// The detections.
    pub detections: Vec<Detection3D>,
}

/// What one detection is made from.
#[derive(Clone, Debug, PartialEq)]
pub struct Object3D {
    /// The instance's id (e.g. its index in the frame's instances).
    pub id: String,
    /// Class name.
    pub class_id: String,
    /// Confidence.
    pub score: f64,
    /// Its box, in the array's frame.
    pub bbox: OrientedBox,
}

impl Pose {
    fn of_box(b: &OrientedBox) -> Pose {
        let c = b.center();
        let (x, y, z) = (c.x, c.y, c.z);
        let [qx, qy, qz, qw] = b.quaternion();
        Pose { position: Xyz { x, y, z }, orientation: Quaternion { x: qx, y: qy, z: qz, w: qw } }
    }
}

impl Detection3DArray {
    /// One detection per object, every one stamped `stamp` in `frame_id`.
    /// Each hypothesis' pose is its box's centre pose; its covariance is
    /// all zero (not estimated, as detectors publishing this message
    /// commonly leave it).
    pub fn new(stamp: Time, frame_id: impl Into<String>, objects: &[Object3D]) -> Detection3DArray {
        let header = Header { stamp, frame_id: frame_id.into() };
        let detections = objects
            .iter()
            .map(|o| {
                let center = Pose::of_box(&o.bbox);
                Detection3D {
                    header: header.clone(),
                    results: vec![ObjectHypothesisWithPose {
                        hypothesis: ObjectHypothesis { class_id: o.class_id.clone(), score: o.score },
                        pose: PoseWithCovariance { pose: center, covariance: vec![0.0; 36] },
                    }],
                    bbox: BoundingBox3D {
                        center,
                        size: Xyz { x: o.bbox.size[0], y: o.bbox.size[1], z: o.bbox.size[2] },
                    },
                    id: o.id.clone(),
                }
            })
            .collect();
        Detection3DArray { header, detections }
    }

    /// Pretty-printed JSON.
    pub fn to_json(&self) -> Result<String> {
        Ok(serde_json::to_string_pretty(self)?)
    }

    /// Writes the JSON to a new file; with `overwrite = false` an existing
    /// file is an error and is left untouched.
    pub fn write(&self, path: impl AsRef<Path>, overwrite: bool) -> Result<()> {
        crate::output_file::write_json(path.as_ref(), &self.to_json()?, overwrite)
    }
}

//! The three camera intrinsics file formats seg3d reads: its own JSON, Open3D's
//! `PinholeCameraIntrinsic` JSON and ROS `camera_info` YAML.

use std::path::Path;

use seg3d_core::{Camera, Distortion};
use serde::Deserialize;

use crate::error::{IoError, Result};

/// Reads a camera file, choosing the format from its content:
/// `.yaml`/`.yml` files are ROS `camera_info` YAML; JSON with an
/// `intrinsic_matrix` is Open3D's `PinholeCameraIntrinsic`; other JSON is
/// our own layout (see `../shared/data/rgbd/*/camera.json`).
pub fn read_camera(path: impl AsRef<Path>) -> Result<Camera> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| IoError::Read { path: path.to_path_buf(), source })?;
    let ext = path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase());
    let parsed = match ext.as_deref() {
        Some("yaml") | Some("yml") => camera_from_ros_yaml(&text),
        _ => camera_from_json(&text),
    };
    parsed.map_err(|e| match e {
        IoError::CameraFile { message, .. } => IoError::CameraFile { path: path.to_path_buf(), message },
        other => other,
    })
}

/// Parses either of the JSON layouts (ours or Open3D's), see [`read_camera`].
pub fn camera_from_json(text: &str) -> Result<Camera> {
    let value: serde_json::Value =
        serde_json::from_str(text).map_err(|e| camera_err(format!("not valid JSON ({e})")))?;
    let cam = if value.get("intrinsic_matrix").is_some() {
        let o: Open3dIntrinsic = serde_json::from_value(value).map_err(|e| {
            camera_err(format!(
                "{e}; Open3D's PinholeCameraIntrinsic JSON needs width, height and a \
                 9-element column-major intrinsic_matrix"
            ))
        })?;
        let m = o.intrinsic_matrix;
        // Column-major: [fx, 0, 0, s, fy, 0, cx, cy, 1].
        if m[3] != 0.0 {
            return Err(camera_err(format!(
                "intrinsic_matrix has skew {}; only zero-skew cameras are supported",
                m[3]
            )));
        }
        Camera::pinhole(o.width, o.height, m[0], m[4], m[6], m[7])
    } else {
        serde_json::from_value::<Camera>(value).map_err(|e| {
            camera_err(format!(
                "{e}; our camera JSON needs width, height, fx, fy, cx, cy and may give \
                 distortion, depth_scale and depth_kind (\"z\" or \"ray\")"
            ))
        })?
    };
    cam.validate()?;
    Ok(cam)
}

/// Parses ROS `camera_info` YAML: either the calibration-file layout
/// (`image_width`, `image_height`, `camera_matrix.data`,
/// `distortion_model`, `distortion_coefficients.data`) or a
/// `sensor_msgs/CameraInfo` message dump (`width`, `height`, `K`, `D`,
/// `distortion_model`).
pub fn camera_from_ros_yaml(text: &str) -> Result<Camera> {
    let r: RosCameraInfo =
        serde_norway::from_str(text).map_err(|e| camera_err(format!("not valid camera_info YAML ({e})")))?;
    let missing = |name: &str| {
        camera_err(format!(
            "missing field `{name}`; ROS camera_info YAML needs image_width, image_height and \
             camera_matrix (or width, height and K)"
        ))
    };
    let width = r.image_width.or(r.width).ok_or_else(|| missing("image_width"))?;
    let height = r.image_height.or(r.height).ok_or_else(|| missing("image_height"))?;
    let k: Vec<f64> = match (r.camera_matrix, r.k) {
        (Some(m), _) => m.data,
        (None, Some(k)) => k,
        (None, None) => return Err(missing("camera_matrix")),
    };
    if k.len() != 9 {
        return Err(camera_err(format!("camera matrix has {} values; it must have 9 (row-major 3x3)", k.len())));
    }
    if k[1] != 0.0 {
        return Err(camera_err(format!("camera matrix has skew {}; only zero-skew cameras are supported", k[1])));
    }
    let coeffs: Vec<f64> = match (r.distortion_coefficients, r.d) {
        (Some(m), _) => m.data,
        (None, Some(d)) => d,
        (None, None) => Vec::new(),
    };
    let model = r.distortion_model.unwrap_or_else(|| "plumb_bob".to_string());
    let distortion = match model.as_str() {
        "plumb_bob" | "rational_polynomial" => {
            if coeffs.len() > 5 && coeffs[5..].iter().any(|c| *c != 0.0) {
                return Err(camera_err(format!(
                    "distortion model {model} with non-zero coefficients beyond k3 ({:?}) is \
                     not supported; only OpenCV's 5-coefficient Brown-Conrady model is",
                    &coeffs[5..]
                )));
            }
            let mut c = [0.0; 5];
            for (dst, src) in c.iter_mut().zip(&coeffs) {
                *dst = *src;
            }
            let d = Distortion::from_opencv(c);
            (!d.is_zero()).then_some(d)
        }
        // Any model with all-zero coefficients is a plain pinhole.
        _ if coeffs.iter().all(|c| *c == 0.0) => None,
        other => {
            return Err(camera_err(format!(
                "distortion model `{other}` is not supported; use plumb_bob (OpenCV's \
                 5-coefficient Brown-Conrady) or rectified images"
            )));
        }
    };
    let cam = Camera {
        width,
        height,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        distortion,
        depth_scale: None,
        depth_kind: None,
    };
    cam.validate()?;
    Ok(cam)
}

fn camera_err(message: String) -> IoError {
    IoError::CameraFile { path: "<string>".into(), message }
}

#[derive(Deserialize)]
struct Open3dIntrinsic {
    width: u32,
    height: u32,
    intrinsic_matrix: [f64; 9],
}

#[derive(Deserialize)]
struct RosMatrix {
    data: Vec<f64>,
}

#[derive(Deserialize)]
struct RosCameraInfo {
    image_width: Option<u32>,
    image_height: Option<u32>,
    width: Option<u32>,
    height: Option<u32>,
    camera_matrix: Option<RosMatrix>,
    #[serde(rename = "K")]
    k: Option<Vec<f64>>,
    distortion_model: Option<String>,
    distortion_coefficients: Option<RosMatrix>,
    #[serde(rename = "D")]
    d: Option<Vec<f64>>,
}

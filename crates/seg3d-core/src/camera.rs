//! Pinhole camera with optional Brown-Conrady distortion, and the three
//! intrinsics file formats we read.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result};

/// What a depth pixel measures.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthKind {
    /// Distance along the optical axis (Kinect, RealSense, TUM, Redwood). The default.
    #[default]
    Z,
    /// Euclidean distance from the camera centre along the pixel's ray (what
    /// the paper's equation (1) assumes, and what some ToF cameras and
    /// renderers store). Converted with `z = d / sqrt(1 + x_n^2 + y_n^2)`,
    /// where `(x_n, y_n)` are the pixel's normalised (principal-point
    /// centred, undistorted) coordinates.
    Ray,
}

/// OpenCV's 5-coefficient Brown-Conrady ("plumb_bob") distortion model.
///
/// A normalised undistorted point `(x, y)` with `r^2 = x^2 + y^2` maps to
/// `x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)` and
/// `y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y`.
/// In JSON it is either an object with these five names or OpenCV's array
/// `[k1, k2, p1, p2, k3]`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(from = "DistortionRepr")]
pub struct Distortion {
    /// Radial coefficient of r^2.
    pub k1: f64,
    /// Radial coefficient of r^4.
    pub k2: f64,
    /// First tangential coefficient.
    pub p1: f64,
    /// Second tangential coefficient.
    pub p2: f64,
    /// Radial coefficient of r^6.
    pub k3: f64,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum DistortionRepr {
    Array([f64; 5]),
    Named {
        #[serde(default)]
        k1: f64,
        #[serde(default)]
        k2: f64,
        #[serde(default)]
        p1: f64,
        #[serde(default)]
        p2: f64,
        #[serde(default)]
        k3: f64,
    },
}

impl From<DistortionRepr> for Distortion {
    fn from(r: DistortionRepr) -> Self {
        match r {
            DistortionRepr::Array(a) => Distortion::from_opencv(a),
            DistortionRepr::Named { k1, k2, p1, p2, k3 } => Distortion { k1, k2, p1, p2, k3 },
        }
    }
}

impl Distortion {
    /// From OpenCV's coefficient order `[k1, k2, p1, p2, k3]`.
    pub fn from_opencv(c: [f64; 5]) -> Self {
        Distortion { k1: c[0], k2: c[1], p1: c[2], p2: c[3], k3: c[4] }
    }

    /// True when every coefficient is zero (the camera is a plain pinhole).
    pub fn is_zero(&self) -> bool {
        [self.k1, self.k2, self.p1, self.p2, self.k3].iter().all(|c| *c == 0.0)
    }

    /// Applies the distortion to a normalised undistorted point.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        (xd, yd)
    }

    /// Inverts [`distort`](Self::distort) by fixed-point iteration (OpenCV's
    /// `undistortPoints` scheme, run to convergence rather than 5 steps).
    /// Returns `None` where the model does not converge (far outside the
    /// calibrated field of view).
    pub fn undistort(&self, xd: f64, yd: f64) -> Option<(f64, f64)> {
        let (mut x, mut y) = (xd, yd);
        for _ in 0..100 {
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
            if radial <= 0.0 || !radial.is_finite() {
                return None;
            }
            let dx = 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
            let dy = self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
            let nx = (xd - dx) / radial;
            let ny = (yd - dy) / radial;
            let step = (nx - x).abs().max((ny - y).abs());
            x = nx;
            y = ny;
            if step < 1e-14 {
                break;
            }
        }
        let (cx, cy) = self.distort(x, y);
        // Accept only a true inverse (1e-9 in normalised units is ~5e-7 px at f = 500).
        if (cx - xd).abs() < 1e-9 && (cy - yd).abs() < 1e-9 { Some((x, y)) } else { None }
    }
}

/// Pinhole intrinsics in pixels, with the pixel-centre convention of OpenCV
/// and Open3D: pixel `(u, v)` (column, row) has its centre at integer
/// coordinates, so `x = (u - cx) z / fx`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Lens distortion; `None` (or all zero) for a rectified image.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion: Option<Distortion>,
    /// Units of the 16-bit depth PNG per metre, when the file gives it
    /// (e.g. 1000 for millimetres, 5000 for TUM).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_scale: Option<f64>,
    /// What the depth values measure, when the file gives it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_kind: Option<DepthKind>,
}

impl Camera {
    /// A distortion-free camera.
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Camera { width, height, fx, fy, cx, cy, distortion: None, depth_scale: None, depth_kind: None }
    }

    /// Checks that the intrinsics are usable: non-zero size, finite positive
    /// focal lengths, a finite principal point at most one image width (height)
    /// outside the image, finite coefficients and depth scale.
    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 {
            return Err(CoreError::InvalidCamera(format!(
                "image size {}x{} must be non-zero",
                self.width, self.height
            )));
        }
        for (name, f) in [("fx", self.fx), ("fy", self.fy)] {
            if !(f.is_finite() && f > 0.0) {
                return Err(CoreError::InvalidCamera(format!(
                    "{name} = {f} must be a finite positive focal length in pixels"
                )));
            }
        }
        for (name, c, side, axis) in [("cx", self.cx, self.width, "wide"), ("cy", self.cy, self.height, "high")] {
            if !c.is_finite() {
                return Err(CoreError::InvalidCamera(format!(
                    "{name} = {c} must be a finite principal point in pixels"
                )));
            }
            // The principal point of a real camera lies near the image centre; one cropped out
            // of a larger image can lie outside it, but not by more than the image itself.
            // Anything further is a unit or file mix-up (metres, another camera's image size).
            let side = side as f64;
            if !(-side..=2.0 * side).contains(&c) {
                return Err(CoreError::InvalidCamera(format!(
                    "{name} = {c} lies far outside the {side} px {axis} image (accepted: {} to {}, \
                     the image centre is {}); give the principal point in pixels of this image",
                    -side,
                    2.0 * side,
                    (side - 1.0) / 2.0
                )));
            }
        }
        if let Some(d) = &self.distortion
            && ![d.k1, d.k2, d.p1, d.p2, d.k3].iter().all(|c| c.is_finite())
        {
            return Err(CoreError::InvalidCamera(format!("distortion coefficients {d:?} must be finite")));
        }
        if let Some(s) = self.depth_scale
            && !(s.is_finite() && s > 0.0)
        {
            return Err(CoreError::InvalidCamera(format!(
                "depth_scale = {s} must be a finite positive number of depth units per metre"
            )));
        }
        Ok(())
    }

    /// The distortion model, if it is not all zero.
    pub fn active_distortion(&self) -> Option<&Distortion> {
        self.distortion.as_ref().filter(|d| !d.is_zero())
    }

    /// Normalised undistorted coordinates `(x/z, y/z)` of the pixel at `(u, v)`
    /// (centre convention as on [`Camera`]); `None` where undistortion fails.
    pub fn normalized(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let xd = (u - self.cx) / self.fx;
        let yd = (v - self.cy) / self.fy;
        match self.active_distortion() {
            None => Some((xd, yd)),
            Some(d) => d.undistort(xd, yd),
        }
    }

    /// Back-projects pixel `(u, v)` with depth `depth` metres of the given
    /// kind to a camera-frame point (x right, y down, z forward), metres.
    pub fn back_project(&self, u: f64, v: f64, depth: f64, kind: DepthKind) -> Option<Vector3<f64>> {
        let (xn, yn) = self.normalized(u, v)?;
        let z = match kind {
            DepthKind::Z => depth,
            DepthKind::Ray => depth / (1.0 + xn * xn + yn * yn).sqrt(),
        };
        Some(Vector3::new(xn * z, yn * z, z))
    }

    /// Projects a camera-frame point (z > 0) to pixel coordinates, applying
    /// the distortion. `None` behind the camera.
    pub fn project(&self, p: Vector3<f64>) -> Option<(f64, f64)> {
        if p[2].is_nan() || p[2] <= 0.0 {
            return None;
        }
        let (x, y) = (p[0] / p[2], p[1] / p[2]);
        let (xd, yd) = match self.active_distortion() {
            None => (x, y),
            Some(d) => d.distort(x, y),
        };
        Some((self.fx * xd + self.cx, self.fy * yd + self.cy))
    }

    /// Fails with [`CoreError::SizeMismatch`] unless an image of `what` has
    /// this camera's size.
    pub fn check_size(&self, what: &str, width: u32, height: u32) -> Result<()> {
        if (width, height) == (self.width, self.height) {
            Ok(())
        } else {
            Err(CoreError::SizeMismatch {
                what: what.to_string(),
                found: (width, height),
                reference: "the camera intrinsics".to_string(),
                expected: (self.width, self.height),
                hint: "use the intrinsics calibrated for this stream at this resolution".to_string(),
            })
        }
    }
}

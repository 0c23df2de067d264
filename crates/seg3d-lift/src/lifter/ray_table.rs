//! Per-pixel normalised ray coordinates of a camera, computed once.

use seg3d_core::Camera;

/// Per-pixel normalised ray coordinates, computed once per camera so that
/// lifting does no undistortion work per frame.
#[derive(Clone, Debug)]
pub(crate) enum RayTable {
    /// No distortion: `x_n` depends only on the column, `y_n` only on the row.
    Pinhole { xs: Vec<f64>, ys: Vec<f64> },
    /// Distortion: one `(x_n, y_n)` per pixel, NaN where undistortion failed.
    Full { width: usize, xy: Vec<[f64; 2]> },
}

impl RayTable {
    pub(crate) fn new(camera: &Camera) -> RayTable {
        let (w, h) = (camera.width as usize, camera.height as usize);
        match camera.active_distortion() {
            None => RayTable::Pinhole {
                xs: (0..w).map(|u| (u as f64 - camera.cx) / camera.fx).collect(),
                ys: (0..h).map(|v| (v as f64 - camera.cy) / camera.fy).collect(),
            },
            Some(_) => {
                let mut xy = Vec::with_capacity(w * h);
                for v in 0..h {
                    for u in 0..w {
                        let n = camera.normalized(u as f64, v as f64).unwrap_or((f64::NAN, f64::NAN));
                        xy.push([n.0, n.1]);
                    }
                }
                RayTable::Full { width: w, xy }
            }
        }
    }

    /// `(x_n, y_n)` of pixel `(u, v)`; NaN where undistortion failed.
    #[inline(always)]
    pub(crate) fn get(&self, u: usize, v: usize) -> (f64, f64) {
        match self {
            RayTable::Pinhole { xs, ys } => (xs[u], ys[v]),
            RayTable::Full { width, xy } => {
                let p = xy[v * width + u];
                (p[0], p[1])
            }
        }
    }
}

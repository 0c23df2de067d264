//! The object's own surface depth at any image point, from the object's
//! lifted points near it: a local planar fit.
//!
//! Model. For a plane `a·X = 1` in the camera frame, `1/z = a_z + a_x x_n +
//! a_y y_n` is *exactly* affine in the normalised image coordinates
//! `(x_n, y_n)`, whatever the plane's tilt. So the depth near an image point
//! is taken from the least-squares affine fit of `1/z` to the object's points
//! (after erosion and the depth filter: the points that belong to the
//! object) in a square window about it (Chebyshev radius), evaluated at the
//! point. A planar face is
//! reproduced exactly, inside its points or extrapolated to its outline; noise
//! averages over the points (standard error `σ(z) · √leverage`, the usual
//! least-squares prediction error); curvature and creases show as residuals.
//!
//! A fit is *planar* when the RMS residual, in depth, is what noise on a
//! plane gives: at most `σ(z) (1 + 3 / √(2n))` for `n` points (the RMS of `n`
//! normal residuals has a relative standard deviation of about `1 / √(2n)`:
//! this is its 3-sigma upper limit; a window that mixes in a little of the
//! next face adds to it), plus 10 µm. The floor covers f32 depth rounding (6·10⁻⁸ z, 0.07 µm
//! at 1.2 m) with a wide margin; it rejects creases, even a window that
//! takes in only a few pixels of the next face (0.05 mm RMS, and its
//! extrapolation to the outline 1.6 mm off, at a box's corner seen from 15°),
//! and the grazing rim of a sphere or cylinder.
//!
//! Cost. The least-squares moments of every window are differences of
//! per-row prefix sums (taken about one of the object's points, so that the
//! sums stay small and lose no precision), so a fit costs one subtraction per
//! window row, not one accumulation per pixel.

use nalgebra::Vector3;

use crate::lifter::mask_ops::Rect;

/// RMS residual, metres, a fit may have beyond 3σ(z) and still count as planar.
pub(crate) const PLANARITY_FLOOR_M: f64 = 1e-5;

/// The object's points, indexed by pixel for neighbourhood queries.
pub(crate) struct Samples {
    win: Rect,
    index: Vec<u32>,
    /// Camera-frame points, metres.
    pub points: Vec<Vector3<f64>>,
    /// Their pixels.
    pub pixels: Vec<[u32; 2]>,
    /// `(x/z, y/z, 1/z)` of the point the moments are taken about.
    origin: [f64; 3],
    /// Per window row, prefix sums (`win.width() + 1` per row) of the moments
    /// `1, x, y, w, xx, xy, yy, xw, yw, ww` of `(x/z, y/z, 1/z) - origin`.
    prefix: Vec<[f64; 10]>,
}

/// A local affine fit `1/z = w0 + bx (x_n - xm) + by (y_n - ym)`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct LocalPlane {
    xm: f64,
    ym: f64,
    w0: f64,
    bx: f64,
    by: f64,
    n: f64,
    // Inverse of the centred 2x2 scatter matrix.
    sinv: [f64; 3],
    /// RMS residual, metres of depth.
    pub rms_z: f64,
}

impl LocalPlane {
    /// Depth at normalised coordinates; `None` where the fitted plane is
    /// behind the camera along that ray.
    pub fn z_at(&self, xn: f64, yn: f64) -> Option<f64> {
        let w = self.w0 + self.bx * (xn - self.xm) + self.by * (yn - self.ym);
        (w > 0.0 && w.is_finite()).then(|| 1.0 / w)
    }

    /// The least-squares leverage of a prediction at `(xn, yn)`: its variance
    /// over one sample's.
    pub fn leverage(&self, xn: f64, yn: f64) -> f64 {
        let (dx, dy) = (xn - self.xm, yn - self.ym);
        1.0 / self.n + self.sinv[0] * dx * dx + 2.0 * self.sinv[1] * dx * dy + self.sinv[2] * dy * dy
    }

    /// Whether the residuals are those of noise on a plane: RMS within
    /// `σ (1 + 3 / √(2n)) + floor` (see the module docs).
    pub fn is_planar(&self, sigma_z: f64) -> bool {
        self.rms_z <= sigma_z * (1.0 + 3.0 / (2.0 * self.n).sqrt()) + PLANARITY_FLOOR_M
    }
}

impl Samples {
    /// Indexes `points` (camera frame, f32 as lifted) at `pixels`, all inside `win`.
    pub fn new(win: Rect, points: &[[f32; 3]], pixels: &[[u32; 2]]) -> Samples {
        let (ww, wh) = (win.width(), win.height());
        let mut index = vec![u32::MAX; ww * wh];
        for (k, p) in pixels.iter().enumerate() {
            let (x, y) = (p[0] as usize - win.x0, p[1] as usize - win.y0);
            index[y * ww + x] = k as u32;
        }
        let points: Vec<Vector3<f64>> =
            points.iter().map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect();
        let q = |p: &Vector3<f64>| [p.x / p.z, p.y / p.z, 1.0 / p.z];
        let origin = points.first().map(q).unwrap_or([0.0; 3]);
        let mut prefix = vec![[0.0f64; 10]; (ww + 1) * wh];
        for y in 0..wh {
            let row = &mut prefix[y * (ww + 1)..(y + 1) * (ww + 1)];
            for x in 0..ww {
                let mut acc = row[x];
                let k = index[y * ww + x];
                if k != u32::MAX {
                    let n = q(&points[k as usize]);
                    let (a, b, c) = (n[0] - origin[0], n[1] - origin[1], n[2] - origin[2]);
                    for (s, m) in acc.iter_mut().zip([1.0, a, b, c, a * a, a * b, b * b, a * c, b * c, c * c]) {
                        *s += m;
                    }
                }
                row[x + 1] = acc;
            }
        }
        Samples { win, index, points, pixels: pixels.to_vec(), origin, prefix }
    }

    /// The sample at pixel `(u, v)`, if any.
    pub fn index_at(&self, u: u32, v: u32) -> Option<usize> {
        let (u, v) = (u as usize, v as usize);
        if u < self.win.x0 || v < self.win.y0 || u >= self.win.x1 || v >= self.win.y1 {
            return None;
        }
        let k = self.index[(v - self.win.y0) * self.win.width() + (u - self.win.x0)];
        (k != u32::MAX).then_some(k as usize)
    }

    /// The window rows and columns (inclusive, window coordinates) within
    /// Chebyshev `radius` of `(u, v)`; `None` when that misses the window.
    fn window(&self, u: f64, v: f64, radius: f64) -> Option<(usize, usize, usize, usize)> {
        let x0 = (u - radius - self.win.x0 as f64).ceil().max(0.0);
        let y0 = (v - radius - self.win.y0 as f64).ceil().max(0.0);
        let x1 = (u + radius - self.win.x0 as f64).floor().min(self.win.width() as f64 - 1.0);
        let y1 = (v + radius - self.win.y0 as f64).floor().min(self.win.height() as f64 - 1.0);
        (x0 <= x1 && y0 <= y1).then_some((x0 as usize, y0 as usize, x1 as usize, y1 as usize))
    }

    /// The nearest sample within `radius` pixels (Euclidean, from pixel
    /// centres) of `(u, v)`: (index, distance in pixels).
    pub fn nearest(&self, u: f64, v: f64, radius: f64) -> Option<(usize, f64)> {
        let (x0, y0, x1, y1) = self.window(u, v, radius)?;
        let mut best: Option<(usize, f64)> = None;
        for y in y0..=y1 {
            for x in x0..=x1 {
                let k = self.index[y * self.win.width() + x];
                if k == u32::MAX {
                    continue;
                }
                let d2 = ((self.win.x0 + x) as f64 - u).powi(2) + ((self.win.y0 + y) as f64 - v).powi(2);
                if d2 <= radius * radius && best.is_none_or(|(_, b)| d2 < b) {
                    best = Some((k as usize, d2));
                }
            }
        }
        best.map(|(k, d2)| (k, d2.sqrt()))
    }

    /// The affine fit of `1/z` to the samples within Chebyshev `radius`
    /// pixels of `(u, v)`; `None` with fewer than 6 samples or samples on one line.
    pub fn fit(&self, u: f64, v: f64, radius: f64) -> Option<LocalPlane> {
        let (x0, y0, x1, y1) = self.window(u, v, radius)?;
        let stride = self.win.width() + 1;
        let mut m = [0.0f64; 10];
        for y in y0..=y1 {
            let (a, b) = (&self.prefix[y * stride + x1 + 1], &self.prefix[y * stride + x0]);
            for k in 0..10 {
                m[k] += a[k] - b[k];
            }
        }
        let nf = m[0].round();
        if nf < 6.0 {
            return None;
        }
        let o = self.origin;
        let (mx, my, mw) = (m[1] / nf, m[2] / nf, m[3] / nf);
        let sxx = m[4] - nf * mx * mx;
        let sxy = m[5] - nf * mx * my;
        let syy = m[6] - nf * my * my;
        let sxw = m[7] - nf * mx * mw;
        let syw = m[8] - nf * my * mw;
        let sww = m[9] - nf * mw * mw;
        let det = sxx * syy - sxy * sxy;
        // Samples on (nearly) one line: the slope across it is undetermined.
        if det.is_nan() || det <= 1e-9 * (sxx + syy) * (sxx + syy) {
            return None;
        }
        let sinv = [syy / det, -sxy / det, sxx / det];
        let bx = sinv[0] * sxw + sinv[1] * syw;
        let by = sinv[1] * sxw + sinv[2] * syw;
        // Residual sum of squares in 1/z, turned into depth at the mean depth.
        let rss = (sww - bx * sxw - by * syw).max(0.0);
        let w0 = mw + o[2];
        let z = 1.0 / w0;
        Some(LocalPlane { xm: mx + o[0], ym: my + o[1], w0, bx, by, n: nf, sinv, rms_z: (rss / nf).sqrt() * z * z })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points of the plane z = 1 + 0.3 x_world (tilted) seen by a 525 px camera.
    fn tilted(win: Rect) -> (Vec<[f32; 3]>, Vec<[u32; 2]>) {
        let (mut pts, mut pix) = (Vec::new(), Vec::new());
        for v in win.y0..win.y1 {
            for u in win.x0..win.x1 {
                let (xn, yn) = ((u as f64 - 320.0) / 525.0, (v as f64 - 240.0) / 525.0);
                // Plane 1/z = 1 - 0.3 x_n  <=>  z - 0.3 x = ... exact in 1/z.
                let z = 1.0 / (1.0 - 0.3 * xn + 0.1 * yn);
                pts.push([(xn * z) as f32, (yn * z) as f32, z as f32]);
                pix.push([u as u32, v as u32]);
            }
        }
        (pts, pix)
    }

    #[test]
    fn a_plane_extrapolates_exactly_and_a_crease_is_not_planar() {
        let win = Rect { x0: 300, y0: 200, x1: 340, y1: 240 };
        let (pts, pix) = tilted(win);
        let s = Samples::new(win, &pts, &pix);
        // Extrapolate 3 px beyond the left edge of the samples.
        let fit = s.fit(297.0, 220.0, 6.0).unwrap();
        assert_eq!(fit.n, 4.0 * 13.0);
        let (xn, yn) = ((297.0 - 320.0) / 525.0, (220.0 - 240.0) / 525.0);
        let truth = 1.0 / (1.0 - 0.3 * xn + 0.1 * yn);
        // f32 points: relative error 6e-8 per coordinate.
        assert!((fit.z_at(xn, yn).unwrap() - truth).abs() < 1e-6);
        assert!(fit.is_planar(0.0), "{}", fit.rms_z);
        assert!(fit.leverage(xn, yn) > 1.0 / 60.0);
        // A 1 cm step in the middle: a crease/edge, far from planar.
        let stepped: Vec<[f32; 3]> =
            pts.iter().zip(&pix).map(|(p, q)| if q[0] >= 320 { [p[0], p[1], p[2] + 0.01] } else { *p }).collect();
        let s = Samples::new(win, &stepped, &pix);
        assert!(!s.fit(320.0, 220.0, 4.0).unwrap().is_planar(0.0));
        // Nearest sample and too few samples.
        assert_eq!(s.nearest(298.5, 220.0, 3.0).map(|(_, d)| d), Some(1.5));
        assert!(s.fit(296.0, 220.0, 4.5).is_none(), "one column of samples is a line");
    }
}

//! What nalgebra lacks for scenes that must come out the same to the bit everywhere: a sine and
//! cosine built from exact IEEE operations only (the platform `sin`/`cos` may differ in the last
//! bit between C libraries, which would change the bytes of a scene from one machine to
//! another), and the few vector and matrix products whose evaluation order nalgebra does not
//! pin down the way the scenes were generated.
//!
//! The geometry uses nalgebra's [`Vector3`] and [`Matrix3`]. Its `+`, `-`, scalar `*`, negation,
//! `cross`, `dot` and `norm` round exactly as the expressions written out here would (nalgebra
//! special-cases 3-vectors to `a.x * b.x + a.y * b.y + a.z * b.z`); matrix products go through
//! its gemv/gemm kernels and `normalize` divides by the norm, so those are written out below.

use seg3d_core::nalgebra::{Matrix3, Vector3};

/// Rotation about +z by the angle whose cosine and sine are given.
pub fn rot_z(c: f64, s: f64) -> Matrix3<f64> {
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// `m * v`, each row as `m[(i, 0)] * v.x + m[(i, 1)] * v.y + m[(i, 2)] * v.z`.
pub fn apply(m: &Matrix3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::from_fn(|i, _| m[(i, 0)] * v.x + m[(i, 1)] * v.y + m[(i, 2)] * v.z)
}

/// `m^T * v`, each entry as `m[(0, j)] * v.x + m[(1, j)] * v.y + m[(2, j)] * v.z`.
pub fn apply_transposed(m: &Matrix3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::from_fn(|j, _| m[(0, j)] * v.x + m[(1, j)] * v.y + m[(2, j)] * v.z)
}

/// `a * b`, each entry the iterator sum of `a[(i, k)] * b[(k, j)]` over k = 0, 1, 2.
pub fn mat_mul(a: &Matrix3<f64>, b: &Matrix3<f64>) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| (0..3).map(|k| a[(i, k)] * b[(k, j)]).sum())
}

/// The unit vector along `v`, as `v * (1 / |v|)` (nalgebra's `normalize` divides instead).
pub fn normalized(v: &Vector3<f64>) -> Vector3<f64> {
    v * (1.0 / v.norm())
}

/// The rows of `m`, as the ground truth's row-major `[[f64; 3]; 3]`.
pub fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

/// Sine and cosine of `degrees`, to within 2 ulp of the true values, from a range reduction to
/// [-45°, 45°] and Taylor series evaluated with additions and multiplications only.
pub fn sin_cos_deg(degrees: f64) -> (f64, f64) {
    // Reduce to [0, 360), then to an octant-centred quarter turn.
    let d = degrees.rem_euclid(360.0);
    let quarter = ((d + 45.0) / 90.0).floor();
    let r = (d - quarter * 90.0) * (std::f64::consts::PI / 180.0);
    let r2 = r * r;
    // Terms up to r^17 / 17!: |r| <= pi/4, so the next term is below 1e-19.
    let mut s = 0.0;
    let mut c = 0.0;
    let mut ts = r;
    let mut tc = 1.0;
    for k in 0..9 {
        s += ts;
        c += tc;
        let n = (2 * k + 2) as f64;
        ts *= -r2 / (n * (n + 1.0));
        tc *= -r2 / ((n - 1.0) * n);
    }
    match quarter as i64 % 4 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// The rotation by `|w|` degrees about the axis `w` (a rotation vector in degrees; zero gives
/// the identity), by Rodrigues' formula `I + sin θ K + (1 - cos θ) K²` with [`sin_cos_deg`].
pub fn rotation_vector_deg(w: &Vector3<f64>) -> Matrix3<f64> {
    let angle = w.norm();
    if angle == 0.0 {
        return Matrix3::identity();
    }
    let k = w * (1.0 / angle);
    let (s, c) = sin_cos_deg(angle);
    let skew = Matrix3::new(0.0, -k.z, k.y, k.z, 0.0, -k.x, -k.y, k.x, 0.0);
    Matrix3::identity() + skew * s + mat_mul(&skew, &skew) * (1.0 - c)
}

/// The unit quaternion `[x, y, z, w]` (`w >= 0`, TUM's order) of a rotation matrix, by
/// Shepperd's method: square roots and divisions only, so the same bits everywhere.
pub fn quaternion_xyzw(m: &Matrix3<f64>) -> [f64; 4] {
    let e = |i: usize, j: usize| m[(i, j)];
    let trace = e(0, 0) + e(1, 1) + e(2, 2);
    let q = if trace > 0.0 {
        let s = (trace + 1.0).sqrt() * 2.0;
        [(e(2, 1) - e(1, 2)) / s, (e(0, 2) - e(2, 0)) / s, (e(1, 0) - e(0, 1)) / s, s / 4.0]
    } else if e(0, 0) > e(1, 1) && e(0, 0) > e(2, 2) {
        let s = (1.0 + e(0, 0) - e(1, 1) - e(2, 2)).sqrt() * 2.0;
        [s / 4.0, (e(0, 1) + e(1, 0)) / s, (e(0, 2) + e(2, 0)) / s, (e(2, 1) - e(1, 2)) / s]
    } else if e(1, 1) > e(2, 2) {
        let s = (1.0 + e(1, 1) - e(0, 0) - e(2, 2)).sqrt() * 2.0;
        [(e(0, 1) + e(1, 0)) / s, s / 4.0, (e(1, 2) + e(2, 1)) / s, (e(0, 2) - e(2, 0)) / s]
    } else {
        let s = (1.0 + e(2, 2) - e(0, 0) - e(1, 1)).sqrt() * 2.0;
        [(e(0, 2) + e(2, 0)) / s, (e(1, 2) + e(2, 1)) / s, s / 4.0, (e(1, 0) - e(0, 1)) / s]
    };
    let sign = if q[3] < 0.0 { -1.0 } else { 1.0 };
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    q.map(|c| sign * c / n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sin_cos_matches_the_library_closely() {
        for i in -800..800 {
            let deg = i as f64 * 0.573;
            let (s, c) = sin_cos_deg(deg);
            let r = deg.to_radians();
            assert!((s - r.sin()).abs() < 1e-15 && (c - r.cos()).abs() < 1e-15, "{deg}: {s} {c}");
        }
        assert_eq!(sin_cos_deg(90.0), (1.0, 0.0));
        assert_eq!(sin_cos_deg(0.0), (0.0, 1.0));
    }

    #[test]
    fn rotations_and_products() {
        let (s, c) = sin_cos_deg(30.0);
        let r = rot_z(c, s);
        let v = apply(&r, &Vector3::new(1.0, 0.0, 0.0));
        assert!((v.x - c).abs() < 1e-15 && (v.y - s).abs() < 1e-15);
        let back = apply_transposed(&r, &v);
        assert!((back - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-15);
        let i = mat_mul(&r, &rot_z(c, -s));
        for a in 0..3 {
            for b in 0..3 {
                assert!((i[(a, b)] - Matrix3::<f64>::identity()[(a, b)]).abs() < 1e-15);
            }
        }
        assert_eq!(rows(&r), [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]);
        assert!((normalized(&Vector3::new(3.0, 0.0, 4.0)) - Vector3::new(0.6, 0.0, 0.8)).norm() < 1e-15);
    }

    #[test]
    fn rotation_vectors_and_quaternions() {
        // 90 degrees about z maps x to y; its quaternion is (0, 0, sin 45, cos 45).
        let r = rotation_vector_deg(&Vector3::new(0.0, 0.0, 90.0));
        assert!((apply(&r, &Vector3::x()) - Vector3::y()).norm() < 1e-15);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let q = quaternion_xyzw(&r);
        for (a, b) in q.iter().zip([0.0, 0.0, h, h]) {
            assert!((a - b).abs() < 1e-15, "{q:?}");
        }
        assert_eq!(rotation_vector_deg(&Vector3::zeros()), Matrix3::identity());
        // Each branch of Shepperd's method (180 degrees about x, y and z, where the trace is -1,
        // and a generic rotation): the quaternion's own matrix is the rotation.
        for w in [[180.0, 0.0, 0.0], [0.0, 180.0, 0.0], [0.0, 0.0, 180.0], [20.0, -35.0, 50.0]] {
            let m = rotation_vector_deg(&Vector3::from(w));
            let got = quaternion_xyzw(&m);
            let [x, y, z, qw] = got;
            #[rustfmt::skip]
            let back = Matrix3::new(
                1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - qw * z), 2.0 * (x * z + qw * y),
                2.0 * (x * y + qw * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - qw * x),
                2.0 * (x * z - qw * y), 2.0 * (y * z + qw * x), 1.0 - 2.0 * (x * x + y * y),
            );
            assert!((back - m).abs().max() < 1e-15, "{w:?}: {got:?}");
            assert!(got[3] >= 0.0);
        }
    }

    #[test]
    fn written_out_products_match_the_hand_expressions() {
        // The exact expressions of the vector kit this module replaced, on awkward values.
        let m = Matrix3::new(0.1, -0.7, 1e-3, 0.3, 0.9, -2.5, 1.7, 0.2, 0.4);
        let v = Vector3::new(0.33, -1.1, 2.9);
        let w = Vector3::new(-0.21, 0.57, 1.3);
        let row = |i: usize| m[(i, 0)] * v[0] + m[(i, 1)] * v[1] + m[(i, 2)] * v[2];
        let col = |j: usize| m[(0, j)] * v[0] + m[(1, j)] * v[1] + m[(2, j)] * v[2];
        for i in 0..3 {
            assert_eq!(apply(&m, &v)[i].to_bits(), row(i).to_bits());
            assert_eq!(apply_transposed(&m, &v)[i].to_bits(), col(i).to_bits());
        }
        let hand_dot = v[0] * w[0] + v[1] * w[1] + v[2] * w[2];
        assert_eq!(v.dot(&w).to_bits(), hand_dot.to_bits());
        assert_eq!(v.norm().to_bits(), (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().to_bits());
        let hand_cross = [v[1] * w[2] - v[2] * w[1], v[2] * w[0] - v[0] * w[2], v[0] * w[1] - v[1] * w[0]];
        assert_eq!(v.cross(&w), Vector3::from(hand_cross));
        let n = 1.0 / v.norm();
        assert_eq!(normalized(&v), Vector3::new(v[0] * n, v[1] * n, v[2] * n));
    }
}

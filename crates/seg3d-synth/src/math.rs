//! Small vector and rotation helpers, and a sine/cosine built from exact IEEE operations only
//! (the platform `sin`/`cos` may differ in the last bit between C libraries, which would change
//! the bytes of a scene from one machine to another).

use std::ops::{Add, Mul, Neg, Sub};

/// A 3-vector of f64.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct V3(pub [f64; 3]);

impl V3 {
    /// From components.
    pub const fn new(x: f64, y: f64, z: f64) -> V3 {
        V3([x, y, z])
    }
    /// x.
    pub fn x(self) -> f64 {
        self.0[0]
    }
    /// y.
    pub fn y(self) -> f64 {
        self.0[1]
    }
    /// z.
    pub fn z(self) -> f64 {
        self.0[2]
    }
    /// Dot product.
    pub fn dot(self, o: V3) -> f64 {
        self.0[0] * o.0[0] + self.0[1] * o.0[1] + self.0[2] * o.0[2]
    }
    /// Cross product.
    pub fn cross(self, o: V3) -> V3 {
        let (a, b) = (self.0, o.0);
        V3([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
    }
    /// Euclidean length.
    pub fn norm(self) -> f64 {
        self.dot(self).sqrt()
    }
    /// Unit vector in this direction.
    pub fn normalized(self) -> V3 {
        self * (1.0 / self.norm())
    }
    /// Component-wise product.
    pub fn hadamard(self, o: V3) -> V3 {
        V3([self.0[0] * o.0[0], self.0[1] * o.0[1], self.0[2] * o.0[2]])
    }
}

impl Add for V3 {
    type Output = V3;
    fn add(self, o: V3) -> V3 {
        V3([self.0[0] + o.0[0], self.0[1] + o.0[1], self.0[2] + o.0[2]])
    }
}
impl Sub for V3 {
    type Output = V3;
    fn sub(self, o: V3) -> V3 {
        V3([self.0[0] - o.0[0], self.0[1] - o.0[1], self.0[2] - o.0[2]])
    }
}
impl Mul<f64> for V3 {
    type Output = V3;
    fn mul(self, s: f64) -> V3 {
        V3([self.0[0] * s, self.0[1] * s, self.0[2] * s])
    }
}
impl Neg for V3 {
    type Output = V3;
    fn neg(self) -> V3 {
        V3([-self.0[0], -self.0[1], -self.0[2]])
    }
}

/// A 3x3 matrix, row-major.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct M3(pub [[f64; 3]; 3]);

impl M3 {
    /// The identity.
    pub const IDENTITY: M3 = M3([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);

    /// From three rows.
    pub fn from_rows(a: V3, b: V3, c: V3) -> M3 {
        M3([a.0, b.0, c.0])
    }

    /// Rotation about +z by the angle whose cosine and sine are given.
    pub fn rot_z(c: f64, s: f64) -> M3 {
        M3([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    }

    /// `self * v`.
    pub fn apply(&self, v: V3) -> V3 {
        let m = &self.0;
        V3([
            m[0][0] * v.0[0] + m[0][1] * v.0[1] + m[0][2] * v.0[2],
            m[1][0] * v.0[0] + m[1][1] * v.0[1] + m[1][2] * v.0[2],
            m[2][0] * v.0[0] + m[2][1] * v.0[1] + m[2][2] * v.0[2],
        ])
    }

    /// `self^T * v`.
    pub fn apply_transposed(&self, v: V3) -> V3 {
        let m = &self.0;
        V3([
            m[0][0] * v.0[0] + m[1][0] * v.0[1] + m[2][0] * v.0[2],
            m[0][1] * v.0[0] + m[1][1] * v.0[1] + m[2][1] * v.0[2],
            m[0][2] * v.0[0] + m[1][2] * v.0[1] + m[2][2] * v.0[2],
        ])
    }

    /// `self * o`.
    pub fn mul(&self, o: &M3) -> M3 {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x = (0..3).map(|k| self.0[i][k] * o.0[k][j]).sum();
            }
        }
        M3(r)
    }

    /// Column `j`.
    pub fn column(&self, j: usize) -> V3 {
        V3([self.0[0][j], self.0[1][j], self.0[2][j]])
    }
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
        let r = M3::rot_z(c, s);
        let v = r.apply(V3::new(1.0, 0.0, 0.0));
        assert!((v.x() - c).abs() < 1e-15 && (v.y() - s).abs() < 1e-15);
        let back = r.apply_transposed(v);
        assert!((back - V3::new(1.0, 0.0, 0.0)).norm() < 1e-15);
        let i = r.mul(&M3::rot_z(c, -s));
        for a in 0..3 {
            for b in 0..3 {
                assert!((i.0[a][b] - M3::IDENTITY.0[a][b]).abs() < 1e-15);
            }
        }
        assert_eq!(V3::new(1.0, 0.0, 0.0).cross(V3::new(0.0, 1.0, 0.0)), V3::new(0.0, 0.0, 1.0));
    }
}

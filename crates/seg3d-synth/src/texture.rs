//! Surface colours: a base colour with an optional second colour in stripes or a checker
//! pattern, plus a fine "grain" (hashed per 5 mm cell) so that surfaces are not flat colour.

use seg3d_core::nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::rng::{Rng, splitmix64};

/// How the two colours of a material are laid out, in the surface's own coordinates (local
/// frame for objects, world frame for the room and table), metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Pattern {
    /// The base colour only.
    Solid,
    /// Bands of width `period / 2` across `axis` (0 = x, 1 = y, 2 = z).
    Stripes {
        /// Axis the bands repeat along.
        axis: usize,
        /// Repeat length.
        period: f64,
    },
    /// A 3D checker of cells `period` wide.
    Checker {
        /// Cell size.
        period: f64,
    },
}

/// A Lambertian surface.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Material {
    /// Linear RGB albedo in [0, 1].
    pub base: [f64; 3],
    /// The pattern's second colour.
    pub second: [f64; 3],
    /// Layout of the two colours.
    pub pattern: Pattern,
    /// Relative brightness variation of the grain, e.g. 0.06 for ±6 %.
    pub grain: f64,
}

impl Material {
    /// A single-colour material with grain.
    pub fn solid(base: [f64; 3], grain: f64) -> Material {
        Material { base, second: base, pattern: Pattern::Solid, grain }
    }

    /// The albedo at surface point `p` (pattern coordinates).
    pub fn albedo(&self, p: Vector3<f64>) -> Vector3<f64> {
        let second = match self.pattern {
            Pattern::Solid => false,
            Pattern::Stripes { axis, period } => (p[axis] / period * 2.0).floor().rem_euclid(2.0) != 0.0,
            Pattern::Checker { period } => {
                let s: f64 = p.iter().map(|c| (c / period).floor()).sum();
                s.rem_euclid(2.0) != 0.0
            }
        };
        let c = if second { self.second } else { self.base };
        let cell = <[f64; 3]>::from(p).map(|c| (c * 200.0).floor() as i64 as u64);
        let h = splitmix64(cell[0] ^ splitmix64(cell[1] ^ splitmix64(cell[2])));
        let g = 1.0 + self.grain * ((h >> 11) as f64 * (2.0 / (1u64 << 53) as f64) - 1.0);
        Vector3::from(c.map(|x| (x * g).clamp(0.0, 1.0)))
    }
}

/// RGB of a hue in [0, 6), saturation and value in [0, 1] (piecewise linear, exact arithmetic).
pub fn hsv(h: f64, s: f64, v: f64) -> [f64; 3] {
    let i = h.floor();
    let f = h - i;
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    match i as i64 % 6 {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    }
}

/// A random saturated colour.
pub fn random_colour(rng: &mut Rng) -> [f64; 3] {
    hsv(rng.range(0.0, 6.0), rng.range(0.45, 0.95), rng.range(0.35, 0.95))
}

/// A random object material: solid, striped or checkered with a second random colour.
pub fn random_object_material(rng: &mut Rng) -> Material {
    let base = random_colour(rng);
    let second = if rng.chance(0.5) { base.map(|c| c * 0.45) } else { random_colour(rng) };
    let pattern = match rng.below(3) {
        0 => Pattern::Solid,
        1 => Pattern::Stripes { axis: rng.below(3) as usize, period: rng.range(0.02, 0.08) },
        _ => Pattern::Checker { period: rng.range(0.015, 0.05) },
    };
    Material { base, second, pattern, grain: rng.range(0.02, 0.08) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_alternate_and_grain_is_bounded() {
        let m = Material {
            base: [0.5, 0.5, 0.5],
            second: [0.1, 0.1, 0.1],
            pattern: Pattern::Stripes { axis: 0, period: 0.1 },
            grain: 0.05,
        };
        let a = m.albedo(Vector3::new(0.01, 0.0, 0.0));
        let b = m.albedo(Vector3::new(0.06, 0.0, 0.0));
        assert!((a.x - 0.5).abs() <= 0.025 + 1e-12 && (b.x - 0.1).abs() <= 0.005 + 1e-12);
        let c = Material { pattern: Pattern::Checker { period: 0.1 }, ..m };
        assert_ne!(c.albedo(Vector3::new(0.05, 0.05, 0.05)).x > 0.3, c.albedo(Vector3::new(0.15, 0.05, 0.05)).x > 0.3);
        assert_eq!(hsv(0.0, 1.0, 1.0), [1.0, 0.0, 0.0]);
        assert_eq!(hsv(2.0, 1.0, 1.0), [0.0, 1.0, 0.0]);
    }
}

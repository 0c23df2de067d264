//! The object classes, with real-world size ranges, and how each is built from primitives.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::rng::Rng;
use crate::shapes::Primitive;

/// An object class.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObjectClass {
    /// A cardboard box: a cuboid 8-30 cm wide, 6 cm to its width deep, 5-25 cm high.
    Box,
    /// A book lying flat: a cuboid 15-28 cm by 10-21 cm, 1.2-5 cm thick.
    Book,
    /// A cup: a cylinder of radius 3.5-5 cm, 8-12 cm high.
    Cup,
    /// A bottle: a cylindrical body (radius 3-4.5 cm, 60 % of the height), a conical shoulder
    /// (15 %) and a neck (radius 1.1-1.6 cm, 25 %); 18-30 cm high.
    Bottle,
    /// A ball: a sphere of radius 3.3 cm (tennis ball) to 11 cm (football).
    Ball,
}

/// Full object dimensions, metres: `width` along the object's local x axis, `depth` along its
/// local y axis (both horizontal; `width >= depth`), `height` along the vertical local z axis.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Dimensions {
    /// Extent along local x.
    pub width: f64,
    /// Extent along local z (vertical).
    pub height: f64,
    /// Extent along local y.
    pub depth: f64,
}

impl Dimensions {
    /// The three extents in decreasing order: what seg3d-lift's PCA box (`Obb::extents`, axes by
    /// decreasing spread) reports for a cloud covering the whole object surface.
    pub fn sorted_extents(&self) -> [f64; 3] {
        let mut e = [self.width, self.height, self.depth];
        e.sort_by(|a, b| b.total_cmp(a));
        e
    }
}

impl ObjectClass {
    /// Every class, in label order.
    pub const ALL: [ObjectClass; 5] =
        [ObjectClass::Box, ObjectClass::Book, ObjectClass::Cup, ObjectClass::Bottle, ObjectClass::Ball];

    /// The class name as written in the ground truth.
    pub fn name(self) -> &'static str {
        match self {
            ObjectClass::Box => "box",
            ObjectClass::Book => "book",
            ObjectClass::Cup => "cup",
            ObjectClass::Bottle => "bottle",
            ObjectClass::Ball => "ball",
        }
    }

    /// Samples a size and returns the dimensions and the primitives (local frame: z up, origin
    /// at the centre of the base, which rests on the table).
    pub fn build(self, rng: &mut Rng) -> (Dimensions, Vec<Primitive>) {
        let cuboid = |w: f64, d: f64, h: f64| {
            (
                Dimensions { width: w, height: h, depth: d },
                vec![Primitive::Cuboid { min: [-w / 2.0, -d / 2.0, 0.0], max: [w / 2.0, d / 2.0, h] }],
            )
        };
        match self {
            ObjectClass::Box => {
                let w = rng.range(0.08, 0.30);
                let d = rng.range(0.06, w);
                cuboid(w, d, rng.range(0.05, 0.25))
            }
            ObjectClass::Book => {
                let w = rng.range(0.15, 0.28);
                let d = rng.range(0.10, w.min(0.21));
                cuboid(w, d, rng.range(0.012, 0.05))
            }
            ObjectClass::Cup => {
                let r = rng.range(0.035, 0.05);
                let h = rng.range(0.08, 0.12);
                (
                    Dimensions { width: 2.0 * r, height: h, depth: 2.0 * r },
                    vec![Primitive::Cylinder { radius: r, z0: 0.0, z1: h }],
                )
            }
            ObjectClass::Bottle => {
                let r = rng.range(0.03, 0.045);
                let rn = rng.range(0.011, 0.016);
                let h = rng.range(0.18, 0.30);
                let (z_body, z_neck) = (0.6 * h, 0.75 * h);
                (
                    Dimensions { width: 2.0 * r, height: h, depth: 2.0 * r },
                    vec![
                        Primitive::Cylinder { radius: r, z0: 0.0, z1: z_body },
                        Primitive::Frustum { r0: r, r1: rn, z0: z_body, z1: z_neck },
                        Primitive::Cylinder { radius: rn, z0: z_neck, z1: h },
                    ],
                )
            }
            ObjectClass::Ball => {
                let r = rng.range(0.033, 0.11);
                let d = 2.0 * r;
                (Dimensions { width: d, height: d, depth: d }, vec![Primitive::Sphere { radius: r, cz: r }])
            }
        }
    }

    /// Radius of the object's footprint on the table (for placing objects without overlap).
    pub fn footprint_radius(dims: &Dimensions) -> f64 {
        0.5 * (dims.width * dims.width + dims.depth * dims.depth).sqrt()
    }
}

impl fmt::Display for ObjectClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ObjectClass {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        ObjectClass::ALL.iter().copied().find(|c| c.name() == s).ok_or_else(|| {
            format!("unknown class `{s}`; the classes are {}", ObjectClass::ALL.map(|c| c.name()).join(", "))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_class_fits_its_dimensions() {
        let mut rng = Rng::new(3, 0);
        for _ in 0..50 {
            for c in ObjectClass::ALL {
                let (d, prims) = c.build(&mut rng);
                assert!(d.width >= d.depth, "{c}: {d:?}");
                let mut lo = [f64::INFINITY; 3];
                let mut hi = [f64::NEG_INFINITY; 3];
                for p in &prims {
                    let (a, b) = p.bounds();
                    for k in 0..3 {
                        lo[k] = lo[k].min(a[k]);
                        hi[k] = hi[k].max(b[k]);
                    }
                }
                let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
                for (e, want) in ext.iter().zip([d.width, d.depth, d.height]) {
                    assert!((e - want).abs() < 1e-12, "{c}: {ext:?} vs {d:?}");
                }
                assert!(lo[2].abs() < 1e-12, "{c} rests on z = 0");
            }
        }
        assert_eq!("cup".parse::<ObjectClass>(), Ok(ObjectClass::Cup));
        assert!("chair".parse::<ObjectClass>().is_err());
    }
}

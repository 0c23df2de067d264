//! The object classes, with real-world size ranges, and how each is built from primitives;
//! and the sizes of the four objects the paper measured (its Table 2).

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
    /// A clock: a disc of radius 8-16 cm, 2-5 cm thick, standing on its edge (its axis
    /// horizontal, along the local y axis: the diameter is its width and height) or lying flat
    /// (axis vertical: the diameter is its width and depth), each with probability 1/2.
    Clock,
}

/// How object sizes are chosen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SizeMode {
    /// Drawn from the class's range (the default).
    #[default]
    Random,
    /// The paper's objects exactly ([`ObjectClass::build_paper`]); only for the classes it
    /// measured, [`ObjectClass::PAPER`].
    Paper,
}

impl SizeMode {
    /// Whether this is [`SizeMode::Random`] (the default, left out of the JSON).
    pub fn is_random(&self) -> bool {
        *self == SizeMode::Random
    }
}

/// The dimension an object's symmetry axis runs along.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// Local x: [`Dimensions::width`].
    Width,
    /// Local z (vertical): [`Dimensions::height`].
    Height,
    /// Local y: [`Dimensions::depth`].
    Depth,
}

/// A disc's diameter and which of its dimensions it is: the diameter spans the two
/// dimensions other than `axis`, and `axis` is its thickness.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Diameter {
    /// The diameter, metres.
    pub diameter_m: f64,
    /// The dimension the disc's axis runs along: `depth` for a disc standing on its edge
    /// (its diameter is its width and its height), `height` for one lying flat (its width and
    /// its depth).
    pub axis: Axis,
}

/// The paper's objects (Table 2). The paper gives one size per object, the one it measured:
/// the book's width, the bottle's height, the clock's diameter and the cup's width; the other
/// dimensions are ordinary values for such objects.
pub mod paper_size {
    /// The book's width (its longer side), metres: the paper's 203 mm.
    pub const BOOK_WIDTH_M: f64 = 0.203;
    /// The book's depth (shorter side): 127 mm, with the width a 5 x 8 inch book.
    pub const BOOK_DEPTH_M: f64 = 0.127;
    /// The book's thickness: 25 mm.
    pub const BOOK_THICKNESS_M: f64 = 0.025;
    /// The bottle's height, metres: the paper's 126 mm.
    pub const BOTTLE_HEIGHT_M: f64 = 0.126;
    /// The bottle's body radius: 30 mm (60 mm across), the smallest of the class's range.
    pub const BOTTLE_RADIUS_M: f64 = 0.030;
    /// The bottle's neck radius: 12 mm.
    pub const BOTTLE_NECK_RADIUS_M: f64 = 0.012;
    /// The clock's diameter, metres: the paper's 228 mm.
    pub const CLOCK_DIAMETER_M: f64 = 0.228;
    /// The clock's thickness: 40 mm.
    pub const CLOCK_THICKNESS_M: f64 = 0.040;
    /// The cup's width (its diameter), metres: the paper's 76 mm.
    pub const CUP_WIDTH_M: f64 = 0.076;
    /// The cup's height: 95 mm, a common mug's.
    pub const CUP_HEIGHT_M: f64 = 0.095;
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
    /// Every class, in label order (the clock, added later, last: the others keep their ids).
    pub const ALL: [ObjectClass; 6] = [
        ObjectClass::Box,
        ObjectClass::Book,
        ObjectClass::Cup,
        ObjectClass::Bottle,
        ObjectClass::Ball,
        ObjectClass::Clock,
    ];

    /// The classes scenes draw from by default ([`crate::SceneConfig::default`]): every class
    /// but the clock, so that a seed gives the scenes it gave before the clock existed.
    pub const STANDARD: [ObjectClass; 5] =
        [ObjectClass::Box, ObjectClass::Book, ObjectClass::Cup, ObjectClass::Bottle, ObjectClass::Ball];

    /// The paper's four objects, which [`SizeMode::Paper`] sizes.
    pub const PAPER: [ObjectClass; 4] = [ObjectClass::Book, ObjectClass::Bottle, ObjectClass::Cup, ObjectClass::Clock];

    /// The class name as written in the ground truth.
    pub fn name(self) -> &'static str {
        match self {
            ObjectClass::Box => "box",
            ObjectClass::Book => "book",
            ObjectClass::Cup => "cup",
            ObjectClass::Bottle => "bottle",
            ObjectClass::Ball => "ball",
            ObjectClass::Clock => "clock",
        }
    }

    /// Samples a size and returns the dimensions and the primitives (local frame: z up, origin
    /// at the centre of the base, which rests on the table).
    pub fn build(self, rng: &mut Rng) -> (Dimensions, Vec<Primitive>) {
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
                cup(r, rng.range(0.08, 0.12))
            }
            ObjectClass::Bottle => {
                let r = rng.range(0.03, 0.045);
                let rn = rng.range(0.011, 0.016);
                bottle(r, rn, rng.range(0.18, 0.30))
            }
            ObjectClass::Ball => ball(rng.range(0.033, 0.11)),
            ObjectClass::Clock => {
                let r = rng.range(0.08, 0.16);
                let t = rng.range(0.02, 0.05);
                clock(r, t, rng.chance(0.5))
            }
        }
    }

    /// The paper's object of this class ([`paper_size`]): `None` for the classes it did not
    /// measure (box, ball). A clock stands on its edge or lies flat, with probability 1/2 each
    /// (the one draw from `rng`).
    pub fn build_paper(self, rng: &mut Rng) -> Option<(Dimensions, Vec<Primitive>)> {
        use paper_size::*;
        match self {
            ObjectClass::Box | ObjectClass::Ball => None,
            ObjectClass::Book => Some(cuboid(BOOK_WIDTH_M, BOOK_DEPTH_M, BOOK_THICKNESS_M)),
            ObjectClass::Cup => Some(cup(CUP_WIDTH_M / 2.0, CUP_HEIGHT_M)),
            ObjectClass::Bottle => Some(bottle(BOTTLE_RADIUS_M, BOTTLE_NECK_RADIUS_M, BOTTLE_HEIGHT_M)),
            ObjectClass::Clock => Some(clock(CLOCK_DIAMETER_M / 2.0, CLOCK_THICKNESS_M, rng.chance(0.5))),
        }
    }

    /// [`ObjectClass::build`] or [`ObjectClass::build_paper`] as `sizes` says.
    pub fn build_sized(self, sizes: SizeMode, rng: &mut Rng) -> Option<(Dimensions, Vec<Primitive>)> {
        match sizes {
            SizeMode::Random => Some(self.build(rng)),
            SizeMode::Paper => self.build_paper(rng),
        }
    }

    /// The diameter of a clock built by this crate (a disc: one cylinder, standing or lying);
    /// `None` for the other classes (a cup's or a bottle's diameter is its width and depth, a
    /// ball's every dimension) and for shapes of another kind.
    pub fn diameter(self, primitives: &[Primitive]) -> Option<Diameter> {
        match (self, primitives) {
            (ObjectClass::Clock, [Primitive::HorizontalCylinder { radius, .. }]) => {
                Some(Diameter { diameter_m: 2.0 * radius, axis: Axis::Depth })
            }
            (ObjectClass::Clock, [Primitive::Cylinder { radius, .. }]) => {
                Some(Diameter { diameter_m: 2.0 * radius, axis: Axis::Height })
            }
            _ => None,
        }
    }

    /// Radius of the object's footprint on the table (for placing objects without overlap).
    pub fn footprint_radius(dims: &Dimensions) -> f64 {
        0.5 * (dims.width * dims.width + dims.depth * dims.depth).sqrt()
    }
}

/// A cuboid `w` (x) by `d` (y) by `h` (z) on its base.
pub(crate) fn cuboid(w: f64, d: f64, h: f64) -> (Dimensions, Vec<Primitive>) {
    (
        Dimensions { width: w, height: h, depth: d },
        vec![Primitive::Cuboid { min: [-w / 2.0, -d / 2.0, 0.0], max: [w / 2.0, d / 2.0, h] }],
    )
}

/// A cup: a cylinder of radius `r`, `h` high.
fn cup(r: f64, h: f64) -> (Dimensions, Vec<Primitive>) {
    (Dimensions { width: 2.0 * r, height: h, depth: 2.0 * r }, vec![Primitive::Cylinder { radius: r, z0: 0.0, z1: h }])
}

/// A bottle `h` high: body of radius `r` (60 % of the height), a conical shoulder (15 %) and a
/// neck of radius `rn` (25 %).
fn bottle(r: f64, rn: f64, h: f64) -> (Dimensions, Vec<Primitive>) {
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

/// A ball of radius `r` resting on z = 0.
fn ball(r: f64) -> (Dimensions, Vec<Primitive>) {
    let d = 2.0 * r;
    (Dimensions { width: d, height: d, depth: d }, vec![Primitive::Sphere { radius: r, cz: r }])
}

/// A clock: a disc of radius `r`, `t` thick, standing on its edge (axis along local y) or
/// lying flat (axis vertical).
fn clock(r: f64, t: f64, standing: bool) -> (Dimensions, Vec<Primitive>) {
    let d = 2.0 * r;
    if standing {
        (
            Dimensions { width: d, height: d, depth: t },
            vec![Primitive::HorizontalCylinder { radius: r, y0: -t / 2.0, y1: t / 2.0, cz: r }],
        )
    } else {
        (Dimensions { width: d, height: t, depth: d }, vec![Primitive::Cylinder { radius: r, z0: 0.0, z1: t }])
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
        assert_eq!("clock".parse::<ObjectClass>(), Ok(ObjectClass::Clock));
        assert!("chair".parse::<ObjectClass>().is_err());
    }

    #[test]
    fn the_clock_comes_last_so_the_other_label_ids_stay() {
        // Label ids (seg3d-eval's category ids) are positions in ALL, plus one.
        assert_eq!(ObjectClass::ALL[..5], ObjectClass::STANDARD);
        assert_eq!(ObjectClass::STANDARD.map(|c| c.name()), ["box", "book", "cup", "bottle", "ball"]);
        assert_eq!(ObjectClass::ALL[5], ObjectClass::Clock);
        assert!(ObjectClass::PAPER.iter().all(|c| c.build_paper(&mut Rng::new(0, 0)).is_some()));
    }

    #[test]
    fn a_clock_stands_or_lies_and_names_its_diameter() {
        let mut rng = Rng::new(5, 0);
        let mut seen = [false; 2];
        for _ in 0..40 {
            let (d, prims) = ObjectClass::Clock.build(&mut rng);
            let dia = ObjectClass::Clock.diameter(&prims).unwrap();
            match dia.axis {
                Axis::Depth => {
                    assert_eq!((d.width, d.height), (dia.diameter_m, dia.diameter_m));
                    seen[0] = true;
                }
                Axis::Height => {
                    assert_eq!((d.width, d.depth), (dia.diameter_m, dia.diameter_m));
                    seen[1] = true;
                }
                Axis::Width => panic!("{d:?}"),
            }
            assert!((0.16..0.32).contains(&dia.diameter_m));
        }
        assert_eq!(seen, [true, true], "both stances in 40 clocks");
        assert_eq!(ObjectClass::Cup.diameter(&ObjectClass::Cup.build(&mut rng).1), None);
    }
}

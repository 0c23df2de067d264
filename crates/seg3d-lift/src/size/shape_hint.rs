//! What shape a class is, so that its size is measured the way that shape allows.

use serde::{Deserialize, Serialize};

/// The shape a class is measured as.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShapeHint {
    /// Anything else: height above the support plane and the footprint's
    /// minimum-area rectangle (length x width).
    BoxLike,
    /// Round about a vertical axis, standing upright (cup, bottle, glass,
    /// vase, bowl): height, and the diameter from the silhouette's tangent
    /// planes about the vertical axis.
    UprightCylinder,
    /// A ball: height, and the diameter from the silhouette's tangent cone.
    Sphere,
    /// A disc (clock, plate, frisbee), standing on its edge or lying flat
    /// (decided from the fitted face): height, footprint, and the diameter
    /// (the silhouette's width on the face plane, or about the vertical axis
    /// when lying flat).
    Disc,
}

impl ShapeHint {
    /// The shape of a class name: seg3d-synth's classes (`box`, `book`,
    /// `cup`, `bottle`, `ball`, `clock`) and the obvious COCO names; case and
    /// surrounding spaces are ignored, `_` and `-` read as spaces. Everything
    /// else is [`ShapeHint::BoxLike`].
    pub fn for_class(name: &str) -> ShapeHint {
        let name = name.trim().to_ascii_lowercase().replace(['_', '-'], " ");
        match name.as_str() {
            "cup" | "mug" | "bottle" | "wine glass" | "glass" | "vase" | "bowl" | "can" | "jar" => {
                ShapeHint::UprightCylinder
            }
            "ball" | "sports ball" | "orange" | "apple" => ShapeHint::Sphere,
            "clock" | "plate" | "frisbee" | "disc" | "disk" => ShapeHint::Disc,
            _ => ShapeHint::BoxLike,
        }
    }

    /// Whether the class has a diameter.
    pub fn is_round(self) -> bool {
        !matches!(self, ShapeHint::BoxLike)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_synth_and_coco_names() {
        for (name, hint) in [
            ("box", ShapeHint::BoxLike),
            ("book", ShapeHint::BoxLike),
            ("cup", ShapeHint::UprightCylinder),
            ("bottle", ShapeHint::UprightCylinder),
            ("wine glass", ShapeHint::UprightCylinder),
            ("wine_glass", ShapeHint::UprightCylinder),
            ("Vase", ShapeHint::UprightCylinder),
            ("bowl", ShapeHint::UprightCylinder),
            ("ball", ShapeHint::Sphere),
            ("sports ball", ShapeHint::Sphere),
            ("orange", ShapeHint::Sphere),
            ("apple", ShapeHint::Sphere),
            ("clock", ShapeHint::Disc),
            (" clock ", ShapeHint::Disc),
            ("laptop", ShapeHint::BoxLike),
            ("", ShapeHint::BoxLike),
        ] {
            assert_eq!(ShapeHint::for_class(name), hint, "{name:?}");
        }
        assert!(!ShapeHint::BoxLike.is_round() && ShapeHint::Disc.is_round());
    }
}

//! The one size every output shows for an object: its gravity-aligned size on the support
//! plane ([`ObjectSize`]) read as width x height x depth on the object's own axes, with the
//! stated uncertainty of each and the lower-bound flag; and the box standing on the plane
//! that those sizes span. The viewer's labels, `report.json` (`measured_size`), the boxes of
//! `detections3d.json` and the demo's table all read them from here, so they cannot disagree.
//!
//! Reading, by shape ([`ShapeHint`]): the height above the plane is the height; a box's
//! footprint length and width are its width and depth; a cup's, a bottle's or a ball's
//! diameter is both its width and its depth; a clock's diameter is its width and its
//! footprint's width its depth (its thickness when it stands on its edge, its diameter again
//! when it lies flat).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::lifter::measure::Obb;
use crate::size::object_size::ObjectSize;
use crate::size::shape_hint::ShapeHint;

/// What [`MeasuredSize`] measures, in words (the viewer and the reports say it).
pub const MEASURED_SIZE_NAME: &str = "gravity-aligned size on the support plane";

/// An object's size as width x height x depth, millimetres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeasuredSize {
    /// Width, height, depth, millimetres.
    pub whd_mm: [f64; 3],
    /// The stated uncertainty of each, millimetres: a calibrated interval's half-width where
    /// `interval_level` says so, else the bound from the outline's localisation and the depth
    /// noise (see [`ObjectSize`]).
    pub uncertainty_mm: [f64; 3],
    /// The share of true sizes the ± held on its calibration's scenes (e.g. 0.9), where the
    /// lifting had a size calibration ([`SizeCalibration`](crate::SizeCalibration)); `None`:
    /// the ± is the bound.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interval_level: Option<f64>,
    /// The object is truncated or occluded: each size is a lower bound.
    pub lower_bound: bool,
}

impl MeasuredSize {
    /// `W x H x D mm ± u u u`, whole millimetres (the demo table's numbers), with
    /// `, lower bound` when flagged.
    pub fn text(&self) -> String {
        let [w, h, d] = self.whd_mm;
        let [uw, uh, ud] = self.uncertainty_mm;
        let level = self.interval_level.map_or(String::new(), |l| format!(" ({:.0} %)", l * 100.0));
        format!(
            "{w:.0} × {h:.0} × {d:.0} mm ± {uw:.0} {uh:.0} {ud:.0}{level}{}",
            if self.lower_bound { ", lower bound" } else { "" }
        )
    }
}

impl ObjectSize {
    /// The size as width x height x depth (see the module docs), its ± the calibrated
    /// interval where the size has one ([`ObjectSize::interval`]), else the bound; `None` when
    /// the size lacks the diameter or footprint its shape needs.
    pub fn measured(&self) -> Option<MeasuredSize> {
        let mut m = self.measured_bound()?;
        if let Some(interval) = &self.interval {
            for (u, f) in m.uncertainty_mm.iter_mut().zip(interval.factors) {
                *u *= f.unwrap_or(1.0);
            }
            m.interval_level = Some(interval.level);
        }
        Some(m)
    }

    /// [`ObjectSize::measured`] with the bound as its ± (what a calibration scales).
    pub fn measured_bound(&self) -> Option<MeasuredSize> {
        let h = self.height;
        let dia = self.diameter.map(|d| d.value);
        let (w, d) = match self.shape {
            ShapeHint::UprightCylinder | ShapeHint::Sphere => (dia?, dia?),
            ShapeHint::Disc => (dia?, self.footprint.map_or(dia?, |f| f.width)),
            ShapeHint::BoxLike => {
                let f = self.footprint?;
                (f.length, f.width)
            }
        };
        Some(MeasuredSize {
            whd_mm: [w.value_mm, h.value_mm, d.value_mm],
            uncertainty_mm: [w.uncertainty_mm, h.uncertainty_mm, d.uncertainty_mm],
            interval_level: None,
            lower_bound: self.lower_bound,
        })
    }

    /// The box standing on the support plane, camera frame: from the plane up to the object's
    /// top (its measured height), its footprint rectangle's sides (length, width) for a
    /// box-like object (a disc standing on its edge: the diameter along the footprint's
    /// length, as [`ObjectSize::measured`] reads it), or the diameter's square about the
    /// axis for a round one. Axes: length, width, up (right-handed), so its sides are
    /// [`MeasuredSize::whd_mm`]'s width, depth and height; `None` when the size has neither
    /// footprint nor diameter.
    pub fn support_box(&self) -> Option<Obb> {
        let n = self.support_plane.normal;
        let h = self.height.value_mm * 1e-3;
        if let Some(f) = &self.footprint {
            let length = match (self.shape, &self.diameter) {
                (ShapeHint::Disc, Some(d)) => d.value.value_mm,
                _ => f.length.value_mm,
            };
            return Some(Obb {
                center: add(f.center_m, n, h / 2.0),
                axes: [f.length_axis, f.width_axis, n],
                extents: Vector3::new(length * 1e-3, f.width.value_mm * 1e-3, h),
            });
        }
        let d = self.diameter.as_ref()?;
        // The footprint's centre: the diameter's centre dropped onto the plane.
        let base = add(d.center_m, n, -self.support_plane.height(d.center_m));
        // Any horizontal axis: the camera axis least along the normal, made perpendicular to it.
        let k = (0..3).min_by(|&a, &b| n[a].abs().total_cmp(&n[b].abs())).expect("three axes");
        let mut e = Vector3::zeros();
        e[k] = 1.0;
        let a0 = unit(cross(n, e));
        let a1 = cross(n, a0);
        let dm = d.value.value_mm * 1e-3;
        Some(Obb { center: add(base, n, h / 2.0), axes: [a0, a1, n], extents: Vector3::new(dm, dm, h) })
    }
}

// Written on components, in the order the outputs were made with (nalgebra's `normalize`
// divides by the norm as `unit` does, but its cross product's order is not pinned down here).
fn add(a: Vector3<f64>, b: Vector3<f64>, s: f64) -> Vector3<f64> {
    Vector3::new(a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2])
}

fn cross(a: Vector3<f64>, b: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
}

fn unit(a: Vector3<f64>) -> Vector3<f64> {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    a.map(|v| v / n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_text_shows_whole_millimetres_and_the_flag() {
        let s = MeasuredSize {
            whd_mm: [86.4, 287.6, 85.6],
            uncertainty_mm: [0.8, 1.5, 0.8],
            interval_level: None,
            lower_bound: false,
        };
        assert_eq!(s.text(), "86 × 288 × 86 mm ± 1 2 1");
        assert_eq!(MeasuredSize { interval_level: Some(0.9), ..s }.text(), "86 × 288 × 86 mm ± 1 2 1 (90 %)");
        let s = MeasuredSize { lower_bound: true, ..s };
        assert!(s.text().ends_with(", lower bound"));
    }
}

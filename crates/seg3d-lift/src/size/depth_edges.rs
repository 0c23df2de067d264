//! The outline pulled in to the depth edge where a mask spills over it.
//!
//! A segmenter's mask often reaches a pixel or two past the object's silhouette (a model working
//! at a quarter of the image's pixels, its masks upsampled). Where the silhouette is a depth
//! edge, the depth says which pixels are not the object: a pixel of the mask whose depth is
//! farther than the object's surface just inside it by more than a real edge's step
//! ([`edge_step_m`]), or that has no depth (the sensor's shadow beside a silhouette), is the
//! background seen past the object. Each outline point whose inside pixel is such a pixel moves
//! inward along its normal, a pixel at a time (at most [`REACH_PX`]), until the inside pixel is
//! the object's; it is then the pixel edge there (localised to half a pixel,
//! [`OutlineSource::DepthEdge`]). The mask only shrinks: where the object meets what it stands
//! on there is no depth edge and the outline stays.
//!
//! A sensor's edge pixels can also take a depth between the two sides (flying pixels): such a
//! pixel of the object counts as background, and its row's outline moves one pixel too far in.
//! The sizes take each straight side as the median of its rows (see `straight_edge`), which a
//! minority of such rows does not move.

use crate::size::outline::{Outline, OutlineSource, PIXEL_EDGE_PX};

/// Farthest an outline point moves in, pixels.
pub(crate) const REACH_PX: usize = 3;

/// The smallest depth step at range `z` that is an edge, metres: 2 cm, or 3 % of the range.
pub(crate) fn edge_step_m(z: f64) -> f64 {
    (0.03 * z).max(0.02)
}

/// Pulls `outline`'s points in to the depth edge (see the module docs); `z_at(u, v)` is a
/// pixel's camera z, `None` without depth or outside the image. The outline's points keep their
/// order; how many moved is returned.
pub(crate) fn pull_in_to_depth_edges(outline: &mut Outline, z_at: impl Fn(i64, i64) -> Option<f64>) -> usize {
    let mut moved = 0;
    for p in &mut outline.points {
        let Some(_) = p.outside else { continue };
        let d = [p.normal[0] as i64, p.normal[1] as i64];
        let inside = [p.inside[0] as i64, p.inside[1] as i64];
        let at = |k: i64| (inside[0] - k * d[0], inside[1] - k * d[1]);
        // The object's surface just inside: the nearest of the three pixels past the reach.
        let surface = |k: i64| {
            (k + 1..=k + 3)
                .filter_map(|j| {
                    let (u, v) = at(j);
                    z_at(u, v)
                })
                .min_by(f64::total_cmp)
        };
        let background = |k: i64| -> bool {
            let (u, v) = at(k);
            match (z_at(u, v), surface(k)) {
                (_, None) => false,
                (None, Some(_)) => true,
                (Some(z), Some(s)) => z > s + edge_step_m(s),
            }
        };
        let mut k = 0;
        while (k as usize) < REACH_PX && background(k) {
            k += 1;
        }
        if k > 0 {
            let (u, v) = at(k);
            p.u = u as f64 + 0.5 * p.normal[0];
            p.v = v as f64 + 0.5 * p.normal[1];
            p.inside = [u as u32, v as u32];
            let (ou, ov) = at(k - 1);
            p.outside = Some([ou as u32, ov as u32]);
            p.localisation_px = PIXEL_EDGE_PX;
            p.gradient_per_px = None;
            p.source = OutlineSource::DepthEdge;
            moved += 1;
        }
    }
    moved
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::size::outline::trace_outline;
    use seg3d_core::Mask;

    /// A 20 x 12 image: an object at 1.0 m in columns 5..=12 against a wall at 1.5 m, resting on
    /// a floor at 1.0 m below row 9 (no depth step there); a mask of columns 3..=14, rows 2..=9.
    fn scene(hole: Option<(i64, i64)>) -> (Outline, impl Fn(i64, i64) -> Option<f64>) {
        let mask: Vec<bool> =
            (0..12).flat_map(|v| (0..20).map(move |u| (3..=14).contains(&u) && (2..=9).contains(&v))).collect();
        let outline = trace_outline(&Mask::new(20, 12, mask).unwrap(), 0.02);
        let z = move |u: i64, v: i64| -> Option<f64> {
            if !(0..20).contains(&u) || !(0..12).contains(&v) || Some((u, v)) == hole {
                return None;
            }
            Some(if (5..=12).contains(&u) || v >= 9 { 1.0 } else { 1.5 })
        };
        (outline, z)
    }

    #[test]
    fn a_mask_past_a_depth_edge_is_pulled_in_and_stays_where_there_is_none() {
        let (mut outline, z) = scene(None);
        let moved = pull_in_to_depth_edges(&mut outline, z);
        for p in &outline.points {
            let side = p.normal[0] != 0.0;
            if side && p.inside[1] < 9 {
                // Left and right sides: two columns of wall inside the mask, the edge at the
                // object's own columns (5 and 12), half a pixel out.
                let want = if p.normal[0] < 0.0 { 4.5 } else { 12.5 };
                assert_eq!(
                    (p.u, p.source, p.localisation_px),
                    (want, OutlineSource::DepthEdge, PIXEL_EDGE_PX),
                    "{p:?}"
                );
            } else {
                // The floor's row and the top and bottom edges have no step across them.
                assert_ne!(p.source, OutlineSource::DepthEdge, "{p:?}");
            }
        }
        assert_eq!(moved, 2 * 7, "two sides of seven rows (2..=8) moved");
    }

    #[test]
    fn a_hole_counts_as_background_and_the_reach_is_bounded() {
        // The mask's left edge pixel (3, 4) has no depth: it is the sensor's shadow.
        let (mut outline, z) = scene(Some((3, 4)));
        pull_in_to_depth_edges(&mut outline, z);
        let p = outline
            .points
            .iter()
            .find(|p| p.inside == [5, 4] && p.normal == [-1.0, 0.0])
            .expect("moved in to column 5");
        assert_eq!(p.outside, Some([4, 4]));
        // A spill of REACH_PX pixels is pulled in whole; one wider is not seen as one (the
        // nearest pixels inside it are the wall too) and stays.
        for (object_from, want) in [(1 + REACH_PX as i64, 1 + REACH_PX as u32), (2 + REACH_PX as i64, 1)] {
            let mask: Vec<bool> = (0..4).flat_map(|_| (0..12).map(|u| u >= 1)).collect();
            let mut outline = trace_outline(&Mask::new(12, 4, mask).unwrap(), 0.02);
            let z = |u: i64, v: i64| {
                ((0..12).contains(&u) && (0..4).contains(&v)).then_some(if u >= object_from { 1.0 } else { 2.0 })
            };
            pull_in_to_depth_edges(&mut outline, z);
            let left = outline.points.iter().find(|p| p.normal == [-1.0, 0.0] && p.inside[1] == 1).unwrap();
            assert_eq!(left.inside, [want, 1], "object from column {object_from}: {left:?}");
        }
    }
}

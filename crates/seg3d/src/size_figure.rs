//! The measured sizes drawn on the colour image: each object's gravity-aligned box (its
//! footprint rectangle on the support plane, raised by its height along the plane's normal)
//! or, for a round object measured by its diameter, its cylinder or sphere, projected through
//! the camera, with its sizes written beside it.

use image::RgbImage;
use seg3d_core::nalgebra::Vector3;
use seg3d_core::{Camera, ColorImage};
use seg3d_lift::{LiftedFrame, ObjectSize, ShapeHint};

use crate::error::{Error, Result};
use crate::render::{draw_label, palette};

/// The eight corners of the measured box, camera frame: the footprint's four corners, then the
/// same raised by the height. `None` without a footprint.
pub fn box_corners(size: &ObjectSize) -> Option<[Vector3<f64>; 8]> {
    let f = size.footprint?;
    let n = size.support_plane.normal;
    let h = size.height.value_mm * 1e-3;
    let mut out = [Vector3::zeros(); 8];
    for (k, c) in f.corners_m.iter().enumerate() {
        out[k] = *c;
        out[k + 4] = Vector3::new(c[0] + n[0] * h, c[1] + n[1] * h, c[2] + n[2] * h);
    }
    Some(out)
}

/// The label of a measured size: `class W x H x D mm` (`ObjectSize::measured`, the numbers of
/// the demo's table, the viewer and `report.json`), `(lower bound)` when flagged; `class height
/// H mm` when the size lacks its footprint or diameter.
pub fn size_label(class: &str, size: &ObjectSize) -> String {
    match size.measured() {
        Some(m) => {
            let [w, h, d] = m.whd_mm;
            format!("{class} {w:.0} x {h:.0} x {d:.0} mm{}", if m.lower_bound { " (lower bound)" } else { "" })
        }
        None => format!(
            "{class} height {:.0} mm{}",
            size.height.value_mm,
            if size.lower_bound { " (lower bound)" } else { "" }
        ),
    }
}

/// A round object's outline as polylines, camera frame: for a shape standing on the plane (an
/// upright cylinder) the rings of its diameter at the base and at its height, joined at four
/// places; for a sphere the great circle facing the camera. `None` without a diameter.
pub fn round_outline(size: &ObjectSize) -> Option<Vec<Vec<Vector3<f64>>>> {
    let d = size.diameter?;
    let r = d.value.value_mm * 0.5e-3;
    let unit = |v: Vector3<f64>| {
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        Vector3::new(v[0] / n, v[1] / n, v[2] / n)
    };
    let cross = |a: Vector3<f64>, b: Vector3<f64>| {
        Vector3::new(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    };
    // the ring's plane is spanned by u, v, orthogonal to `axis`
    let ring = |c: Vector3<f64>, axis: Vector3<f64>| {
        let helper = if axis[0].abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        let u = unit(cross(axis, helper));
        let v = cross(axis, u);
        (0..=32)
            .map(|k| {
                let t = k as f64 * std::f64::consts::TAU / 32.0;
                let (a, b) = (r * t.cos(), r * t.sin());
                Vector3::new(c[0] + a * u[0] + b * v[0], c[1] + a * u[1] + b * v[1], c[2] + a * u[2] + b * v[2])
            })
            .collect::<Vec<_>>()
    };
    match size.shape {
        ShapeHint::Sphere => Some(vec![ring(d.center_m, unit(d.center_m))]),
        _ => {
            let n = size.support_plane.normal;
            let h = size.height.value_mm * 1e-3;
            let c = d.center_m;
            let top = Vector3::new(c[0] + n[0] * h, c[1] + n[1] * h, c[2] + n[2] * h);
            let (bottom, upper) = (ring(c, n), ring(top, n));
            let mut lines: Vec<Vec<Vector3<f64>>> = (0..4).map(|q| vec![bottom[q * 8], upper[q * 8]]).collect();
            lines.push(bottom);
            lines.push(upper);
            Some(lines)
        }
    }
}

fn draw_line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), color: [u8; 3]) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as i64).clamp(1, 8 * (w + h));
    for i in 0..=steps {
        let t = i as f64 / steps as f64;
        let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
        // two pixels wide, so that the box reads at full resolution
        for (dx, dy) in [(0, 0), (1, 0), (0, 1)] {
            let (px, py) = (x.floor() as i64 + dx, y.floor() as i64 + dy);
            if px >= 0 && py >= 0 && px < w && py < h {
                img.get_pixel_mut(px as u32, py as u32).0 = color;
            }
        }
    }
}

/// The colour image with every measured object's box and sizes drawn on it, in the
/// instance's colour (as in the overlay). [`Error::Input`] if `color`'s pixels do not fill
/// its width and height.
pub fn size_figure(color: &ColorImage, camera: &Camera, lifted: &LiftedFrame) -> Result<RgbImage> {
    const EDGES: [(usize, usize); 12] =
        [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)];
    let (w, h) = (color.width(), color.height());
    let mut img = RgbImage::from_raw(w, h, color.as_bytes().to_vec()).ok_or_else(|| {
        Error::input(format!("colour image of {w}x{h} holds {} bytes, not {}", color.as_bytes().len(), 3 * w * h))
    })?;
    let mut labels = Vec::new();
    for inst in &lifted.instances {
        let (Some(size), color) = (&inst.size, palette(inst.index)) else { continue };
        // a box where the footprint is measured, else the round outline
        let lines: Vec<Vec<Vector3<f64>>> = match (box_corners(size), round_outline(size)) {
            (_, Some(round)) if size.shape != ShapeHint::BoxLike && size.footprint.is_none() => round,
            (Some(c), _) => EDGES.iter().map(|&(a, b)| vec![c[a], c[b]]).collect(),
            (None, Some(round)) => round,
            (None, None) => continue,
        };
        let mut top: Option<(f64, f64)> = None;
        for line in &lines {
            let px: Vec<Option<(f64, f64)>> = line.iter().map(|p| camera.project(*p)).collect();
            for pair in px.windows(2) {
                if let [Some(pa), Some(pb)] = pair {
                    draw_line(&mut img, *pa, *pb, color);
                }
            }
            for p in px.into_iter().flatten() {
                if top.is_none_or(|t| p.1 < t.1) {
                    top = Some(p);
                }
            }
        }
        // the label above the outline's highest point
        if let Some((x, y)) = top {
            labels.push((size_label(&inst.class_name, size), x as i64 - 20, y as i64 - 14, color));
        }
    }
    for (text, x, y, color) in labels {
        draw_label(&mut img, &text, x, y, color);
    }
    Ok(img)
}

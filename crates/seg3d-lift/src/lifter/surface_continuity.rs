//! The object's surface for sizing: the points the depth filter kept, and
//! the pixels of the eroded mask it dropped that continue that surface.
//!
//! The depth filter keeps a band of depths about the object's median
//! ([`OutlierFilter`](crate::OutlierFilter)); that drops what a mask picked up
//! from behind, and also the far part of a face seen near grazing: the top
//! of a box 0.5 m away, seen 15° from above, spans 10 cm of depth and the
//! band (median ± 8 MAD) cut its far 4 cm off. Sizes then come out short by
//! what was cut. So, for sizing only (the cloud stays as filtered), a pixel
//! the filter dropped is taken back when it is in the eroded mask, has
//! valid depth, and is 4-connected to a kept point through steps of at most
//! [`MAX_STEP_PX`] pixel footprints (`MAX_STEP_PX · z / f` in depth): a
//! surface turned up to 86° from the camera (`tan 86° = 14.3`) continues;
//! a surface behind the object (a wall, the table behind its top edge) does
//! not, it is a jump of centimetres to metres.

use std::collections::VecDeque;

use nalgebra::Vector3;

use crate::lifter::mask_ops::Rect;

/// Largest depth step between 4-neighbours of one surface, in pixel footprints `z / f`.
pub(crate) const MAX_STEP_PX: f64 = 15.0;

/// Pixels of `eroded` (a 0/1 buffer over `win`) connected to the `kept`
/// pixels through depth steps of at most `MAX_STEP_PX · z / fx`; returns
/// their pixels and points. `point_at` gives a pixel's valid point.
pub(crate) fn reclaim(
    win: Rect,
    eroded: &[u8],
    kept: &[[u32; 2]],
    kept_points: &[[f32; 3]],
    fx: f64,
    point_at: &dyn Fn(u32, u32) -> Option<Vector3<f64>>,
) -> (Vec<[u32; 2]>, Vec<[f32; 3]>) {
    let (ww, wh) = (win.width(), win.height());
    let mut z = vec![f64::NAN; ww * wh];
    let mut queue = VecDeque::with_capacity(kept.len());
    for (p, x) in kept.iter().zip(kept_points) {
        let i = (p[1] as usize - win.y0) * ww + (p[0] as usize - win.x0);
        z[i] = x[2] as f64;
        queue.push_back(i);
    }
    let (mut pixels, mut points) = (Vec::new(), Vec::new());
    while let Some(i) = queue.pop_front() {
        let (x, y) = (i % ww, i / ww);
        let step = MAX_STEP_PX * z[i] / fx;
        for (dx, dy) in [(1isize, 0isize), (-1, 0), (0, 1), (0, -1)] {
            let (nx, ny) = (x as isize + dx, y as isize + dy);
            if nx < 0 || ny < 0 || nx as usize >= ww || ny as usize >= wh {
                continue;
            }
            let j = ny as usize * ww + nx as usize;
            if eroded[j] == 0 || !z[j].is_nan() {
                continue;
            }
            let (u, v) = ((win.x0 + nx as usize) as u32, (win.y0 + ny as usize) as u32);
            if let Some(p) = point_at(u, v)
                && (p.z - z[i]).abs() <= step
            {
                z[j] = p.z;
                pixels.push([u, v]);
                points.push([p.x as f32, p.y as f32, p.z as f32]);
                queue.push_back(j);
            }
        }
    }
    (pixels, points)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn takes_back_a_continuing_surface_and_not_a_jump() {
        // One row: kept pixel at x = 0 (z = 1.0); x = 1..4 continue in 10 mm
        // steps (under 15 px * 1 m / 525 = 28.6 mm), x = 5 jumps 0.5 m.
        let win = Rect { x0: 0, y0: 0, x1: 6, y1: 1 };
        let depth = [1.0, 1.01, 1.02, 1.03, 1.04, 1.54];
        let at = |u: u32, _: u32| Some(Vector3::new(0.0, 0.0, depth[u as usize]));
        let (px, pts) = reclaim(win, &[1; 6], &[[0, 0]], &[[0.0, 0.0, 1.0]], 525.0, &at);
        assert_eq!(px, vec![[1, 0], [2, 0], [3, 0], [4, 0]]);
        assert_eq!(pts.len(), 4);
        // Outside the eroded mask nothing comes back.
        let (px, _) = reclaim(win, &[1, 1, 0, 1, 1, 1], &[[0, 0]], &[[0.0, 0.0, 1.0]], 525.0, &at);
        assert_eq!(px, vec![[1, 0]]);
    }
}

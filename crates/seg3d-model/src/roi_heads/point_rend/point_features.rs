//! Point features (detectron2 `projects/PointRend/point_rend/point_features.py`): bilinear
//! sampling of a feature map at points given in box-normalised coordinates, the regular grid
//! of the first step, and the choice of the most uncertain cells of a step
//! ([`get_uncertain_point_coords_on_grid`]).

use burn::tensor::ops::{GridSampleOptions, GridSamplePaddingMode, InterpolateMode};
use burn::tensor::{Device, Tensor};
use rayon::prelude::*;

use crate::backbone::FeatureMap;
use crate::host_device::to_device;
use crate::layers::host_sampling::{HostWindow, Taps, apply_taps};
use crate::layers::top_k::top_k_descending_by;

/// `point_sample`: bilinear sampling of `input [N, C, H, W]` at `coords [N, Ho, Wo, 2]` given
/// in [0, 1] x [0, 1] of the map (align_corners false, zeros outside).
pub fn point_sample(input: Tensor<4>, coords: Tensor<4>) -> Tensor<4> {
    let grid = coords.mul_scalar(2.0).sub_scalar(1.0);
    input.grid_sample_2d(
        grid,
        GridSampleOptions::new(InterpolateMode::Bilinear)
            .with_padding_mode(GridSamplePaddingMode::Zeros)
            .with_align_corners(false),
    )
}

/// The regular `side` x `side` grid of points `((j + 0.5) / side, (i + 0.5) / side)`,
/// row-major, as `[side * side * 2]` host values.
pub fn regular_grid(side: usize) -> Vec<f32> {
    let mut v = Vec::with_capacity(side * side * 2);
    for i in 0..side {
        for j in 0..side {
            v.push((j as f32 + 0.5) / side as f32);
            v.push((i as f32 + 0.5) / side as f32);
        }
    }
    v
}

/// detectron2's `get_uncertain_point_coords_on_grid` with its `calculate_uncertainty`: of each
/// detection's `side x side` map of predicted-class `logits` (rows of `logits`), the `n` most
/// uncertain cells (the largest `-|logit|`), as flat indices and as the cell centres `(x, y)` in
/// [0, 1] (computed in f32 as detectron2 does: `col * step + step / 2`). The selection runs on
/// the host on the logits where they lie, ranking by `-|logit|` on the fly (see
/// [`crate::layers::top_k`]), the detections split across rayon's threads.
pub fn get_uncertain_point_coords_on_grid(logits: &[f32], side: usize, n: usize) -> (Vec<i64>, Vec<f32>) {
    let per_detection: Vec<Vec<usize>> =
        logits.par_chunks_exact(side * side).map(|row| top_k_descending_by(row, n, |logit| -logit.abs())).collect();
    let indices: Vec<i64> = per_detection.into_iter().flatten().map(|i| i as i64).collect();
    let step = 1.0 / side as f32;
    let coords = indices
        .iter()
        .flat_map(|&i| {
            let (row, col) = (i / side as i64, i % side as i64);
            [col as f32 * step + step / 2.0, row as f32 * step + step / 2.0]
        })
        .collect();
    (indices, coords)
}

/// `map` sampled at box-normalised `coords [D, P, 2]` inside `boxes [D, 4]` (device), on a
/// padded image of `padded = [h, w]`: `[D, C, P]`, on the device.
fn point_features_device(map: &FeatureMap, boxes: &Tensor<2>, coords: Tensor<3>, padded: [usize; 2]) -> Tensor<3> {
    let [d, p, _] = coords.dims();
    let c = map.tensor.dims()[1];
    let x0 = boxes.clone().slice_dim(1, 0..1).reshape([d, 1]);
    let y0 = boxes.clone().slice_dim(1, 1..2).reshape([d, 1]);
    let x1 = boxes.clone().slice_dim(1, 2..3).reshape([d, 1]);
    let y1 = boxes.clone().slice_dim(1, 3..4).reshape([d, 1]);
    let px = coords.clone().slice_dim(2, 0..1).reshape([d, p]);
    let py = coords.slice_dim(2, 1..2).reshape([d, p]);
    // Image coordinates (multiply first, then add), over the padded image size.
    let [ph, pw] = [map.tensor.dims()[2] * map.stride, map.tensor.dims()[3] * map.stride];
    debug_assert_eq!([ph, pw], padded);
    let ix = (px * (x1 - x0.clone()) + x0).div_scalar(pw as f32);
    let iy = (py * (y1 - y0.clone()) + y0).div_scalar(ph as f32);
    let grid: Tensor<3> = Tensor::stack(vec![ix, iy], 2);
    let sampled = point_sample(map.tensor.clone(), grid.reshape([1, d, p, 2])); // [1, C, D, P]
    sampled.reshape([c, d, p]).swap_dims(0, 1)
}

/// The map coordinate (in cells, `grid_sample`'s unnormalisation with `align_corners = false`)
/// of image coordinate `v` along an axis of `cells` cells over `padded` pixels: the device
/// path's f32 operations in its order (normalise to [0, 1], to [-1, 1], then to cells).
fn map_coordinate(v: f32, cells: usize, padded: usize) -> f32 {
    let g = v / padded as f32 * 2.0 - 1.0;
    ((g + 1.0) * cells as f32 - 1.0) / 2.0
}

/// The bilinear taps on `map` of box-normalised `coords` (`D * P` x-y pairs) inside `boxes`
/// (host values), on a padded image of `padded = [h, w]`: the same f32 operations as the device
/// path and `grid_sample` (align_corners false, zero padding, each out-of-map tap zero).
fn point_taps(map: &FeatureMap, boxes: &[[f32; 4]], coords: &[f32], padded: [usize; 2]) -> Taps {
    let [_, _, h, w] = map.tensor.dims();
    let [ph, pw] = padded;
    let per_box = coords.len() / 2 / boxes.len().max(1);
    let mut taps = Taps::new();
    for (b, bx) in boxes.iter().enumerate() {
        for pt in coords[b * per_box * 2..(b + 1) * per_box * 2].chunks_exact(2) {
            let x = map_coordinate(pt[0] * (bx[2] - bx[0]) + bx[0], w, pw);
            let y = map_coordinate(pt[1] * (bx[3] - bx[1]) + bx[1], h, ph);
            taps.push_bilinear(x, y, [w, h], 0);
            taps.close_output();
        }
    }
    taps
}

/// The cells of `map` (`[y0, y1, x0, x1]`) that the bilinear taps of points inside any of
/// `boxes` can read (the arithmetic of [`point_taps`] at the boxes' edges, a cell of margin
/// each side), on a padded image of `padded = [h, w]`; empty for no boxes.
pub fn boxes_window(map: &FeatureMap, boxes: &[[f32; 4]], padded: [usize; 2]) -> [usize; 4] {
    let [_, _, h, w] = map.tensor.dims();
    let [ph, pw] = padded;
    let span = |lo: f32, hi: f32, n: usize, padded: usize| {
        let (a, b) = (map_coordinate(lo, n, padded).floor() - 1.0, map_coordinate(hi, n, padded).floor() + 3.0);
        (a.clamp(0.0, n as f32) as usize, b.clamp(0.0, n as f32) as usize)
    };
    let mut rect: Option<[usize; 4]> = None;
    for b in boxes {
        let (y0, y1) = span(b[1].min(b[3]), b[1].max(b[3]), h, ph);
        let (x0, x1) = span(b[0].min(b[2]), b[0].max(b[2]), w, pw);
        let r = rect.get_or_insert([y0, y1, x0, x1]);
        *r = [r[0].min(y0), r[1].max(y1), r[2].min(x0), r[3].max(x1)];
    }
    rect.unwrap_or([0, 0, 0, 0])
}

/// Fine-grained features at the points: rows `[D * P, C]` on the device, or, on the CPU
/// backends, the map's shared host copy and the points' taps on it, which the point head's
/// first layer samples block by block inside its product on flex (a fused sampling + GEMM:
/// the rows never exist whole) and applies whole elsewhere.
pub enum FineFeatures<'a> {
    /// Sampled rows (boxed: a `Tensor` is a large value).
    Rows(Box<Tensor<2>>),
    /// A host window of the map that covers every tap, and one output of taps per point.
    Host {
        /// The map, channel-last on the host.
        window: &'a HostWindow,
        /// Four bilinear taps per point.
        taps: Taps,
    },
}

impl FineFeatures<'_> {
    /// The rows `[D * P, C]` on `device`.
    pub fn into_rows(self, device: &Device) -> Tensor<2> {
        match self {
            FineFeatures::Rows(rows) => *rows,
            FineFeatures::Host { window, taps } => {
                to_device(window.apply(&taps), [taps.outputs(), window.channels()], device)
            }
        }
    }
}

/// The fine-grained features of `map` at box-normalised `coords` (host values, `D * P` x-y
/// pairs) inside `boxes` (host values, and `boxes_t` on the device): on the host for the CPU
/// backends (from the map's shared host copy), else sampled on the device.
pub fn fine_features<'a>(
    map: &'a FeatureMap,
    boxes: &[[f32; 4]],
    boxes_t: &Tensor<2>,
    coords: &[f32],
    padded: [usize; 2],
    device: &Device,
) -> FineFeatures<'a> {
    let d = boxes.len();
    let p = coords.len() / 2 / d.max(1);
    let c = map.tensor.dims()[1];
    if let Some(window) = map.host() {
        let taps = point_taps(map, boxes, coords, padded);
        if window.covers(&taps) {
            return FineFeatures::Host { window, taps };
        }
        if let Some(rows) = apply_taps(&map.tensor, &taps) {
            return FineFeatures::Rows(Box::new(to_device(rows, [d * p, c], device)));
        }
    }
    let coords_t = to_device(coords.to_vec(), [d, p, 2], device);
    FineFeatures::Rows(Box::new(
        point_features_device(map, boxes_t, coords_t, padded).swap_dims(1, 2).reshape([d * p, c]),
    ))
}

/// [`fine_features`] as rows `[D * P, C]` on `device`.
pub fn point_feature_rows(
    map: &FeatureMap,
    boxes: &[[f32; 4]],
    boxes_t: &Tensor<2>,
    coords: &[f32],
    padded: [usize; 2],
    device: &Device,
) -> Tensor<2> {
    fine_features(map, boxes, boxes_t, coords, padded, device).into_rows(device)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regular_grid_is_cell_centres_row_major() {
        let g = regular_grid(2);
        assert_eq!(g, vec![0.25, 0.25, 0.75, 0.25, 0.25, 0.75, 0.75, 0.75]);
    }

    #[test]
    fn uncertain_points_are_the_top_cells_at_their_centres() {
        // Two detections on a 2x2 grid of logits; the most uncertain cells (smallest |logit|)
        // of the first are 3 then 1, of the second 2 then 3.
        let logits = [0.9f32, -0.5, 0.8, 0.1, 1.0, 2.0, -0.7, 0.8];
        let (idx, coords) = get_uncertain_point_coords_on_grid(&logits, 2, 2);
        assert_eq!(idx, vec![3, 1, 2, 3]);
        assert_eq!(&coords[..4], &[0.75, 0.75, 0.75, 0.25]);
    }

    /// Every tap of points inside the boxes (corners, edges, inside) reads inside the boxes'
    /// window, which is clipped to the map and no larger than the boxes plus its margin.
    #[test]
    fn the_boxes_window_holds_every_tap_of_their_points() {
        use crate::backbone::FeatureMaps;
        use crate::layers::host_sampling::tap_window;
        let (h, w, stride) = (20, 28, 4);
        let padded = [h * stride, w * stride];
        let maps = FeatureMaps::new(&[("p2", stride)], vec![Tensor::zeros([1, 3, h, w], &Device::flex())]);
        let map = maps.get("p2");
        let boxes = [[10.5f32, 7.25, 40.0, 33.0], [0.0, 0.0, 5.0, 3.5], [90.0, 60.0, 112.0, 80.0]];
        let coords: Vec<f32> =
            (0..boxes.len()).flat_map(|_| [0.0f32, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.5, 0.5, 0.99, 0.01]).collect();
        let taps = point_taps(map, &boxes, &coords, padded);
        let [ty0, ty1, tx0, tx1] = tap_window(&taps, w).expect("taps inside the map");
        let [y0, y1, x0, x1] = boxes_window(map, &boxes, padded);
        assert!(
            y0 <= ty0 && ty1 <= y1 && x0 <= tx0 && tx1 <= x1,
            "taps {:?} outside {:?}",
            [ty0, ty1, tx0, tx1],
            [y0, y1, x0, x1]
        );
        assert_eq!([y0, y1, x0, x1], [0, h, 0, w], "the last box reaches the far corner, the second the origin");
        // The first box alone: map rows 7.25 / 4 - 0.5 = 1.31 to 33 / 4 - 0.5 = 7.75, columns
        // 2.125 to 9.5; floors, a cell of margin before and the bilinear neighbour plus a cell
        // after: rows 0..10, columns 1..12.
        assert_eq!(boxes_window(map, &boxes[..1], padded), [0, 10, 1, 12]);
        assert_eq!(boxes_window(map, &[], padded), [0, 0, 0, 0]);
    }
}

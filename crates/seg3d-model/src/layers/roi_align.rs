//! RoIAlign with torchvision's `roi_align` semantics (used by detectron2's `ROIAlign` too):
//! `aligned` false or true, fixed or adaptive sampling ratio, samples more than one pixel
//! outside the map contribute zero, samples within clamp to the border.
//!
//! The sample positions and bilinear weights of every bin are computed on the host (cheap:
//! a few numbers per box), as [`Taps`]. On the CPU backends they are applied to the host copy
//! of the map ([`HostWindow`]); elsewhere the features are gathered and reduced on the device.

use std::collections::BTreeMap;

use burn::tensor::Tensor;

use crate::host_device::{index_tensor, to_device};
use crate::layers::host_sampling::{HostWindow, Taps};

/// Parameters of one RoIAlign.
#[derive(Debug, Clone, Copy)]
pub struct RoiAlignParams {
    /// Output side (7 for boxes, 14 for masks).
    pub output: usize,
    /// Feature map scale relative to the image (1/4 for p2).
    pub spatial_scale: f32,
    /// Samples per bin side; 0 = adaptive (`ceil(roi_size / output)`).
    pub sampling_ratio: usize,
    /// Half-pixel offset (`aligned=True`, detectron2's ROIAlignV2).
    pub aligned: bool,
}

/// Appends the bilinear taps of every bin of one RoI `[x0, y0, x1, y1]` (image coordinates)
/// on an `h` x `w` map to `taps`, one output per bin in row-major order, weights including
/// the 1/count average; the arithmetic is torchvision's CPU kernel's, in f32. Returns the
/// number of taps per bin (4 per sample).
pub fn push_roi_taps(taps: &mut Taps, roi: [f32; 4], h: usize, w: usize, p: &RoiAlignParams) -> usize {
    let offset = if p.aligned { 0.5f32 } else { 0.0 };
    let scale = p.spatial_scale;
    let start_w = roi[0] * scale - offset;
    let start_h = roi[1] * scale - offset;
    let end_w = roi[2] * scale - offset;
    let end_h = roi[3] * scale - offset;
    let mut roi_w = end_w - start_w;
    let mut roi_h = end_h - start_h;
    if !p.aligned {
        roi_w = roi_w.max(1.0);
        roi_h = roi_h.max(1.0);
    }
    let pooled = p.output as f32;
    let bin_h = roi_h / pooled;
    let bin_w = roi_w / pooled;
    let grid_h = if p.sampling_ratio > 0 { p.sampling_ratio } else { (roi_h / pooled).ceil().max(0.0) as usize };
    let grid_w = if p.sampling_ratio > 0 { p.sampling_ratio } else { (roi_w / pooled).ceil().max(0.0) as usize };
    let count = (grid_h * grid_w).max(1) as f32;
    let (hf, wf) = (h as f32, w as f32);
    for ph in 0..p.output {
        for pw in 0..p.output {
            for iy in 0..grid_h {
                let yy = start_h + ph as f32 * bin_h + (iy as f32 + 0.5) * bin_h / grid_h as f32;
                for ix in 0..grid_w {
                    let xx = start_w + pw as f32 * bin_w + (ix as f32 + 0.5) * bin_w / grid_w as f32;
                    let (mut y, mut x) = (yy, xx);
                    if y < -1.0 || y > hf || x < -1.0 || x > wf {
                        taps.index.extend_from_slice(&[0; 4]);
                        taps.weight.extend_from_slice(&[0.0; 4]);
                        continue;
                    }
                    if y <= 0.0 {
                        y = 0.0;
                    }
                    if x <= 0.0 {
                        x = 0.0;
                    }
                    let mut y_low = y as usize;
                    let mut x_low = x as usize;
                    let y_high;
                    let x_high;
                    if y_low >= h - 1 {
                        y_low = h - 1;
                        y_high = h - 1;
                        y = y_low as f32;
                    } else {
                        y_high = y_low + 1;
                    }
                    if x_low >= w - 1 {
                        x_low = w - 1;
                        x_high = w - 1;
                        x = x_low as f32;
                    } else {
                        x_high = x_low + 1;
                    }
                    let ly = y - y_low as f32;
                    let lx = x - x_low as f32;
                    let hy = 1.0 - ly;
                    let hx = 1.0 - lx;
                    taps.index.extend_from_slice(&[
                        y_low * w + x_low,
                        y_low * w + x_high,
                        y_high * w + x_low,
                        y_high * w + x_high,
                    ]);
                    taps.weight.extend_from_slice(&[
                        hy * hx / count,
                        hy * lx / count,
                        ly * hx / count,
                        ly * lx / count,
                    ]);
                }
            }
            taps.close_output();
        }
    }
    grid_h * grid_w * 4
}

/// Gathered floats per device call (taps x channels): bounds the temporary memory.
const GATHER_BUDGET: usize = 1 << 20;

/// RoIAlign of `rois` on one feature map `[1, C, H, W]`: returns `[R, C, P, P]` in `rois`
/// order. `rois` must not be empty.
///
/// With a host copy of the map (`host`, the CPU backends: see [`crate::layers::host_sampling`])
/// the taps are applied on the host; otherwise (wgpu) gathered and reduced on the device.
pub fn roi_align(
    feature: &Tensor<4>,
    host: Option<&HostWindow>,
    rois: &[[f32; 4]],
    params: &RoiAlignParams,
) -> Tensor<4> {
    let [_, c, h, w] = feature.dims();
    if let Some(window) = host {
        let mut taps = Taps::new();
        for roi in rois {
            push_roi_taps(&mut taps, *roi, h, w, params);
        }
        if window.covers(&taps) {
            let p = params.output;
            let rows = window.apply(&taps);
            return to_device(rows, [rois.len(), p, p, c], &feature.device()).permute([0, 3, 1, 2]);
        }
    }
    roi_align_device(feature, rois, params)
}

/// [`roi_align`] on the device: host taps, device gather and weighted sum, RoIs grouped by
/// their number of taps per bin.
fn roi_align_device(feature: &Tensor<4>, rois: &[[f32; 4]], params: &RoiAlignParams) -> Tensor<4> {
    let [_, c, h, w] = feature.dims();
    let device = feature.device();
    let p = params.output;
    assert!(!rois.is_empty(), "roi_align needs at least one RoI");
    // Channel-last `[H * W, C]`, materialised once: the reshape after the permute makes the
    // backends copy, so every gather below reads contiguous rows instead of re-laying-out the
    // whole map per call.
    let table = feature.clone().permute([0, 2, 3, 1]).reshape([h * w, c]);
    let taps: Vec<(Taps, usize)> = rois
        .iter()
        .map(|r| {
            let mut t = Taps::new();
            let k = push_roi_taps(&mut t, *r, h, w, params);
            (t, k)
        })
        .collect();
    let mut groups: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (i, (_, k)) in taps.iter().enumerate() {
        groups.entry(*k).or_default().push(i);
    }
    let mut outputs = Vec::new();
    let mut order = Vec::with_capacity(rois.len());
    for (k, members) in groups {
        let per_call = (GATHER_BUDGET / (p * p * k.max(1) * c)).max(1);
        for chunk in members.chunks(per_call) {
            let n = chunk.len();
            order.extend_from_slice(chunk);
            if k == 0 {
                outputs.push(Tensor::zeros([n, c, p, p], &device));
                continue;
            }
            let mut index = Vec::with_capacity(n * p * p * k);
            let mut weight = Vec::with_capacity(n * p * p * k);
            for &r in chunk {
                index.extend(taps[r].0.index.iter().map(|&i| i as i64));
                weight.extend_from_slice(&taps[r].0.weight);
            }
            let l = index.len();
            let gathered = table.clone().select(0, index_tensor(index, &device));
            let weighted = gathered * to_device(weight, [l, 1], &device);
            let pooled = weighted.reshape([n * p * p, k, c]).sum_dim(1).reshape([n, p, p, c]).permute([0, 3, 1, 2]);
            outputs.push(pooled);
        }
    }
    let out = Tensor::cat(outputs, 0);
    restore_order(out, &order)
}

/// Rows of `t` are in `order` (row i holds item `order[i]`); returns them in item order.
pub fn restore_order(t: Tensor<4>, order: &[usize]) -> Tensor<4> {
    if order.iter().enumerate().all(|(i, &o)| i == o) {
        return t;
    }
    let mut inverse = vec![0i64; order.len()];
    for (row, &item) in order.iter().enumerate() {
        inverse[item] = row as i64;
    }
    let device = t.device();
    t.select(0, index_tensor(inverse, &device))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::host_device::floats;
    use burn::tensor::Device;

    fn params(output: usize, sampling_ratio: usize, aligned: bool, spatial_scale: f32) -> RoiAlignParams {
        RoiAlignParams { output, spatial_scale, sampling_ratio, aligned }
    }

    /// Bilinear interpolation is exact on a linear map, so each bin of a box well inside the
    /// map pools to the map's value at the bin centre (aligned: pixel centres at integers).
    #[test]
    fn a_linear_map_pools_to_its_value_at_each_bin_centre() {
        let (c, h, w) = (2usize, 20usize, 30usize);
        let values: Vec<f32> = (0..c * h * w)
            .map(|i| ((i / (h * w)) as f32 + 1.0) * ((i % w) as f32 + 3.0 * ((i / w) % h) as f32))
            .collect();
        let device = Device::flex();
        let map = to_device(values, [1, c, h, w], &device);
        let roi = [8.0f32, 6.0, 40.0, 30.0]; // image coordinates at scale 1/2: map box [4, 3, 20, 15]
        for sampling in [0usize, 2] {
            let p = params(4, sampling, true, 0.5);
            let out = floats(roi_align(&map, None, &[roi], &p)).unwrap();
            let (bin_w, bin_h) = ((20.0 - 4.0) / 4.0, (15.0 - 3.0) / 4.0);
            for ch in 0..c {
                for ph in 0..4 {
                    for pw in 0..4 {
                        // aligned: the map coordinate x of pixel column x is x - 0.5 offset away.
                        let x = 4.0 - 0.5 + (pw as f32 + 0.5) * bin_w;
                        let y = 3.0 - 0.5 + (ph as f32 + 0.5) * bin_h;
                        let expected = (ch as f32 + 1.0) * (x + 3.0 * y);
                        let got = out[(ch * 4 + ph) * 4 + pw];
                        assert!(
                            (got - expected).abs() < 1e-4,
                            "sampling {sampling} c{ch} bin ({ph},{pw}): {got} vs {expected}"
                        );
                    }
                }
            }
        }
    }

    /// The host kernel (flex, ndarray) and the device gather (wgpu) are the same computation.
    #[test]
    fn host_kernel_and_device_gather_agree() {
        let (c, h, w) = (3usize, 17usize, 23usize);
        let mut state = 12345u32;
        let values: Vec<f32> = (0..c * h * w)
            .map(|_| {
                state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (state >> 8) as f32 / (1u32 << 24) as f32 - 0.5
            })
            .collect();
        let device = Device::flex();
        let map = to_device(values.clone(), [1, c, h, w], &device);
        // Inside, across the border, wholly outside, degenerate, and large (adaptive ratio).
        let rois = [
            [3.0f32, 4.0, 30.0, 25.0],
            [-10.0, -6.0, 12.0, 9.0],
            [60.0, 50.0, 80.0, 70.0],
            [10.0, 10.0, 10.0, 10.0],
            [0.0, 0.0, 46.0, 34.0],
        ];
        for (sampling, aligned) in [(0usize, true), (2, false), (0, false), (2, true)] {
            let p = params(7, sampling, aligned, 0.5);
            let window = HostWindow::read(&map, [0, h, 0, w]).unwrap();
            let host = floats(roi_align(&map, Some(&window), &rois, &p)).unwrap();
            let dev = floats(roi_align_device(&map, &rois, &p)).unwrap();
            assert_eq!(host.len(), dev.len());
            let worst = host.iter().zip(&dev).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
            assert!(worst < 1e-6, "sampling {sampling} aligned {aligned}: worst difference {worst}");
        }
    }
}

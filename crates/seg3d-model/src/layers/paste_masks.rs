//! Pasting the fixed-size mask predictions into the image. torchvision's
//! `paste_masks_in_image`: pad the M x M mask by one pixel, grow the box by (M+2)/M,
//! truncate it to integers, bilinearly resize the padded mask to the box and copy the part
//! inside the image. detectron2's `_do_paste_mask`: bilinear `grid_sample` of the mask at the
//! pixel centres of a window one pixel larger than the box. Both on the host: it is a few thousand multiply-adds per mask, and its
//! output (the full-size masks) is needed on the host anyway.

use crate::detection::InstanceMask;
use crate::preprocess::linear_taps;

/// Pastes one `m` x `m` probability mask for `bbox` (image coordinates) into an image of
/// `image_size = [h, w]`.
pub fn paste_mask_torchvision(
    mask: &[f32],
    m: usize,
    bbox: [f32; 4],
    image_size: [usize; 2],
    threshold: f32,
) -> InstanceMask {
    let padded_side = m + 2;
    let mut padded = vec![0.0f32; padded_side * padded_side];
    for y in 0..m {
        padded[(y + 1) * padded_side + 1..(y + 1) * padded_side + 1 + m].copy_from_slice(&mask[y * m..(y + 1) * m]);
    }
    let scale = padded_side as f32 / m as f32;
    let mut w_half = (bbox[2] - bbox[0]) * 0.5;
    let mut h_half = (bbox[3] - bbox[1]) * 0.5;
    let x_c = (bbox[2] + bbox[0]) * 0.5;
    let y_c = (bbox[3] + bbox[1]) * 0.5;
    w_half *= scale;
    h_half *= scale;
    // `.to(torch.int64)` truncates toward zero.
    let b = [(x_c - w_half) as i64, (y_c - h_half) as i64, (x_c + w_half) as i64, (y_c + h_half) as i64];
    let w = (b[2] - b[0] + 1).max(1) as usize;
    let h = (b[3] - b[1] + 1).max(1) as usize;
    let [im_h, im_w] = image_size;
    let x_0 = b[0].max(0);
    let x_1 = (b[2] + 1).min(im_w as i64);
    let y_0 = b[1].max(0);
    let y_1 = (b[3] + 1).min(im_h as i64);
    if x_1 <= x_0 || y_1 <= y_0 {
        return InstanceMask::empty(image_size, threshold, false);
    }
    let th = linear_taps(padded_side, h);
    let tw = linear_taps(padded_side, w);
    let (pw, ph) = ((x_1 - x_0) as usize, (y_1 - y_0) as usize);
    let mut probs = Vec::with_capacity(pw * ph);
    for t in &th[(y_0 - b[1]) as usize..(y_1 - b[1]) as usize] {
        let r0 = &padded[t.i0 * padded_side..(t.i0 + 1) * padded_side];
        let r1 = &padded[t.i1 * padded_side..(t.i1 + 1) * padded_side];
        for s in &tw[(x_0 - b[0]) as usize..(x_1 - b[0]) as usize] {
            let t0 = r0[s.i0] * s.l0 + r0[s.i1] * s.l1;
            let t1 = r1[s.i0] * s.l0 + r1[s.i1] * s.l1;
            probs.push(t0 * t.l0 + t1 * t.l1);
        }
    }
    InstanceMask {
        image_size,
        origin: [x_0 as usize, y_0 as usize],
        size: [ph, pw],
        probs,
        threshold,
        inclusive: false,
    }
}

/// detectron2's paste of one `m` x `m` probability mask for `bbox` (image coordinates):
/// `grid_sample(bilinear, zeros, align_corners=False)` at the pixel centres of the window
/// `[floor(x0) - 1, ceil(x1) + 1)` (clipped to the image), with the CPU kernel's arithmetic;
/// pixels are in the mask when `prob >= threshold`.
pub fn paste_mask_detectron2(
    mask: &[f32],
    m: usize,
    bbox: [f32; 4],
    image_size: [usize; 2],
    threshold: f32,
) -> InstanceMask {
    let [im_h, im_w] = image_size;
    let x0_int = ((bbox[0].floor() - 1.0).max(0.0)) as usize;
    let y0_int = ((bbox[1].floor() - 1.0).max(0.0)) as usize;
    let x1_int = ((bbox[2].ceil() + 1.0).min(im_w as f32)).max(0.0) as usize;
    let y1_int = ((bbox[3].ceil() + 1.0).min(im_h as f32)).max(0.0) as usize;
    if x1_int <= x0_int || y1_int <= y0_int {
        return InstanceMask::empty(image_size, threshold, true);
    }
    let half = m as f32 / 2.0;
    // Source coordinate of each output column / row: g = (c - x0) / (x1 - x0) * 2 - 1, then
    // grid_sample's unnormalisation (g + 1) * (size / 2) - 0.5.
    let source = |c: usize, lo: f32, hi: f32| -> f32 {
        let g = ((c as f32 + 0.5) - lo) / (hi - lo) * 2.0 - 1.0;
        (g + 1.0) * half - 0.5
    };
    let xs: Vec<f32> = (x0_int..x1_int).map(|x| source(x, bbox[0], bbox[2])).collect();
    let ys: Vec<f32> = (y0_int..y1_int).map(|y| source(y, bbox[1], bbox[3])).collect();
    let at = |yi: i64, xi: i64| -> f32 {
        if yi < 0 || xi < 0 || yi >= m as i64 || xi >= m as i64 { 0.0 } else { mask[yi as usize * m + xi as usize] }
    };
    let mut probs = Vec::with_capacity(xs.len() * ys.len());
    for &y in &ys {
        let y_n = y.floor();
        let n = y - y_n;
        let s = 1.0 - n;
        let yi = y_n as i64;
        for &x in &xs {
            let x_w = x.floor();
            let w = x - x_w;
            let e = 1.0 - w;
            let xi = x_w as i64;
            let v = at(yi, xi) * (s * e)
                + at(yi, xi + 1) * (s * w)
                + at(yi + 1, xi) * (n * e)
                + at(yi + 1, xi + 1) * (n * w);
            probs.push(v);
        }
    }
    InstanceMask { image_size, origin: [x0_int, y0_int], size: [ys.len(), xs.len()], probs, threshold, inclusive: true }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_mask_covers_its_box_and_fades_at_the_padding() {
        let m = 4;
        let mask = vec![1.0f32; m * m];
        let im = paste_mask_torchvision(&mask, m, [10.0, 10.0, 30.0, 20.0], [50, 60], 0.5);
        // The centre is fully inside.
        assert!((im.prob(20, 15) - 1.0).abs() < 1e-6);
        // Far outside the box is zero.
        assert_eq!(im.prob(40, 40), 0.0);
        // The binary mask spans about the box.
        let bin = im.binary();
        let xs: Vec<usize> = (0..60).filter(|&x| bin[15 * 60 + x]).collect();
        assert!(xs[0] >= 9 && xs[0] <= 11 && *xs.last().unwrap() >= 29 && *xs.last().unwrap() <= 31, "{xs:?}");
    }

    #[test]
    fn detectron2_paste_covers_the_box_with_a_one_pixel_margin() {
        let m = 4;
        let im = paste_mask_detectron2(&vec![1.0f32; m * m], m, [10.0, 10.0, 30.0, 20.0], [50, 60], 0.5);
        assert_eq!(im.origin, [9, 9]);
        assert_eq!(im.size, [12, 22]);
        assert!((im.prob(20, 15) - 1.0).abs() < 1e-6);
        // The top edge's pixel centre (y 10.5) samples the mask 0.3 texels past its first
        // row's centre: 0.7 of it, inside. One pixel left of the box (x 9.5) gets 0.4: outside.
        assert!((im.prob(20, 10) - 0.7).abs() < 1e-6, "{}", im.prob(20, 10));
        assert!(im.contains(im.prob(20, 10)));
        assert!((im.prob(9, 15) - 0.4).abs() < 1e-6, "{}", im.prob(9, 15));
        assert!(!im.contains(im.prob(9, 15)));
    }

    #[test]
    fn boxes_outside_the_image_give_an_empty_mask() {
        let im = paste_mask_torchvision(&[1.0; 4], 2, [100.0, 100.0, 120.0, 120.0], [50, 50], 0.5);
        assert_eq!(im.area(), 0);
        assert_eq!(im.full_probs().len(), 2500);
    }
}

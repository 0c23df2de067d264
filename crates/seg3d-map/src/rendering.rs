//! The map's objects as the frame's camera would see them: each object's occupied voxels
//! projected with the frame's pose onto a grid of cells, nearest first (a z-buffer over all
//! objects), leaving out voxels the frame's depth shows something in front of. Association
//! compares these renderings with the detections' masks on the same cells.

use nalgebra::Vector3;
use seg3d_core::{Camera, DepthImage, DepthKind, Mask, RigidTransform};

/// The cell grid of one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cells {
    /// Cell side, pixels.
    pub cell_px: u32,
    /// Cells across.
    pub cols: u32,
    /// Cells down.
    pub rows: u32,
}

impl Cells {
    /// The cells covering a `width x height` image.
    pub fn new(width: u32, height: u32, cell_px: u32) -> Cells {
        Cells { cell_px, cols: width.div_ceil(cell_px), rows: height.div_ceil(cell_px) }
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.cols as usize * self.rows as usize
    }

    /// Whether there are no cells.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The cells a mask covers: those at least half of whose pixels are in it, sorted. With the
    /// detector's `bbox` (pixel edges), only the pixels inside it are read (a box that does not
    /// hold all of the mask gives only the cells inside it).
    pub fn of_mask(&self, mask: &Mask, bbox: Option<[f32; 4]>) -> Vec<u32> {
        let mut counts = vec![0u32; self.len()];
        let (w, h) = (mask.width(), mask.height());
        let clamp = |x: f32, n: u32| (x.max(0.0) as u32).min(n);
        let [u0, v0, u1, v1] = match bbox {
            Some([x0, y0, x1, y1]) if x0.is_finite() && y0.is_finite() && x1.is_finite() && y1.is_finite() => {
                [clamp(x0.floor(), w), clamp(y0.floor(), h), clamp(x1.ceil(), w), clamp(y1.ceil(), h)]
            }
            _ => [0, 0, w, h],
        };
        let data = mask.as_slice();
        for v in v0..v1 {
            let row = &data[(v * w + u0) as usize..(v * w + u1) as usize];
            let base = ((v / self.cell_px) * self.cols) as usize;
            for (u, _) in row.iter().enumerate().filter(|(_, m)| **m) {
                counts[base + (u + u0 as usize) / self.cell_px as usize] += 1;
            }
        }
        let full = |c: usize| {
            let (cu, cv) = (c as u32 % self.cols, c as u32 / self.cols);
            let cw = (w - cu * self.cell_px).min(self.cell_px);
            let ch = (h - cv * self.cell_px).min(self.cell_px);
            cw * ch
        };
        (0..self.len()).filter(|&c| counts[c] > 0 && 2 * counts[c] >= full(c)).map(|c| c as u32).collect()
    }
}

/// The frame a rendering is made for.
#[derive(Clone, Copy, Debug)]
pub struct View<'a> {
    /// Intrinsics.
    pub camera: &'a Camera,
    /// The frame's depth (metres).
    pub depth: &'a DepthImage,
    /// Its kind.
    pub depth_kind: DepthKind,
    /// World to camera.
    pub world_to_camera: &'a RigidTransform,
    /// How much nearer the frame's depth may be than a voxel for the voxel to count as seen.
    pub depth_tolerance_m: f64,
}

impl View<'_> {
    /// Where a world point lands: pixel `(u, v)`, its camera-frame point, and the frame's depth
    /// there in metres along the same measure as the point's (`z` or range); `None` outside
    /// the image or behind the camera.
    pub fn locate(&self, p: &Vector3<f64>) -> Option<(u32, u32, Vector3<f64>, f64)> {
        let q = self.world_to_camera.apply_point(*p);
        let (u, v) = self.camera.project(q)?;
        let (ur, vr) = (u.round(), v.round());
        if !(ur >= 0.0 && vr >= 0.0 && ur < self.camera.width as f64 && vr < self.camera.height as f64) {
            return None;
        }
        let d = self.depth.get(ur as u32, vr as u32) as f64;
        Some((ur as u32, vr as u32, q, d))
    }

    /// The point's depth as the frame measures it.
    pub fn measure(&self, q: &Vector3<f64>) -> f64 {
        match self.depth_kind {
            DepthKind::Z => q.z,
            DepthKind::Ray => q.norm(),
        }
    }
}

/// One object's rendering: the cells it is nearest in, sorted.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Rendering {
    /// Cells, sorted.
    pub cells: Vec<u32>,
    /// Pixels those cells hold (the object's expected visible area).
    pub pixels: usize,
}

/// Renders each object (its occupied voxel means, world frame) into `cells`, z-buffered over
/// all of them. A voxel covers the cells its footprint (`voxel_m` across at its depth) touches.
pub fn render(objects: &[Vec<Vector3<f64>>], voxel_m: f64, view: &View<'_>, cells: &Cells) -> Vec<Rendering> {
    let mut nearest = vec![(f64::INFINITY, u32::MAX); cells.len()];
    let (fx, cell) = (view.camera.fx, cells.cell_px as f64);
    for (o, points) in objects.iter().enumerate() {
        for p in points {
            let Some((u, v, q, d)) = view.locate(p) else { continue };
            let z = view.measure(&q);
            if d > 0.0 && d.is_finite() && d < z - view.depth_tolerance_m {
                continue; // something the map does not hold is in front
            }
            let r = 0.5 * voxel_m * fx / q.z;
            let (c0, c1) = (((u as f64 - r) / cell).floor().max(0.0), ((u as f64 + r) / cell).floor());
            let (r0, r1) = (((v as f64 - r) / cell).floor().max(0.0), ((v as f64 + r) / cell).floor());
            for cv in r0 as u32..=(r1 as u32).min(cells.rows - 1) {
                for cu in c0 as u32..=(c1 as u32).min(cells.cols - 1) {
                    let slot = &mut nearest[(cv * cells.cols + cu) as usize];
                    if z < slot.0 {
                        *slot = (z, o as u32);
                    }
                }
            }
        }
    }
    let mut out = vec![Rendering::default(); objects.len()];
    let (w, h) = (view.camera.width, view.camera.height);
    for (c, &(_, o)) in nearest.iter().enumerate() {
        if o != u32::MAX {
            let (cu, cv) = (c as u32 % cells.cols, c as u32 / cells.cols);
            let px = (w - cu * cells.cell_px).min(cells.cell_px) * (h - cv * cells.cell_px).min(cells.cell_px);
            out[o as usize].cells.push(c as u32);
            out[o as usize].pixels += px as usize;
        }
    }
    out
}

/// Intersection over union of two sorted cell lists.
pub fn iou(a: &[u32], b: &[u32]) -> f64 {
    let (mut i, mut j, mut both) = (0, 0, 0usize);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                both += 1;
                i += 1;
                j += 1;
            }
        }
    }
    let union = a.len() + b.len() - both;
    if union == 0 { 0.0 } else { both as f64 / union as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall_view(depth_m: f32) -> (Camera, DepthImage) {
        let camera = Camera::pinhole(64, 48, 60.0, 60.0, 31.5, 23.5);
        let depth = DepthImage::from_metres(64, 48, vec![depth_m; 64 * 48]).unwrap();
        (camera, depth)
    }

    /// A square patch of points `side` metres across at depth `z`, centred on the optical axis.
    fn patch(side: f64, z: f64, step: f64) -> Vec<Vector3<f64>> {
        let n = (side / step) as i32;
        (0..=n)
            .flat_map(|i| {
                (0..=n).map(move |j| Vector3::new(i as f64 * step - side / 2.0, j as f64 * step - side / 2.0, z))
            })
            .collect()
    }

    #[test]
    fn the_nearer_object_owns_the_cells_both_cover_and_hidden_voxels_are_left_out() {
        let (camera, depth) = wall_view(3.0);
        let pose = RigidTransform::identity();
        let view = View {
            camera: &camera,
            depth: &depth,
            depth_kind: DepthKind::Z,
            world_to_camera: &pose,
            depth_tolerance_m: 0.03,
        };
        let cells = Cells::new(64, 48, 4);
        let near = patch(0.2, 1.0, 0.005); // 12 px across
        let far = patch(0.8, 2.0, 0.005); // 24 px across
        let r = render(&[near.clone(), far.clone()], 0.005, &view, &cells);
        assert!(!r[0].cells.is_empty() && !r[1].cells.is_empty());
        assert_eq!(iou(&r[0].cells, &r[1].cells), 0.0, "a cell has one owner");
        // The near patch spans 0.2 * 60 / 1.0 = 12 px: 3 to 4 cells a side.
        assert!((9..=25).contains(&r[0].cells.len()), "{}", r[0].cells.len());
        // Behind a wall at 1.5 m, the far patch is hidden; the near one is not.
        let (_, wall) = wall_view(1.5);
        let view = View { depth: &wall, ..view };
        let r = render(&[near, far], 0.005, &view, &cells);
        assert!(r[1].cells.is_empty() && !r[0].cells.is_empty());
    }

    #[test]
    fn mask_cells_need_half_their_pixels_and_iou_counts_shared_cells() {
        let cells = Cells::new(8, 8, 4);
        let mask = Mask::from_fn(8, 8, |u, v| u < 6 && v < 4);
        // Cell 0 (16/16 px) and cell 1 (8/16 px) are in; the lower ones are empty.
        assert_eq!(cells.of_mask(&mask, None), vec![0, 1]);
        // The detector's box bounds what is read.
        assert_eq!(cells.of_mask(&mask, Some([0.0, 0.0, 6.0, 4.0])), vec![0, 1]);
        assert_eq!(cells.of_mask(&mask, Some([4.0, 0.0, 8.0, 8.0])), vec![1]);
        assert_eq!(iou(&[0, 1, 2], &[1, 2, 3]), 0.5);
        assert_eq!(iou(&[], &[]), 0.0);
    }
}

//! A sparse voxel grid in the world frame: what one object's (or the background's) surface
//! looks like fused over views. Each voxel keeps the mean of the points that fell in it, their
//! mean colour, in how many views it received points and in how many it was seen outside the
//! object's mask, so its size is the surface's area over the voxel's, whatever the number of
//! frames.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use nalgebra::Vector3;

/// A voxel's integer coordinates: `floor(p / voxel_m)` per axis.
pub type VoxelKey = [i32; 3];

/// A fast hasher for voxel keys (three small integers): a multiply-rotate mix. Not for
/// untrusted keys (no flooding resistance is needed: keys come from measured points).
#[derive(Default, Clone, Copy)]
pub struct KeyHasher(u64);

impl Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(b as u64);
        }
    }

    fn write_i32(&mut self, i: i32) {
        self.write_u64(i as u32 as u64);
    }

    fn write_u64(&mut self, i: u64) {
        self.0 = (self.0.rotate_left(21) ^ i).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }

    fn write_usize(&mut self, i: usize) {
        self.write_u64(i as u64);
    }
}

/// A map from voxel keys, hashed with [`KeyHasher`].
pub type KeyMap<V> = HashMap<VoxelKey, V, BuildHasherDefault<KeyHasher>>;

/// What one voxel holds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Voxel {
    /// Sum of the points, relative to the voxel's corner, metres (keeps precision far from the
    /// origin).
    pub offset_sum: [f32; 3],
    /// Sum of the points' colours.
    pub color_sum: [u32; 3],
    /// Points that fell in it.
    pub points: u32,
    /// Views that put points in it.
    pub views: u16,
    /// Views that saw it (its depth agreed) outside the object's mask.
    pub misses: u16,
    /// Index + 1 of the last view that put points in it (0: none).
    pub last_view: u32,
}

/// A sparse voxel grid.
#[derive(Clone, Debug)]
pub struct VoxelGrid {
    voxel_m: f64,
    max_voxels: usize,
    voxels: KeyMap<Voxel>,
    dropped_points: u64,
    bounds: Option<(VoxelKey, VoxelKey)>,
}

impl VoxelGrid {
    /// An empty grid of `voxel_m` voxels holding at most `max_voxels`.
    pub fn new(voxel_m: f64, max_voxels: usize) -> VoxelGrid {
        VoxelGrid { voxel_m, max_voxels, voxels: KeyMap::default(), dropped_points: 0, bounds: None }
    }

    /// The voxel side, metres.
    pub fn voxel_m(&self) -> f64 {
        self.voxel_m
    }

    /// The key of the voxel holding `p`.
    pub fn key_of(&self, p: &Vector3<f64>) -> VoxelKey {
        let k = |x: f64| (x / self.voxel_m).floor().clamp(i32::MIN as f64, i32::MAX as f64) as i32;
        [k(p.x), k(p.y), k(p.z)]
    }

    fn corner(&self, key: &VoxelKey) -> Vector3<f64> {
        Vector3::new(key[0] as f64, key[1] as f64, key[2] as f64) * self.voxel_m
    }

    /// Adds a point seen in view `view`; `false` when it fell in a new voxel beyond the cap.
    pub fn add(&mut self, p: &Vector3<f64>, color: Option<[u8; 3]>, view: u32) -> bool {
        let key = self.key_of(p);
        let corner = self.corner(&key);
        let full = self.voxels.len() >= self.max_voxels;
        let voxel = match self.voxels.get_mut(&key) {
            Some(v) => v,
            None if full => {
                self.dropped_points += 1;
                return false;
            }
            None => {
                self.grow_bounds(&key);
                self.voxels.entry(key).or_default()
            }
        };
        let d = p - corner;
        for (s, x) in voxel.offset_sum.iter_mut().zip([d.x, d.y, d.z]) {
            *s += x as f32;
        }
        if let Some(c) = color {
            for (s, x) in voxel.color_sum.iter_mut().zip(c) {
                *s += x as u32;
            }
        }
        voxel.points += 1;
        if voxel.last_view != view + 1 {
            voxel.views = voxel.views.saturating_add(1);
            voxel.last_view = view + 1;
        }
        true
    }

    fn grow_bounds(&mut self, k: &VoxelKey) {
        self.bounds = Some(match self.bounds {
            None => (*k, *k),
            Some((lo, hi)) => (std::array::from_fn(|i| lo[i].min(k[i])), std::array::from_fn(|i| hi[i].max(k[i]))),
        });
    }

    /// The smallest and largest key of every voxel ever held (the grid's box, in voxels).
    pub fn bounds(&self) -> Option<(VoxelKey, VoxelKey)> {
        self.bounds
    }

    /// Counts a view that saw voxel `key` outside the object's mask.
    pub fn add_miss(&mut self, key: &VoxelKey) {
        if let Some(v) = self.voxels.get_mut(key) {
            v.misses = v.misses.saturating_add(1);
        }
    }

    /// The voxel at `key`.
    pub fn get(&self, key: &VoxelKey) -> Option<&Voxel> {
        self.voxels.get(key)
    }

    /// Whether a voxel counts as occupied: points in at least `min_views` views, and in at
    /// least as many as saw it empty.
    pub fn is_occupied(v: &Voxel, min_views: u16) -> bool {
        v.views >= min_views && v.views >= v.misses
    }

    /// The occupied voxels: key, mean point (world, metres) and mean colour.
    pub fn occupied(&self, min_views: u16) -> impl Iterator<Item = (VoxelKey, Vector3<f64>, [u8; 3])> + '_ {
        self.voxels.iter().filter(move |(_, v)| Self::is_occupied(v, min_views)).map(|(k, v)| {
            let n = v.points.max(1) as f64;
            let s = v.offset_sum;
            let mean = self.corner(k) + Vector3::new(s[0] as f64, s[1] as f64, s[2] as f64) / n;
            let c = v.color_sum.map(|c| ((c as f64 / n).round()).min(255.0) as u8);
            (*k, mean, c)
        })
    }

    /// Voxels held.
    pub fn len(&self) -> usize {
        self.voxels.len()
    }

    /// Whether the grid holds no voxel.
    pub fn is_empty(&self) -> bool {
        self.voxels.is_empty()
    }

    /// Points dropped because the grid was full.
    pub fn dropped_points(&self) -> u64 {
        self.dropped_points
    }

    /// Heap bytes the grid holds (its table's capacity times an entry and its control byte).
    pub fn memory_bytes(&self) -> usize {
        self.voxels.capacity() * (std::mem::size_of::<(VoxelKey, Voxel)>() + 1)
    }

    /// Moves every voxel of `other` (same voxel size) into this grid, adding their sums.
    pub fn absorb(&mut self, other: VoxelGrid) {
        self.dropped_points += other.dropped_points;
        for (k, o) in other.voxels {
            let full = self.voxels.len() >= self.max_voxels;
            match self.voxels.get_mut(&k) {
                Some(v) => {
                    for i in 0..3 {
                        v.offset_sum[i] += o.offset_sum[i];
                        v.color_sum[i] += o.color_sum[i];
                    }
                    v.points += o.points;
                    v.views = v.views.saturating_add(o.views);
                    v.misses = v.misses.saturating_add(o.misses);
                    v.last_view = v.last_view.max(o.last_view);
                }
                None if full => self.dropped_points += o.points as u64,
                None => {
                    self.grow_bounds(&k);
                    self.voxels.insert(k, o);
                }
            }
        }
    }

    /// Keeps only the voxels `keep` accepts.
    pub fn retain(&mut self, mut keep: impl FnMut(&Voxel) -> bool) {
        self.voxels.retain(|_, v| keep(v));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_voxel_keeps_the_mean_of_its_points_and_counts_views_once() {
        let mut g = VoxelGrid::new(0.01, 10);
        let a = Vector3::new(1.001, -2.002, 0.003);
        let b = Vector3::new(1.009, -2.008, 0.007);
        assert!(g.add(&a, Some([10, 20, 30]), 0));
        assert!(g.add(&b, Some([30, 40, 50]), 0));
        assert!(g.add(&a, Some([20, 30, 40]), 1));
        assert_eq!(g.len(), 1);
        let (key, mean, color) = g.occupied(1).next().unwrap();
        assert_eq!(key, [100, -201, 0]);
        let want = (a * 2.0 + b) / 3.0;
        assert!((mean - want).norm() < 1e-6, "{mean} vs {want}");
        assert_eq!(color, [20, 30, 40]);
        assert_eq!(g.get(&key).unwrap().views, 2);
        assert_eq!(g.get(&key).unwrap().points, 3);
    }

    #[test]
    fn the_cap_drops_new_voxels_but_not_points_in_old_ones() {
        let mut g = VoxelGrid::new(0.01, 2);
        assert!(g.add(&Vector3::new(0.0, 0.0, 0.0), None, 0));
        assert!(g.add(&Vector3::new(0.02, 0.0, 0.0), None, 0));
        assert!(!g.add(&Vector3::new(0.04, 0.0, 0.0), None, 0));
        assert!(g.add(&Vector3::new(0.001, 0.0, 0.0), None, 1));
        assert_eq!((g.len(), g.dropped_points()), (2, 1));
    }

    #[test]
    fn misses_outvote_views_and_the_voxel_is_no_longer_occupied() {
        let mut g = VoxelGrid::new(0.01, 10);
        let p = Vector3::new(0.5, 0.5, 0.5);
        g.add(&p, None, 0);
        g.add(&p, None, 1);
        let k = g.key_of(&p);
        g.add_miss(&k);
        g.add_miss(&k);
        assert_eq!(g.occupied(2).count(), 1);
        g.add_miss(&k);
        assert_eq!(g.occupied(2).count(), 0);
        assert_eq!(g.occupied(3).count(), 0);
    }

    #[test]
    fn absorbing_adds_sums_and_keeps_both_voxels() {
        let mut a = VoxelGrid::new(0.01, 10);
        let mut b = VoxelGrid::new(0.01, 10);
        a.add(&Vector3::new(0.001, 0.0, 0.0), None, 0);
        b.add(&Vector3::new(0.003, 0.0, 0.0), None, 5);
        b.add(&Vector3::new(0.5, 0.0, 0.0), None, 5);
        a.absorb(b);
        assert_eq!(a.len(), 2);
        let v = a.get(&[0, 0, 0]).unwrap();
        assert_eq!((v.points, v.views, v.last_view), (2, 2, 6));
    }
}

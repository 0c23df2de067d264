//! Duplicates: two objects of the same class whose occupied voxels overlap are one object seen
//! twice (a detection that missed its match), as are two of any classes that each overlap the
//! other twice as much; the younger is merged into the older.

use std::collections::HashSet as StdHashSet;
use std::hash::BuildHasherDefault;

use crate::association::class_allows;
use crate::config::MapConfig;
use crate::map_object::MapObject;
#[cfg(test)]
use crate::voxel_grid::VoxelGrid;
use crate::voxel_grid::{KeyHasher, VoxelKey};

/// A set of voxel keys, hashed with [`KeyHasher`].
pub type KeySet = StdHashSet<VoxelKey, BuildHasherDefault<KeyHasher>>;

/// The share of `a`'s occupied voxels that have an occupied voxel of `b` at or beside them
/// (the six face neighbours).
pub fn overlap(a: &KeySet, b: &KeySet) -> f64 {
    if a.is_empty() {
        return 0.0;
    }
    let near = |k: &VoxelKey| {
        let [x, y, z] = *k;
        [[x, y, z], [x + 1, y, z], [x - 1, y, z], [x, y + 1, z], [x, y - 1, z], [x, y, z + 1], [x, y, z - 1]]
            .iter()
            .any(|n| b.contains(n))
    };
    a.iter().filter(|k| near(k)).count() as f64 / a.len() as f64
}

fn occupied_keys(o: &MapObject, config: &MapConfig) -> KeySet {
    o.grid.occupied(o.voxel_views(config)).map(|(k, _, _)| k).collect()
}

/// Merges every pair of objects that are duplicates, one of them among `touched` (the ids a
/// frame changed: only those can have become duplicates), the younger into the older, until
/// none is left; returns `(absorbed, into)` ids in the order merged.
pub fn merge_duplicates(objects: &mut Vec<MapObject>, config: &MapConfig, touched: &[u64]) -> Vec<(u64, u64)> {
    let mut merged = Vec::new();
    let mut touched = touched.to_vec();
    'again: loop {
        // Each object's keys, built once per pass and only for objects a check needs.
        let mut keys: Vec<Option<KeySet>> = vec![None; objects.len()];
        for i in 0..objects.len() {
            if !touched.contains(&objects[i].id) {
                continue;
            }
            for j in 0..objects.len() {
                let same = class_allows(&objects[i], objects[j].class_name(), config)
                    || class_allows(&objects[j], objects[i].class_name(), config);
                if i == j || !touching(objects[i].grid.bounds(), objects[j].grid.bounds()) {
                    continue;
                }
                for k in [i, j] {
                    if keys[k].is_none() {
                        keys[k] = Some(occupied_keys(&objects[k], config));
                    }
                }
                let (a, b) = (keys[i].as_ref().expect("built above"), keys[j].as_ref().expect("built above"));
                let (small, large) = if a.len() <= b.len() { (a, b) } else { (b, a) };
                // Two objects cannot fill the same space: each holding twice the overlap of the
                // other merges whatever the classes say (a detector that calls one object two
                // names in turn); one inside the other's bleed does not.
                let share = overlap(small, large);
                let mutual = share.min(overlap(large, small));
                if (same && share >= config.merge_overlap) || mutual >= (2.0 * config.merge_overlap).min(0.9) {
                    let (old, young) = if objects[i].id < objects[j].id { (i, j) } else { (j, i) };
                    let y = objects.remove(young);
                    let into = if young < old { old - 1 } else { old };
                    merged.push((y.id, objects[into].id));
                    touched.push(objects[into].id);
                    objects[into].absorb(y);
                    continue 'again;
                }
            }
        }
        return merged;
    }
}

fn touching(a: Option<(VoxelKey, VoxelKey)>, b: Option<(VoxelKey, VoxelKey)>) -> bool {
    match (a, b) {
        (Some((alo, ahi)), Some((blo, bhi))) => (0..3).all(|i| alo[i] <= bhi[i] + 1 && blo[i] <= ahi[i] + 1),
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn keys_of(grid: &VoxelGrid) -> KeySet {
        grid.occupied(1).map(|(k, _, _)| k).collect()
    }

    #[test]
    fn overlap_counts_voxels_beside_the_other_objects_ones() {
        let mut a = VoxelGrid::new(0.01, 100);
        let mut b = VoxelGrid::new(0.01, 100);
        for i in 0..10 {
            a.add(&Vector3::new(i as f64 * 0.01 + 0.005, 0.005, 0.005), None, 0);
        }
        // b: the same row one voxel up for the first half, far away for the rest.
        for i in 0..5 {
            b.add(&Vector3::new(i as f64 * 0.01 + 0.005, 0.015, 0.005), None, 0);
            b.add(&Vector3::new(i as f64 * 0.01 + 0.005, 0.5, 0.005), None, 0);
        }
        assert_eq!(overlap(&keys_of(&a), &keys_of(&b)), 0.5);
        assert_eq!(overlap(&KeySet::default(), &keys_of(&b)), 0.0);
    }
}

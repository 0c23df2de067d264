//! Top-k selection on the host. Burn 0.22.1's device top-k is a per-thread k-list reduction
//! (fine for small k, pathological for k in the hundreds on GPUs and software Vulkan) and its
//! cubecl sort reads the data back to the host itself, so the selections with large k (RPN
//! per-level top 1000, PointRend's 784 most uncertain points) read their scores back, select
//! here with a partial sort, and send the indices back.

/// Indices of the `k` largest values, largest first (ties by lower index first; values ordered
/// by `total_cmp`). The `k`-th largest value is selected on a copy of the values (contiguous
/// floats, no indirection), then one pass keeps the indices above it and, in index order, the
/// ties at it up to `k`: the same indices as a partial sort of all the indices by (value, index),
/// in 0.36 ms instead of 0.56 for PointRend's 784 of 50176 (one core of the AMD EPYC, AVX2).
pub fn top_k_descending(values: &[f32], k: usize) -> Vec<usize> {
    use std::cmp::Ordering;
    let k = k.min(values.len());
    let cmp = |a: &usize, b: &usize| values[*b].total_cmp(&values[*a]).then(a.cmp(b));
    let mut idx: Vec<usize> = if k == 0 {
        Vec::new()
    } else if k < values.len() {
        let mut copy = values.to_vec();
        let kth = *copy.select_nth_unstable_by(k - 1, |a, b| b.total_cmp(a)).1;
        let mut idx: Vec<usize> =
            (0..values.len()).filter(|&i| values[i].total_cmp(&kth) == Ordering::Greater).collect();
        let ties = k - idx.len();
        idx.extend((0..values.len()).filter(|&i| values[i].total_cmp(&kth) == Ordering::Equal).take(ties));
        idx
    } else {
        (0..values.len()).collect()
    };
    idx.sort_by(cmp);
    idx
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top_k_is_sorted_and_complete() {
        let v = [0.5, 3.0, -1.0, 3.0, 2.0];
        assert_eq!(top_k_descending(&v, 3), vec![1, 3, 4]);
        assert_eq!(top_k_descending(&v, 10), vec![1, 3, 4, 0, 2]);
    }

    /// Against a full sort of every index by (value descending, index ascending), on values
    /// with many ties (a few distinct values), negative zeros and NaNs, for every `k`.
    #[test]
    fn top_k_is_a_full_sort_cut_at_k() {
        let values: Vec<f32> = (0..300)
            .map(|i| match i % 11 {
                0 => f32::NAN,
                1 => -0.0,
                2 => 0.0,
                _ => ((i * 7919) % 13) as f32 - 6.0,
            })
            .collect();
        let mut all: Vec<usize> = (0..values.len()).collect();
        all.sort_by(|a, b| values[*b].total_cmp(&values[*a]).then(a.cmp(b)));
        for k in 0..=values.len() + 1 {
            assert_eq!(top_k_descending(&values, k), all[..k.min(values.len())], "k = {k}");
        }
    }
}

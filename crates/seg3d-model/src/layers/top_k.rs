//! Top-k selection on the host. Burn 0.22.1's device top-k is a per-thread k-list reduction
//! (fine for small k, pathological for k in the hundreds on GPUs and software Vulkan) and its
//! cubecl sort reads the data back to the host itself, so the selections with large k (RPN
//! per-level top 1000, PointRend's 784 most uncertain points) read their scores back, select
//! here, and send the indices back.
//!
//! The selection reads the values where they are and writes nothing but a histogram: the
//! `k`-th largest key is found by a radix select over the keys' order-preserving bits (three
//! passes of 11, 11 and 10 bits, each counting only the values still in the running), then one
//! pass keeps the indices above it and, in index order, the ties at it up to `k`. A key can be
//! a function of the value (PointRend ranks cells by `-|logit|`), computed on the fly, so no
//! map of keys is built either.

/// Indices of the `k` largest values, largest first (ties by lower index first; values ordered
/// by `total_cmp`): the same indices as a partial sort of all the indices by (value, index).
pub fn top_k_descending(values: &[f32], k: usize) -> Vec<usize> {
    top_k_descending_by(values, k, |v| v)
}

/// [`top_k_descending`] of `key(v)` for each value `v`, without building the keys.
pub fn top_k_descending_by(values: &[f32], k: usize, key: impl Fn(f32) -> f32) -> Vec<usize> {
    let k = k.min(values.len());
    let rank = |i: usize| order_bits(key(values[i]));
    let mut idx: Vec<usize> = if k == 0 {
        Vec::new()
    } else if k < values.len() {
        let (kth, mut ties) = kth_largest_bits(values.iter().map(|&v| order_bits(key(v))), k);
        let mut idx = Vec::with_capacity(k);
        for i in 0..values.len() {
            let r = rank(i);
            if r > kth || (r == kth && ties > 0) {
                ties -= usize::from(r == kth);
                idx.push(i);
            }
        }
        idx
    } else {
        (0..values.len()).collect()
    };
    idx.sort_unstable_by(|&a, &b| rank(b).cmp(&rank(a)).then(a.cmp(&b)));
    idx
}

/// The bits of `v` as an unsigned integer in `f32::total_cmp`'s order: negative values (sign
/// bit set, NaNs included) have all their bits flipped, the others only the sign bit.
fn order_bits(v: f32) -> u32 {
    let bits = v.to_bits();
    if bits & 0x8000_0000 != 0 { !bits } else { bits | 0x8000_0000 }
}

/// The `k`-th largest (`1..=len`) of `keys`, a re-iterable sequence, and how many keys equal
/// to it the `k` largest hold (the others are greater): each pass counts the next digit of the
/// keys that share the digits chosen so far, and descends into the bucket where the `k`-th
/// largest lies.
fn kth_largest_bits<I: Iterator<Item = u32> + Clone>(keys: I, k: usize) -> (u32, usize) {
    const DIGITS: [(u32, u32); 3] = [(21, 11), (10, 11), (0, 10)];
    let (mut prefix, mut prefix_mask, mut rank) = (0u32, 0u32, k);
    let mut counts = [0usize; 1 << 11];
    for (shift, width) in DIGITS {
        let buckets = 1usize << width;
        counts[..buckets].fill(0);
        for key in keys.clone() {
            if key & prefix_mask == prefix {
                counts[((key >> shift) as usize) & (buckets - 1)] += 1;
            }
        }
        // Down from the largest digit until the bucket holding the `rank`-th largest.
        let mut digit = buckets - 1;
        while counts[digit] < rank {
            rank -= counts[digit];
            digit -= 1;
        }
        prefix |= (digit as u32) << shift;
        prefix_mask |= ((buckets - 1) as u32) << shift;
    }
    (prefix, rank)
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

    /// Every index sorted by (key descending under `total_cmp`, index ascending).
    fn full_sort(values: &[f32], key: impl Fn(f32) -> f32) -> Vec<usize> {
        let mut all: Vec<usize> = (0..values.len()).collect();
        all.sort_by(|&a, &b| key(values[b]).total_cmp(&key(values[a])).then(a.cmp(&b)));
        all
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
        let all = full_sort(&values, |v| v);
        for k in 0..=values.len() + 1 {
            assert_eq!(top_k_descending(&values, k), all[..k.min(values.len())], "k = {k}");
        }
    }

    /// The order of the bits is `total_cmp`'s, across signs, zeros, subnormals, infinities and
    /// NaNs of both signs.
    #[test]
    fn order_bits_follow_total_cmp() {
        let values = [
            f32::NAN,
            -f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            0.0,
            -0.0,
            f32::MIN_POSITIVE / 4.0,
            -f32::MIN_POSITIVE / 4.0,
            1.0,
            -1.0,
            f32::MAX,
            f32::MIN,
            3.5e-12,
            -7.25e20,
        ];
        for a in values {
            for b in values {
                assert_eq!(order_bits(a).cmp(&order_bits(b)), a.total_cmp(&b), "{a:?} against {b:?}");
            }
        }
    }

    /// PointRend's ranking, by `-|logit|`, against the full sort of those keys: values spread
    /// over many exponents (so every digit of the radix select decides somewhere), clusters of
    /// ties that straddle the cut, `±0`, NaNs of both signs; several map sizes and every `k`
    /// around the cut's ties.
    #[test]
    fn top_k_by_a_key_is_the_full_sort_of_the_keys() {
        let uncertainty = |v: f32| -v.abs();
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for len in [1usize, 7, 196, 3136, 50176] {
            let values: Vec<f32> = (0..len)
                .map(|_| {
                    let r = next();
                    match r % 17 {
                        0 => f32::NAN,
                        1 => -f32::NAN,
                        2 => -0.0,
                        3 => 0.0,
                        4..=6 => [0.125f32, -0.125, 2.0][(r >> 8) as usize % 3],
                        _ => {
                            let mantissa = ((r >> 16) % 10_000) as f32 / 1000.0 - 5.0;
                            mantissa * 2f32.powi(((r >> 40) % 40) as i32 - 20)
                        }
                    }
                })
                .collect();
            let all = full_sort(&values, uncertainty);
            let ks = [0, 1, 2, len / 17, len / 3, 784.min(len), len - 1, len, len + 3];
            for k in ks {
                assert_eq!(top_k_descending_by(&values, k, uncertainty), all[..k.min(len)], "len {len}, k = {k}");
            }
        }
    }
}

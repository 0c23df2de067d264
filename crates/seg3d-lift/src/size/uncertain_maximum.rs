//! The largest of many uncertain values, with a bound on its error: how a
//! side of a footprint, a height or a silhouette's extreme is measured.
//!
//! Each candidate has a value, a hard pixel bound `b_i` (how far its outline
//! localisation can move it) and a Gaussian noise σ_i. The measured maximum
//! `M = max_i (v_i + e_i)` differs from the true `M* = max_i v_i` by at most
//! `max_i b_i` from localisation (the maximum of perturbed values moves by
//! no more than the largest perturbation), over the candidates that can be
//! the maximum at all: those with `v_i >= M - reach_i - reach_top`, where
//! `reach_i = b_i + 5σ_i` (the true maximum is at least `M - reach_top`, and
//! candidate `i` at most `v_i + reach_i`). The noise part is `k σ`
//! with σ the largest of theirs and `k = √(2 ln N) + 2` for `N` of them: the
//! expected maximum of `N` independent normal errors (the upward bias of
//! taking a maximum) plus two standard deviations. Neighbouring smoothed
//! points share samples, so their errors are not independent and `N`
//! overstates the bias: the bound errs on the safe side.

/// One candidate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Candidate {
    pub value: f64,
    pub pixel: f64,
    pub sigma: f64,
}

/// The maximum and its error bounds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Extreme {
    pub value: f64,
    /// Bound from outline localisation.
    pub pixel: f64,
    /// Bound from depth noise.
    pub noise: f64,
    /// Index of the candidate attaining the maximum.
    pub index: usize,
}

/// The noise multiplier for the maximum of `n` candidates.
pub(crate) fn noise_k(n: usize) -> f64 {
    (2.0 * (n.max(1) as f64).ln()).sqrt() + 2.0
}

/// The maximum of `candidates` (`None` when empty or all non-finite).
pub(crate) fn extreme(candidates: &[Candidate]) -> Option<Extreme> {
    let (index, top) = candidates
        .iter()
        .enumerate()
        .filter(|(_, c)| c.value.is_finite())
        .max_by(|a, b| a.1.value.total_cmp(&b.1.value))?;
    let reach = |c: &Candidate| c.pixel + 5.0 * c.sigma;
    let r_top = reach(top);
    let (mut n, mut pixel, mut sigma) = (0usize, 0.0f64, 0.0f64);
    for c in candidates {
        if c.value.is_finite() && c.value >= top.value - reach(c) - r_top {
            n += 1;
            pixel = pixel.max(c.pixel);
            sigma = sigma.max(c.sigma);
        }
    }
    Some(Extreme { value: top.value, pixel, noise: noise_k(n) * sigma, index })
}

/// The position of a straight edge that many candidates measure, each within its pixel bound
/// (the rays of one side of an upright cylinder's silhouette, all on its tangent ruling), from
/// their outermost `top` ([`extreme`] of them): the median of `values` within `width` of it. The
/// outermost alone is the most outward error of them all: a binary mask's edge rows are each up
/// to half a pixel off, and the largest of a side's many rows is about half a pixel out, so a
/// diameter taken between two such maxima is about a pixel too wide. With every candidate at
/// most the true edge `E` plus its bound `b`, the outermost is within `b` of `E` and those taken
/// at least `E - b - width`: the median is within `b + width` (`pixel`; the noise term is the
/// outermost's). Without a value within `width`, `top` itself.
pub(crate) fn straight_edge(top: &Extreme, values: impl Iterator<Item = f64>, width: f64) -> Extreme {
    let mut near: Vec<f64> = values.filter(|v| v.is_finite() && *v >= top.value - width).collect();
    if near.is_empty() {
        return *top;
    }
    near.sort_by(f64::total_cmp);
    let m = near.len() / 2;
    let value = if near.len() % 2 == 1 { near[m] } else { (near[m - 1] + near[m]) / 2.0 };
    Extreme { value, pixel: top.pixel + width, ..*top }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_candidates_that_can_be_the_maximum_count() {
        let c = |value, pixel| Candidate { value, pixel, sigma: 0.0 };
        // The true maximum is at least 1.0 - 0.05. 0.92 may reach 1.02, so it
        // counts; 0.5 reaches 0.9 and 0.9 reaches 0.92, so they do not.
        let e = extreme(&[c(0.5, 0.4), c(1.0, 0.05), c(0.92, 0.1), c(0.9, 0.02)]).unwrap();
        assert_eq!((e.value, e.pixel, e.noise, e.index), (1.0, 0.1, 0.0, 1));
        let e = extreme(&[c(0.5, 0.4), c(1.0, 0.05), c(0.9, 0.02)]).unwrap();
        assert_eq!(e.pixel, 0.05);
        assert!(extreme(&[]).is_none());
        assert!(extreme(&[c(f64::NAN, 0.0)]).is_none());
    }

    #[test]
    fn a_straight_edge_is_the_median_near_the_largest() {
        // 200 rows of one edge at 10.0, each quantised to within ±0.5 (a binary mask): the
        // largest is about 10.5, the median of those within 1.0 of it about 10.0.
        let c: Vec<Candidate> = (0..200)
            .map(|i| Candidate { value: 10.0 + ((i * 37) % 100) as f64 / 100.0 - 0.5, pixel: 0.5, sigma: 0.0 })
            .chain([Candidate { value: 7.0, pixel: 0.5, sigma: 0.0 }])
            .collect();
        let top = extreme(&c).unwrap();
        let e = straight_edge(&top, c.iter().map(|c| c.value), 1.0);
        assert!(top.value > 10.45, "{}", top.value);
        assert!((e.value - 10.0).abs() < 0.02, "{}", e.value);
        assert_eq!((e.pixel, e.index), (1.5, top.index));
        // Nothing within the band: the outermost itself.
        assert_eq!(straight_edge(&top, [7.0].into_iter(), 1.0), top);
    }

    #[test]
    fn the_noise_bound_covers_the_bias_of_a_maximum() {
        // 500 values all 0 with unit noise, 400 repeats: the maximum's error
        // stays below k(500) = 5.5 every time (its mean is about 3.0).
        let mut state = 11u64;
        let mut normal = || {
            let mut u = || {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
        };
        let k = noise_k(500);
        let mut worst: f64 = 0.0;
        for _ in 0..400 {
            let c: Vec<Candidate> = (0..500).map(|_| Candidate { value: normal(), pixel: 0.0, sigma: 1.0 }).collect();
            let e = extreme(&c).unwrap();
            assert!((e.noise - k).abs() < 1e-12);
            worst = worst.max(e.value);
        }
        assert!(worst < k, "max error {worst} >= bound {k}");
    }
}

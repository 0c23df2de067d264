//! Robust plane fitting: seeded 3-point RANSAC, then least squares on the
//! inliers, as PCL's `SACSegmentation` (`SACMODEL_PLANE`, `SAC_RANSAC`) with
//! `optimizeCoefficients` and Open3D's `segment_plane` do.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// A plane `normal . x + offset = 0` (unit normal) with what its fit tells
/// about its precision.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct PlaneFit {
    pub normal: Vector3<f64>,
    pub offset: f64,
    /// Indices of the inliers, ascending.
    pub inliers: Vec<usize>,
    /// RMS orthogonal distance of the inliers, metres.
    pub rms: f64,
    /// Centroid of the inliers.
    pub centroid: Vector3<f64>,
    /// Standard error of the plane's position along its normal at the centroid, metres.
    pub offset_sigma: f64,
    /// Standard error of the normal's direction, radians (the larger of its two tilts).
    pub tilt_sigma: f64,
}

impl PlaneFit {
    /// Signed distance of `p`.
    pub fn distance(&self, p: &Vector3<f64>) -> f64 {
        self.normal.dot(p) + self.offset
    }

    /// The same plane with its normal reversed.
    pub fn flipped(mut self) -> PlaneFit {
        self.normal = -self.normal;
        self.offset = -self.offset;
        self
    }
}

/// SplitMix64: a seeded, dependency-free generator, so that a fit is the
/// same on every run and every machine.
pub(crate) struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> SplitMix64 {
        SplitMix64(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `0..n` (n > 0); the modulo bias is below 2^-40 for any n here.
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}

/// Hypotheses are scored on at most this many points (an even stride through
/// the input): the count of a plane holding a fraction `q` of the points is
/// then off by about `sqrt(q (1 - q) / 4096) < 0.8 %` of them, plenty to rank
/// hypotheses; the refinement uses every point.
const SCORE_POINTS: usize = 4096;

/// The best plane of `points` by RANSAC (`iterations` random 3-point
/// hypotheses scored by their inlier count within `threshold` metres among
/// up to [`SCORE_POINTS`] evenly spaced points, ties to the first), refined by least squares on its inliers and once more on the
/// inliers of the refined plane. `None` when fewer than 3 points or every
/// sample was degenerate.
pub(crate) fn ransac_plane(
    points: &[Vector3<f64>],
    threshold: f64,
    iterations: u32,
    rng: &mut SplitMix64,
) -> Option<PlaneFit> {
    let n = points.len();
    if n < 3 {
        return None;
    }
    // The points each hypothesis is scored on, gathered once: every iteration reads them in
    // one contiguous pass instead of striding over all of them.
    let scored: Vec<Vector3<f64>> = points.iter().step_by(n.div_ceil(SCORE_POINTS)).copied().collect();
    let mut best: Option<(usize, Vector3<f64>, f64)> = None;
    for _ in 0..iterations {
        let (i, j, k) = (rng.below(n), rng.below(n), rng.below(n));
        let (a, b, c) = (points[i], points[j], points[k]);
        let cross = (b - a).cross(&(c - a));
        let norm = cross.norm();
        // Degenerate (repeated or collinear) samples: the normal is undefined.
        if norm <= 1e-12 * (b - a).norm_squared().max((c - a).norm_squared()) || norm == 0.0 {
            continue;
        }
        let normal = cross / norm;
        let offset = -normal.dot(&a);
        let count = scored.iter().filter(|p| (normal.dot(p) + offset).abs() <= threshold).count();
        if best.is_none_or(|(c, _, _)| count > c) {
            best = Some((count, normal, offset));
        }
    }
    let (_, normal, offset) = best?;
    let mut fit = least_squares(points, &inliers_of(points, &normal, offset, threshold))?;
    for _ in 0..2 {
        let inliers = inliers_of(points, &fit.normal, fit.offset, threshold);
        if inliers == fit.inliers {
            break;
        }
        fit = least_squares(points, &inliers)?;
    }
    Some(fit)
}

fn inliers_of(points: &[Vector3<f64>], normal: &Vector3<f64>, offset: f64, threshold: f64) -> Vec<usize> {
    (0..points.len()).filter(|&i| (normal.dot(&points[i]) + offset).abs() <= threshold).collect()
}

/// The total-least-squares plane of `points[idx]` (through the centroid,
/// normal = smallest principal axis); `None` for fewer than 3 points or
/// collinear ones.
pub(crate) fn least_squares(points: &[Vector3<f64>], idx: &[usize]) -> Option<PlaneFit> {
    let m = idx.len();
    if m < 3 {
        return None;
    }
    let centroid = idx.iter().map(|&i| points[i]).sum::<Vector3<f64>>() / m as f64;
    let mut cov = Matrix3::zeros();
    for &i in idx {
        let d = points[i] - centroid;
        cov += d * d.transpose();
    }
    let eig = SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let (l0, l1) = (eig.eigenvalues[order[0]].max(0.0), eig.eigenvalues[order[1]]);
    if l1 <= 0.0 || !l1.is_finite() {
        return None;
    }
    let normal: Vector3<f64> = eig.eigenvectors.column(order[0]).into_owned().normalize();
    let offset = -normal.dot(&centroid);
    // Residual variance: the smallest eigenvalue is the sum of squared residuals.
    let rms = (l0 / m as f64).sqrt();
    let dof = (m as f64 - 3.0).max(1.0);
    let sigma = (l0 / dof).sqrt();
    Some(PlaneFit {
        normal,
        offset,
        inliers: idx.to_vec(),
        rms,
        centroid,
        offset_sigma: sigma / (m as f64).sqrt(),
        // Tilt about the axis of least in-plane spread: sigma / sqrt(sum of squared spread).
        tilt_sigma: sigma / l1.sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane_points(rng: &mut SplitMix64, n: usize, noise: f64) -> Vec<Vector3<f64>> {
        // z = 1 + 0.2 x - 0.1 y with uniform noise in z.
        (0..n)
            .map(|_| {
                let x = (rng.next_u64() % 1000) as f64 / 1000.0 - 0.5;
                let y = (rng.next_u64() % 1000) as f64 / 1000.0 - 0.5;
                let e = ((rng.next_u64() % 1000) as f64 / 1000.0 - 0.5) * 2.0 * noise;
                Vector3::new(x, y, 1.0 + 0.2 * x - 0.1 * y + e)
            })
            .collect()
    }

    #[test]
    fn finds_the_plane_among_outliers_and_is_deterministic() {
        let mut rng = SplitMix64::new(1);
        let mut pts = plane_points(&mut rng, 600, 0.0);
        // 40 % outliers scattered over a metre.
        for _ in 0..400 {
            let r = |rng: &mut SplitMix64| (rng.next_u64() % 1000) as f64 / 1000.0;
            pts.push(Vector3::new(r(&mut rng) - 0.5, r(&mut rng) - 0.5, 1.0 + r(&mut rng)));
        }
        let a = ransac_plane(&pts, 0.002, 200, &mut SplitMix64::new(9)).unwrap();
        let b = ransac_plane(&pts, 0.002, 200, &mut SplitMix64::new(9)).unwrap();
        assert_eq!(a, b);
        let truth = Vector3::new(-0.2, 0.1, 1.0).normalize();
        assert!(a.normal.dot(&truth).abs() > 1.0 - 1e-12, "{:?}", a.normal);
        // Every plane point is an inlier, and only outliers within 2 mm of it join them.
        assert!(a.inliers.len() >= 600 && a.inliers.len() < 620, "{}", a.inliers.len());
        assert!(a.rms < 2e-3);
    }

    #[test]
    fn degenerate_input_gives_no_plane() {
        let line: Vec<_> = (0..50).map(|i| Vector3::new(i as f64, 2.0 * i as f64, 1.0)).collect();
        assert!(ransac_plane(&line, 0.01, 50, &mut SplitMix64::new(0)).is_none());
        assert!(ransac_plane(&line[..2], 0.01, 50, &mut SplitMix64::new(0)).is_none());
    }

    #[test]
    fn standard_errors_match_the_scatter_of_repeated_fits() {
        // Uniform noise of half-width 3 mm: sigma = 3 / sqrt(3) mm.
        let mut offsets = Vec::new();
        let mut predicted = 0.0;
        for seed in 0..200 {
            let mut rng = SplitMix64::new(seed);
            let pts = plane_points(&mut rng, 400, 0.003);
            let all: Vec<usize> = (0..pts.len()).collect();
            let fit = least_squares(&pts, &all).unwrap();
            // Position along the true normal at the true plane's point above the origin.
            offsets.push(fit.distance(&Vector3::new(0.0, 0.0, 1.0)));
            predicted += fit.offset_sigma / 200.0;
        }
        let mean = offsets.iter().sum::<f64>() / 200.0;
        let sd = (offsets.iter().map(|o| (o - mean).powi(2)).sum::<f64>() / 199.0).sqrt();
        // 200 repeats estimate an sd to about 1/sqrt(2 * 199) = 5 %; allow 3 of those.
        assert!((sd / predicted - 1.0).abs() < 0.15, "scatter {sd} vs predicted {predicted}");
    }
}

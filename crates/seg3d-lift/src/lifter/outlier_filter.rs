//! Depth outlier filters that keep an object's own depth and drop what a
//! mask picked up from behind or in front of it.

use serde::{Deserialize, Serialize};

use crate::error::{LiftError, Result};

/// How to drop depth outliers among an instance's valid pixels. Both filters
/// work on `z` (depth along the optical axis, after any `ray` conversion).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum OutlierFilter {
    /// Keep every valid pixel.
    None,
    /// The robust band (default): keep `|z - median| <= max(k * MAD,
    /// min_half_width_m)`, where MAD is the (unscaled) median absolute
    /// deviation of the instance's depths. The median and MAD ignore up to
    /// half the pixels being something else, so a mask that bled onto a
    /// surface behind the object does not move the band.
    ///
    /// `k` must cover the object's own depth tail. In MADs from the median,
    /// the farthest visible point of a flat or turned box is 2, of a sphere
    /// 4.0, of a cylinder seen side-on 7.2 (its flanks turn away from the
    /// camera), so the default `k = 8` keeps all of these; for Gaussian
    /// noise (σ ≈ 1.4826 MAD) it is ±5.4σ. A surface behind the object is
    /// dropped when it is more than `k * MAD` away: with `k = 8`, 1 m behind
    /// any object whose MAD is under 12 cm (a 45° turned box 0.4 m deep has
    /// a MAD of 5 cm). `min_half_width_m` (default 2 cm) keeps the band
    /// open for flat, noise-free objects whose MAD is 0.
    Mad {
        /// Half-width in MADs.
        k: f32,
        /// Smallest half-width, metres.
        min_half_width_m: f32,
    },
    /// The paper's filter (Yasir, Sadiq, Ahn, "3D Instance Segmentation
    /// Using Deep Learning on RGB-D Indoor Data"): keep the pixels whose
    /// depth lies within a band around the mean depth of the object's
    /// pixels, `|z - mean| <= half_width_m`. The paper gives no number we
    /// reproduce; the half-width is configurable and defaults to 0.3 m
    /// (roughly half the depth of a chair). Every bled background pixel
    /// pulls the mean towards the background, so this band is shifted by
    /// exactly what it is meant to remove.
    MeanBand {
        /// Half-width of the band, metres.
        half_width_m: f32,
    },
}

impl Default for OutlierFilter {
    fn default() -> Self {
        OutlierFilter::Mad { k: 8.0, min_half_width_m: 0.02 }
    }
}

impl OutlierFilter {
    /// The paper's mean band with its default half-width (0.3 m).
    pub fn mean_band() -> Self {
        OutlierFilter::MeanBand { half_width_m: 0.3 }
    }

    /// Rejects negative, NaN or infinite parameters.
    pub fn validate(&self) -> Result<()> {
        let ok = |field: &'static str, v: f32| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(LiftError::InvalidConfig { field, value: v.to_string(), requirement: "be finite and >= 0".into() })
            }
        };
        match *self {
            OutlierFilter::None => Ok(()),
            OutlierFilter::Mad { k, min_half_width_m } => {
                ok("filter.k", k)?;
                ok("filter.min_half_width_m", min_half_width_m)
            }
            OutlierFilter::MeanBand { half_width_m } => ok("filter.half_width_m", half_width_m),
        }
    }

    /// The band of depths to keep for these depths. `scratch` is reordered.
    /// Returns `None` for an empty slice.
    pub(crate) fn band(&self, depths: &[f32], scratch: &mut Vec<f32>) -> Option<DepthBand> {
        if depths.is_empty() {
            return None;
        }
        Some(match *self {
            OutlierFilter::None => {
                let (lo, hi) =
                    depths.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &z| (a.min(z), b.max(z)));
                DepthBand { center_m: median(depths, scratch), low_m: lo, high_m: hi }
            }
            OutlierFilter::Mad { k, min_half_width_m } => {
                let med = median(depths, scratch);
                scratch.clear();
                scratch.extend(depths.iter().map(|z| (z - med).abs()));
                let mad = median_in_place(scratch);
                let half = (k * mad).max(min_half_width_m);
                DepthBand { center_m: med, low_m: med - half, high_m: med + half }
            }
            OutlierFilter::MeanBand { half_width_m } => {
                let mean = (depths.iter().map(|&z| z as f64).sum::<f64>() / depths.len() as f64) as f32;
                DepthBand { center_m: mean, low_m: mean - half_width_m, high_m: mean + half_width_m }
            }
        })
    }
}

/// The depth band an instance's filter kept, metres (`low_m <= z <= high_m`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DepthBand {
    /// The band's centre: the median (robust filter, no filter) or mean (mean band).
    pub center_m: f32,
    /// Lowest depth kept.
    pub low_m: f32,
    /// Highest depth kept.
    pub high_m: f32,
}

impl DepthBand {
    /// Whether depth `z` is kept.
    #[inline(always)]
    pub fn contains(&self, z: f32) -> bool {
        z >= self.low_m && z <= self.high_m
    }
}

/// Median of `values` (mean of the two middle values for an even count),
/// using `scratch` as working space. `values` must be non-empty and NaN-free.
pub(crate) fn median(values: &[f32], scratch: &mut Vec<f32>) -> f32 {
    scratch.clear();
    scratch.extend_from_slice(values);
    median_in_place(scratch)
}

/// Median of `v` (reordered); `v` must be non-empty.
pub(crate) fn median_in_place(v: &mut [f32]) -> f32 {
    let n = v.len();
    let mid = n / 2;
    let (_, &mut upper, _) = v.select_nth_unstable_by(mid, f32::total_cmp);
    if n % 2 == 1 {
        upper
    } else {
        // The lower middle is the largest of the elements left of `mid`.
        let lower = v[..mid].iter().copied().fold(f32::NEG_INFINITY, f32::max);
        ((lower as f64 + upper as f64) / 2.0) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_odd_and_even() {
        let mut s = Vec::new();
        assert_eq!(median(&[3.0, 1.0, 2.0], &mut s), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0], &mut s), 2.5);
        assert_eq!(median(&[7.0], &mut s), 7.0);
    }

    #[test]
    fn mad_band_ignores_a_minority_far_behind() {
        // 70 % of the pixels on the object at 1.00..1.07 m, 30 % on a wall at 2.5 m.
        let mut d: Vec<f32> = (0..70).map(|i| 1.0 + i as f32 * 0.001).collect();
        d.extend(std::iter::repeat_n(2.5, 30));
        let f = OutlierFilter::Mad { k: 4.5, min_half_width_m: 0.0 };
        let b = f.band(&d, &mut Vec::new()).unwrap();
        assert!(b.contains(1.0) && b.contains(1.069), "{b:?}");
        assert!(!b.contains(2.5), "{b:?}");
        // The mean band is dragged 0.45 m towards the wall and loses the object.
        let m = OutlierFilter::MeanBand { half_width_m: 0.3 }.band(&d, &mut Vec::new()).unwrap();
        assert!((m.center_m - (0.7 * 1.0345 + 0.3 * 2.5)).abs() < 1e-4, "{m:?}");
        assert!(!m.contains(1.0), "{m:?}");
    }

    #[test]
    fn min_half_width_keeps_flat_objects() {
        let d = vec![2.0f32; 50];
        let b = OutlierFilter::default().band(&d, &mut Vec::new()).unwrap();
        assert!((b.low_m - 1.98).abs() < 1e-6 && (b.high_m - 2.02).abs() < 1e-6, "{b:?}");
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(OutlierFilter::MeanBand { half_width_m: -1.0 }.validate().is_err());
        assert!(OutlierFilter::Mad { k: f32::NAN, min_half_width_m: 0.0 }.validate().is_err());
    }
}

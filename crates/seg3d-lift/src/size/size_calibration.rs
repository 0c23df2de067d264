//! A calibrated interval for each measured size: per class and dimension, the factor that
//! turns a size's stated bound (`pixel_mm + depth_mm`, which covers the outline's localisation
//! and the depth noise but not a mask's own error) into an interval that held the true size
//! for a given share (`level`, 0.9) of the measurements on scenes of its own.
//!
//! The factor is split-conformal: over `n` calibration measurements of a class and dimension,
//! with ratios `r_i = |error_i| / bound_i`, it is the `⌈(n + 1) level⌉`-th smallest ratio (the
//! largest when that rank passes `n`). A new measurement of the same kind then falls within
//! `factor × bound` with probability at least `level` when it is exchangeable with the
//! calibration ones (same model, sensor and kind of scene), and at most `level + 1 / (n + 1)`
//! for distinct ratios. A class with fewer than [`MIN_MEASUREMENTS`] of a dimension takes the
//! factor pooled over every class for it.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::{LiftError, Result};

/// Fewest measurements of a class and dimension for a factor of its own.
pub const MIN_MEASUREMENTS: usize = 20;

/// The factors of one class (or of all, pooled), for width, height and depth.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassFactors {
    /// Width, height, depth: interval = factor × stated bound; `None` without measurements.
    pub factors: [Option<f64>; 3],
    /// Calibration measurements behind each factor.
    pub measurements: [usize; 3],
}

/// One calibration measurement: the detection's class, the dimension (0 width, 1 height,
/// 2 depth), the error and the stated bound, millimetres.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrationSample {
    /// The class the lifting saw (the detection's).
    pub class_name: String,
    /// 0 width, 1 height, 2 depth.
    pub dimension: usize,
    /// Measured minus true, millimetres.
    pub error_mm: f64,
    /// The size's stated bound, millimetres.
    pub bound_mm: f64,
}

/// The calibration of a model's sizes (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SizeCalibration {
    /// The share of true sizes the intervals held on the calibration scenes (0.9).
    pub level: f64,
    /// What it was calibrated on, in words (model, scenes, seeds).
    pub calibrated_on: String,
    /// By class name (the detection's class).
    pub classes: BTreeMap<String, ClassFactors>,
    /// Pooled over every class: for a class not listed, or a dimension it has too few of.
    pub pooled: ClassFactors,
}

/// The `⌈(n + 1) level⌉`-th smallest of `ratios` (the largest past `n`); `None` when empty.
fn conformal_factor(mut ratios: Vec<f64>, level: f64) -> Option<f64> {
    if ratios.is_empty() {
        return None;
    }
    ratios.sort_by(f64::total_cmp);
    let rank = ((ratios.len() + 1) as f64 * level).ceil() as usize;
    Some(ratios[rank.clamp(1, ratios.len()) - 1])
}

fn factors_of<'a>(samples: impl Iterator<Item = &'a CalibrationSample> + Clone, level: f64) -> ClassFactors {
    let ratios = |d: usize| -> Vec<f64> {
        samples.clone().filter(|s| s.dimension == d).map(|s| s.error_mm.abs() / s.bound_mm).collect()
    };
    let per: [Vec<f64>; 3] = [ratios(0), ratios(1), ratios(2)];
    ClassFactors {
        measurements: [per[0].len(), per[1].len(), per[2].len()],
        factors: per.map(|r| conformal_factor(r, level)),
    }
}

impl SizeCalibration {
    /// The calibration at `level` of `samples`; samples with a non-finite value, a bound that is
    /// not positive or a dimension past 2 are left out.
    pub fn from_samples(level: f64, calibrated_on: String, samples: &[CalibrationSample]) -> Result<SizeCalibration> {
        let usable: Vec<&CalibrationSample> = samples
            .iter()
            .filter(|s| s.dimension < 3 && s.error_mm.is_finite() && s.bound_mm.is_finite() && s.bound_mm > 0.0)
            .collect();
        let mut classes = BTreeMap::new();
        for s in &usable {
            classes
                .entry(s.class_name.clone())
                .or_insert_with(|| factors_of(usable.iter().copied().filter(|t| t.class_name == s.class_name), level));
        }
        let calibration =
            SizeCalibration { level, calibrated_on, classes, pooled: factors_of(usable.iter().copied(), level) };
        calibration.validate()?;
        Ok(calibration)
    }

    /// The factors for `class_name`'s width, height and depth: its own where it has at least
    /// [`MIN_MEASUREMENTS`] of a dimension, else the pooled one; `None` for a dimension
    /// nothing calibrated.
    pub fn factors(&self, class_name: &str) -> [Option<f64>; 3] {
        let own = self.classes.get(class_name);
        [0, 1, 2].map(|d| match own {
            Some(c) if c.measurements[d] >= MIN_MEASUREMENTS && c.factors[d].is_some() => c.factors[d],
            _ => self.pooled.factors[d],
        })
    }

    /// Checks the level (in (0, 1)) and every factor (finite, positive).
    pub fn validate(&self) -> Result<()> {
        if !(self.level > 0.0 && self.level < 1.0) {
            return Err(LiftError::InvalidConfig {
                field: "size.calibration.level",
                value: self.level.to_string(),
                requirement: "be in (0, 1), e.g. 0.9".into(),
            });
        }
        let all = self.classes.iter().map(|(k, c)| (k.as_str(), c)).chain(std::iter::once(("pooled", &self.pooled)));
        for (name, c) in all {
            if let Some(f) = c.factors.iter().flatten().find(|f| !(f.is_finite() && **f > 0.0)) {
                return Err(LiftError::InvalidConfig {
                    field: "size.calibration.classes",
                    value: format!("{name}: factor {f}"),
                    requirement: "be finite factors > 0 (remake the calibration)".into(),
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(class: &str, dimension: usize, error_mm: f64, bound_mm: f64) -> CalibrationSample {
        CalibrationSample { class_name: class.into(), dimension, error_mm, bound_mm }
    }

    #[test]
    fn the_factor_is_the_conformal_rank_of_the_ratios() {
        // Ratios 1..=9 (n = 9): rank ⌈10 × 0.9⌉ = 9, the largest; with 19 ratios rank 18.
        let nine: Vec<f64> = (1..=9).map(f64::from).collect();
        assert_eq!(conformal_factor(nine, 0.9), Some(9.0));
        let nineteen: Vec<f64> = (1..=19).rev().map(f64::from).collect();
        assert_eq!(conformal_factor(nineteen, 0.9), Some(18.0));
        assert_eq!(conformal_factor(vec![], 0.9), None);
    }

    #[test]
    fn a_class_with_few_measurements_takes_the_pooled_factor() {
        let mut samples: Vec<CalibrationSample> = (0..40).map(|i| sample("cup", 0, i as f64, 10.0)).collect();
        samples.extend((0..5).map(|i| sample("book", 0, -(i as f64) * 10.0, 1.0)));
        samples.push(sample("cup", 1, f64::NAN, 1.0));
        samples.push(sample("cup", 1, 1.0, 0.0));
        let c = SizeCalibration::from_samples(0.9, "test".into(), &samples).unwrap();
        // cup width: 40 ratios 0.0..3.9, rank ⌈41 × 0.9⌉ = 37: 3.6.
        assert!((c.factors("cup")[0].unwrap() - 3.6).abs() < 1e-12);
        assert_eq!(c.classes["book"].measurements, [5, 0, 0]);
        // book has 5 widths: the pooled factor (45 ratios, rank 41 of them sorted: 10.0).
        assert_eq!(c.factors("book")[0], c.pooled.factors[0]);
        assert_eq!(c.pooled.factors[0], Some(10.0));
        // The unusable height samples were left out: no height factor anywhere.
        assert_eq!(c.factors("cup")[1], None);
        assert_eq!(c.factors("plate"), c.pooled.factors);
    }

    #[test]
    fn bad_calibrations_are_refused_by_field() {
        let mut c = SizeCalibration::from_samples(0.9, "t".into(), &[sample("cup", 0, 1.0, 1.0)]).unwrap();
        c.level = 1.5;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("size.calibration.level"), "{e}");
        c.level = 0.9;
        c.pooled.factors[2] = Some(-1.0);
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("pooled") && e.contains("-1"), "{e}");
    }
}

//! Means over seeds with 95 % confidence intervals (Student's t).

use serde::{Deserialize, Serialize};

/// The two-sided 95 % quantile t(0.975, df) for df = 1 … 30 (any statistics table).
const T975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
    2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
    2.052, 2.048, 2.045, 2.042,
];

/// t(0.975, df): the table up to 30 degrees of freedom, beyond it the Cornish–Fisher expansion
/// around z = 1.959964 (within 1e-3 of the exact value there). `None` for df = 0.
pub fn t975(df: usize) -> Option<f64> {
    match df {
        0 => None,
        1..=30 => T975.get(df - 1).copied(),
        _ => {
            let z: f64 = 1.959_964;
            let n = df as f64;
            Some(
                z + (z.powi(3) + z) / (4.0 * n)
                    + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * n * n),
            )
        }
    }
}

/// A mean over seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// Samples (seeds with a value).
    pub n: usize,
    /// Their mean.
    pub mean: f64,
    /// Half-width of the 95 % confidence interval, t(0.975, n − 1) · s / √n (`None` for n = 1).
    pub ci95: Option<f64>,
}

/// Round to nine significant decimals, so that JSON is stable and readable.
pub fn round9(x: f64) -> f64 {
    (x * 1e9).round() / 1e9
}

impl Estimate {
    /// The estimate of `values` (`None` when empty). Summed in the given order.
    pub fn of(values: &[f64]) -> Option<Estimate> {
        let n = values.len();
        if n == 0 {
            return None;
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let ci95 = t975(n - 1).map(|t| {
            let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            round9(t * var.sqrt() / (n as f64).sqrt())
        });
        Some(Estimate {
            n,
            mean: round9(mean),
            ci95,
        })
    }

    /// Low end of the interval (the mean when n = 1).
    pub fn low(&self) -> f64 {
        self.mean - self.ci95.unwrap_or(0.0)
    }

    /// High end of the interval (the mean when n = 1).
    pub fn high(&self) -> f64 {
        self.mean + self.ci95.unwrap_or(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn five_seeds_one_to_five_give_mean_3_and_half_width_1_963() {
        // s = √2.5 = 1.5811, s/√5 = 0.7071, × t(0.975, 4) = 2.776 → 1.9629.
        let e = Estimate::of(&[1.0, 2.0, 3.0, 4.0, 5.0]).unwrap();
        assert_eq!(e.n, 5);
        assert_eq!(e.mean, 3.0);
        assert!((e.ci95.unwrap() - 1.962_929).abs() < 1e-5, "{e:?}");
        assert!((e.low() - 1.037_071).abs() < 1e-5);
    }

    #[test]
    fn one_seed_has_no_interval_and_none_has_no_estimate() {
        let e = Estimate::of(&[0.7]).unwrap();
        assert_eq!((e.mean, e.ci95), (0.7, None));
        assert_eq!((e.low(), e.high()), (0.7, 0.7));
        assert!(Estimate::of(&[]).is_none());
    }

    #[test]
    fn t_beyond_the_table_approaches_the_normal_quantile() {
        assert_eq!(t975(4), Some(2.776));
        // Exact: t(0.975, 40) = 2.0211, t(0.975, 120) = 1.9799.
        assert!((t975(40).unwrap() - 2.0211).abs() < 1e-3);
        assert!((t975(120).unwrap() - 1.9799).abs() < 1e-3);
        assert_eq!(t975(0), None);
    }
}

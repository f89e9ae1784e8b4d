//! Descriptive statistics, as pandas' `describe()` prints them (the original report's tables).
use serde::Serialize;

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Describe {
    pub count: usize,
    pub mean: f64,
    /// Sample standard deviation (n - 1), as pandas computes it; 0 for a single value.
    pub std: f64,
    pub min: f64,
    pub p25: f64,
    pub p50: f64,
    pub p75: f64,
    pub max: f64,
}

impl Describe {
    /// What describes no values at all.
    pub const EMPTY: Describe = Describe {
        count: 0,
        mean: f64::NAN,
        std: f64::NAN,
        min: f64::NAN,
        p25: f64::NAN,
        p50: f64::NAN,
        p75: f64::NAN,
        max: f64::NAN,
    };

    /// `None` for no values; non-finite values are left out.
    pub fn of(values: &[f64]) -> Option<Describe> {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let mean = v.iter().sum::<f64>() / n as f64;
        let std = if n > 1 {
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            0.0
        };
        Some(Describe {
            count: n,
            mean,
            std,
            min: v[0],
            p25: quantile(&v, 0.25),
            p50: quantile(&v, 0.5),
            p75: quantile(&v, 0.75),
            max: v[n - 1],
        })
    }
}

/// Linear interpolation between closest ranks (pandas' default) on sorted values.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_pandas_describe() {
        // pandas.Series([1, 2, 3, 4, 10]).describe()
        let d = Describe::of(&[4.0, 1.0, 10.0, 3.0, 2.0]).unwrap();
        assert_eq!(d.count, 5);
        assert_eq!(d.mean, 4.0);
        assert!((d.std - 3.5355339059327378).abs() < 1e-12);
        assert_eq!(
            (d.min, d.p25, d.p50, d.p75, d.max),
            (1.0, 2.0, 3.0, 4.0, 10.0)
        );
        let d = Describe::of(&[1.0, 2.0]).unwrap();
        assert_eq!(d.p25, 1.25);
        assert_eq!(Describe::of(&[]), None);
        assert_eq!(Describe::of(&[f64::NAN, 5.0]).unwrap().count, 1);
    }
}

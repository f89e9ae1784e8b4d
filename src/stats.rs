//! Descriptive statistics, as pandas' `describe()` prints them (the original report's
//! tables), for `eval`, `report` and `calibrate` alike.
//!
//! Hand-written: it is a few dozen lines, and the statistics crates differ in their
//! quantile definitions; this one matches the original report's (pandas) figures.
use serde::Serialize;

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Describe {
    pub count: usize,
    pub mean: f64,
    /// Sample standard deviation (n - 1), as pandas computes it; NaN (null in JSON) for a
    /// single value, as pandas gives.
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
            f64::NAN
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

/// The q-quantile (0..1) of the finite values among `values`, by linear interpolation; NaN
/// if there are none.
pub fn quantile_of(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    quantile(&v, q)
}

/// A figure for a table: `-` where it is NaN (no value), as a report would leave it blank.
pub fn cell(v: f64, width: usize, precision: usize) -> String {
    if v.is_nan() {
        format!("{:>width$}", "-")
    } else {
        format!("{v:>width$.precision$}")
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
        // Interpolated quartiles: pandas.Series([1, 2, 3, 4]).quantile(0.25) == 1.75
        let d = Describe::of(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert_eq!((d.p25, d.p50, d.p75), (1.75, 2.5, 3.25));
        let one = Describe::of(&[7.0]).unwrap();
        assert!(one.std.is_nan());
        assert_eq!((one.p25, one.max), (7.0, 7.0));
        assert_eq!(cell(f64::NAN, 4, 1), "   -");
        assert_eq!(cell(2.25, 5, 1), "  2.2");
    }

    #[test]
    fn quantile_of_skips_nan_and_interpolates() {
        let v = [4.0, f64::NAN, 1.0, 3.0, 2.0];
        assert_eq!(quantile_of(&v, 0.5), 2.5);
        assert_eq!(quantile_of(&v, 0.0), 1.0);
        assert_eq!(quantile_of(&v, 1.0), 4.0);
        assert!(quantile_of(&[f64::NAN], 0.5).is_nan());
    }
}

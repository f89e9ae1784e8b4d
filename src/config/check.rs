//! The checks every section's validator is made of: each takes a key, the value as written
//! (or the default) and says what would be valid.
use std::net::SocketAddr;

use super::model::{MAX_TIME_SCALE, MIN_TIME_SCALE};
use super::Invalid;

pub(super) fn positive(key: &str, value: Option<f64>, default: f64) -> Result<f64, Invalid> {
    let v = value.unwrap_or(default);
    // Written as containment so that NaN fails.
    if v > 0.0 && v.is_finite() {
        Ok(v)
    } else {
        Err(Invalid::new(
            key,
            v,
            "must be a finite number greater than 0",
        ))
    }
}

pub(super) fn non_negative(key: &str, value: Option<f64>, default: f64) -> Result<f64, Invalid> {
    let v = value.unwrap_or(default);
    if v >= 0.0 && v.is_finite() {
        Ok(v)
    } else {
        Err(Invalid::new(key, v, "must be a finite number, 0 or more"))
    }
}

pub(super) fn finite(key: &str, value: Option<f64>, default: f64) -> Result<f64, Invalid> {
    let v = value.unwrap_or(default);
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Invalid::new(key, v, "must be a finite number"))
    }
}

pub(super) fn fraction(key: &str, value: Option<f64>, default: f64) -> Result<f64, Invalid> {
    let v = value.unwrap_or(default);
    if (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(Invalid::new(key, v, "must be between 0 and 1"))
    }
}

/// A loopback address and port: the endpoint has no authentication, so it never listens
/// beyond this machine.
pub fn metrics_addr(key: &str, text: &str) -> Result<SocketAddr, Invalid> {
    match text.parse::<SocketAddr>() {
        Ok(a) if a.ip().is_loopback() => Ok(a),
        Ok(_) => Err(Invalid::new(
            key,
            format!("{text:?}"),
            "must be a loopback address (127.0.0.1 or [::1]): the endpoint has no authentication",
        )),
        Err(_) => Err(Invalid::new(
            key,
            format!("{text:?}"),
            "must be an address and port such as \"127.0.0.1:9464\" (port 0 picks a free one)",
        )),
    }
}

/// Upper bounds keep every duration representable: past them a value is a typo, and
/// turning it into a `Duration` would overflow.
pub(super) fn at_most(key: &str, v: f64, max: f64, unit: &str) -> Result<f64, Invalid> {
    if v <= max {
        Ok(v)
    } else {
        // A huge number is shown as the user probably wrote it, not as 300 digits.
        let shown = if v.abs() >= 1e16 {
            format!("{v:e}")
        } else {
            v.to_string()
        };
        Err(Invalid::new(
            key,
            shown,
            format!("must be at most {max}{unit}"),
        ))
    }
}

/// `simulator.time_scale` (and `--time-scale`): positive, and within a range where the
/// wall-clock period stays a representable duration.
pub fn time_scale(key: &str, value: Option<f64>) -> Result<f64, Invalid> {
    let v = positive(key, value, 1.0)?;
    if v < MIN_TIME_SCALE {
        return Err(Invalid::new(
            key,
            v,
            format!("must be at least {MIN_TIME_SCALE}"),
        ));
    }
    at_most(key, v, MAX_TIME_SCALE, "")
}

pub(super) fn port(key: &str, value: i64) -> Result<u16, Invalid> {
    u16::try_from(value).map_err(|_| Invalid::new(key, value, "must be a port from 0 to 65535"))
}

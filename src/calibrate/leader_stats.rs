//! Statistics of a Leader's drive from its GPS track, the same code for Unity's records and
//! for our simulated Leader sampled the same way (4 Hz GPS read once per control tick).
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::replay::quantile;
use super::timing::GPS_HZ;
use crate::config::LeaderConfig;
use crate::sim::leader::LeaderDrive;
use crate::sim::PHYSICS_STEP_S;

/// The track is resampled on this grid (s) by linear interpolation between GPS fixes.
pub const GRID_S: f64 = 0.5;
/// Longest Leader track resampled, s.
const MAX_TRACK_S: f64 = 86_400.0;
/// Speed is the chord over this window (s), centred.
pub const SPEED_WINDOW_S: f64 = 2.0;
/// Course is the direction of the chord over this window (s), centred.
pub const COURSE_WINDOW_S: f64 = 1.0;
/// Turn rate is the change of course over this window (s), centred.
pub const TURN_WINDOW_S: f64 = 2.0;
/// Samples before this time (s) are the Leader's ramp-up from rest and are left out.
pub const RAMP_UP_S: f64 = 10.0;
/// Below this |turn rate| (deg/s) the Leader counts as going straight.
pub const STRAIGHT_DPS: f64 = 1.0;
/// The speed trend is the change of speed over this window (s), centred.
pub const TREND_WINDOW_S: f64 = 2.0;
/// A speed change slower than this (units/s^2) is no trend.
pub const TREND_DEADBAND: f64 = 0.05;

/// One Leader's behaviour, pooled over one or more runs.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LeaderStats {
    /// Minutes of track the figures come from (after the ramp-up).
    pub minutes: f64,
    pub speed_median: f64,
    pub speed_p5: f64,
    pub speed_p95: f64,
    /// Of |turn rate|, deg/s.
    pub turn_rate_median_dps: f64,
    pub turn_rate_p95_dps: f64,
    /// Share of samples with |turn rate| below `STRAIGHT_DPS`.
    pub straight_share: f64,
    /// Mean length of a run of samples turning the same way (left, straight, right), s;
    /// runs cut by the start or end of a track are left out.
    pub segment_mean_s: f64,
    /// Changes between speeding up and slowing down, per minute.
    pub trend_flips_per_min: f64,
}

/// Per-sample series of one track, before pooling.
#[derive(Debug, Clone, Default)]
struct Series {
    speeds: Vec<f64>,
    turns: Vec<f64>,
    segment_lengths: Vec<f64>,
    flips: usize,
    seconds: f64,
}

/// One run's track: the Leader's GPS as each control tick read it.
pub fn series_of(times_s: &[f64], xz: &[(f64, f64)]) -> Option<SeriesHandle> {
    // Distinct fixes, first timed by the tick that first saw them.
    let mut seen_t = Vec::new();
    let mut fix_p: Vec<(f64, f64)> = Vec::new();
    for (i, (&t, &p)) in times_s.iter().zip(xz).enumerate() {
        if p == (0.0, 0.0) {
            continue;
        }
        if i == 0 || fix_p.last() != Some(&p) {
            seen_t.push(t);
            fix_p.push(p);
        }
    }
    if seen_t.len() < 8 {
        return None;
    }
    // The GPS refreshes at exactly GPS_HZ, so fixes are 1/GPS_HZ apart; a tick sees a fix up
    // to one tick late, which would add noise. With ticks shorter than a GPS period no fix
    // is missed, so the fixes can be timed on the GPS clock.
    let mut gaps: Vec<f64> = times_s.windows(2).map(|w| w[1] - w[0]).collect();
    gaps.sort_by(f64::total_cmp);
    let tick = gaps.get(gaps.len() / 2).copied().unwrap_or(0.0);
    let fix_t = if tick < 1.0 / GPS_HZ {
        (0..seen_t.len())
            .map(|i| seen_t[0] + i as f64 / GPS_HZ)
            .collect()
    } else {
        // Fixes may be missed and the count between two is unknown: keep the tick times.
        seen_t
    };
    let t_end = *fix_t.last()?;
    // A record of more than a day is not one (a corrupt time column): no grid for it.
    let span = t_end - fix_t[0];
    if span.is_nan() || span > MAX_TRACK_S {
        return None;
    }
    let mut grid = Vec::new();
    let mut j = 0;
    let mut t = fix_t[0];
    while t <= t_end {
        while j + 1 < fix_t.len() && fix_t[j + 1] < t {
            j += 1;
        }
        let (ta, tb) = (fix_t[j], fix_t[(j + 1).min(fix_t.len() - 1)]);
        let (pa, pb) = (fix_p[j], fix_p[(j + 1).min(fix_p.len() - 1)]);
        let f = if tb > ta {
            ((t - ta) / (tb - ta)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        grid.push((t, pa.0 + (pb.0 - pa.0) * f, pa.1 + (pb.1 - pa.1) * f));
        t += GRID_S;
    }
    let half = |w: f64| (w / GRID_S / 2.0).round() as usize;
    let (hs, hc, ht) = (
        half(SPEED_WINDOW_S),
        half(COURSE_WINDOW_S),
        half(TURN_WINDOW_S),
    );
    let ha = half(TREND_WINDOW_S);
    let n = grid.len();
    let speed = |m: usize| {
        let (a, b) = (grid[m - hs], grid[m + hs]);
        (b.1 - a.1).hypot(b.2 - a.2) / (b.0 - a.0)
    };
    let course = |m: usize| {
        let (a, b) = (grid[m - hc], grid[m + hc]);
        (b.1 - a.1).atan2(b.2 - a.2).to_degrees()
    };
    let margin = (hs + ha).max(hc + ht) + 1;
    let mut s = Series::default();
    if n < 2 * margin + 4 {
        return None;
    }
    let mut trend = 0i8;
    let mut class: Option<(i8, usize)> = None;
    let mut first_run = true;
    for m in margin..n - margin {
        if grid[m].0 - fix_t[0] < RAMP_UP_S {
            continue;
        }
        let v = speed(m);
        let turn = super::replay::heading_diff_deg(course(m + ht), course(m - ht))
            / (grid[m + ht].0 - grid[m - ht].0);
        s.speeds.push(v);
        s.turns.push(turn);
        s.seconds += GRID_S;
        // Trend: sign of the speed change across the trend window, ignoring the dead band;
        // a flip is a change of sign (a pause inside the dead band is not one).
        let a = (speed(m + ha) - speed(m - ha)) / (grid[m + ha].0 - grid[m - ha].0);
        let now = if a > TREND_DEADBAND {
            1
        } else if a < -TREND_DEADBAND {
            -1
        } else {
            0
        };
        if now != 0 {
            if trend != 0 && now != trend {
                s.flips += 1;
            }
            trend = now;
        }
        let c = if turn.abs() < STRAIGHT_DPS {
            0
        } else if turn > 0.0 {
            1
        } else {
            -1
        };
        class = match class {
            Some((k, len)) if k == c => Some((k, len + 1)),
            Some((_, len)) => {
                if !first_run {
                    s.segment_lengths.push(len as f64 * GRID_S);
                }
                first_run = false;
                Some((c, 1))
            }
            None => Some((c, 1)),
        };
    }
    if s.speeds.is_empty() {
        return None;
    }
    Some(SeriesHandle(s))
}

/// The per-sample figures of one track; pool several with [`pool`].
#[derive(Debug, Clone)]
pub struct SeriesHandle(Series);

/// Pools tracks into one set of statistics.
pub fn pool(tracks: &[SeriesHandle]) -> Option<LeaderStats> {
    let mut all = Series::default();
    for SeriesHandle(s) in tracks {
        all.speeds.extend(&s.speeds);
        all.turns.extend(s.turns.iter().map(|t| t.abs()));
        all.segment_lengths.extend(&s.segment_lengths);
        all.flips += s.flips;
        all.seconds += s.seconds;
    }
    if all.speeds.is_empty() {
        return None;
    }
    let straight =
        all.turns.iter().filter(|t| **t < STRAIGHT_DPS).count() as f64 / all.turns.len() as f64;
    let seg = if all.segment_lengths.is_empty() {
        f64::NAN
    } else {
        all.segment_lengths.iter().sum::<f64>() / all.segment_lengths.len() as f64
    };
    Some(LeaderStats {
        minutes: all.seconds / 60.0,
        speed_median: quantile(&all.speeds, 0.5),
        speed_p5: quantile(&all.speeds, 0.05),
        speed_p95: quantile(&all.speeds, 0.95),
        turn_rate_median_dps: quantile(&all.turns, 0.5),
        turn_rate_p95_dps: quantile(&all.turns, 0.95),
        straight_share: straight,
        segment_mean_s: seg,
        trend_flips_per_min: all.flips as f64 / (all.seconds / 60.0),
    })
}

/// Our Leader driven for `seconds` from rest, its GPS latched at `GPS_HZ` and read once per
/// control tick of `period_s` (snapped to physics steps, as in Unity).
pub fn simulate_track(
    cfg: &LeaderConfig,
    seed: u64,
    seconds: f64,
    period_s: f64,
) -> (Vec<f64>, Vec<(f64, f64)>) {
    let mut drive = LeaderDrive::new(cfg.clone(), ChaCha8Rng::seed_from_u64(seed));
    let (mut x, mut z, mut h) = (1.0f64, 14.96f64, 0.0f64);
    let steps = (seconds / PHYSICS_STEP_S).round() as i64;
    let mut gps = (x, z);
    let mut times = Vec::new();
    let mut fixes = Vec::new();
    let mut next_tick = 0i64;
    let mut k = 0i64;
    for s in 0..=steps {
        if s == next_tick {
            times.push(s as f64 * PHYSICS_STEP_S);
            fixes.push(gps);
            k += 1;
            next_tick = (k as f64 * period_s / PHYSICS_STEP_S).round() as i64;
        }
        let m = drive.step(PHYSICS_STEP_S);
        h = (h + m.turn_rate_dps * PHYSICS_STEP_S).rem_euclid(360.0);
        let (sn, cs) = h.to_radians().sin_cos();
        x += m.speed * sn * PHYSICS_STEP_S;
        z += m.speed * cs * PHYSICS_STEP_S;
        if gps_due(s) {
            gps = (x, z);
        }
    }
    (times, fixes)
}

/// True when the GPS refreshes at the end of physics step `s` (every 1/GPS_HZ on average:
/// 12 or 13 steps of 0.02 s, as in Unity and in `World`).
pub fn gps_due(s: i64) -> bool {
    let f = |s: i64| (s as f64 * PHYSICS_STEP_S * GPS_HZ + 1e-9).floor();
    f(s + 1) > f(s)
}

/// Statistics of our Leader over `runs` seeded runs of `seconds` each.
pub fn simulated(
    cfg: &LeaderConfig,
    runs: u64,
    seconds: f64,
    period_s: f64,
) -> Option<LeaderStats> {
    let tracks: Vec<SeriesHandle> = (0..runs)
        .filter_map(|seed| {
            let (t, p) = simulate_track(cfg, seed, seconds, period_s);
            series_of(&t, &p)
        })
        .collect();
    pool(&tracks)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A circle at constant speed and turn rate gives back exactly those.
    #[test]
    fn constant_turn_is_measured() {
        let (v, w) = (2.5, 4.0);
        let mut times = Vec::new();
        let mut xz = Vec::new();
        let (mut x, mut z, mut h) = (0.0f64, 0.0f64, 0.0f64);
        let mut gps = (x, z);
        for s in 0..6000 {
            let t = s as f64 * 0.02;
            if s % 7 == 0 {
                times.push(t);
                xz.push(gps);
            }
            h += w * 0.02;
            x += v * h.to_radians().sin() * 0.02;
            z += v * h.to_radians().cos() * 0.02;
            if gps_due(s) {
                gps = (x + 1.0, z);
            }
        }
        let st = pool(&[series_of(&times, &xz).unwrap()]).unwrap();
        assert!((st.speed_median - v).abs() < 0.05, "{st:?}");
        assert!((st.turn_rate_median_dps - w).abs() < 0.2, "{st:?}");
        assert_eq!(st.straight_share, 0.0);
        assert_eq!(st.trend_flips_per_min, 0.0);
    }
}

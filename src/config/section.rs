//! One validator per section of the file: raw values in, the model's section out, every
//! error naming its key and value (written as positive containment, so a NaN fails).
use std::net::IpAddr;
use std::path::PathBuf;
use std::time::Duration;

use super::check::{
    at_most, finite, fraction, metrics_addr, non_negative, port, positive, time_scale,
};
use super::model::{
    ControlConfig, DaemonConfig, LeaderConfig, RunConfig, SimMode, SimulatorConfig, Threading,
    WorldSpread, DEFAULT_BASE_PORT, MAX_DURATION_S, MIN_PERIOD_MS,
};
use super::raw::{
    RawBand, RawControl, RawDaemon, RawLeader, RawPredictiveGains, RawRun, RawSeedGains,
    RawSimulator,
};
use super::Invalid;
use crate::band::Band;
use crate::control::{LawConfig, PredictiveGains, SeedGains};
use crate::plant::RoverPreset;

/// `[simulator]`, and the first port of the default layout.
pub(super) fn simulator(raw: Option<RawSimulator>) -> Result<(SimulatorConfig, u16), Invalid> {
    let s = raw.unwrap_or_default();
    let world = world(&s)?;
    let mode = match s.mode.as_deref() {
        None | Some("embedded") => SimMode::Embedded,
        Some("external") => SimMode::External,
        Some(other) => {
            return Err(Invalid::new(
                "simulator.mode",
                format!("{other:?}"),
                "must be \"embedded\" or \"external\"",
            ))
        }
    };
    let host_text = s.host.unwrap_or_else(|| "127.0.0.1".into());
    let host: IpAddr = host_text.parse().map_err(|_| {
        Invalid::new(
            "simulator.host",
            format!("{host_text:?}"),
            "must be an IP address such as \"127.0.0.1\"",
        )
    })?;
    let base_port = port(
        "simulator.base_port",
        s.base_port.unwrap_or(i64::from(DEFAULT_BASE_PORT)),
    )?;
    let shared_port = s.shared_port.unwrap_or(false);
    let lockstep = s.lockstep.unwrap_or(false);
    let rover = match s.rover.as_deref() {
        None => RoverPreset::default(),
        Some(name) => RoverPreset::from_name(name).ok_or_else(|| {
            Invalid::new(
                "simulator.rover",
                format!("{name:?}"),
                format!("must be {}", RoverPreset::names()),
            )
        })?,
    };
    let frame_ms = at_most(
        "simulator.frame_ms",
        non_negative("simulator.frame_ms", s.frame_ms, 0.0)?,
        1000.0,
        " (ms)",
    )?;
    if lockstep && frame_ms > 0.0 {
        return Err(Invalid::new(
            "simulator.frame_ms",
            frame_ms,
            "must be 0 with simulator.lockstep = true (frames pace the wall clock, lockstep has none)",
        ));
    }
    let simulator = SimulatorConfig {
        mode,
        host,
        shared_port,
        time_scale: time_scale("simulator.time_scale", s.time_scale)?,
        min_message_gap: Duration::from_secs_f64(
            at_most(
                "simulator.min_message_gap_ms",
                non_negative("simulator.min_message_gap_ms", s.min_message_gap_ms, 0.0)?,
                1000.0,
                " (ms)",
            )? / 1000.0,
        ),
        lockstep,
        world,
        rover,
        frame: Duration::from_secs_f64(frame_ms / 1000.0),
        scan_noise_sd: at_most(
            "simulator.scan_noise_sd",
            non_negative("simulator.scan_noise_sd", s.scan_noise_sd, 0.0)?,
            10.0,
            " (units)",
        )?,
        command_timeout_s: off_or_ms("simulator.command_timeout_ms", s.command_timeout_ms)?
            .map(|ms| ms / 1000.0),
    };
    Ok((simulator, base_port))
}

/// `simulator.world` and the keys that override its preset. A spread is a fraction below
/// 1, so every constant it scales stays positive.
fn world(s: &RawSimulator) -> Result<WorldSpread, Invalid> {
    let preset = match s.world.as_deref() {
        None | Some("calibrated") => WorldSpread::CALIBRATED,
        Some("perturbed") => WorldSpread::PERTURBED,
        Some(other) => {
            return Err(Invalid::new(
                "simulator.world",
                format!("{other:?}"),
                "must be \"calibrated\" or \"perturbed\"",
            ))
        }
    };
    let spread = |key: &str, v: Option<f64>, default: f64| -> Result<f64, Invalid> {
        let v = v.unwrap_or(default);
        if (0.0..1.0).contains(&v) {
            Ok(v)
        } else {
            Err(Invalid::new(
                key,
                v,
                "must be at least 0 and less than 1 (a fraction of the calibrated value)",
            ))
        }
    };
    let dead_time_s = match &s.dead_time_s {
        None => preset.dead_time_s,
        Some(range) => {
            let shown = format!("{range:?}");
            match range.as_slice() {
                [lo, hi] if (0.0..=*hi).contains(lo) && *hi <= 2.0 => Some((*lo, *hi)),
                _ => {
                    return Err(Invalid::new(
                        "simulator.dead_time_s",
                        shown,
                        "must be [low, high] with 0 <= low <= high <= 2 (s)",
                    ))
                }
            }
        }
    };
    Ok(WorldSpread {
        lag_spread: spread("simulator.lag_spread", s.lag_spread, preset.lag_spread)?,
        top_speed_spread: spread(
            "simulator.top_speed_spread",
            s.top_speed_spread,
            preset.top_speed_spread,
        )?,
        yaw_gain_spread: spread(
            "simulator.yaw_gain_spread",
            s.yaw_gain_spread,
            preset.yaw_gain_spread,
        )?,
        deadband_spread: spread(
            "simulator.deadband_spread",
            s.deadband_spread,
            preset.deadband_spread,
        )?,
        dead_time_s,
        gps_noise_sd: at_most(
            "simulator.gps_noise_sd",
            non_negative(
                "simulator.gps_noise_sd",
                s.gps_noise_sd,
                preset.gps_noise_sd,
            )?,
            10.0,
            " (units)",
        )?,
        compass_noise_sd_deg: at_most(
            "simulator.compass_noise_sd_deg",
            non_negative(
                "simulator.compass_noise_sd_deg",
                s.compass_noise_sd_deg,
                preset.compass_noise_sd_deg,
            )?,
            90.0,
            " (degrees)",
        )?,
        // At most half the GPS period: Config::from_raw checks it against [leader] gps_hz.
        leader_gps_jitter_s: non_negative(
            "simulator.leader_gps_jitter_s",
            s.leader_gps_jitter_s,
            preset.leader_gps_jitter_s,
        )?,
    })
}

/// `[leader]`: the random drive's ranges, each low end at most its high end.
pub(super) fn leader(raw: Option<RawLeader>) -> Result<LeaderConfig, Invalid> {
    let l = raw.unwrap_or_default();
    let d = LeaderConfig::default();
    let leader = LeaderConfig {
        min_speed: at_most(
            "leader.min_speed",
            positive("leader.min_speed", l.min_speed, d.min_speed)?,
            100.0,
            " (units/s)",
        )?,
        max_speed: at_most(
            "leader.max_speed",
            positive("leader.max_speed", l.max_speed, d.max_speed)?,
            100.0,
            " (units/s)",
        )?,
        min_accel: at_most(
            "leader.min_accel",
            positive("leader.min_accel", l.min_accel, d.min_accel)?,
            100.0,
            " (units/s^2)",
        )?,
        max_accel: at_most(
            "leader.max_accel",
            positive("leader.max_accel", l.max_accel, d.max_accel)?,
            100.0,
            " (units/s^2)",
        )?,
        min_turn_rate_dps: at_most(
            "leader.min_turn_rate_dps",
            non_negative(
                "leader.min_turn_rate_dps",
                l.min_turn_rate_dps,
                d.min_turn_rate_dps,
            )?,
            3600.0,
            " (deg/s)",
        )?,
        max_turn_rate_dps: at_most(
            "leader.max_turn_rate_dps",
            positive(
                "leader.max_turn_rate_dps",
                l.max_turn_rate_dps,
                d.max_turn_rate_dps,
            )?,
            3600.0,
            " (deg/s)",
        )?,
        straight_share: fraction("leader.straight_share", l.straight_share, d.straight_share)?,
        segment_min_s: at_most(
            "leader.segment_min_s",
            positive("leader.segment_min_s", l.segment_min_s, d.segment_min_s)?,
            3600.0,
            " (s)",
        )?,
        segment_max_s: at_most(
            "leader.segment_max_s",
            positive("leader.segment_max_s", l.segment_max_s, d.segment_max_s)?,
            3600.0,
            " (s)",
        )?,
        trend_flips_per_min: at_most(
            "leader.trend_flips_per_min",
            non_negative(
                "leader.trend_flips_per_min",
                l.trend_flips_per_min,
                d.trend_flips_per_min,
            )?,
            6000.0,
            " (a minute)",
        )?,
        gps_hz: at_most(
            "leader.gps_hz",
            positive("leader.gps_hz", l.gps_hz, d.gps_hz)?,
            1000.0,
            " (Hz)",
        )?,
        ramp_accel: at_most(
            "leader.ramp_accel",
            positive("leader.ramp_accel", l.ramp_accel, d.ramp_accel)?,
            100.0,
            " (units/s^2)",
        )?,
    };
    if leader.min_speed >= leader.max_speed {
        return Err(Invalid::new(
            "leader.min_speed",
            leader.min_speed,
            format!("must be less than leader.max_speed ({})", leader.max_speed),
        ));
    }
    if leader.min_accel > leader.max_accel {
        return Err(Invalid::new(
            "leader.min_accel",
            leader.min_accel,
            format!("must be at most leader.max_accel ({})", leader.max_accel),
        ));
    }
    if leader.min_turn_rate_dps > leader.max_turn_rate_dps {
        return Err(Invalid::new(
            "leader.min_turn_rate_dps",
            leader.min_turn_rate_dps,
            format!(
                "must be at most leader.max_turn_rate_dps ({})",
                leader.max_turn_rate_dps
            ),
        ));
    }
    if leader.segment_min_s > leader.segment_max_s {
        return Err(Invalid::new(
            "leader.segment_min_s",
            leader.segment_min_s,
            format!(
                "must be at most leader.segment_max_s ({})",
                leader.segment_max_s
            ),
        ));
    }
    Ok(leader)
}

/// `[band]`.
pub(super) fn band(raw: Option<RawBand>) -> Result<Band, Invalid> {
    let b = raw.unwrap_or_default();
    let band = Band {
        too_close: positive("band.too_close", b.too_close, 12.0)?,
        too_far: positive("band.too_far", b.too_far, 15.0)?,
    };
    if band.too_close >= band.too_far {
        return Err(Invalid::new(
            "band.too_close",
            band.too_close,
            format!("must be less than band.too_far ({})", band.too_far),
        ));
    }
    Ok(band)
}

/// `[control]`; a lockstep run needs a period of whole physics steps.
pub(super) fn control(raw: Option<RawControl>, lockstep: bool) -> Result<ControlConfig, Invalid> {
    let c = raw.unwrap_or_default();
    let period_ms = at_most(
        "control.period_ms",
        positive("control.period_ms", c.period_ms, 100.0)?,
        10_000.0,
        " (ms)",
    )?;
    if period_ms < MIN_PERIOD_MS {
        return Err(Invalid::new(
            "control.period_ms",
            period_ms,
            format!("must be at least {MIN_PERIOD_MS} (ms): one 20 ms physics step"),
        ));
    }
    let law = law(c.law.as_deref(), c.seed, c.predictive)?;
    let control = ControlConfig {
        period_s: period_ms / 1000.0,
        law,
    };
    let steps = period_ms / 20.0;
    if lockstep && (steps.round() - steps).abs() > 1e-9 {
        return Err(Invalid::new(
            "control.period_ms",
            period_ms,
            "must be a multiple of the 20 ms physics step with simulator.lockstep = true",
        ));
    }
    Ok(control)
}

/// `control.law` and its gains: the predictive law unless the file names the seed law.
/// Both gain sections are checked whichever law runs, so a typo never waits for the day
/// the other law is chosen.
fn law(
    name: Option<&str>,
    seed: Option<RawSeedGains>,
    predictive: Option<RawPredictiveGains>,
) -> Result<LawConfig, Invalid> {
    let seed_law = match name {
        None | Some("predictive") => false,
        Some("seed") => true,
        Some(other) => {
            return Err(Invalid::new(
                "control.law",
                format!("{other:?}"),
                "must be \"seed\" or \"predictive\"",
            ))
        }
    };
    let seed = seed_gains(seed)?;
    let predictive = predictive_gains(predictive)?;
    Ok(if seed_law {
        LawConfig::Seed(seed)
    } else {
        LawConfig::Predictive(predictive)
    })
}

/// `[control.seed]`: the original controller's gains.
fn seed_gains(raw: Option<RawSeedGains>) -> Result<SeedGains, Invalid> {
    let g = raw.unwrap_or_default();
    let d = SeedGains::default();
    Ok(SeedGains {
        k_p: finite("control.seed.k_p", g.k_p, d.k_p)?,
        k_i: finite("control.seed.k_i", g.k_i, d.k_i)?,
        k_d: finite("control.seed.k_d", g.k_d, d.k_d)?,
        growth: positive("control.seed.growth", g.growth, d.growth)?,
        mid: finite("control.seed.mid", g.mid, d.mid)?,
        coeff: finite("control.seed.coeff", g.coeff, d.coeff)?,
        v_max: positive("control.seed.v_max", g.v_max, d.v_max)?,
        wheel_radius: positive("control.seed.wheel_radius", g.wheel_radius, d.wheel_radius)?,
        axle_length: positive("control.seed.axle_length", g.axle_length, d.axle_length)?,
    })
}

/// `[control.predictive]`.
fn predictive_gains(raw: Option<RawPredictiveGains>) -> Result<PredictiveGains, Invalid> {
    let g = raw.unwrap_or_default();
    let d = PredictiveGains::default();
    Ok(PredictiveGains {
        k_e: non_negative("control.predictive.k_e", g.k_e, d.k_e)?,
        k_v: non_negative("control.predictive.k_v", g.k_v, d.k_v)?,
        k_i: non_negative("control.predictive.k_i", g.k_i, d.k_i)?,
        i_max: non_negative("control.predictive.i_max", g.i_max, d.i_max)?,
        t_v: positive("control.predictive.t_v", g.t_v, d.t_v)?,
        k_theta: non_negative("control.predictive.k_theta", g.k_theta, d.k_theta)?,
        k_i_theta: non_negative("control.predictive.k_i_theta", g.k_i_theta, d.k_i_theta)?,
        i_theta_max: non_negative(
            "control.predictive.i_theta_max",
            g.i_theta_max,
            d.i_theta_max,
        )?,
        alpha: fraction("control.predictive.alpha", g.alpha, d.alpha)?,
        beta: fraction("control.predictive.beta", g.beta, d.beta)?,
        alpha_own: fraction("control.predictive.alpha_own", g.alpha_own, d.alpha_own)?,
        beta_own: fraction("control.predictive.beta_own", g.beta_own, d.beta_own)?,
        w_intent: fraction("control.predictive.w_intent", g.w_intent, d.w_intent)?,
        a_filter_head: fraction(
            "control.predictive.a_filter_head",
            g.a_filter_head,
            d.a_filter_head,
        )?,
        lookahead_s: non_negative(
            "control.predictive.lookahead_s",
            g.lookahead_s,
            d.lookahead_s,
        )?,
        k_a: non_negative("control.predictive.k_a", g.k_a, d.k_a)?,
        a_filter: fraction("control.predictive.a_filter", g.a_filter, d.a_filter)?,
        headway_s: non_negative("control.predictive.headway_s", g.headway_s, d.headway_s)?,
        headway_v_ref: non_negative(
            "control.predictive.headway_v_ref",
            g.headway_v_ref,
            d.headway_v_ref,
        )?,
        headway_max: non_negative(
            "control.predictive.headway_max",
            g.headway_max,
            d.headway_max,
        )?,
        // Unset, the clamp is symmetric: as far below the optimal as `headway_max` above.
        headway_min: non_negative(
            "control.predictive.headway_min",
            g.headway_min,
            g.headway_max.unwrap_or(d.headway_min),
        )?,
        headway_min_head: non_negative(
            "control.predictive.headway_min_head",
            g.headway_min_head,
            g.headway_max.unwrap_or(d.headway_min_head),
        )?,
        intent_cap: fraction("control.predictive.intent_cap", g.intent_cap, d.intent_cap)?,
        brake_max: at_most(
            "control.predictive.brake_max",
            non_negative("control.predictive.brake_max", g.brake_max, d.brake_max)?,
            100.0,
            "",
        )?,
        brake_margin: non_negative(
            "control.predictive.brake_margin",
            g.brake_margin,
            d.brake_margin,
        )?,
    })
}

/// `[daemon]`; the watchdog's threshold defaults to three control periods.
pub(super) fn daemon(raw: Option<RawDaemon>, period_ms: f64) -> Result<DaemonConfig, Invalid> {
    let dm = raw.unwrap_or_default();
    let threading = match dm.threading.as_deref() {
        None | Some("threaded") => Threading::Threaded,
        Some("sequential") => Threading::Sequential,
        Some(other) => {
            return Err(Invalid::new(
                "daemon.threading",
                format!("{other:?}"),
                "must be \"threaded\" or \"sequential\"",
            ))
        }
    };
    let ms = |key: &str, v: Option<f64>, default: f64| {
        at_most(key, positive(key, v, default)?, 60_000.0, " (ms)")
    };
    let stale_after_ms = ms("daemon.stale_after_ms", dm.stale_after_ms, 3.0 * period_ms)?;
    if stale_after_ms < period_ms {
        return Err(Invalid::new(
            "daemon.stale_after_ms",
            stale_after_ms,
            format!(
                "must be at least control.period_ms ({period_ms}): a pose is up to one period old between two ticks"
            ),
        ));
    }
    let reconnect_min_ms = ms("daemon.reconnect_min_ms", dm.reconnect_min_ms, 100.0)?;
    let reconnect_max_ms = ms("daemon.reconnect_max_ms", dm.reconnect_max_ms, 250.0)?;
    if reconnect_max_ms < reconnect_min_ms {
        return Err(Invalid::new(
            "daemon.reconnect_max_ms",
            reconnect_max_ms,
            format!("must be at least daemon.reconnect_min_ms ({reconnect_min_ms})"),
        ));
    }
    let daemon = DaemonConfig {
        threading,
        io_timeout: Duration::from_secs_f64(
            ms("daemon.io_timeout_ms", dm.io_timeout_ms, 500.0)? / 1000.0,
        ),
        metrics_addr: dm
            .metrics_addr
            .as_deref()
            .map(|a| metrics_addr("daemon.metrics_addr", a))
            .transpose()?,
        stale_after_s: stale_after_ms / 1000.0,
        reconnect_min: Duration::from_secs_f64(reconnect_min_ms / 1000.0),
        reconnect_max: Duration::from_secs_f64(reconnect_max_ms / 1000.0),
        deadman: off_or_ms("daemon.deadman_ms", dm.deadman_ms)?
            .map(|ms| Duration::from_secs_f64(ms / 1000.0)),
    };
    Ok(daemon)
}

/// `[run]`.
pub(super) fn run(raw: Option<RawRun>) -> Result<RunConfig, Invalid> {
    let r = raw.unwrap_or_default();
    let duration = at_most(
        "run.duration_s",
        non_negative("run.duration_s", r.duration_s, 60.0)?,
        MAX_DURATION_S,
        " (s; 0 runs until a signal)",
    )?;
    let seed = r.seed.unwrap_or(1);
    let seed = u64::try_from(seed)
        .map_err(|_| Invalid::new("run.seed", seed, "must be a whole number, 0 or more"))?;
    let run = RunConfig {
        duration_s: (duration > 0.0).then_some(duration),
        out: PathBuf::from(r.out.unwrap_or_else(|| "out".into())),
        seed,
    };
    Ok(run)
}

/// A time in ms that 0 (or absence) turns off: `None`, or `Some(ms)` up to an hour.
fn off_or_ms(key: &str, v: Option<f64>) -> Result<Option<f64>, Invalid> {
    let ms = at_most(key, non_negative(key, v, 0.0)?, 3_600_000.0, " (ms)")?;
    Ok((ms > 0.0).then_some(ms))
}

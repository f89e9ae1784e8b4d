//! The validated configuration: every number checked, names resolved to `RoverId`s.
use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::time::Duration;

use super::raw::{RawConfig, RawRover};
use super::Invalid;
pub use crate::control::PredictiveGains;

/// Index of a rover in `Topology::rovers`; the root (the Leader) is always 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct RoverId(pub usize);

/// Where the simulation comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimMode {
    /// `convoy run` starts our headless simulator in-process.
    Embedded,
    /// Connect to a simulation that is already running (`convoy sim` or real SimGen).
    External,
}

/// How Supervisors are scheduled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Threading {
    /// One OS thread and one socket per Supervisor.
    Threaded,
    /// All Supervisors in chain order on one thread, as the original convoy did.
    Sequential,
}

#[derive(Debug, Clone, PartialEq)]
pub struct SimulatorConfig {
    pub mode: SimMode,
    pub host: IpAddr,
    /// All rovers share one channel (port) instead of one port each.
    pub shared_port: bool,
    pub time_scale: f64,
    /// Minimum wall-clock gap between two messages written on one socket (Unity needs 10 ms).
    pub min_message_gap: Duration,
    /// The world advances only when the daemon says `World,step(n)` (our simulator only).
    pub lockstep: bool,
}

/// Parameters of the simulated Leader's random drive.
#[derive(Debug, Clone, PartialEq)]
pub struct LeaderConfig {
    pub min_speed: f64,
    pub max_speed: f64,
    pub min_accel: f64,
    pub max_accel: f64,
    pub min_turn_rate_dps: f64,
    pub max_turn_rate_dps: f64,
    pub straight_share: f64,
    pub segment_min_s: f64,
    pub segment_max_s: f64,
    pub trend_flips_per_min: f64,
    pub gps_hz: f64,
    /// Acceleration of the ramp-up from rest to `min_speed` at the start, units/s^2.
    pub ramp_accel: f64,
}

impl Default for LeaderConfig {
    /// Fitted by `convoy calibrate --fit-leader` so that our Leader's statistics match the
    /// Unity records' (`docs/calibration.md`); `gps_hz` and `ramp_accel` are not fitted.
    fn default() -> Self {
        Self {
            min_speed: 1.685,
            max_speed: 3.335,
            min_accel: 0.028,
            max_accel: 0.304,
            min_turn_rate_dps: 2.024,
            max_turn_rate_dps: 10.271,
            straight_share: 0.330,
            segment_min_s: 1.968,
            segment_max_s: 4.651,
            trend_flips_per_min: 8.292,
            gps_hz: 4.0,
            ramp_accel: 0.3,
        }
    }
}

/// The distance band a follower must stay in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band {
    pub too_close: f64,
    pub too_far: f64,
}

/// Where a distance falls relative to the band.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BandState {
    InBand,
    TooFar,
    TooClose,
}

impl BandState {
    pub fn as_str(self) -> &'static str {
        match self {
            BandState::InBand => "in_band",
            BandState::TooFar => "too_far",
            BandState::TooClose => "too_close",
        }
    }
}

impl Band {
    pub fn optimal(&self) -> f64 {
        (self.too_close + self.too_far) / 2.0
    }
    pub fn classify(&self, distance: f64) -> BandState {
        if distance < self.too_close {
            BandState::TooClose
        } else if distance > self.too_far {
            BandState::TooFar
        } else {
            BandState::InBand
        }
    }
}

impl Default for Band {
    fn default() -> Self {
        Self {
            too_close: 12.0,
            too_far: 15.0,
        }
    }
}

/// Gains and geometry of the original Python controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeedGains {
    pub k_p: f64,
    pub k_i: f64,
    pub k_d: f64,
    pub growth: f64,
    pub mid: f64,
    pub coeff: f64,
    pub v_max: f64,
    pub wheel_radius: f64,
    pub axle_length: f64,
}

impl Default for SeedGains {
    /// The original project's best gains.
    fn default() -> Self {
        Self {
            k_p: 30.0,
            k_i: 0.5,
            k_d: 0.1,
            growth: 10.0,
            mid: 1.0,
            coeff: 3.0,
            v_max: 100.0,
            wheel_radius: 0.5,
            axle_length: 2.8,
        }
    }
}

/// Which control law a Supervisor runs, with its gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LawConfig {
    Seed(SeedGains),
    Predictive(PredictiveGains),
}

impl LawConfig {
    pub fn name(&self) -> &'static str {
        match self {
            LawConfig::Seed(_) => "seed",
            LawConfig::Predictive(_) => "predictive",
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct ControlConfig {
    /// Control period in simulated seconds.
    pub period_s: f64,
    pub law: LawConfig,
}

#[derive(Debug, Clone, PartialEq)]
pub struct DaemonConfig {
    pub threading: Threading,
    /// Read and write timeout of every socket, wall clock.
    pub io_timeout: Duration,
    /// Where to serve `/metrics` and `/status`; `None`: no endpoint. Always loopback.
    pub metrics_addr: Option<SocketAddr>,
    /// The watchdog stops a follower whose leader's pose is older than this, in simulated
    /// seconds (like the control period); 3 control periods unless the config says otherwise.
    pub stale_after_s: f64,
    /// First wait before reconnecting a lost connection, wall clock (100 ms); it doubles after
    /// every failed attempt up to `reconnect_max` (250 ms, so control resumes well within
    /// a second of a simulator coming back).
    pub reconnect_min: Duration,
    pub reconnect_max: Duration,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RunConfig {
    /// Simulated seconds to run; `None` runs until a signal.
    pub duration_s: Option<f64>,
    pub out: PathBuf,
    pub seed: u64,
}

/// Starting pose of a rover: position (x, z) and compass heading in degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartPose {
    pub x: f64,
    pub z: f64,
    pub heading_deg: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RoverSpec {
    pub id: RoverId,
    pub name: String,
    /// The rover this one follows; `None` only for the Leader.
    pub follows: Option<RoverId>,
    /// Channel port; 0 asks the embedded simulator for an ephemeral port.
    pub port: u16,
    pub start: StartPose,
}

/// Rovers in an order where every rover comes after the one it follows.
#[derive(Debug, Clone, PartialEq)]
pub struct Topology {
    pub rovers: Vec<RoverSpec>,
}

impl Topology {
    pub fn leader(&self) -> &RoverSpec {
        &self.rovers[0]
    }
    pub fn get(&self, id: RoverId) -> &RoverSpec {
        &self.rovers[id.0]
    }
    pub fn by_name(&self, name: &str) -> Option<&RoverSpec> {
        self.rovers.iter().find(|r| r.name == name)
    }
    /// Every rover but the Leader, parents before children.
    pub fn followers(&self) -> impl Iterator<Item = &RoverSpec> {
        self.rovers.iter().skip(1)
    }
    /// The rovers that follow `id` directly, in declaration order.
    pub fn children(&self, id: RoverId) -> impl Iterator<Item = &RoverSpec> {
        self.rovers.iter().filter(move |r| r.follows == Some(id))
    }
    /// How many hops from the Leader.
    pub fn depth(&self, id: RoverId) -> usize {
        let mut depth = 0;
        let mut cur = self.get(id);
        while let Some(parent) = cur.follows {
            depth += 1;
            cur = self.get(parent);
        }
        depth
    }
}

/// One piece of a scripted Leader's drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Speed target, units/s; the Leader gets there as fast as `[leader] max_accel` allows.
    pub speed: f64,
    /// Turn rate, degrees/s, clockwise positive; clamped to `[leader] max_turn_rate_dps`.
    pub turn_rate_dps: f64,
    pub duration_s: f64,
}

/// A scripted Leader: `None` in `Config::scenario` means the random drive.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub repeat: bool,
    /// Each segment's speed, turn rate and duration are scaled by 1 + U(-jitter, jitter).
    pub jitter: f64,
    pub segments: Vec<Segment>,
}

impl Scenario {
    /// Validates a `[scenario]` section.
    pub fn from_raw(
        raw: super::raw::RawScenario,
        fallback_name: &str,
    ) -> Result<Scenario, Invalid> {
        let segments_raw = raw.segment.unwrap_or_default();
        if segments_raw.is_empty() {
            return Err(Invalid::new(
                "scenario.segment",
                "(none)",
                "a scenario needs at least one [[scenario.segment]]",
            ));
        }
        let mut segments = Vec::with_capacity(segments_raw.len());
        for (i, s) in segments_raw.into_iter().enumerate() {
            let key = |k: &str| format!("scenario.segment[{i}].{k}");
            let speed = s.speed.ok_or_else(|| {
                Invalid::new(key("speed"), "(missing)", "every segment needs a speed")
            })?;
            let duration = s.duration_s.ok_or_else(|| {
                Invalid::new(
                    key("duration_s"),
                    "(missing)",
                    "every segment needs a duration_s",
                )
            })?;
            segments.push(Segment {
                speed: non_negative(&key("speed"), Some(speed), 0.0)?,
                turn_rate_dps: finite(&key("turn_rate_dps"), s.turn_rate_dps, 0.0)?,
                duration_s: positive(&key("duration_s"), Some(duration), 1.0)?,
            });
        }
        let jitter = raw.jitter.unwrap_or(0.05);
        if !(0.0..=0.5).contains(&jitter) {
            return Err(Invalid::new(
                "scenario.jitter",
                jitter,
                "must be between 0 and 0.5",
            ));
        }
        Ok(Scenario {
            name: raw.name.unwrap_or_else(|| fallback_name.to_string()),
            repeat: raw.repeat.unwrap_or(true),
            jitter,
            segments,
        })
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    pub simulator: SimulatorConfig,
    pub leader: LeaderConfig,
    pub band: Band,
    pub control: ControlConfig,
    pub daemon: DaemonConfig,
    pub run: RunConfig,
    pub topology: Topology,
    /// A scripted Leader instead of the random drive.
    pub scenario: Option<Scenario>,
}

/// Range of `simulator.time_scale` (also for `--time-scale`).
pub const MIN_TIME_SCALE: f64 = 0.001;
pub const MAX_TIME_SCALE: f64 = 1000.0;
/// First port of the default layout: rover i listens on `DEFAULT_BASE_PORT + i`.
pub const DEFAULT_BASE_PORT: u16 = 47800;
/// Longest run or episode, s (a week): past it a value is a typo.
pub const MAX_DURATION_S: f64 = 604_800.0;
/// Shortest control period, ms: one physics step.
pub const MIN_PERIOD_MS: f64 = 20.0;
/// Default spacing between starting positions, as between Leader and Rover in Unity.
const START_SPACING: f64 = 14.03;
/// Lateral spacing between siblings of a tree at the start.
const SIBLING_SPACING: f64 = 6.0;

fn positive(key: &str, value: Option<f64>, default: f64) -> Result<f64, Invalid> {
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

fn non_negative(key: &str, value: Option<f64>, default: f64) -> Result<f64, Invalid> {
    let v = value.unwrap_or(default);
    if v >= 0.0 && v.is_finite() {
        Ok(v)
    } else {
        Err(Invalid::new(key, v, "must be a finite number, 0 or more"))
    }
}

fn finite(key: &str, value: Option<f64>, default: f64) -> Result<f64, Invalid> {
    let v = value.unwrap_or(default);
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Invalid::new(key, v, "must be a finite number"))
    }
}

fn fraction(key: &str, value: Option<f64>, default: f64) -> Result<f64, Invalid> {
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
fn at_most(key: &str, v: f64, max: f64, unit: &str) -> Result<f64, Invalid> {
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

fn port(key: &str, value: i64) -> Result<u16, Invalid> {
    u16::try_from(value).map_err(|_| Invalid::new(key, value, "must be a port from 0 to 65535"))
}

fn rover_name_ok(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        && name != "World"
}

impl Config {
    /// Validates a parsed file into the model.
    pub fn from_raw(raw: RawConfig) -> Result<Config, Invalid> {
        let s = raw.simulator.unwrap_or_default();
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
            lockstep: s.lockstep.unwrap_or(false),
        };

        let l = raw.leader.unwrap_or_default();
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

        let b = raw.band.unwrap_or_default();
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

        let c = raw.control.unwrap_or_default();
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
        let law = match c.law.as_deref() {
            None | Some("seed") => {
                let g = c.seed.unwrap_or_default();
                let d = SeedGains::default();
                LawConfig::Seed(SeedGains {
                    k_p: finite("control.seed.k_p", g.k_p, d.k_p)?,
                    k_i: finite("control.seed.k_i", g.k_i, d.k_i)?,
                    k_d: finite("control.seed.k_d", g.k_d, d.k_d)?,
                    growth: positive("control.seed.growth", g.growth, d.growth)?,
                    mid: finite("control.seed.mid", g.mid, d.mid)?,
                    coeff: finite("control.seed.coeff", g.coeff, d.coeff)?,
                    v_max: positive("control.seed.v_max", g.v_max, d.v_max)?,
                    wheel_radius: positive(
                        "control.seed.wheel_radius",
                        g.wheel_radius,
                        d.wheel_radius,
                    )?,
                    axle_length: positive(
                        "control.seed.axle_length",
                        g.axle_length,
                        d.axle_length,
                    )?,
                })
            }
            Some("predictive") => {
                let g = c.predictive.unwrap_or_default();
                let d = PredictiveGains::default();
                LawConfig::Predictive(PredictiveGains {
                    k_e: non_negative("control.predictive.k_e", g.k_e, d.k_e)?,
                    k_v: non_negative("control.predictive.k_v", g.k_v, d.k_v)?,
                    k_i: non_negative("control.predictive.k_i", g.k_i, d.k_i)?,
                    i_max: non_negative("control.predictive.i_max", g.i_max, d.i_max)?,
                    t_v: positive("control.predictive.t_v", g.t_v, d.t_v)?,
                    k_theta: non_negative("control.predictive.k_theta", g.k_theta, d.k_theta)?,
                    k_i_theta: non_negative(
                        "control.predictive.k_i_theta",
                        g.k_i_theta,
                        d.k_i_theta,
                    )?,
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
                    headway_s: non_negative(
                        "control.predictive.headway_s",
                        g.headway_s,
                        d.headway_s,
                    )?,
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
                })
            }
            Some(other) => {
                return Err(Invalid::new(
                    "control.law",
                    format!("{other:?}"),
                    "must be \"seed\" or \"predictive\"",
                ))
            }
        };
        let control = ControlConfig {
            period_s: period_ms / 1000.0,
            law,
        };
        let steps = period_ms / 20.0;
        if simulator.lockstep && (steps.round() - steps).abs() > 1e-9 {
            return Err(Invalid::new(
                "control.period_ms",
                period_ms,
                "must be a multiple of the 20 ms physics step with simulator.lockstep = true",
            ));
        }

        let dm = raw.daemon.unwrap_or_default();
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
        };

        let r = raw.run.unwrap_or_default();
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

        let topology = topology(raw.convoy, raw.rover, base_port, shared_port, mode)?;
        let scenario = raw
            .scenario
            .map(|s| Scenario::from_raw(s, "inline"))
            .transpose()?;
        Ok(Config {
            scenario,
            simulator,
            leader,
            band,
            control,
            daemon,
            run,
            topology,
        })
    }
}

/// Default names of an N-follower chain, as in the original convoy.
pub fn chain_names(leader: &str, followers: usize) -> Vec<String> {
    let mut names = vec![leader.to_string()];
    for i in 1..=followers {
        names.push(if i == 1 {
            "Rover".to_string()
        } else {
            format!("Follower{i}")
        });
    }
    names
}

fn topology(
    convoy: Option<super::raw::RawConvoy>,
    rovers: Option<Vec<RawRover>>,
    base_port: u16,
    shared_port: bool,
    mode: SimMode,
) -> Result<Topology, Invalid> {
    let raw_rovers: Vec<RawRover> = match (convoy, rovers) {
        (Some(_), Some(_)) => {
            return Err(Invalid::new(
                "convoy",
                "[convoy] and [[rover]]",
                "give either the [convoy] shorthand or a list of [[rover]], not both",
            ))
        }
        (Some(c), None) => {
            let n = c.followers.unwrap_or(1);
            if !(1..=1024).contains(&n) {
                return Err(Invalid::new(
                    "convoy.followers",
                    n,
                    "must be a whole number from 1 to 1024",
                ));
            }
            let leader = c.leader.unwrap_or_else(|| "Leader".into());
            let names = chain_names(&leader, n as usize);
            names
                .iter()
                .enumerate()
                .map(|(i, name)| RawRover {
                    name: Some(name.clone()),
                    follows: (i > 0).then(|| names[i - 1].clone()),
                    port: None,
                    start: None,
                })
                .collect()
        }
        (None, Some(r)) => r,
        (None, None) => chain_names("Leader", 1)
            .into_iter()
            .enumerate()
            .map(|(i, name)| RawRover {
                name: Some(name),
                follows: (i > 0).then(|| "Leader".to_string()),
                port: None,
                start: None,
            })
            .collect(),
    };

    if raw_rovers.len() < 2 {
        return Err(Invalid::new(
            "rover",
            raw_rovers.len(),
            "needs a Leader and at least one follower",
        ));
    }
    let mut names: Vec<String> = Vec::with_capacity(raw_rovers.len());
    for (i, r) in raw_rovers.iter().enumerate() {
        let name = r.name.clone().ok_or_else(|| {
            Invalid::new(
                format!("rover[{i}].name"),
                "(missing)",
                "every rover needs a name",
            )
        })?;
        if !rover_name_ok(&name) {
            return Err(Invalid::new(
                format!("rover[{i}].name"),
                format!("{name:?}"),
                "must be 1-64 ASCII letters, digits, '_' or '-', and not \"World\"",
            ));
        }
        if names.contains(&name) {
            return Err(Invalid::new(
                format!("rover[{i}].name"),
                format!("{name:?}"),
                "is used by another rover: names must be unique",
            ));
        }
        names.push(name);
    }
    let mut parent: Vec<Option<usize>> = Vec::with_capacity(raw_rovers.len());
    for (i, r) in raw_rovers.iter().enumerate() {
        parent.push(match &r.follows {
            None => None,
            Some(f) => match names.iter().position(|n| n == f) {
                Some(p) if p == i => {
                    return Err(Invalid::new(
                        format!("rover[{i}].follows"),
                        format!("{f:?}"),
                        "a rover cannot follow itself",
                    ))
                }
                Some(p) => Some(p),
                None => {
                    return Err(Invalid::new(
                        format!("rover[{i}].follows"),
                        format!("{f:?}"),
                        format!("names no rover; known rovers: {}", names.join(", ")),
                    ))
                }
            },
        });
    }
    let roots: Vec<usize> = (0..parent.len()).filter(|&i| parent[i].is_none()).collect();
    if roots.len() != 1 {
        let which: Vec<&str> = roots.iter().map(|&i| names[i].as_str()).collect();
        return Err(Invalid::new(
            "rover.follows",
            if which.is_empty() {
                "(every rover follows another)".to_string()
            } else {
                which.join(", ")
            },
            if which.is_empty() {
                "there is a cycle: exactly one rover (the Leader) must have no `follows`"
                    .to_string()
            } else {
                "exactly one rover (the Leader) may have no `follows`".to_string()
            },
        ));
    }
    for (start, name) in names.iter().enumerate() {
        let mut seen = vec![false; parent.len()];
        let mut cur = start;
        while let Some(p) = parent[cur] {
            if seen[cur] {
                return Err(Invalid::new(
                    format!("rover[{start}].follows"),
                    format!("{name:?}"),
                    "is part of a cycle: following must lead back to the Leader",
                ));
            }
            seen[cur] = true;
            cur = p;
        }
    }

    // Order: breadth-first from the root, so parents come before children.
    let mut order = vec![roots[0]];
    let mut k = 0;
    while k < order.len() {
        let cur = order[k];
        for (i, p) in parent.iter().enumerate() {
            if *p == Some(cur) {
                order.push(i);
            }
        }
        k += 1;
    }
    let new_id = |old: usize| order.iter().position(|&o| o == old).unwrap_or(0);

    let mut specs: Vec<RoverSpec> = Vec::with_capacity(order.len());
    let mut used_ports: Vec<(u16, String)> = Vec::new();
    for (id, &old) in order.iter().enumerate() {
        let r = &raw_rovers[old];
        let default_port = if base_port == 0 || shared_port {
            base_port
        } else {
            base_port.checked_add(id as u16).ok_or_else(|| {
                Invalid::new(
                    "simulator.base_port",
                    base_port,
                    "is too high for this many rovers",
                )
            })?
        };
        let p = match r.port {
            Some(p) => port(&format!("rover[{old}].port"), p)?,
            None => default_port,
        };
        if p == 0 && mode == SimMode::External {
            return Err(Invalid::new(
                format!("rover[{old}].port"),
                0,
                "port 0 (ephemeral) only works with simulator.mode = \"embedded\"",
            ));
        }
        if p != 0 && !shared_port {
            if let Some((_, other)) = used_ports.iter().find(|(q, _)| *q == p) {
                return Err(Invalid::new(
                    format!("rover[{old}].port"),
                    p,
                    format!("is already used by {other}; set simulator.shared_port = true to put rovers on one channel"),
                ));
            }
        }
        used_ports.push((p, names[old].clone()));
        let follows = parent[old].map(|o| RoverId(new_id(o)));
        let start = match &r.start {
            Some(v) => {
                if v.len() != 2 && v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
                    return Err(Invalid::new(
                        format!("rover[{old}].start"),
                        format!("{v:?}"),
                        "must be [x, z] or [x, z, heading_deg] with finite numbers",
                    ));
                }
                StartPose {
                    x: v[0],
                    z: v[1],
                    heading_deg: v.get(2).copied().unwrap_or(0.0).rem_euclid(360.0),
                }
            }
            None => match follows {
                None => StartPose {
                    x: 1.0,
                    z: 14.96,
                    heading_deg: 0.0,
                },
                Some(pid) => {
                    let ps = specs[pid.0].start;
                    let sibling = specs.iter().filter(|s| s.follows == Some(pid)).count();
                    // Siblings alternate right and left of the line behind their leader.
                    let side = if sibling % 2 == 0 { 1.0 } else { -1.0 };
                    let lateral = side * SIBLING_SPACING * sibling.div_ceil(2) as f64;
                    let h = ps.heading_deg.to_radians();
                    StartPose {
                        x: ps.x - START_SPACING * h.sin() + lateral * h.cos(),
                        z: ps.z - START_SPACING * h.cos() - lateral * h.sin(),
                        heading_deg: ps.heading_deg,
                    }
                }
            },
        };
        specs.push(RoverSpec {
            id: RoverId(id),
            name: names[old].clone(),
            follows,
            port: p,
            start,
        });
    }
    Ok(Topology { rovers: specs })
}

//! Serde structs that mirror the TOML file one to one; `model.rs` validates them.
use serde::Deserialize;

/// The whole file as written. Every section is optional; absent keys take the defaults of
/// the validated model.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawConfig {
    pub simulator: Option<RawSimulator>,
    pub leader: Option<RawLeader>,
    pub band: Option<RawBand>,
    pub control: Option<RawControl>,
    pub daemon: Option<RawDaemon>,
    pub run: Option<RawRun>,
    pub convoy: Option<RawConvoy>,
    pub rover: Option<Vec<RawRover>>,
    pub scenario: Option<RawScenario>,
    pub obstacle: Option<Vec<super::scene::RawObstacle>>,
    pub obstacles: Option<super::scene::RawObstacleField>,
    pub terrain: Option<Vec<super::scene::RawTerrain>>,
    pub intruder: Option<Vec<super::scene::RawIntruder>>,
    pub safety: Option<super::safety::RawSafety>,
    pub records: Option<super::records::RawRecords>,
    /// Only `convoy supervise` reads it.
    pub zenoh: Option<RawZenoh>,
    pub watch: Option<super::watch::RawWatch>,
}

/// A scripted Leader. Also the whole content of a file under `config/scenarios/`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawScenario {
    pub name: Option<String>,
    pub repeat: Option<bool>,
    pub jitter: Option<f64>,
    pub segment: Option<Vec<RawSegment>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSegment {
    pub speed: Option<NumberOrName>,
    pub turn_rate_dps: Option<f64>,
    pub duration_s: Option<f64>,
    pub accel: Option<NumberOrName>,
    pub swing_hz: Option<f64>,
}

/// A value given as a number or as a name (`speed = "max"`); `model.rs` says which names.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
pub enum NumberOrName {
    Number(f64),
    Name(String),
}

/// A scenario file: only a `[scenario]` section.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawScenarioFile {
    pub scenario: Option<RawScenario>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSimulator {
    pub mode: Option<String>,
    pub host: Option<String>,
    pub base_port: Option<i64>,
    pub shared_port: Option<bool>,
    pub time_scale: Option<f64>,
    pub min_message_gap_ms: Option<f64>,
    pub lockstep: Option<bool>,
    /// `"calibrated"` or `"perturbed"`: a preset of the keys below, which override it.
    pub world: Option<String>,
    pub lag_spread: Option<f64>,
    pub top_speed_spread: Option<f64>,
    pub yaw_gain_spread: Option<f64>,
    pub deadband_spread: Option<f64>,
    pub dead_time_s: Option<Vec<f64>>,
    pub gps_noise_sd: Option<f64>,
    pub compass_noise_sd_deg: Option<f64>,
    pub leader_gps_jitter_s: Option<f64>,
    /// A rover model preset by name (`unity`, `unity-convoy`).
    pub rover: Option<String>,
    /// Unity's frame, ms: each channel answers at most one message per frame (0 = off).
    pub frame_ms: Option<f64>,
    /// Standard deviation of the noise on each `scan()` range, units (0 = exact).
    pub scan_noise_sd: Option<f64>,
    /// Stop a rover whose last command is older than this, simulated ms (0 = off).
    pub command_timeout_ms: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLeader {
    pub min_speed: Option<f64>,
    pub max_speed: Option<f64>,
    pub max_accel: Option<f64>,
    pub min_accel: Option<f64>,
    pub max_turn_rate_dps: Option<f64>,
    pub min_turn_rate_dps: Option<f64>,
    pub straight_share: Option<f64>,
    pub segment_min_s: Option<f64>,
    pub segment_max_s: Option<f64>,
    pub trend_flips_per_min: Option<f64>,
    pub gps_hz: Option<f64>,
    pub ramp_accel: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawBand {
    pub too_close: Option<f64>,
    pub too_far: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawControl {
    pub period_ms: Option<f64>,
    pub law: Option<String>,
    pub seed: Option<RawSeedGains>,
    pub predictive: Option<RawPredictiveGains>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPredictiveGains {
    pub k_e: Option<f64>,
    pub k_v: Option<f64>,
    pub k_i: Option<f64>,
    pub i_max: Option<f64>,
    pub t_v: Option<f64>,
    pub k_theta: Option<f64>,
    pub k_i_theta: Option<f64>,
    pub i_theta_max: Option<f64>,
    pub alpha: Option<f64>,
    pub beta: Option<f64>,
    pub alpha_own: Option<f64>,
    pub beta_own: Option<f64>,
    pub a_filter_head: Option<f64>,
    pub w_intent: Option<f64>,
    pub lookahead_s: Option<f64>,
    pub k_a: Option<f64>,
    pub a_filter: Option<f64>,
    pub headway_s: Option<f64>,
    pub headway_v_ref: Option<f64>,
    pub headway_max: Option<f64>,
    pub headway_min: Option<f64>,
    pub headway_min_head: Option<f64>,
    pub intent_cap: Option<f64>,
    pub brake_max: Option<f64>,
    pub brake_margin: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSeedGains {
    pub k_p: Option<f64>,
    pub k_i: Option<f64>,
    pub k_d: Option<f64>,
    pub growth: Option<f64>,
    pub mid: Option<f64>,
    pub coeff: Option<f64>,
    pub v_max: Option<f64>,
    pub wheel_radius: Option<f64>,
    pub axle_length: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDaemon {
    pub threading: Option<String>,
    pub io_timeout_ms: Option<f64>,
    /// Serve `/metrics` and `/status` here (off when absent).
    pub metrics_addr: Option<String>,
    pub stale_after_ms: Option<f64>,
    pub reconnect_min_ms: Option<f64>,
    pub reconnect_max_ms: Option<f64>,
    /// `convoy serve`: stop every rover when no operator called the API for this long.
    pub deadman_ms: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRun {
    pub duration_s: Option<f64>,
    pub out: Option<String>,
    pub seed: Option<i64>,
}

/// Shorthand for a chain: `followers = N` gives Leader <- Rover <- Follower2 <- ...
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawConvoy {
    pub followers: Option<i64>,
    pub leader: Option<String>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRover {
    pub name: Option<String>,
    pub follows: Option<String>,
    pub port: Option<i64>,
    pub start: Option<Vec<f64>>,
    /// A place in a formation instead of the plain chain distance.
    pub slot: Option<RawSlot>,
    /// In the simulator but driven by nobody until `convoy ctl join` (no `follows`).
    pub standby: Option<bool>,
}

/// `slot = { behind = 13.5, lateral = -6.0 }`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSlot {
    pub behind: Option<f64>,
    pub lateral: Option<f64>,
}

/// `[zenoh]`: the network between hosts of `convoy supervise`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawZenoh {
    pub mode: Option<String>,
    pub listen: Option<Vec<String>>,
    pub connect: Option<Vec<String>>,
    pub convoy: Option<String>,
    pub lease_ms: Option<f64>,
    pub clock_tolerance_ms: Option<f64>,
    pub predict_to_now: Option<bool>,
    pub relink: Option<bool>,
    pub auth: Option<RawZenohAuth>,
}

/// `[zenoh.auth]`: who may join the convoy's network and publish which rover's pose.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawZenohAuth {
    pub dictionary: Option<String>,
    pub user: Option<String>,
    pub members: Option<std::collections::BTreeMap<String, Vec<String>>>,
}

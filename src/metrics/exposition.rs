//! The registry as Prometheus text (`/metrics`) and as JSON (`/status`).
use std::fmt::Write;

use serde::Serialize;

use super::{FollowerSnapshot, Latency, Registry};
use crate::config::Threading;

/// Upper bounds of the histogram buckets, seconds: fine below a period (chain lag, tick
/// latency), around it (100, 110, 150 ms for the command interval) and well past it.
const BUCKETS_S: [f64; 16] = [
    0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.11, 0.15, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0,
];

/// Prometheus label values escape `\`, `"` and newlines.
fn escape(v: &str) -> String {
    v.replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

fn header(out: &mut String, name: &str, kind: &str, help: &str) {
    let _ = writeln!(out, "# HELP {name} {help}");
    let _ = writeln!(out, "# TYPE {name} {kind}");
}

/// Prometheus' text exposition format, version 0.0.4.
pub fn prometheus(reg: &Registry) -> String {
    let mut out = String::with_capacity(512 + reg.followers.len() * 6000);
    header(
        &mut out,
        "convoy_run_seconds",
        "gauge",
        "Wall-clock seconds since the run started.",
    );
    let _ = writeln!(
        out,
        "convoy_run_seconds {}",
        reg.started.elapsed().as_secs_f64()
    );
    header(
        &mut out,
        "convoy_followers",
        "gauge",
        "Followers in the run.",
    );
    let _ = writeln!(out, "convoy_followers {}", reg.followers.len());

    let labels: Vec<String> = reg
        .followers
        .iter()
        .map(|m| {
            format!(
                "rover=\"{}\",leader=\"{}\"",
                escape(&m.rover),
                escape(&m.leader)
            )
        })
        .collect();
    type Scalar = fn(&super::follower::FollowerState) -> f64;
    let scalars: [(&str, &str, &str, Scalar); 6] = [
        (
            "convoy_follower_distance",
            "gauge",
            "Latest distance to the leader, world units (NaN before the first tick with both poses).",
            |s| s.distance,
        ),
        (
            "convoy_follower_in_band_ratio",
            "gauge",
            "Share of the ticks so far with the distance in the band.",
            |s| s.tally.in_band_pct() / 100.0,
        ),
        (
            "convoy_follower_commands_total",
            "counter",
            "Wheel commands sent.",
            |s| s.commands as f64,
        ),
        (
            "convoy_follower_deadline_misses_total",
            "counter",
            "Command intervals longer than 1.5 control periods.",
            |s| s.deadline_misses as f64,
        ),
        (
            "convoy_follower_stale_stops_total",
            "counter",
            "Stop commands sent because the follower's or its leader's pose was missing.",
            |s| s.stale_stops as f64,
        ),
        (
            "convoy_follower_reconnects_total",
            "counter",
            "Connections to the simulator re-established.",
            |s| s.reconnects as f64,
        ),
    ];
    for (name, kind, help, value) in scalars {
        header(&mut out, name, kind, help);
        for (m, l) in reg.followers.iter().zip(&labels) {
            let v = m.with_state(value);
            let _ = writeln!(out, "{name}{{{l}}} {v}");
        }
    }
    type Hist = fn(&super::follower::FollowerState) -> &Latency;
    let histograms: [(&str, &str, Hist); 3] = [
        (
            "convoy_follower_leader_pose_age_seconds",
            "Chain lag: command sent minus the leader's pose sampled (run clock: simulated in lockstep).",
            |s| &s.leader_pose_age,
        ),
        (
            "convoy_follower_tick_latency_seconds",
            "Own pose request sent to command sent.",
            |s| &s.tick_latency,
        ),
        (
            "convoy_follower_command_interval_seconds",
            "Time between two consecutive commands to the follower; the target is the control period.",
            |s| &s.command_interval,
        ),
    ];
    for (name, help, get) in histograms {
        header(&mut out, name, "histogram", help);
        for (m, l) in reg.followers.iter().zip(&labels) {
            m.with_state(|s| {
                let h = get(s);
                for le in BUCKETS_S {
                    let _ = writeln!(
                        out,
                        "{name}_bucket{{{l},le=\"{le}\"}} {}",
                        h.count_at_most_s(le)
                    );
                }
                let _ = writeln!(out, "{name}_bucket{{{l},le=\"+Inf\"}} {}", h.count());
                let _ = writeln!(out, "{name}_sum{{{l}}} {}", h.sum_s());
                let _ = writeln!(out, "{name}_count{{{l}}} {}", h.count());
            });
        }
    }
    out
}

/// `/status`: what the run is and every follower's figures.
#[derive(Debug, Clone, Serialize)]
pub struct Status {
    pub elapsed_s: f64,
    pub period_ms: f64,
    pub threading: &'static str,
    pub lockstep: bool,
    pub followers: Vec<FollowerSnapshot>,
}

pub fn status(reg: &Registry) -> Status {
    Status {
        elapsed_s: reg.started.elapsed().as_secs_f64(),
        period_ms: reg.period_s * 1000.0,
        threading: match reg.threading {
            Threading::Threaded => "threaded",
            Threading::Sequential => "sequential",
        },
        lockstep: reg.lockstep,
        followers: reg.snapshots(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::band::BandState;
    use crate::metrics::{CommandTiming, FollowerMetrics};
    use std::sync::Arc;
    use std::time::Instant;

    fn registry() -> Registry {
        let m = Arc::new(FollowerMetrics::new("Follower2", "Rover", 100_000_000));
        for k in 1..=3u64 {
            m.on_command(&CommandTiming {
                tick_started_ns: Some(k * 100_000_000),
                sent_ns: k * 100_000_000 + 3_000_000,
                leader_sampled_ns: Some(k * 100_000_000 + 1_000_000),
                outcome: Some((13.0, BandState::InBand)),
            });
        }
        Registry {
            started: Instant::now(),
            period_s: 0.1,
            threading: Threading::Threaded,
            lockstep: false,
            followers: vec![m],
        }
    }

    #[test]
    fn prometheus_text_has_help_type_and_labelled_series() {
        let text = prometheus(&registry());
        let l = "rover=\"Follower2\",leader=\"Rover\"";
        for want in [
            "# TYPE convoy_follower_leader_pose_age_seconds histogram".to_string(),
            format!("convoy_follower_distance{{{l}}} 13"),
            format!("convoy_follower_commands_total{{{l}}} 3"),
            format!("convoy_follower_in_band_ratio{{{l}}} 1"),
            // Ages of 2 ms: none at or below 1 ms, all three at or below 2 ms.
            format!("convoy_follower_leader_pose_age_seconds_bucket{{{l},le=\"0.001\"}} 0"),
            format!("convoy_follower_leader_pose_age_seconds_bucket{{{l},le=\"0.002\"}} 3"),
            format!("convoy_follower_leader_pose_age_seconds_bucket{{{l},le=\"+Inf\"}} 3"),
            format!("convoy_follower_command_interval_seconds_count{{{l}}} 2"),
        ] {
            assert!(text.contains(&want), "missing {want} in\n{text}");
        }
        // Every sample line belongs to a metric declared with HELP and TYPE before it.
        let mut declared = Vec::new();
        for line in text.lines() {
            if let Some(rest) = line.strip_prefix("# TYPE ") {
                declared.push(rest.split(' ').next().unwrap().to_string());
            } else if !line.starts_with('#') {
                let name = line.split(['{', ' ']).next().unwrap();
                let base = ["_bucket", "_sum", "_count"]
                    .iter()
                    .find_map(|s| {
                        name.strip_suffix(s)
                            .filter(|b| declared.iter().any(|d| d == b))
                    })
                    .unwrap_or(name);
                assert!(declared.iter().any(|d| d == base), "undeclared {line}");
            }
        }
    }

    #[test]
    fn status_is_json_with_every_follower() {
        let v = serde_json::to_value(status(&registry())).unwrap();
        assert_eq!(v["threading"], "threaded");
        assert_eq!(v["followers"][0]["rover"], "Follower2");
        assert_eq!(v["followers"][0]["commands"], 3);
        assert_eq!(v["followers"][0]["distance"], 13.0);
    }

    #[test]
    fn label_values_are_escaped() {
        assert_eq!(escape("a\"b\\c\nd"), "a\\\"b\\\\c\\nd");
    }
}

//! The registry as Prometheus text (`/metrics`: the 0.0.4 format or OpenMetrics, both
//! encoded by `prometheus-client`) and as JSON (`/status`).
use std::sync::Arc;

use prometheus_client::collector::Collector;
use prometheus_client::encoding::{
    prometheus_text, text, DescriptorEncoder, EncodeGaugeValue, MetricEncoder, NoLabelSet,
};
use prometheus_client::metrics::MetricType;
use serde::Serialize;

use super::follower::FollowerState;
use super::{FollowerMetrics, FollowerSnapshot, Latency, Registry};
use crate::config::Threading;
use crate::role::Role;

/// Upper bounds of the histogram buckets, seconds: fine below a period (chain lag, tick
/// latency), around it (100, 110, 150 ms for the command interval) and well past it.
/// The HDR histograms behind them keep every value to 1 %, so any bounds could be read off;
/// `/status` gives their p50, p99 and max.
const BUCKETS_S: [f64; 16] = [
    0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.11, 0.15, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0,
];

/// The two text formats of `/metrics`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Prometheus' text format 0.0.4: what `curl` and older scrapers get.
    Prometheus,
    /// OpenMetrics 1.0: what a Prometheus server asks for first.
    OpenMetrics,
}

impl Format {
    /// OpenMetrics if the `Accept` header names it, else the 0.0.4 text, which every
    /// scraper reads (Prometheus itself offers both, OpenMetrics first).
    pub fn negotiate(accept: Option<&str>) -> Format {
        match accept {
            Some(a) if a.contains("application/openmetrics-text") => Format::OpenMetrics,
            _ => Format::Prometheus,
        }
    }

    pub fn content_type(self) -> &'static str {
        match self {
            Format::Prometheus => prometheus_text::CONTENT_TYPE,
            Format::OpenMetrics => "application/openmetrics-text; version=1.0.0; charset=utf-8",
        }
    }
}

/// `/metrics` of one run: a `prometheus-client` registry whose only collector reads the
/// followers' live figures at each scrape, so the Supervisors keep writing their own
/// `FollowerState` and nothing is copied between scrapes.
#[derive(Debug)]
pub struct Exposition {
    registry: prometheus_client::registry::Registry,
}

impl Exposition {
    pub fn new(reg: Arc<Registry>) -> Self {
        Self::of(Box::new(RunCollector(reg)))
    }

    /// The exposition of another collector (`convoy serve`'s, over all its convoys).
    pub fn of(collector: Box<dyn Collector>) -> Self {
        let mut registry = prometheus_client::registry::Registry::default();
        registry.register_collector(collector);
        Self { registry }
    }

    /// The whole exposition in `format`.
    pub fn text(&self, format: Format) -> String {
        let mut out = String::new();
        // Writing into a String cannot fail, and our collector returns only the writer's errors.
        let written = match format {
            Format::Prometheus => prometheus_text::encode(&mut out, &self.registry),
            Format::OpenMetrics => text::encode(&mut out, &self.registry),
        };
        debug_assert!(written.is_ok());
        out
    }
}

/// Reads a run's [`Registry`] into `prometheus-client`'s encoders.
#[derive(Debug)]
struct RunCollector(Arc<Registry>);

type Scalar = fn(&FollowerState) -> f64;
type Count = fn(&FollowerState) -> u64;
type Hist = fn(&FollowerState) -> &Latency;

/// Per-follower gauges: name, help, value.
const GAUGES: [(&str, &str, Scalar); 2] = [
    (
        "convoy_follower_distance",
        "Latest distance to the leader, world units (NaN before the first tick with both poses).",
        |s| s.distance,
    ),
    (
        "convoy_follower_in_band_ratio",
        "Share of the ticks so far with the distance in the band.",
        |s| s.tally.in_band_pct() / 100.0,
    ),
];

/// Per-follower counters, named without the `_total` the encoders add.
const COUNTERS: [(&str, &str, Count); 4] = [
    ("convoy_follower_commands", "Wheel commands sent.", |s| {
        s.commands
    }),
    (
        "convoy_follower_deadline_misses",
        "Command intervals longer than 1.5 control periods.",
        |s| s.deadline_misses,
    ),
    (
        "convoy_follower_stale_stops",
        "Stop commands sent because the follower's or its leader's pose was missing.",
        |s| s.stale_stops,
    ),
    (
        "convoy_follower_reconnects",
        "Connections to the simulator re-established.",
        |s| s.reconnects,
    ),
];

/// Per-follower histograms, read off the HDR histograms at [`BUCKETS_S`].
const HISTOGRAMS: [(&str, &str, Hist); 3] = [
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

/// `(upper bound, count in that bucket alone)`, as `prometheus-client` takes them, ending
/// with `+Inf` for the values past the last bound.
fn buckets(h: &Latency) -> Vec<(f64, u64)> {
    let mut below = 0;
    let mut out = Vec::with_capacity(BUCKETS_S.len() + 1);
    for le in BUCKETS_S {
        let at_most = h.count_at_most_s(le);
        out.push((le, at_most.saturating_sub(below)));
        below = at_most;
    }
    out.push((f64::INFINITY, h.count().saturating_sub(below)));
    out
}

impl Collector for RunCollector {
    fn encode(&self, mut encoder: DescriptorEncoder) -> Result<(), std::fmt::Error> {
        encode_runs(
            &mut encoder,
            &[Run {
                labels: Vec::new(),
                registry: &self.0,
            }],
        )
    }
}

/// A run's own gauge: bare for `convoy run` (as its endpoint always was), labelled else.
fn run_gauge<V: EncodeGaugeValue>(
    family: &mut MetricEncoder,
    labels: &Labels,
    v: &V,
) -> Result<(), std::fmt::Error> {
    if labels.is_empty() {
        family.encode_gauge(v)
    } else {
        family.encode_family(labels)?.encode_gauge(v)
    }
}

/// A series' labels, in order.
type Labels<'a> = Vec<(&'a str, &'a str)>;

/// One run's registry and the labels that tell it from the others on one endpoint
/// (`convoy="NAME"` under `convoy serve`; none for `convoy run`).
pub struct Run<'a> {
    pub labels: Labels<'a>,
    pub registry: &'a Registry,
}

/// Every family once, with the series of every run under it (a family declared twice is
/// not valid exposition), each series carrying its run's labels first.
pub fn encode_runs(
    encoder: &mut DescriptorEncoder,
    runs: &[Run<'_>],
) -> Result<(), std::fmt::Error> {
    let mut family = encoder.encode_descriptor(
        "convoy_run_seconds",
        "Wall-clock seconds since the run started.",
        None,
        MetricType::Gauge,
    )?;
    for run in runs {
        run_gauge(
            &mut family,
            &run.labels,
            &run.registry.started.elapsed().as_secs_f64(),
        )?;
    }
    // Every follower driven so far (joiners too), with whom it follows and its role now,
    // read once so that all families of one scrape agree.
    let now: Vec<Vec<(Arc<FollowerMetrics>, String, Role)>> = runs
        .iter()
        .map(|run| {
            run.registry
                .all()
                .into_iter()
                .map(|m| {
                    let (leader, role) = m.with_state(|s| (s.leader.clone(), s.role));
                    (m, leader, role)
                })
                .collect()
        })
        .collect();
    let mut family = encoder.encode_descriptor(
        "convoy_followers",
        "Followers in the run now (joiners counted, those that left not).",
        None,
        MetricType::Gauge,
    )?;
    for (run, followers) in runs.iter().zip(&now) {
        let driven = followers.iter().filter(|f| f.2 != Role::Left).count();
        run_gauge(&mut family, &run.labels, &(driven as u64))?;
    }

    // Each follower's labels: the run's, then rover and the leader it follows now (a
    // re-link starts a series under the new leader).
    let series: Vec<(&Arc<FollowerMetrics>, Labels)> = runs
        .iter()
        .zip(&now)
        .flat_map(|(run, followers)| {
            followers.iter().map(|(m, leader, _)| {
                let mut l = run.labels.clone();
                l.push(("rover", m.rover.as_str()));
                l.push(("leader", leader.as_str()));
                (m, l)
            })
        })
        .collect();
    // A state set: one series per role, 1 for the one it is in (a leaver stays, `left`).
    let mut family = encoder.encode_descriptor(
        "convoy_follower_role",
        "1 for the follower's part in a join or a leave now (following, joining, making_room, relinked, leaving, left), 0 for the others.",
        None,
        MetricType::Gauge,
    )?;
    let roles = now.iter().flatten().map(|f| f.2);
    for ((_, l), role) in series.iter().zip(roles) {
        for r in Role::ALL {
            let mut l = l.clone();
            l.push(("role", r.as_str()));
            family
                .encode_family(&l)?
                .encode_gauge(&u64::from(r == role))?;
        }
    }
    for (name, help, value) in GAUGES {
        let mut family = encoder.encode_descriptor(name, help, None, MetricType::Gauge)?;
        for (m, l) in &series {
            family
                .encode_family(l)?
                .encode_gauge(&m.with_state(value))?;
        }
    }
    for (name, help, value) in COUNTERS {
        let mut family = encoder.encode_descriptor(name, help, None, MetricType::Counter)?;
        for (m, l) in &series {
            family
                .encode_family(l)?
                .encode_counter::<NoLabelSet, _, u64>(&m.with_state(value), None)?;
        }
    }
    for (name, help, get) in HISTOGRAMS {
        let mut family = encoder.encode_descriptor(name, help, None, MetricType::Histogram)?;
        for (m, l) in &series {
            // A copy taken under the lock, read off outside it: the Supervisor takes the
            // same lock once a tick to record its command.
            let h = m.with_state(|s| get(s).clone());
            let (sum, count, buckets) = (h.sum_s(), h.count(), buckets(&h));
            family
                .encode_family(l)?
                .encode_histogram::<NoLabelSet>(sum, count, &buckets, None)?;
        }
    }
    Ok(())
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
    use std::time::Instant;

    fn registry(rover: &str) -> Arc<Registry> {
        let m = Arc::new(FollowerMetrics::new(rover, "Rover", 100_000_000));
        for k in 1..=3u64 {
            m.on_command(&CommandTiming {
                tick_started_ns: Some(k * 100_000_000),
                sent_ns: k * 100_000_000 + 3_000_000,
                leader_sampled_ns: Some(k * 100_000_000 + 1_000_000),
                outcome: Some((13.0, BandState::InBand)),
            });
        }
        Arc::new(Registry {
            started: Instant::now(),
            period_s: 0.1,
            threading: Threading::Threaded,
            lockstep: false,
            followers: vec![m],
            joined: Default::default(),
        })
    }

    /// The value of one sample line `NAME{LABELS} VALUE`.
    fn sample(text: &str, series: &str) -> Option<f64> {
        text.lines()
            .find_map(|l| l.strip_prefix(series)?.strip_prefix(' ')?.parse().ok())
    }

    /// Every sample line belongs to a metric declared with HELP and TYPE before it.
    fn assert_declared(text: &str) {
        let mut declared = Vec::new();
        for line in text.lines() {
            if let Some(rest) = line.strip_prefix("# TYPE ") {
                declared.push(rest.split(' ').next().unwrap().to_string());
            } else if !line.starts_with('#') {
                let name = line.split(['{', ' ']).next().unwrap();
                let base = ["_bucket", "_sum", "_count", "_total"]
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
    fn prometheus_text_has_help_type_and_labelled_series() {
        let text = Exposition::new(registry("Follower2")).text(Format::Prometheus);
        let l = "rover=\"Follower2\",leader=\"Rover\"";
        for want in [
            "# TYPE convoy_follower_leader_pose_age_seconds histogram",
            "# TYPE convoy_follower_commands_total counter",
            "# HELP convoy_follower_commands_total Wheel commands sent.",
        ] {
            assert!(text.contains(want), "missing {want} in\n{text}");
        }
        let h = "convoy_follower_leader_pose_age_seconds";
        for (series, want) in [
            ("convoy_followers".to_string(), 1.0),
            (format!("convoy_follower_distance{{{l}}}"), 13.0),
            (format!("convoy_follower_commands_total{{{l}}}"), 3.0),
            (format!("convoy_follower_in_band_ratio{{{l}}}"), 1.0),
            // Ages of 2 ms: none at or below 1 ms, all three at or below 2 ms.
            (format!("{h}_bucket{{{l},le=\"0.001\"}}"), 0.0),
            (format!("{h}_bucket{{{l},le=\"0.002\"}}"), 3.0),
            (format!("{h}_bucket{{{l},le=\"10\"}}"), 3.0),
            (format!("{h}_bucket{{{l},le=\"+Inf\"}}"), 3.0),
            (format!("{h}_count{{{l}}}"), 3.0),
            (
                format!("convoy_follower_command_interval_seconds_count{{{l}}}"),
                2.0,
            ),
        ] {
            assert_eq!(sample(&text, &series), Some(want), "{series} in\n{text}");
        }
        let sum = sample(&text, &format!("{h}_sum{{{l}}}")).unwrap();
        assert!((sum - 0.006).abs() < 1e-12, "{sum}");
        // One +Inf bucket per histogram, none added twice by the encoder.
        assert_eq!(text.matches("le=\"+Inf\"").count(), HISTOGRAMS.len());
        assert_declared(&text);
        assert!(!text.contains("# EOF"));
    }

    #[test]
    fn openmetrics_text_types_counters_without_total_and_ends_with_eof() {
        let text = Exposition::new(registry("Follower2")).text(Format::OpenMetrics);
        let l = "rover=\"Follower2\",leader=\"Rover\"";
        assert!(text.ends_with("# EOF\n"), "{text}");
        assert!(
            text.contains("# TYPE convoy_follower_commands counter\n"),
            "{text}"
        );
        assert_eq!(
            sample(&text, &format!("convoy_follower_commands_total{{{l}}}")),
            Some(3.0)
        );
        // This encoder writes `le` before the family's labels (order carries no meaning).
        assert_eq!(
            sample(
                &text,
                &format!("convoy_follower_leader_pose_age_seconds_bucket{{le=\"+Inf\",{l}}}")
            ),
            Some(3.0)
        );
        assert_declared(&text);
    }

    #[test]
    fn buckets_hold_each_value_once_with_the_rest_in_inf() {
        let mut h = Latency::new();
        for ms in [0, 1, 7, 7, 300, 20_000] {
            h.record_ns(ms * 1_000_000);
        }
        let b = buckets(&h);
        assert_eq!(b.len(), BUCKETS_S.len() + 1);
        assert_eq!(b.iter().map(|(_, n)| n).sum::<u64>(), h.count());
        assert_eq!(b.last(), Some(&(f64::INFINITY, 1)), "{b:?}");
        let at = |le: f64| b.iter().find(|(u, _)| *u == le).map(|(_, n)| *n);
        assert_eq!(at(0.0005), Some(1));
        assert_eq!(at(0.001), Some(1));
        assert_eq!(at(0.01), Some(2));
        assert_eq!(at(0.5), Some(1));
    }

    #[test]
    fn negotiates_openmetrics_only_when_asked() {
        let prometheus_server =
            "application/openmetrics-text;version=1.0.0;q=0.5,text/plain;version=0.0.4;q=0.3";
        assert_eq!(
            Format::negotiate(Some(prometheus_server)),
            Format::OpenMetrics
        );
        assert_eq!(Format::negotiate(Some("*/*")), Format::Prometheus);
        assert_eq!(Format::negotiate(None), Format::Prometheus);
    }

    #[test]
    fn a_joiner_is_reported_under_the_leader_it_follows_now_and_a_leaver_marked_left() {
        let reg = registry("Follower2");
        let joiner = Arc::new(FollowerMetrics::new("Spare1", "Follower2", 100_000_000));
        reg.add(Arc::clone(&joiner));
        let text = Exposition::new(Arc::clone(&reg)).text(Format::Prometheus);
        let role = |rover: &str, leader: &str, role: &str| {
            format!("convoy_follower_role{{rover=\"{rover}\",leader=\"{leader}\",role=\"{role}\"}}")
        };
        assert_eq!(sample(&text, "convoy_followers"), Some(2.0), "{text}");
        assert_eq!(
            sample(&text, &role("Spare1", "Follower2", "following")),
            Some(1.0)
        );
        assert_eq!(
            sample(&text, &role("Spare1", "Follower2", "joining")),
            Some(0.0)
        );
        // Follower2 re-links to Rover's leader and leaves; Spare1 closes up behind Rover.
        reg.followers[0].on_link("Leader", Role::Left);
        joiner.on_link("Rover", Role::Relinked);
        let text = Exposition::new(Arc::clone(&reg)).text(Format::Prometheus);
        assert_eq!(sample(&text, "convoy_followers"), Some(1.0), "{text}");
        assert_eq!(
            sample(&text, &role("Follower2", "Leader", "left")),
            Some(1.0)
        );
        assert_eq!(
            sample(&text, &role("Spare1", "Rover", "relinked")),
            Some(1.0)
        );
        assert!(
            !text.contains("leader=\"Follower2\""),
            "no series under the old leader:\n{text}"
        );
        // Its figures stay (commands so far), under the leader it followed last.
        assert_eq!(
            sample(
                &text,
                "convoy_follower_commands_total{rover=\"Follower2\",leader=\"Leader\"}"
            ),
            Some(3.0)
        );
        let s = serde_json::to_value(status(&reg)).unwrap();
        assert_eq!(s["followers"][1]["rover"], "Spare1");
        assert_eq!(
            (
                s["followers"][1]["leader"].as_str(),
                s["followers"][1]["role"].as_str()
            ),
            (Some("Rover"), Some("relinked"))
        );
        assert_declared(&text);
    }

    #[test]
    fn status_is_json_with_every_follower() {
        let v = serde_json::to_value(status(&registry("Follower2"))).unwrap();
        assert_eq!(v["threading"], "threaded");
        assert_eq!(v["followers"][0]["rover"], "Follower2");
        assert_eq!(v["followers"][0]["commands"], 3);
        assert_eq!(v["followers"][0]["distance"], 13.0);
    }

    #[test]
    fn label_values_are_escaped() {
        for format in [Format::Prometheus, Format::OpenMetrics] {
            let text = Exposition::new(registry("a\"b\\c\nd")).text(format);
            assert!(
                text.contains("{rover=\"a\\\"b\\\\c\\nd\",leader=\"Rover\"}"),
                "{text}"
            );
        }
    }
}

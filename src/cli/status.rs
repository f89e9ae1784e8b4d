//! The live status line of `convoy run` on a terminal: elapsed / duration, the worst
//! follower's distance and band state, read from the run's metrics a few times a second.
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::band::{Band, BandState};
use crate::config::Config;
use crate::metrics::{FollowerSnapshot, Registry};

/// How often the line is redrawn.
const REFRESH: Duration = Duration::from_millis(250);

/// What the line needs to know of the run besides the metrics.
#[derive(Debug, Clone, Copy)]
pub struct RunShape {
    pub duration_s: Option<f64>,
    pub time_scale: f64,
    pub band: Band,
}

impl RunShape {
    pub fn of(cfg: &Config) -> Self {
        Self {
            duration_s: cfg.run.duration_s,
            time_scale: cfg.simulator.time_scale,
            band: cfg.band,
        }
    }
}

/// The thread that redraws the line; [`StatusLine::finish`] stops it and clears the line.
pub struct StatusLine {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl StatusLine {
    /// Starts redrawing on stdout (the caller checked that stdout is a terminal).
    pub fn start(registry: Arc<Registry>, shape: RunShape) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name("status-line".into())
            .spawn(move || {
                let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stdout());
                bar.set_style(
                    ProgressStyle::with_template("{msg}")
                        .unwrap_or_else(|_| ProgressStyle::default_spinner()),
                );
                while !flag.load(Ordering::Relaxed) {
                    let elapsed_s = if registry.lockstep {
                        let ticks = registry.snapshots().iter().map(|s| s.commands).max();
                        ticks.unwrap_or(0) as f64 * registry.period_s
                    } else {
                        registry.started.elapsed().as_secs_f64() * shape.time_scale
                    };
                    bar.set_message(line(elapsed_s, &shape, &registry.snapshots()));
                    std::thread::sleep(REFRESH);
                }
                bar.finish_and_clear();
            })
            .ok();
        Self { stop, thread }
    }

    /// Stops the redrawing and clears the line, so the summary starts on a clean line.
    pub fn finish(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The followers ranked by how far they are from the optimal distance: out of band first.
fn worst(snapshots: &[FollowerSnapshot], band: &Band) -> Option<(String, f64, BandState)> {
    snapshots
        .iter()
        .filter_map(|s| Some((s, s.distance?)))
        .max_by(|(_, a), (_, b)| {
            let off = |d: f64| (d - band.optimal()).abs();
            off(*a).total_cmp(&off(*b))
        })
        .map(|(s, d)| (s.rover.clone(), d, band.classify(d)))
}

/// One status line, e.g. `12.3 / 60.0 s  worst Follower3 at 14.21 (in band)  lowest in band so far 99.8 %`.
pub fn line(elapsed_s: f64, shape: &RunShape, snapshots: &[FollowerSnapshot]) -> String {
    let time = match shape.duration_s {
        Some(d) => format!("{:.1} / {d:.1} s", elapsed_s.min(d)),
        None => format!("{elapsed_s:.1} s (until a signal)"),
    };
    let worst = match worst(snapshots, &shape.band) {
        Some((rover, d, state)) => format!(
            "worst {rover} at {d:.2} ({})",
            match state {
                BandState::InBand => "in band",
                BandState::TooFar => "too far",
                BandState::TooClose => "too close",
            }
        ),
        None => "waiting for the first poses".to_string(),
    };
    let lowest = snapshots
        .iter()
        .filter(|s| s.distance.is_some())
        .map(|s| s.in_band_fraction)
        .fold(f64::INFINITY, f64::min);
    if lowest.is_finite() {
        format!(
            "{time}  {worst}  lowest in band so far {:.1} %",
            100.0 * lowest
        )
    } else {
        format!("{time}  {worst}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{CommandTiming, FollowerMetrics};

    fn snapshot(rover: &str, distances: &[f64], band: &Band) -> FollowerSnapshot {
        let m = FollowerMetrics::new(rover, "Leader", 100_000_000);
        for (i, d) in distances.iter().enumerate() {
            m.on_command(&CommandTiming {
                tick_started_ns: Some(i as u64 * 100_000_000),
                sent_ns: i as u64 * 100_000_000 + 1,
                leader_sampled_ns: Some(i as u64 * 100_000_000),
                outcome: Some((*d, band.classify(*d))),
            });
        }
        m.snapshot()
    }

    #[test]
    fn the_worst_follower_is_the_one_furthest_from_optimal() {
        let cfg = crate::config::default_config();
        let shape = RunShape {
            duration_s: Some(60.0),
            time_scale: 1.0,
            band: cfg.band,
        };
        let optimal = cfg.band.optimal();
        let s = [
            snapshot("Rover", &[optimal + 0.2], &cfg.band),
            snapshot("Follower2", &[optimal, cfg.band.too_far + 0.5], &cfg.band),
            snapshot("Follower3", &[], &cfg.band),
        ];
        let text = line(12.34, &shape, &s);
        let far = cfg.band.too_far + 0.5;
        assert!(text.starts_with("12.3 / 60.0 s"), "{text}");
        assert!(
            text.contains(&format!("worst Follower2 at {far:.2} (too far)")),
            "{text}"
        );
        assert!(text.contains("lowest in band so far 50.0 %"), "{text}");
        // Past the end the clock stops at the duration; before any pose there is no worst.
        let text = line(61.0, &shape, &s[2..]);
        assert_eq!(text, "60.0 / 60.0 s  waiting for the first poses");
    }
}

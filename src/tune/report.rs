//! What `convoy tune` reports: the start and the best gains' scores on the tuning seeds and on
//! held-out seeds, as one `Display` type (the CLI prints it, the snippet quotes it).
use std::fmt;

use super::search::{Method, Score};

/// A finished search and how its best gains did on seeds it never saw.
#[derive(Debug, Clone)]
pub struct TuneReport {
    pub method: Method,
    pub trials: usize,
    /// Tuning seeds, inclusive.
    pub seeds: (u64, u64),
    /// Leader drives per seed (the random Leader and each scenario).
    pub drives: usize,
    pub start: Score,
    pub best: Score,
    /// Held-out seeds, inclusive.
    pub holdout: (u64, u64),
    pub holdout_start: Score,
    pub holdout_best: Score,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Random => "random",
            Method::Grid => "grid",
            Method::Cmaes => "cmaes",
        }
    }
}

fn score_line(f: &mut fmt::Formatter<'_>, name: &str, s: &Score) -> fmt::Result {
    writeln!(
        f,
        "{name:<24} objective {:.4}  in band {:.2} % (worst group {:.2} %)  too close {:.3} %  min distance {:.2}  worst RMS ratio {:.3}",
        s.objective,
        100.0 * s.in_band,
        100.0 * s.worst_group_in_band,
        100.0 * s.too_close,
        s.min_distance,
        s.worst_rms_ratio
    )
}

impl fmt::Display for TuneReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} evaluations ({}), tuned on seeds {}..{} with {} drive(s); the objective is maximised (higher is better; at most 0.1)",
            self.trials,
            self.method.name(),
            self.seeds.0,
            self.seeds.1,
            self.drives
        )?;
        score_line(f, "start (tuning seeds)", &self.start)?;
        score_line(f, "best (tuning seeds)", &self.best)?;
        writeln!(f, "held-out seeds {}..{}:", self.holdout.0, self.holdout.1)?;
        score_line(f, "start (held-out seeds)", &self.holdout_start)?;
        score_line(f, "best (held-out seeds)", &self.holdout_best)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn score(objective: f64) -> Score {
        Score {
            objective,
            in_band: 0.99,
            worst_group_in_band: 0.98,
            too_close: 0.001,
            worst_rms_ratio: 0.97,
            min_distance: 12.3,
        }
    }

    #[test]
    fn the_report_says_which_way_is_better_and_every_score() {
        let r = TuneReport {
            method: Method::Cmaes,
            trials: 7,
            seeds: (1, 4),
            drives: 2,
            start: score(-0.5),
            best: score(0.0987),
            holdout: (100, 120),
            holdout_start: score(-0.25),
            holdout_best: score(0.0912),
        };
        let text = r.to_string();
        assert!(text.starts_with("7 evaluations (cmaes), tuned on seeds 1..4 with 2 drive(s)"));
        assert!(text.contains("higher is better"), "{text}");
        for (name, objective) in [
            ("start (tuning seeds)", "-0.5000"),
            ("best (tuning seeds)", "0.0987"),
            ("start (held-out seeds)", "-0.2500"),
            ("best (held-out seeds)", "0.0912"),
        ] {
            let line = text.lines().find(|l| l.starts_with(name)).unwrap();
            assert!(line.contains(&format!("objective {objective}")), "{line}");
        }
        assert!(text.contains("held-out seeds 100..120:"), "{text}");
    }
}

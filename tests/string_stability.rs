//! The shipped law keeps a chain of 8 string-stable: neither the spacing-error RMS nor the
//! largest |spacing error| grows from one follower to the next (docs/control.md, "String
//! stability"), and every follower stays in the band. In-process episodes, the same code
//! `convoy eval` runs.
use convoy::config::{self, Config};
use convoy::control::LawConfig;
use convoy::tune::eval::{evaluate, summarize};

fn chain_of_8(headway_s: Option<f64>) -> Config {
    let text = std::fs::read_to_string("config/convoy.toml")
        .unwrap()
        .replace("followers = 4", "followers = 8");
    let mut cfg = config::parse(&text, "config/convoy.toml").unwrap();
    if let (Some(h), LawConfig::Predictive(g)) = (headway_s, &mut cfg.control.law) {
        g.headway_s = h;
    }
    cfg
}

/// Spacing-error RMS per follower (mean over the episodes), head first, and the in-band
/// percentage and largest |spacing error| (means over the episodes).
fn rms_down_the_chain(cfg: &Config, seeds: (u64, u64)) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let results = evaluate(cfg, seeds, 0.0);
    let e = summarize(cfg, seeds, &results, 0.0);
    assert_eq!(e.followers.len(), 8);
    (
        e.followers.iter().map(|f| f.spacing_rms.mean).collect(),
        e.followers.iter().map(|f| f.in_band_pct.mean).collect(),
        e.followers
            .iter()
            .map(|f| f.max_spacing_error.mean)
            .collect(),
    )
}

#[test]
fn spacing_error_does_not_grow_down_a_chain_of_8() {
    let (rms, in_band, max_err) = rms_down_the_chain(&chain_of_8(None), (1, 40));
    for (i, w) in rms.windows(2).enumerate() {
        assert!(
            w[1] <= w[0],
            "follower {} RMS {:.4} > follower {} RMS {:.4}: {rms:?}",
            i + 2,
            w[1],
            i + 1,
            w[0]
        );
    }
    for w in max_err.windows(2) {
        assert!(w[1] <= w[0], "largest |spacing error| grows: {max_err:?}");
    }
    assert!(in_band.iter().all(|&p| p >= 99.0), "{in_band:?}");
}

/// The check can fail: with a constant spacing (no time gap) the same chain's RMS grows
/// from the third follower on.
#[test]
fn without_the_time_gap_the_chain_is_not_string_stable() {
    let (rms, _, _) = rms_down_the_chain(&chain_of_8(Some(0.0)), (1, 40));
    let growing = rms.windows(2).filter(|w| w[1] > w[0]).count();
    assert!(growing >= 3, "{rms:?}");
}

/// Regression: a follower used to publish its speed as its last two fixes differentiated
/// over one tick, so 0.1 units of GPS noise put ~1.4 u/s of noise into the feed-forward of
/// the rover behind and the second follower of a perturbed chain was in band about half
/// the time. With the law's own speed estimate on the board every follower holds the band.
#[test]
fn gps_noise_does_not_break_the_chain_behind_the_first_follower() {
    let cfg = convoy::tune::perturb::perturbed(&chain_of_8(None));
    let seeds = (10001, 10040);
    let results = evaluate(&cfg, seeds, 0.0);
    let e = summarize(&cfg, seeds, &results, 0.0);
    for f in &e.followers[1..] {
        assert!(
            f.in_band_pct.mean >= 99.0 && f.min_distance.min > 10.0,
            "{} in band {:.2} %, closest {:.2}",
            f.rover,
            f.in_band_pct.mean,
            f.min_distance.min
        );
    }
}

//! The `[safety]` section: the collision-avoidance filter between each follower's law and
//! its wheels (`src/safety`), as the file writes it and as it is validated.
use serde::Deserialize;

use super::check::{at_most, non_negative, positive};
use super::Invalid;

/// `[safety]` as written.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSafety {
    pub enabled: Option<bool>,
    pub min_separation: Option<f64>,
    pub radius: Option<f64>,
    pub horizon_s: Option<f64>,
    pub scan: Option<bool>,
    pub known_rocks: Option<bool>,
}

/// The filter's settings. On by default: it leaves the law's command alone unless a
/// rover or obstacle comes near enough to need it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SafetyConfig {
    pub enabled: bool,
    /// Gap kept between two rovers' bounding circles (or a rover's and an obstacle's), units.
    pub min_separation: f64,
    /// Rovers and obstacles farther than this from the follower's GPS point are not
    /// looked at, units.
    pub radius: f64,
    /// How far ahead the filter predicts, s.
    pub horizon_s: f64,
    /// Each follower asks its simulator for `scan()` every tick and keeps clear of what
    /// the rays hit beyond what it knows (off by default: real SimGen has no such action;
    /// a follower whose simulator does not answer carries on without it).
    pub scan: bool,
    /// The filters are told the config's rocks (`[[obstacle]]`, `[obstacles]`): what a
    /// follower knows of the ground before it starts. Off: they know none, as on ground
    /// nobody surveyed, and only the scan (if on) shows them (the simulator still has them).
    pub known_rocks: bool,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            min_separation: 1.0,
            radius: 40.0,
            horizon_s: 8.0,
            scan: false,
            known_rocks: true,
        }
    }
}

/// Longest prediction, s: past it a value is a typo (and every tick would pay for it).
pub const MAX_HORIZON_S: f64 = 60.0;

pub(super) fn safety(raw: Option<RawSafety>) -> Result<SafetyConfig, Invalid> {
    let r = raw.unwrap_or_default();
    let d = SafetyConfig::default();
    let min_separation = at_most(
        "safety.min_separation",
        non_negative("safety.min_separation", r.min_separation, d.min_separation)?,
        100.0,
        " (units)",
    )?;
    let radius = at_most(
        "safety.radius",
        positive("safety.radius", r.radius, d.radius)?,
        10_000.0,
        " (units)",
    )?;
    let horizon_s = positive("safety.horizon_s", r.horizon_s, d.horizon_s)?;
    let horizon_s = at_most("safety.horizon_s", horizon_s, MAX_HORIZON_S, " (s)")?;
    Ok(SafetyConfig {
        enabled: r.enabled.unwrap_or(d.enabled),
        min_separation,
        radius,
        horizon_s,
        scan: r.scan.unwrap_or(d.scan),
        known_rocks: r.known_rocks.unwrap_or(d.known_rocks),
    })
}

#[cfg(test)]
mod tests {
    use crate::config::parse;

    #[test]
    fn defaults_and_bad_values_name_the_key() {
        let cfg = parse("", "t.toml").unwrap();
        assert_eq!(cfg.safety, super::SafetyConfig::default());
        let off = parse("[safety]\nenabled = false\nradius = 25\n", "t.toml").unwrap();
        assert!(!off.safety.enabled);
        assert_eq!(off.safety.radius, 25.0);
        assert!(!cfg.safety.scan);
        assert!(cfg.safety.known_rocks);
        let blind = parse("[safety]\nknown_rocks = false\n", "t.toml").unwrap();
        assert!(!blind.safety.known_rocks);
        assert!(
            parse("[safety]\nscan = true\n", "t.toml")
                .unwrap()
                .safety
                .scan
        );
        let e = parse("[safety]\nscan = \"auto\"\n", "t.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("scan"), "{e}");
        for (text, key) in [
            ("[safety]\nmin_separation = -1\n", "safety.min_separation"),
            ("[safety]\nradius = 0\n", "safety.radius"),
            ("[safety]\nhorizon_s = nan\n", "safety.horizon_s"),
            ("[safety]\nhorizon_s = 600\n", "safety.horizon_s"),
        ] {
            let e = parse(text, "t.toml").unwrap_err().to_string();
            assert!(e.contains(key), "{text}: {e}");
        }
        let e = parse("[safety]\nradus = 3\n", "t.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("radus"), "{e}");
    }
}

//! Formations: followers in slots keep places of their own (siblings no longer drive into
//! one spot), the shipped formation configs check and run, and episodes report the closest
//! pair of rovers over all pairs.
mod common;

use std::path::{Path, PathBuf};

use common::*;
use convoy::config::{self, RoverId};
use convoy::sim::contact::Footprint;
use convoy::tune::run_episode;

const SHIPPED: [&str; 2] = ["config/wedge.toml", "config/column-of-pairs.toml"];

/// A shipped config with ephemeral ports, so that tests can run side by side.
fn ephemeral(shipped: &str) -> String {
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(shipped)).unwrap();
    assert!(text.contains("mode = \"embedded\"\n"), "{shipped}");
    text.replacen(
        "mode = \"embedded\"\n",
        "mode = \"embedded\"\nbase_port = 0\n",
        1,
    )
}

/// `convoy run CONFIG --lockstep --duration S`, records in `dir/tag`.
fn run_lockstep(dir: &Path, tag: &str, config: &str, duration_s: u32) -> PathBuf {
    let cfg = write(dir, &format!("{tag}.toml"), config);
    let out = dir.join(tag);
    let o = convoy()
        .args(["run", "--lockstep", "--no-replay", "--quiet", "--duration"])
        .arg(duration_s.to_string())
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{tag}: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

/// The last recorded position of `rover`.
fn last_position(out: &Path, rover: &str) -> (f64, f64) {
    let (h, rows) = read_csv(&out.join(format!("records/{rover}.csv")));
    let last = rows.last().unwrap();
    let get = |c: &str| last[col(&h, c)].parse::<f64>().unwrap();
    (get("follower_world_cs_x"), get("follower_world_cs_z"))
}

fn apart(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

#[test]
fn the_clearance_is_twice_the_footprint() {
    assert_eq!(
        config::topology::SLOT_CLEARANCE,
        2.0 * (2.0 * Footprint::UNITY.half_length)
    );
}

/// Regression (issue 13): `A follows Leader; B follows Leader`, lockstep, seed 1, 60 s,
/// ended the run 0.00 units apart (1.76 since rovers collide: pressed side by side; with
/// the safety filter about 4 apart, still fighting for one spot). In slots of the wedge
/// they end about 12 apart.
#[test]
fn siblings_in_slots_no_longer_end_in_one_spot() {
    let dir = tempfile::tempdir().unwrap();
    let plain = "[simulator]\nbase_port = 0\n[[rover]]\nname = \"Leader\"\n[[rover]]\nname = \"A\"\nfollows = \"Leader\"\n[[rover]]\nname = \"B\"\nfollows = \"Leader\"\n";
    let unguarded = format!("{plain}[safety]\nenabled = false\n");
    let out = run_lockstep(dir.path(), "plain", &unguarded, 60);
    let together = apart(last_position(&out, "A"), last_position(&out, "B"));
    // Without the safety filter, against each other: the contacts keep them a rover's
    // width (1.6) apart at most.
    assert!(together < 2.5, "plain siblings ended {together:.2} apart");
    // The filter keeps them off each other, though they still want the same spot.
    let out = run_lockstep(dir.path(), "guarded", plain, 60);
    let guarded = apart(last_position(&out, "A"), last_position(&out, "B"));
    assert!(guarded > 2.5, "guarded siblings ended {guarded:.2} apart");

    let out = run_lockstep(dir.path(), "wedge", &ephemeral("config/wedge.toml"), 60);
    let wings = apart(last_position(&out, "Left1"), last_position(&out, "Right1"));
    assert!(
        (wings - 12.0).abs() < 1.5,
        "the wings ended {wings:.2} apart"
    );
    // The slot columns are there, and the band state is the slot error's.
    let (h, rows) = read_csv(&out.join("records/Left1.csv"));
    let (err, along, state, dist) = (
        col(&h, "slot_error"),
        col(&h, "slot_along"),
        col(&h, "band_state"),
        col(&h, "distance"),
    );
    assert_eq!(rows.len(), 600);
    for r in &rows {
        let e: f64 = r[err].parse().unwrap();
        let a: f64 = r[along].parse().unwrap();
        assert!(a.abs() <= e.abs() + 1e-9 && a * e >= 0.0, "{e} {a}");
        let expect = if e.abs() <= 1.5 { "in_band" } else { "" };
        if !expect.is_empty() {
            assert_eq!(r[state], expect);
        }
        // The distance column is the leader's: 13.5 behind and 6 aside is about 14.8.
        let d: f64 = r[dist].parse().unwrap();
        assert!(d > 12.0 && d < 17.0, "{d}");
    }
    // A plain follower's records have no slot columns: they are what they were.
    let (h, _) = read_csv(&dir.path().join("plain/records/A.csv"));
    assert!(!h.iter().any(|c| c.starts_with("slot_")), "{h:?}");
}

#[test]
fn shipped_formations_check_and_run() {
    let dir = tempfile::tempdir().unwrap();
    for shipped in SHIPPED {
        let o = convoy().args(["check", shipped]).output().unwrap();
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(
            o.status.success(),
            "{shipped}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(
            text.contains("follows Leader in slot { behind = 13.5"),
            "{text}"
        );
        let tag = Path::new(shipped).file_stem().unwrap().to_string_lossy();
        let out = run_lockstep(dir.path(), &tag, &ephemeral(shipped), 20);
        let summary = std::fs::read_to_string(out.join("summary.csv")).unwrap();
        let cfg = config::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join(shipped)).unwrap();
        assert_eq!(
            summary.lines().count(),
            cfg.topology.rovers.len(),
            "{summary}"
        );
    }
}

/// The closest pair is over all pairs: in the wedge the two wings of a rank are 12 apart
/// and nothing else comes closer than the 5 units slots are kept apart by.
#[test]
fn episodes_report_the_closest_pair_of_all_rovers() {
    let mut cfg =
        config::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("config/wedge.toml")).unwrap();
    cfg.run.duration_s = Some(20.0);
    let r = run_episode(&cfg);
    assert_eq!(r.followers.len(), 4);
    assert!(r.followers.iter().all(|f| f.slotted));
    assert!(
        r.min_pair_distance > 5.0 && r.min_pair_distance < 13.0,
        "{}",
        r.min_pair_distance
    );
    for f in &r.followers {
        assert!(
            f.spacing_rms < 1.0,
            "{}: slot error rms {}",
            f.rover,
            f.spacing_rms
        );
        assert!(f.in_band > 0.95, "{}: {}", f.rover, f.in_band);
    }
    // Plain siblings: the closest pair is the two of them, far closer than either ever
    // comes to the Leader.
    let siblings = "[run]\nduration_s = 20\n[[rover]]\nname = \"Leader\"\n[[rover]]\nname = \"A\"\nfollows = \"Leader\"\n[[rover]]\nname = \"B\"\nfollows = \"Leader\"\n";
    let plain = config::parse(
        &format!("{siblings}[safety]\nenabled = false\n"),
        "plain.toml",
    )
    .unwrap();
    let r = run_episode(&plain);
    assert!(r.min_pair_distance < 3.0, "{}", r.min_pair_distance);
    // With the safety filter (the default) they never touch.
    let guarded = run_episode(&config::parse(siblings, "guarded.toml").unwrap());
    assert!(
        guarded.min_pair_distance > 2.5 && guarded.contacts == 0,
        "{} {}",
        guarded.min_pair_distance,
        guarded.contacts
    );
    let to_leader = r
        .followers
        .iter()
        .map(|f| f.min_distance)
        .fold(f64::INFINITY, f64::min);
    assert!(to_leader > 10.0, "{to_leader}");
    assert_eq!(plain.topology.get(RoverId(1)).slot, None);
}

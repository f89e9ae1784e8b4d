//! The replay page in a real headless Chromium: no console errors, the right number of
//! rovers, the scrubber moves them to where the records say, and a screenshot.
//!
//! `CONVOY_UPDATE_SCREENSHOT=1 cargo test --test replay_browser` also copies the screenshot
//! to docs/replay.png, the one the README shows.
mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::*;

const CHROMIUM: &str = "/usr/bin/chromium";

fn chromium(args: &[&str], url: &str) -> (String, String) {
    assert!(
        Path::new(CHROMIUM).exists(),
        "{CHROMIUM} is missing: the replay test needs Debian's chromium \
         (`bash tests/run.sh` installs it: apt-get install -y chromium)"
    );
    let profile = tempfile::tempdir().unwrap();
    let out = Command::new(CHROMIUM)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            "--enable-logging=stderr",
            "--v=0",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .args(args)
        .arg(url)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "chromium failed: {stderr}");
    (stdout, stderr)
}

/// What the page wrote into `#replay-state` after opening at `#hash` (and letting
/// `virtual_ms` of virtual time pass, when given).
fn page_state(html: &Path, hash: &str, virtual_ms: Option<u32>) -> (serde_json::Value, String) {
    let url = format!("file://{}#{hash}", html.display());
    let budget = virtual_ms.map(|ms| format!("--virtual-time-budget={ms}"));
    let mut args = vec!["--dump-dom"];
    args.extend(budget.as_deref());
    let (dom, log) = chromium(&args, &url);
    // The page logs nothing; any console line (an error above all) is a failure.
    let console: Vec<&str> = log.lines().filter(|l| l.contains("CONSOLE")).collect();
    assert!(
        console.is_empty(),
        "console output at #{hash}: {console:#?}"
    );
    assert!(
        !dom.contains("data-errors="),
        "the page caught errors at #{hash}"
    );
    let start = dom
        .find("<output id=\"replay-state\" hidden=\"\">")
        .unwrap_or_else(|| panic!("no #replay-state in the DOM at #{hash}"));
    let body = &dom[start..];
    let json = &body[body.find('>').unwrap() + 1..body.find("</output>").unwrap()];
    let json = json
        .replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&amp;", "&");
    let state: serde_json::Value =
        serde_json::from_str(&json).unwrap_or_else(|e| panic!("state at #{hash}: {e}: {json}"));
    (state, dom)
}

/// The recorded position of a follower at the tick nearest `t`.
fn recorded_at(dir: &Path, rover: &str, t: f64) -> (f64, f64) {
    let (h, rows) = read_csv(&dir.join("records").join(format!("{rover}.csv")));
    let (ti, xi, zi) = (
        col(&h, "time"),
        col(&h, "follower_world_cs_x"),
        col(&h, "follower_world_cs_z"),
    );
    let row = rows
        .iter()
        .min_by(|a, b| {
            let da = (a[ti].parse::<f64>().unwrap() - t).abs();
            let db = (b[ti].parse::<f64>().unwrap() - t).abs();
            da.total_cmp(&db)
        })
        .unwrap();
    (row[xi].parse().unwrap(), row[zi].parse().unwrap())
}

fn run_dir() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let (out, _) = run_to_end(
        dir.path(),
        "chain.toml",
        &format!(
            "[simulator]\nbase_port = 0\ntime_scale = 20\n[run]\nduration_s = 30\nseed = 3\n{}",
            chain_rovers(4, None)
        ),
    );
    (dir, out)
}

#[test]
fn replay_page_plays_the_run_in_chromium() {
    let (_keep, out) = run_dir();
    for f in ["replay.html", "paths.svg", "deviation.svg", "summary.csv"] {
        assert!(out.join(f).is_file(), "convoy run left no {f}");
    }
    let html = out.join("replay.html");
    let page = std::fs::read_to_string(&html).unwrap();
    for banned in ["src=", "href=", "http://", "https://"] {
        assert!(!page.contains(banned), "the page refers to {banned}");
    }
    for svg in ["paths.svg", "deviation.svg"] {
        let text = std::fs::read_to_string(out.join(svg)).unwrap();
        assert!(text.contains("<svg"), "{svg}");
        assert!(text.contains("Follower4"), "{svg} does not name Follower4");
    }

    let (early, dom) = page_state(&html, "t=5&follow=0", None);
    assert!(dom.contains("data-rovers=\"5\""), "data-rovers is not 5");
    assert_eq!(early["rovers"], 5, "{early}");
    assert_eq!(early["errors"].as_array().map(Vec::len), Some(0));
    let (late, _) = page_state(&html, "t=25&follow=0", None);
    assert_eq!(late["scrubber"].as_f64(), Some(25.0), "{late}");
    assert_eq!(late["time"].as_f64(), Some(25.0), "{late}");
    let names = ["Leader", "Rover", "Follower2", "Follower3", "Follower4"];
    for name in names {
        let a = &early["positions"][name];
        let b = &late["positions"][name];
        let moved = (a["px"].as_f64().unwrap() - b["px"].as_f64().unwrap())
            .hypot(a["py"].as_f64().unwrap() - b["py"].as_f64().unwrap());
        assert!(
            moved > 10.0,
            "{name} moved {moved} px on screen between t=5 and t=25"
        );
    }
    // Where the page draws a follower is where the records put it.
    for (state, t) in [(&early, 5.0), (&late, 25.0)] {
        for name in &names[1..] {
            let (x, z) = recorded_at(&out, name, t);
            let p = &state["positions"][name];
            let off = (p["x"].as_f64().unwrap() - x).hypot(p["z"].as_f64().unwrap() - z);
            assert!(off < 0.5, "{name} at t={t}: page {p}, records ({x}, {z})");
        }
    }

    // Without a time in the URL the page plays, at 1x: 3 s of (virtual) time, about 3 s on.
    let (playing, _) = page_state(&html, "", Some(3000));
    assert_eq!(playing["playing"].as_bool(), Some(true), "{playing}");
    let t = playing["time"].as_f64().unwrap();
    assert!(
        (2.0..=4.0).contains(&t),
        "after 3 s of playing the page is at {t} s"
    );

    let shot = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("replay.png");
    let _ = std::fs::remove_file(&shot);
    chromium(
        &[
            &format!("--screenshot={}", shot.display()),
            "--window-size=1280,800",
        ],
        &format!("file://{}#t=20", html.display()),
    );
    let png = std::fs::read(&shot).unwrap_or_else(|e| panic!("no screenshot: {e}"));
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 20_000,
        "{} bytes",
        png.len()
    );
    if std::env::var_os("CONVOY_UPDATE_SCREENSHOT").is_some() {
        std::fs::copy(
            &shot,
            concat!(env!("CARGO_MANIFEST_DIR"), "/docs/replay.png"),
        )
        .unwrap();
    }
}

/// The harness itself: a page whose script fails must be reported, not pass quietly.
#[test]
fn a_broken_page_is_caught() {
    let (_keep, out) = run_dir();
    let page = std::fs::read_to_string(out.join("replay.html")).unwrap();
    let broken = page.replacen(
        "var rovers = data.rovers;",
        "var rovers = data.nope.rovers;",
        1,
    );
    assert_ne!(
        page, broken,
        "the page changed: update this test's injected error"
    );
    let bad = out.join("broken.html");
    std::fs::write(&bad, broken).unwrap();
    let url = format!("file://{}#t=5", bad.display());
    let (dom, _) = chromium(&["--dump-dom"], &url);
    assert!(
        dom.contains("data-errors=\"1\""),
        "the error went unnoticed"
    );
    assert!(!dom.contains("data-rovers="), "a broken page claims rovers");
}

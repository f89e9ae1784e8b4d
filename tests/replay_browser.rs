//! The replay page in a real headless Chromium: no console errors, the right number of
//! rovers, the scrubber moves them to where the records say, and a screenshot; in a world
//! with a scene, the rocks, terrain, intruder, slots and the safety filter's state are drawn
//! where `scene.json` and the records put them (read back from the page's canvas), and so
//! are a scanning follower's rays.
//!
//! `CONVOY_UPDATE_SCREENSHOT=1 cargo test --test replay_browser` also copies the screenshot
//! to docs/replay.png, the one the README shows.
mod common;

use std::path::{Path, PathBuf};

use common::*;

fn chromium(args: &[&str], url: &str) -> (String, String) {
    let profile = tempfile::tempdir().unwrap();
    let out = headless_chromium(profile.path(), "the replay test")
        .args(["--enable-logging=stderr", "--v=0"])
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

/// A lockstep run of a chain with two slotted followers through a rock field, a terrain
/// patch beside the route (where no track lies over its centre) and an intruder crossing
/// the route.
const SCENE_CONFIG: &str = r#"
[simulator]
lockstep = true
base_port = 0
[run]
duration_s = 20
seed = 2
[[rover]]
name = "Leader"
[[rover]]
name = "Rover"
follows = "Leader"
[[rover]]
name = "Left"
follows = "Rover"
slot = { behind = 13.5, lateral = -6.0 }
[[rover]]
name = "Right"
follows = "Rover"
slot = { behind = 13.5, lateral = 6.0 }
[obstacles]
density = 20
radius = [1.5, 4.0]
keep_clear_of_start = 6
lateral = 8
[[terrain]]
x = 16
z = 30
radius = 6
friction = 0.6
[[intruder]]
name = "Intruder1"
x = -40
z = 50
heading_deg = 90
speed = 3
start_s = 4
"#;

fn rgb(hex: &str) -> [i32; 3] {
    let v = |i: usize| i32::from_str_radix(&hex[1 + 2 * i..3 + 2 * i], 16).unwrap();
    [v(0), v(1), v(2)]
}

fn near_colour(a: &str, b: &str, tolerance: i32) -> bool {
    rgb(a)
        .iter()
        .zip(rgb(b))
        .all(|(x, y)| (x - y).abs() <= tolerance)
}

fn num(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn replay_page_draws_the_scene_slots_and_the_filter() {
    let dir = tempfile::tempdir().unwrap();
    let (out, _) = run_to_end(dir.path(), "scene.toml", SCENE_CONFIG);
    let scene: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scene.json")).unwrap()).unwrap();
    let rocks = scene["obstacles"].as_array().unwrap().len();
    assert!(rocks >= 5, "the field has {rocks} rocks");

    // A tick on which a slotted follower's filter acted, from its records (its slot's
    // detour round the rocks spares it most of them).
    let (slotted, h, row) = ["Left", "Right"]
        .into_iter()
        .find_map(|name| {
            let (h, rows) = read_csv(&out.join(format!("records/{name}.csv")));
            let ai = col(&h, "avoid");
            let row = rows
                .into_iter()
                .find(|r| r[ai] != "none" && r[ai].parse::<f64>().is_err())?;
            Some((name, h, row))
        })
        .expect(
            "no slotted follower avoided anything: the scene no longer tests the filter's colours",
        );
    let (ti, ai, sx, sz) = (
        col(&h, "time"),
        col(&h, "avoid"),
        col(&h, "slot_x"),
        col(&h, "slot_z"),
    );
    let t: f64 = format!("{:.1}", row[ti].parse::<f64>().unwrap())
        .parse()
        .unwrap();
    let html = out.join("replay.html");
    let (state, _) = page_state(&html, &format!("t={t}&follow=0"), None);
    assert_eq!(state["time"].as_f64(), Some(t), "{state}");
    assert_eq!(state["scene"]["obstacles"].as_u64(), Some(rocks as u64));
    assert_eq!(state["scene"]["terrain"].as_u64(), Some(1));
    assert_eq!(state["scene"]["intruders"].as_u64(), Some(1));
    let colours = &state["colours"];

    // Rocks: on the canvas, most rock centres are rock-coloured (a rover's label or a
    // track may lie over a few).
    let drawn = state["drawn"]["obstacles"].as_array().unwrap();
    assert!(
        drawn.len() >= rocks / 2,
        "{} of {rocks} rocks on the map",
        drawn.len()
    );
    let grey = drawn.iter().filter(|o| o["rgb"] == colours["rock"]).count();
    assert!(
        2 * grey > drawn.len(),
        "{grey} of {} rock centres are {}: {drawn:?}",
        drawn.len(),
        colours["rock"]
    );
    // The terrain patch.
    let patch = &state["drawn"]["terrain"][0];
    let (want, got) = (
        colours["terrain"].as_str().unwrap(),
        patch["rgb"].as_str().unwrap(),
    );
    assert!(
        near_colour(want, got, 40),
        "terrain drawn {got}, not {want}"
    );

    // The intruder: where its scripted path puts it now, in its colour. The daemon watched
    // it (`[watch]`, on for intruders), so the page draws the track it saw, which in
    // lockstep is the scripted path where nothing pushed it.
    assert_eq!(scene["watched"][0]["name"], "Intruder1", "{scene}");
    let i = &state["drawn"]["intruders"]["Intruder1"];
    assert_eq!(i["rgb"], colours["intruder"], "{i}");
    let path = &scene["intruders"][0];
    let k = path["t"]
        .as_array()
        .unwrap()
        .iter()
        .position(|u| (num(u) - t).abs() < 1e-6)
        .unwrap();
    let off = (num(&i["x"]) - num(&path["x"][k])).hypot(num(&i["z"]) - num(&path["z"][k]));
    assert!(
        off < 0.01,
        "intruder at {i}, its path at t={t}: {}",
        path["x"][k]
    );
    // It crosses east (3 units/s from 4 s on): drawn further right at 15 s than at 6 s.
    let at = |when: &str| {
        let (s, _) = page_state(&html, &format!("t={when}&follow=0"), None);
        s["drawn"]["intruders"]["Intruder1"].clone()
    };
    let (early, later) = (at("6"), at("15"));
    assert!(
        num(&later["x"]) > -40.0 + 25.0,
        "the intruder at 15 s: {later}"
    );
    assert!(
        num(&later["px"]) > num(&early["px"]) + 10.0,
        "{early} then {later}"
    );

    // That follower: its avoidance state as recorded, a ring in that state's colour, and
    // its slot.
    let left = &state["positions"][slotted];
    assert_eq!(left["avoid"].as_str(), Some(row[ai].as_str()), "{left}");
    assert_eq!(
        left["avoid_ring_rgb"],
        colours["avoid"][row[ai].as_str()],
        "{left}"
    );
    let slot = &left["slot"];
    let (x, z): (f64, f64) = (row[sx].parse().unwrap(), row[sz].parse().unwrap());
    assert!(
        (num(&slot["x"]) - x).hypot(num(&slot["z"]) - z) < 0.01,
        "slot drawn at {slot}, recorded ({x}, {z})"
    );
    // The Rover follows its leader plainly: no slot, and no ring while the filter is idle.
    let (rh, rrows) = read_csv(&out.join("records/Rover.csv"));
    let (rti, rai) = (col(&rh, "time"), col(&rh, "avoid"));
    let rover_row = rrows
        .iter()
        .find(|r| (r[rti].parse::<f64>().unwrap() - t).abs() < 0.01)
        .unwrap();
    let rover = &state["positions"]["Rover"];
    assert!(rover.get("slot").is_none(), "{rover}");
    assert_eq!(rover["avoid"].as_str(), Some(rover_row[rai].as_str()));
    if rover_row[rai] == "none" {
        assert!(rover.get("avoid_ring_rgb").is_none(), "{rover}");
    }
}

/// A lockstep run with `[safety] scan = true`: the Leader drives straight up +z, its
/// follower behind it, past a rock to their right.
const SCAN_CONFIG: &str = r#"
[simulator]
lockstep = true
[safety]
scan = true
[run]
duration_s = 12
seed = 2
[scenario]
repeat = true
jitter = 0.0
[[scenario.segment]]
speed = 2.5
turn_rate_dps = 0.0
duration_s = 60.0
[[rover]]
name = "Leader"
[[rover]]
name = "Rover"
follows = "Leader"
[[obstacle]]
x = 7
z = 9
radius = 2
"#;

#[test]
fn replay_page_draws_the_scan_rays() {
    let dir = tempfile::tempdir().unwrap();
    let (out, _) = run_to_end(dir.path(), "scan.toml", SCAN_CONFIG);
    let (h, rows) = read_csv(&out.join("records/Rover.csv"));
    let (ti, xi, zi, hi, si) = (
        col(&h, "time"),
        col(&h, "follower_world_cs_x"),
        col(&h, "follower_world_cs_z"),
        col(&h, "follower_compass_heading"),
        col(&h, "scan"),
    );
    let ranges =
        |r: &Vec<String>| -> Vec<f64> { r[si].split(';').map(|x| x.parse().unwrap()).collect() };
    // A tick (on the replay's 0.1 s grid) on which a ray to the right hit the rock.
    let row = rows
        .iter()
        .filter(|r| !r[si].is_empty())
        .find(|r| ranges(r)[1] < 10.0 || ranges(r)[2] < 10.0)
        .expect("the rock was never on the Rover's right-hand rays");
    let t: f64 = format!("{:.1}", row[ti].parse::<f64>().unwrap())
        .parse()
        .unwrap();
    let row = rows
        .iter()
        .find(|r| (r[ti].parse::<f64>().unwrap() - t).abs() < 1e-6)
        .unwrap();
    let recorded = ranges(row);
    let (state, _) = page_state(&out.join("replay.html"), &format!("t={t}&follow=0"), None);
    let scan = &state["positions"]["Rover"]["scan"];
    let shown: Vec<f64> = scan["ranges"].as_array().unwrap().iter().map(num).collect();
    assert_eq!(shown.len(), 8, "{scan}");
    for (a, b) in shown.iter().zip(&recorded) {
        assert!(
            (a - b).abs() < 1e-3,
            "drawn {shown:?}, recorded {recorded:?}"
        );
    }
    // Each hit drawn where its ray from the recorded pose ends, in the hit colour, and the
    // right-hand one on the rock's edge.
    let (x, z, heading): (f64, f64, f64) = (
        row[xi].parse().unwrap(),
        row[zi].parse().unwrap(),
        row[hi].parse().unwrap(),
    );
    let hits = scan["hits"].as_array().unwrap();
    assert_eq!(
        hits.len(),
        recorded.iter().filter(|&&r| r < 10.0).count(),
        "{scan}"
    );
    let mut on_rock = 0;
    for hit in hits {
        let k = num(&hit["k"]);
        let a = (heading + 45.0 * k).to_radians();
        let r = recorded[k as usize];
        let (ex, ez) = (x + r * a.sin(), z + r * a.cos());
        assert!(
            (num(&hit["x"]) - ex).hypot(num(&hit["z"]) - ez) < 0.01,
            "ray {k} drawn to {hit}, recorded ({ex}, {ez})"
        );
        assert_eq!(hit["rgb"], state["colours"]["scan_hit"], "{hit}");
        if ((ex - 7.0).hypot(ez - 9.0) - 2.0).abs() < 0.05 {
            on_rock += 1;
        }
    }
    assert!(on_rock >= 1, "no hit on the rock's edge: {scan}");
    // A tick without a hit (once the rock is behind) draws none.
    let on_grid = |r: &Vec<String>| {
        let u = r[ti].parse::<f64>().unwrap() * 10.0;
        (u - u.round()).abs() < 1e-6
    };
    let clear = rows
        .iter()
        .filter(|r| r[ti].parse::<f64>().unwrap() > t + 1.0 && on_grid(r))
        .find(|r| ranges(r).iter().all(|&x| x == 10.0))
        .expect("the rock is never out of sight");
    let clear_t = format!("{:.1}", clear[ti].parse::<f64>().unwrap());
    let (later, _) = page_state(
        &out.join("replay.html"),
        &format!("t={clear_t}&follow=0"),
        None,
    );
    let later_scan = &later["positions"]["Rover"]["scan"];
    assert_eq!(
        later_scan["hits"].as_array().unwrap().len(),
        0,
        "{later_scan}"
    );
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

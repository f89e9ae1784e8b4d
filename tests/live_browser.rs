//! `convoy serve`'s live page in a real headless Chromium: a real `serve` with two convoys
//! started through the API (one driving, one e-stopped with a band it starts outside), the
//! page opened as a browser opens it (`/live?token=`, the cookie, the event stream), its
//! state read twice some time apart: the driving rovers moved, the held ones did not, and
//! every follower's colour (as drawn, read back from the canvas) is its band state in
//! `/status`. Also: the streams' bound, that they never hold up the API, and the gate.
//!
//! `CONVOY_UPDATE_SCREENSHOT=1 cargo test --test live_browser` also copies the screenshot
//! to docs/live.png, the one the README shows.
mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use common::serve::Serve;
use common::*;
use serde_json::{json, Value};

/// The page's colours of the band states (live.html's STATE_COLOURS).
const COLOURS: [(&str, &str); 3] = [
    ("in_band", "#2b9348"),
    ("too_far", "#f08c00"),
    ("too_close", "#d62839"),
];

/// Every follower's band state in `/status` (`ctl status NAME --json`).
fn bands(serve: &Serve, convoy: &str) -> Vec<(String, Option<String>)> {
    let (status, body) = serve.call("GET", &format!("/convoys/{convoy}"), None);
    assert_eq!(status, 200, "{body}");
    body["live"]["followers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            (
                f["rover"].as_str().unwrap().to_string(),
                f["band_state"].as_str().map(str::to_string),
            )
        })
        .collect()
}

/// Chromium headless with tests/replay_browser.rs's flags, driven over the DevTools
/// protocol on a pipe (`--remote-debugging-pipe`: fd 3 in, fd 4 out, each message ending
/// in a NUL): the page's stream never ends, so a one-shot `--dump-dom` reads the page
/// before its first event, and `--virtual-time-budget` waits on the open stream for ever.
struct Browser {
    child: Child,
    to: std::fs::File,
    from: std::sync::mpsc::Receiver<Value>,
    next_id: u64,
    session: String,
    _profile: tempfile::TempDir,
}

impl Browser {
    fn open(url: &str) -> Browser {
        use std::os::fd::AsRawFd;
        use std::os::unix::process::CommandExt;
        let profile = tempfile::tempdir().unwrap();
        let (their_in, to) = std::io::pipe().unwrap();
        let (from, their_out) = std::io::pipe().unwrap();
        let (fd_in, fd_out) = (their_in.as_raw_fd(), their_out.as_raw_fd());
        let mut cmd = headless_chromium(profile.path(), "the live page test");
        cmd.args(["--window-size=1280,800", "--remote-debugging-pipe"])
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        // SAFETY: fcntl and dup2 are async-signal-safe; they only put the two pipe ends on
        // the fds Chromium speaks the protocol on, by way of fds above both (either end
        // may itself be 3 or 4).
        unsafe {
            cmd.pre_exec(move || {
                let high_in = libc::fcntl(fd_in, libc::F_DUPFD, 10);
                let high_out = libc::fcntl(fd_out, libc::F_DUPFD, 10);
                if high_in < 0
                    || high_out < 0
                    || libc::dup2(high_in, 3) < 0
                    || libc::dup2(high_out, 4) < 0
                {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let child = cmd.spawn().unwrap();
        drop((their_in, their_out));
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut r = BufReader::new(from);
            loop {
                let mut msg = Vec::new();
                match r.read_until(0, &mut msg) {
                    Ok(0) | Err(_) => return,
                    Ok(_) => {}
                }
                msg.pop();
                if let Ok(v) = serde_json::from_slice::<Value>(&msg) {
                    if tx.send(v).is_err() {
                        return;
                    }
                }
            }
        });
        let mut b = Browser {
            child,
            to: std::fs::File::from(std::os::fd::OwnedFd::from(to)),
            from: rx,
            next_id: 0,
            session: String::new(),
            _profile: profile,
        };
        let target = b.call("Target.createTarget", json!({ "url": url }));
        let target = target["targetId"].as_str().unwrap().to_string();
        let attached = b.call(
            "Target.attachToTarget",
            json!({ "targetId": target, "flatten": true }),
        );
        b.session = attached["sessionId"].as_str().unwrap().to_string();
        b
    }

    /// One protocol call (to the page, once attached); its result.
    fn call(&mut self, method: &str, params: Value) -> Value {
        self.next_id += 1;
        let id = self.next_id;
        let mut msg = json!({ "id": id, "method": method, "params": params });
        if !self.session.is_empty() {
            msg["sessionId"] = json!(self.session);
        }
        let mut bytes = serde_json::to_vec(&msg).unwrap();
        bytes.push(0);
        self.to.write_all(&bytes).unwrap();
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let v = self
                .from
                .recv_timeout(left)
                .unwrap_or_else(|e| panic!("chromium did not answer {method}: {e}"));
            if v["id"] == id {
                assert!(v.get("error").is_none(), "{method}: {v}");
                return v["result"].clone();
            }
        }
    }

    fn eval(&mut self, expression: &str) -> Value {
        let r = self.call(
            "Runtime.evaluate",
            json!({ "expression": expression, "returnByValue": true }),
        );
        assert!(r.get("exceptionDetails").is_none(), "{expression}: {r}");
        r["result"]["value"].clone()
    }

    /// `#live-state` once the page has drawn more than `after` snapshots (waits up to 20 s).
    fn state(&mut self, after: u64) -> Value {
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            // Null until the page (after the cookie's redirect) is there.
            let text = self.eval(
                "(function () { var e = document.getElementById('live-state'); return e ? e.textContent : null; })()",
            );
            let state = text
                .as_str()
                .and_then(|t| serde_json::from_str::<Value>(t).ok());
            if let Some(state) = state.filter(|s| s["updates"].as_u64().unwrap_or(0) > after) {
                assert_eq!(state["connected"], true, "{state}");
                assert_eq!(state["errors"], json!([]), "{state}");
                return state;
            }
            let errors = self.eval(
                "(function () { var d = document.documentElement; return d ? d.getAttribute('data-errors') : null; })()",
            );
            assert!(errors.is_null(), "the page caught errors: {errors}");
            assert!(Instant::now() < deadline, "the page drew nothing: {text}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    fn screenshot(&mut self) -> Vec<u8> {
        use base64::Engine;
        let r = self.call("Page.captureScreenshot", json!({ "format": "png" }));
        base64::engine::general_purpose::STANDARD
            .decode(r["data"].as_str().unwrap())
            .unwrap()
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn colour_of(band: &str) -> &'static str {
    COLOURS.iter().find(|(b, _)| *b == band).unwrap().1
}

/// The page drew each follower of `convoy` in the colour of the band state `/status` gave
/// it both just before and just after the page was read (a follower whose state changed
/// in between is skipped); returns the states compared.
fn colours_match_status(
    state: &Value,
    convoy: &str,
    before: &[(String, Option<String>)],
    after: &[(String, Option<String>)],
) -> Vec<String> {
    let mut compared = Vec::new();
    for ((rover, b), (_, a)) in before.iter().zip(after) {
        let (Some(b), Some(a)) = (b, a) else { continue };
        if a != b {
            continue;
        }
        let drawn = &state["convoys"][convoy]["rovers"][rover];
        assert_eq!(drawn["band"], json!(b), "{convoy}/{rover}: {drawn}");
        assert_eq!(drawn["fill"], colour_of(b), "{convoy}/{rover}: {drawn}");
        // What is on the canvas at the rover's centre, not only what the script meant.
        assert_eq!(drawn["pixel"], colour_of(b), "{convoy}/{rover}: {drawn}");
        compared.push(b.clone());
    }
    compared
}

fn position(state: &Value, convoy: &str, rover: &str) -> (f64, f64) {
    let r = &state["convoys"][convoy]["rovers"][rover];
    (
        r["x"]
            .as_f64()
            .unwrap_or_else(|| panic!("{convoy}/{rover}: {r}")),
        r["z"].as_f64().unwrap(),
    )
}

/// A raw request; the status and the answer: up to its `Content-Length`, or for a stream
/// up to the end of its first event.
fn raw(stream: &mut (impl Read + Write), request: &str) -> (u16, String) {
    stream.write_all(request.as_bytes()).unwrap();
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    let done = |out: &[u8]| {
        let text = String::from_utf8_lossy(out);
        let Some(head_end) = text.find("\r\n\r\n") else {
            return false;
        };
        let length = text[..head_end]
            .lines()
            .find_map(|l| l.strip_prefix("Content-Length: "))
            .and_then(|n| n.trim().parse::<usize>().ok());
        match length {
            Some(n) => out.len() >= head_end + 4 + n,
            None => text
                .find("data: ")
                .is_some_and(|i| text[i..].contains("\n\n")),
        }
    };
    while let Ok(n) = stream.read(&mut buf) {
        if n == 0 {
            break;
        }
        out.extend_from_slice(&buf[..n]);
        if done(&out) {
            break;
        }
    }
    let text = String::from_utf8_lossy(&out).to_string();
    let status = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    (status, text)
}

fn unix(serve: &Serve) -> UnixStream {
    let s = UnixStream::connect(&serve.socket).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    s
}

fn tcp(serve: &Serve) -> TcpStream {
    let s = TcpStream::connect(&serve.tcp).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    s
}

#[test]
fn the_live_page_shows_the_convoys_moving_in_their_band_colours() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let serve = Serve::start(d, &[]);
    let yard = write(
        d,
        "yard.toml",
        &format!(
            // An intruder behind the start line, driving away from the convoy's path: the
            // convoy watches it (`[watch] intruders` is on by default) and the page draws it.
            "[simulator]\nbase_port = 0\ntime_scale = 2\n{}\n{}",
            chain_rovers(3, None),
            "[[intruder]]\nname = \"Intruder1\"\nx = -30.0\nz = -60.0\nheading_deg = 270.0\nspeed = 2.0\n"

        ),
    );
    // Its followers start about 14 apart, well inside 20: too close, and held there.
    let tight = write(
        d,
        "tight.toml",
        &format!(
            "[simulator]\nbase_port = 0\n[band]\ntoo_close = 20.0\ntoo_far = 30.0\n{}",
            chain_rovers(2, None)
        ),
    );
    for cfg in [&yard, &tight] {
        let (status, body) = serve.call(
            "POST",
            "/convoys",
            Some(json!({"config": cfg.to_str().unwrap()})),
        );
        assert_eq!(status, 201, "{body}");
    }
    let (status, body) = serve.call("POST", "/estop", Some(json!({"convoy": "tight"})));
    assert_eq!(status, 200, "{body}");

    let yard_rovers = ["Leader", "Rover", "Follower2", "Follower3"];
    let mut browser = Browser::open(&format!("http://{}/live?token={}", serve.tcp, serve.token));
    let mut compared = Vec::new();
    let mut states = Vec::new();
    let mut shots = Vec::new();
    for _ in 0..2 {
        let before = [bands(&serve, "yard"), bands(&serve, "tight")];
        let seen = states
            .last()
            .map_or(0, |s: &Value| s["updates"].as_u64().unwrap());
        let state = browser.state(seen);
        let after = [bands(&serve, "yard"), bands(&serve, "tight")];
        shots.push(browser.screenshot());
        for (i, convoy) in ["yard", "tight"].into_iter().enumerate() {
            compared.extend(colours_match_status(&state, convoy, &before[i], &after[i]));
        }
        assert_eq!(state["convoys"]["yard"]["estop"], false, "{state}");
        assert_eq!(state["convoys"]["tight"]["estop"], true, "{state}");
        let banner =
            browser.eval("document.querySelector('[data-convoy=tight] .banner').className");
        assert_eq!(banner, "banner on", "no e-stop banner on tight");
        for r in yard_rovers {
            position(&state, "yard", r);
        }
        // The watched rover: drawn in its colour, on `yard`'s map only.
        let drawn = &state["convoys"]["yard"]["watched"]["Intruder1"];
        assert_eq!(drawn["pixel"], "#ff6f00", "the intruder as drawn: {state}");
        assert_eq!(
            state["convoys"]["tight"]["watched"],
            json!({}),
            "tight watches nobody"
        );
        // Each follower's contacts and what the safety filter did, on the map's state and
        // in its row of the table.
        for (convoy, followers) in [
            ("yard", &yard_rovers[1..]),
            ("tight", &["Rover", "Follower2"][..]),
        ] {
            for r in followers {
                let drawn = &state["convoys"][convoy]["rovers"][*r];
                let avoid = drawn["avoid"]
                    .as_str()
                    .unwrap_or_else(|| panic!("{convoy}/{r}: {drawn}"));
                assert!(
                    ["none", "slowing", "steering", "stopped"].contains(&avoid),
                    "{convoy}/{r}: {drawn}"
                );
                let contacts = drawn["contacts"]
                    .as_u64()
                    .unwrap_or_else(|| panic!("{convoy}/{r}: {drawn}"));
                let row = browser.eval(&format!(
                    "(function () {{ var tr = document.querySelector('table[data-convoy-table={convoy}] tr[data-rover={r}]'); return tr ? [tr.cells[5].textContent, tr.cells[6].textContent] : null; }})()"
                ));
                let row: Vec<&str> = row
                    .as_array()
                    .unwrap_or_else(|| panic!("{convoy}/{r}: no row in the table"))
                    .iter()
                    .map(|c| c.as_str().unwrap())
                    .collect();
                // The table is drawn from the same snapshot as the map.
                assert_eq!(
                    row,
                    [contacts.to_string().as_str(), avoid],
                    "{convoy}/{r}: the table's contacts and avoid"
                );
            }
        }
        states.push(state);
        std::thread::sleep(Duration::from_millis(1500));
    }
    for r in yard_rovers {
        let (a, b) = (
            position(&states[0], "yard", r),
            position(&states[1], "yard", r),
        );
        let moved = (a.0 - b.0).hypot(a.1 - b.1);
        assert!(
            moved > 1.0,
            "yard/{r} moved {moved} units between the two reads"
        );
    }
    // The intruder drives west (2 u/s, time scale 2, 1.5 s wall apart): x falls, z stays.
    let at = |s: &Value| {
        let w = &s["convoys"]["yard"]["watched"]["Intruder1"];
        (w["x"].as_f64().unwrap(), w["z"].as_f64().unwrap())
    };
    let (a, b) = (at(&states[0]), at(&states[1]));
    assert!(
        a.0 - b.0 > 3.0 && (a.1 - b.1).abs() < 0.5 && (a.1 + 60.0).abs() < 0.5,
        "the watched intruder from {a:?} to {b:?}"
    );
    // The held followers stay where they are (the Leader of `tight` drives on).
    for r in ["Rover", "Follower2"] {
        let (a, b) = (
            position(&states[0], "tight", r),
            position(&states[1], "tight", r),
        );
        let moved = (a.0 - b.0).hypot(a.1 - b.1);
        assert!(moved < 0.3, "e-stopped tight/{r} moved {moved} units");
    }
    // Not a vacuous match: most followers compared, and both colours seen.
    assert!(compared.len() >= 6, "only {compared:?} compared");
    assert!(compared.iter().any(|s| s == "in_band"), "{compared:?}");
    assert!(compared.iter().any(|s| s == "too_close"), "{compared:?}");
    // Two screenshots, the rovers moved between them.
    for png in &shots {
        assert!(
            png.starts_with(b"\x89PNG") && png.len() > 20_000,
            "{} bytes",
            png.len()
        );
    }
    assert_ne!(shots[0], shots[1], "the two screenshots are the same");
    let shot = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("live.png");
    std::fs::write(&shot, &shots[1]).unwrap();
    if std::env::var_os("CONVOY_UPDATE_SCREENSHOT").is_some() {
        std::fs::copy(&shot, concat!(env!("CARGO_MANIFEST_DIR"), "/docs/live.png")).unwrap();
    }
    drop(browser);
    let log = std::fs::read_to_string(&serve.log).unwrap();
    assert!(
        !log.contains(&serve.token),
        "the token is in the log:\n{log}"
    );
}

#[test]
fn streams_are_bounded_never_hold_up_the_api_and_end_with_their_client() {
    let dir = tempfile::tempdir().unwrap();
    let serve = Serve::start(dir.path(), &[]);
    let events = "GET /live/events HTTP/1.1\r\nHost: localhost\r\n\r\n";
    let mut open: Vec<UnixStream> = (0..8)
        .map(|i| {
            let mut s = unix(&serve);
            let (status, text) = raw(&mut s, events);
            assert_eq!(status, 200, "stream {i}: {text}");
            assert!(text.contains("text/event-stream"), "{text}");
            assert!(text.contains("data: {\"seq\":1"), "{text}");
            s
        })
        .collect();
    // One more is refused at once, with a message.
    let (status, text) = raw(&mut unix(&serve), events);
    assert_eq!(status, 503, "{text}");
    assert!(text.contains("live views are open"), "{text}");
    // The control routes answer while the eight streams run.
    let asked = Instant::now();
    let (status, body) = serve.call("GET", "/convoys", None);
    assert_eq!((status, body), (200, json!({"convoys": []})));
    assert!(
        asked.elapsed() < Duration::from_secs(1),
        "{:?}",
        asked.elapsed()
    );
    // A stream whose client went frees its place: a new one is let in soon after.
    drop(open.pop());
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let (status, text) = raw(&mut unix(&serve), events);
        if status == 200 {
            break;
        }
        assert_eq!(status, 503, "{text}");
        assert!(
            Instant::now() < deadline,
            "the closed stream's place was never freed"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn the_tcp_live_view_takes_the_token_once_then_its_cookie() {
    let dir = tempfile::tempdir().unwrap();
    let serve = Serve::start(dir.path(), &[]);
    let host = format!("Host: {}\r\n", serve.tcp);
    let get = |path: &str, extra: &str| {
        raw(
            &mut tcp(&serve),
            &format!("GET {path} HTTP/1.1\r\n{host}{extra}Connection: close\r\n\r\n"),
        )
    };
    let (status, text) = get("/live", "");
    assert_eq!(status, 401, "{text}");
    assert!(text.contains("open /live?token=TOKEN once"), "{text}");
    let (status, _) = get("/live/events", "");
    assert_eq!(status, 401);
    let (status, text) = get("/live?token=nope", "");
    assert_eq!(status, 401, "{text}");
    // A page that rebinds its name to 127.0.0.1 sends its own Host: refused.
    let (status, text) = raw(
        &mut tcp(&serve),
        &format!(
            "GET /live?token={} HTTP/1.1\r\nHost: evil.example\r\nConnection: close\r\n\r\n",
            serve.token
        ),
    );
    assert_eq!(status, 403, "{text}");

    let (status, text) = get(&format!("/live?token={}", serve.token), "");
    assert_eq!(status, 303, "{text}");
    assert!(text.contains("Location: /live\r\n"), "{text}");
    let cookie = text
        .lines()
        .find_map(|l| l.strip_prefix("Set-Cookie: "))
        .unwrap_or_else(|| panic!("no cookie: {text}"));
    assert!(
        cookie.contains("HttpOnly") && cookie.contains("SameSite=Strict"),
        "{cookie}"
    );
    let pair = cookie.split(';').next().unwrap();
    assert!(!pair.contains(&serve.token), "the cookie is the token");
    let (status, text) = get("/live", &format!("Cookie: {pair}\r\n"));
    assert_eq!(status, 200, "{text}");
    assert!(text.contains("new EventSource('/live/events')"), "{text}");
    let (status, text) = get("/live/events", &format!("Cookie: {pair}\r\n"));
    assert_eq!(status, 200, "{text}");
    assert!(text.contains("data: {"), "{text}");
    // The cookie opens the live view only, never the control routes.
    let (status, text) = get("/convoys", &format!("Cookie: {pair}\r\n"));
    assert_eq!(status, 401, "{text}");
    let (status, text) = get(
        "/live/snapshot",
        &format!("Authorization: Bearer {}\r\n", serve.token),
    );
    assert_eq!(status, 200, "{text}");
    assert!(text.contains("\"convoys\":[]"), "{text}");
}

/// The page's table row of `rover` in `convoy`: its leader and role cells, if it has a row.
fn table_row(browser: &mut Browser, convoy: &str, rover: &str) -> Option<(String, String)> {
    let row = browser.eval(&format!(
        "(function () {{ var tr = document.querySelector('table[data-convoy-table={convoy}] tr[data-rover={rover}]'); return tr ? [tr.cells[1].textContent, tr.cells[2].textContent] : null; }})()"
    ));
    let cells = row.as_array()?;
    Some((
        cells[0].as_str()?.to_string(),
        cells[1].as_str()?.to_string(),
    ))
}

/// Waits (up to 20 s) until the page shows `rover` of `convoy` following `leader` in
/// `role`, on its map's state and in its table, and returns what it showed.
fn page_shows(
    browser: &mut Browser,
    convoy: &str,
    rover: &str,
    leader: Option<&str>,
    role: &str,
    row: Option<(&str, &str)>,
) {
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut updates = 0;
    loop {
        let state = browser.state(updates);
        updates = state["updates"].as_u64().unwrap();
        let drawn = &state["convoys"][convoy]["rovers"][rover];
        let shown = table_row(browser, convoy, rover);
        let want_row = row.map(|(l, r)| (l.to_string(), r.to_string()));
        if drawn["leader"].as_str() == leader && drawn["role"] == role && shown == want_row {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "{convoy}/{rover}: drawn {drawn}, table row {shown:?}; wanted {leader:?} {role} {want_row:?}"
        );
    }
}

#[test]
fn the_live_page_follows_a_join_and_a_leave() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let serve = Serve::start(d, &[]);
    let cfg = write(
        d,
        "jl.toml",
        "[simulator]\nbase_port = 0\ntime_scale = 2\n\
         [[rover]]\nname = \"Leader\"\n\
         [[rover]]\nname = \"Rover\"\nfollows = \"Leader\"\n\
         [[rover]]\nname = \"Follower2\"\nfollows = \"Rover\"\n\
         [[rover]]\nname = \"Spare1\"\nstandby = true\n",
    );
    let (status, body) = serve.call(
        "POST",
        "/convoys",
        Some(json!({"config": cfg.to_str().unwrap()})),
    );
    assert_eq!(status, 201, "{body}");
    let mut browser = Browser::open(&format!("http://{}/live?token={}", serve.tcp, serve.token));
    // Parked, driven by nobody (no pose of it on the board): not drawn, not in the table.
    page_shows(
        &mut browser,
        "jl",
        "Follower2",
        Some("Rover"),
        "following",
        Some(("Rover", "following")),
    );
    let state = browser.state(0);
    assert!(
        state["convoys"]["jl"]["rovers"]["Spare1"].is_null(),
        "{state}"
    );
    assert_eq!(table_row(&mut browser, "jl", "Spare1"), None);
    let (status, body) = serve.call("POST", "/convoys/jl/join", Some(json!({"rover": "Spare1"})));
    assert_eq!(status, 200, "{body}");
    page_shows(
        &mut browser,
        "jl",
        "Spare1",
        Some("Follower2"),
        "joining",
        Some(("Follower2", "joining (gap mode)")),
    );
    // Rover leaves: Follower2's row shows the Leader it re-linked to, Rover's row its pull-out.
    let (status, body) = serve.call("POST", "/convoys/jl/leave", Some(json!({"rover": "Rover"})));
    assert_eq!(status, 200, "{body}");
    page_shows(
        &mut browser,
        "jl",
        "Follower2",
        Some("Leader"),
        "relinked",
        Some(("Leader", "re-linked")),
    );
    page_shows(
        &mut browser,
        "jl",
        "Rover",
        Some("Leader"),
        "leaving",
        Some(("Leader", "leaving")),
    );
}

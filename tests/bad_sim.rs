//! Bad input from the simulator's side: a proxy on Rover's channel mixes garbage, replies for
//! the wrong instance, replies without `;`, NaN and infinite numbers and a 1 MB line without
//! a newline into the real replies, and swallows some replies altogether. The daemon must log
//! each with the rover's name, skip the tick safely, count it, and never panic.
mod common;

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use common::proxy::{proxied_chain, Tamper};
use common::*;

/// What the proxy does to every eighth GPS reply of Rover, in turn. Spaced so that no more
/// than three land in any second: the link logs a burst of five per second, and this test
/// wants every kind in the log.
const MISCHIEF: [&str; 7] = [
    "garbage",
    "wrong instance",
    "no semicolon",
    "NaN",
    "infinite",
    "1 MB line",
    "no reply",
];

fn tamper(done: Arc<AtomicUsize>) -> Tamper {
    let mut gps_replies = 0usize;
    Box::new(move |line: &[u8]| {
        let text = String::from_utf8_lossy(line);
        // Rover's GPS reply has two values, its compass reply one.
        let is_gps = text.starts_with("Rover,") && text.matches(',').count() == 2;
        if !is_gps {
            return line.to_vec();
        }
        gps_replies += 1;
        if !gps_replies.is_multiple_of(8) {
            return line.to_vec();
        }
        let k = done.fetch_add(1, Ordering::SeqCst);
        let mut out: Vec<u8> = match MISCHIEF[k % MISCHIEF.len()] {
            "garbage" => b"\x00\xff\xfe Rover\x07,,;;\n".to_vec(),
            "wrong instance" => b"Follower2,1.5,2.5;\n".to_vec(),
            "no semicolon" => b"Rover,1.5,2.5\n".to_vec(),
            "NaN" => b"Rover,NaN,2.5;\n".to_vec(),
            "infinite" => b"Rover,1.5,inf;\n".to_vec(),
            // The real reply that follows becomes the end of this line, so it is lost too.
            "1 MB line" => vec![b'x'; 1 << 20],
            _ => return Vec::new(),
        };
        out.extend_from_slice(line);
        out
    })
}

#[test]
fn bad_replies_are_logged_counted_and_survived() {
    let dir = tempfile::tempdir().unwrap();
    let sim_cfg = write(
        dir.path(),
        "sim.toml",
        &format!(
            "[simulator]\nbase_port = 0\ntime_scale = 2\n{}",
            chain_rovers(2, None)
        ),
    );
    let log = dir.path().join("commands.csv");
    let sim = SimProcess::start(&sim_cfg, &["--command-log", log.to_str().unwrap()]);
    let done = Arc::new(AtomicUsize::new(0));
    let (_proxy, rovers) = proxied_chain(&sim, "Rover", 2, Some(tamper(Arc::clone(&done))));
    let run_cfg = write(
        dir.path(),
        "run.toml",
        &format!(
            "[simulator]\nmode = \"external\"\ntime_scale = 2\n[daemon]\nio_timeout_ms = 200\n[run]\nduration_s = 0\n{rovers}",
        ),
    );
    let out = dir.path().join("out");
    let stderr_path = dir.path().join("daemon.log");
    let mut run = spawn_run_logged(&run_cfg, &out, &stderr_path);
    // Every kind of mischief, then a few good ticks.
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    while done.load(Ordering::SeqCst) < MISCHIEF.len() {
        assert!(
            std::time::Instant::now() < deadline,
            "the daemon stopped asking"
        );
        assert!(run.try_wait().unwrap().is_none(), "the daemon died");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(500));
    sigterm(run.id());
    let status = wait_exit(&mut run, Duration::from_secs(5));
    let stderr = std::fs::read_to_string(&stderr_path).unwrap();
    if std::env::var_os("SHOW_LOG").is_some() {
        eprintln!("{stderr}");
    }
    assert_eq!(status.code(), Some(0), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");

    // Each kind is logged, naming the rover.
    let about_rover: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("rover=Rover") || l.contains("rover=\"Rover\""))
        .collect();
    for needle in [
        "line is not valid UTF-8",
        "a reply for another instance",
        "reply does not end with ';'",
        "non-finite number \"NaN\"",
        "non-finite number \"inf\"",
        "line exceeds 4096 bytes",
        "no reply from",
    ] {
        assert!(
            about_rover.iter().any(|l| l.contains(needle)),
            "no log line about Rover with {needle:?}:\n{stderr}"
        );
    }
    // Counted.
    let (h, rows) = read_csv(&out.join("summary.csv"));
    let get = |rover: &str, c: &str| -> u64 {
        let r = rows.iter().find(|r| r[col(&h, "rover")] == rover).unwrap();
        r[col(&h, c)].parse().unwrap()
    };
    assert!(get("Rover", "bad_replies") >= 6, "{rows:?}");
    assert!(get("Rover", "timeouts") >= 2, "{rows:?}");
    assert!(get("Rover", "watchdog_stops") >= 2, "{rows:?}");
    assert_eq!(get("Follower2", "bad_replies"), 0);
    // The lost ticks were skipped safely: recorded as stops, commanded (0, 0).
    let (h, rows) = read_csv(&out.join("records/Rover.csv"));
    let w = col(&h, "watchdog");
    let unread = rows.iter().filter(|r| r[w] == "follower_unread").count();
    assert!(unread >= 2, "{unread} follower_unread rows");
    let last = &last_commands(&log, &["Rover"])[0];
    assert!(last.is_stop(), "SIGTERM's stop: {last:?}");
    // The ticks that lost their reply were stopped at the simulator too, and control went
    // on after them: Rover was driven after the last mischief.
    let cmds = commands(&log);
    let rover: Vec<&Cmd> = cmds.iter().filter(|c| c.rover == "Rover").collect();
    let stops_before_the_end = rover[..rover.len() - 1]
        .iter()
        .filter(|c| c.is_stop())
        .count();
    assert!(stops_before_the_end >= 2, "{stops_before_the_end} stops");
    assert!(!rover[rover.len() - 2].is_stop() || !rover[rover.len() - 3].is_stop());
}

//! Logs: human-readable by default, one JSON object per line with `--log-json`, level from RUST_LOG.
mod common;

use common::*;

fn run_logs(extra: &[&str], rust_log: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(
        dir.path(),
        "pair.toml",
        "[simulator]\nbase_port = 0\n[run]\nduration_s = 1\n",
    );
    let out = convoy()
        .env("RUST_LOG", rust_log)
        .arg("run")
        .arg(&cfg)
        .args(["--lockstep", "--out"])
        .arg(dir.path().join("out"))
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stderr).to_string()
}

#[test]
fn log_json_writes_one_object_per_line() {
    let text = run_logs(&["--log-json"], "info");
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines.len() >= 2, "{text}");
    for l in &lines {
        let v: serde_json::Value =
            serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}"));
        assert_eq!(v["level"], "INFO", "{l}");
        assert!(v["fields"]["message"].is_string(), "{l}");
    }
    assert!(text.contains("convoy running"), "{text}");
}

#[test]
fn plain_logs_by_default_and_the_level_comes_from_rust_log() {
    let text = run_logs(&[], "info");
    assert!(
        text.contains(" INFO ") && text.contains("convoy running"),
        "{text}"
    );
    assert!(!text.trim_start().starts_with('{'), "{text}");
    assert_eq!(run_logs(&["--log-json"], "error"), "");
}

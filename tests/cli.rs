//! Exit codes and messages of the command line: 0 success, 2 bad input, 1 runtime failure.
mod common;

use common::*;

#[test]
fn shipped_configs_check() {
    for (cfg, law) in [
        ("config/convoy.toml", "law: predictive"),
        ("config/pair.toml", "law: predictive"),
        ("config/seed-pair.toml", "law: seed"),
    ] {
        let out = convoy().args(["check", cfg]).output().unwrap();
        assert!(
            out.status.success(),
            "{cfg}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains("Rover follows Leader"), "{text}");
        assert!(text.contains(law), "{cfg}: {text}");
    }
    let out = convoy()
        .args(["check", "config/convoy.toml"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("Follower4 follows Follower3"), "{text}");
}

#[test]
fn bad_config_exits_two_naming_file_key_and_value() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "bad.toml", "[band]\ntoo_close = 16\n");
    for sub in ["check", "run", "sim"] {
        let out = convoy().arg(sub).arg(&p).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{sub}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("bad.toml: band.too_close = 16: must be less than band.too_far (15)"),
            "{sub}: {err}"
        );
    }
}

#[test]
fn missing_file_and_bad_flags_exit_two() {
    let out = convoy()
        .args(["check", "/nonexistent/x.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("/nonexistent/x.toml: cannot read the file")
    );
    let out = convoy()
        .args(["run", "config/pair.toml", "--time-scale", "0"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--time-scale 0"));
    let out = convoy().args(["run", "--bogus"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn unreachable_simulator_is_a_runtime_failure() {
    let dir = tempfile::tempdir().unwrap();
    // A port nothing listens on, outside the ephemeral range so that no other test's
    // simulator (bound to port 0) can be listening there by the time we connect.
    let port = free_ports(1)[0];
    let p = write(
        dir.path(),
        "ext.toml",
        &format!("[simulator]\nmode = \"external\"\n[[rover]]\nname = \"Leader\"\nport = {port}\n[[rover]]\nname = \"Rover\"\nfollows = \"Leader\"\nport = {}\n", port),
    );
    // Two rovers on one port needs shared_port; this must be a config error first.
    let out = convoy().arg("run").arg(&p).output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let p = write(
        dir.path(),
        "ext2.toml",
        &format!("[simulator]\nmode = \"external\"\nshared_port = true\nbase_port = {port}\n[convoy]\nfollowers = 1\n"),
    );
    let out = convoy()
        .arg("run")
        .arg(&p)
        .arg("--out")
        .arg(dir.path().join("o"))
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot connect"));
}

//! The config corpus: every invalid config under tests/fixtures/configs/invalid/ makes the real
//! `convoy check` exit 2 with exactly the message in its `.expected` sibling.
mod common;

use std::path::Path;

use common::*;

#[test]
fn every_invalid_config_gets_its_exact_message() {
    let dir = Path::new("tests/fixtures/configs/invalid");
    let mut configs: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    configs.sort();
    assert!(configs.len() >= 30, "only {} configs", configs.len());
    let mut failures = Vec::new();
    for config in &configs {
        let expected_path = config.with_extension("expected");
        let expected = std::fs::read_to_string(&expected_path)
            .unwrap_or_else(|e| panic!("{}: {e}", expected_path.display()))
            .replace("{file}", &config.display().to_string());
        let out = convoy().arg("check").arg(config).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        if out.status.code() != Some(2) || stderr != expected {
            failures.push(format!(
                "{}: exit {:?}\n  expected: {expected}  got:      {stderr}",
                config.display(),
                out.status.code()
            ));
        }
        // Every message names the file it is about.
        assert!(stderr.starts_with(&format!("error: {}: ", config.display())));
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

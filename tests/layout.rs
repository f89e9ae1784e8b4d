//! The top level of the repository is what the design asks for: `Cargo.toml`, `src`,
//! `config`, `tests`, `docs`, `README.md`, and beside them only `Cargo.lock`, `.ci/`,
//! `benches/` and dotfiles (`target/` is the build's, ignored by git). A tool that drops a
//! directory of its own there (proptest's `proptest-regressions/` did) fails this test.
use std::path::Path;

const ALLOWED: [&str; 9] = [
    "Cargo.toml",
    "Cargo.lock",
    "README.md",
    "src",
    "config",
    "tests",
    "docs",
    "benches",
    "target",
];

#[test]
fn the_top_level_holds_only_what_the_design_asks_for() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut strays = Vec::new();
    for entry in std::fs::read_dir(root).expect("the package root can be listed") {
        let name = entry.expect("a directory entry").file_name();
        let name = name.to_string_lossy().into_owned();
        if !name.starts_with('.') && !ALLOWED.contains(&name.as_str()) {
            strays.push(name);
        }
    }
    strays.sort();
    assert!(
        strays.is_empty(),
        "not allowed at the top level: {strays:?}"
    );
}

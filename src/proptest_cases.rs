//! Property-test settings shared by the crate's unit tests: how many cases each runs, and
//! where a failing case's seed is kept so that every later run tries it first. Proptest's
//! default keeps them in a `proptest-regressions/` directory at the top of the repository,
//! which the layout has no room for; they live under `tests/fixtures/proptest/` instead, one
//! file per source file, checked in.
use proptest::test_runner::{Config, FileFailurePersistence};

/// `cases` cases, failures kept in `file` (a path from the package root, where `cargo
/// test` runs the unit tests).
pub(crate) fn cases(cases: u32, file: &'static str) -> Config {
    Config {
        cases,
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct(file))),
        ..Config::default()
    }
}

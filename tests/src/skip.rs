//! A test that cannot run on this machine (no root for namespaces, no `openssl`, no core or
//! `gdb`) says so where `cargo test` shows it, and under CI fails instead.

use std::io::Write as _;

/// Whether this run is CI's (`CI` set, as `.ci/run` and CI services do): root, with every tool
/// `.ci/run` installs, so nothing may skip.
pub fn under_ci() -> bool {
    std::env::var_os("CI").is_some()
}

/// Says that `test` does nothing here because of `why`. Under CI it panics instead, naming what
/// was missing: a skip there is a failure, never a silent `ok`. Elsewhere it writes
/// `SKIPPED <test>: <why>` straight to the process's stderr: libtest captures only the print
/// macros, so the line shows in `cargo test`'s output although the test passes (an
/// `eprintln!` would be hidden with the rest of a passing test's output).
pub fn skip(test: &str, why: &str) {
    assert!(!under_ci(), "{test} cannot run under CI: {why}");
    let _ = writeln!(std::io::stderr().lock(), "SKIPPED {test}: {why}");
}

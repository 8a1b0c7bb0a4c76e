//! CI must not hide a skipped test (issue 13): a test that cannot run says so in `cargo test`'s
//! output (not only with `--nocapture`), and fails under CI naming what was missing. Checked on
//! this test executable run again as a child, as `cargo test` runs it.

use std::process::Command;

/// Not a test by itself: run by the test below in a child process, it skips.
#[test]
#[ignore = "run in a child process by a_skip_is_visible_and_fails_under_ci"]
fn child_that_cannot_run() {
    if std::env::var_os("OMNI_SKIP_CHILD").is_none() {
        return;
    }
    omni_tests::skip("child_that_cannot_run", "needs a unicorn (apt-get install unicorn)");
}

fn run_child(ci: bool) -> (bool, String) {
    let exe = std::env::current_exe().expect("the test executable");
    let mut cmd = Command::new(exe);
    // As `cargo test` runs it: output captured, no --nocapture.
    cmd.args(["child_that_cannot_run", "--exact", "--ignored", "--test-threads=1"])
        .env("OMNI_SKIP_CHILD", "1");
    if ci {
        cmd.env("CI", "true");
    } else {
        cmd.env_remove("CI");
    }
    let out = cmd.output().expect("run the child");
    let text =
        format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    (out.status.success(), text)
}

#[test]
fn a_skip_is_visible_and_fails_under_ci() {
    let (ok, text) = run_child(false);
    assert!(ok, "outside CI a skip passes:\n{text}");
    assert!(
        text.contains("SKIPPED child_that_cannot_run: needs a unicorn (apt-get install unicorn)"),
        "the reason is not in the output:\n{text}"
    );
    let (ok, text) = run_child(true);
    assert!(!ok, "under CI a skip must fail:\n{text}");
    assert!(
        text.contains("child_that_cannot_run cannot run under CI: needs a unicorn"),
        "the failure does not name what was missing:\n{text}"
    );
}

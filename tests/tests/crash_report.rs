//! A child that crashes leaves its evidence in the test output: the signal, and the
//! backtrace of its core dump (issue 19). The crasher is a shell that sends itself SIGSEGV.

use std::process::Command;
use std::time::Duration;

use omni_tests::{crash, spawn_command, workspace};

#[test]
fn a_crashed_child_is_reported_with_the_backtrace_of_its_core() {
    let mut cmd = Command::new("sh");
    cmd.args(["-c", "kill -SEGV $$"]);
    let mut crasher = spawn_command("crasher", cmd, &[]);
    let status = crasher.wait_exit(Duration::from_secs(10)).expect("the crasher exits");
    let report = crash::report("crasher", crasher.pid(), &status, "/bin/sh".as_ref(), &workspace())
        .expect("a death by SIGSEGV is a crash");
    eprintln!("{report}");
    assert!(report.contains("died of SIGSEGV"), "{report}");
    let found = report.contains("core: ") && report.contains("#0");
    if !found {
        // Cores need `ulimit -c` above 0, a core_pattern we can follow, and gdb: `.ci/run` sets
        // all three, so under CI a missing backtrace is a failure; elsewhere say it plainly.
        omni_tests::skip(
            "the backtrace part of a_crashed_child_is_reported_with_the_backtrace_of_its_core",
            &format!("no core or no gdb here (CI must leave a core backtrace):\n{report}"),
        );
    }
}

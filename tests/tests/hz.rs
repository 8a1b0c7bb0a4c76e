//! `omni hz` with several keys at once against a live simulator: one line per key each
//! report, every key's rate measured.

use std::time::Duration;

use omni_tests::{Stack, run};

#[test]
fn hz_reports_one_line_per_key_for_several_keys() {
    let mut stack = Stack::new("hz");
    stack.node("simulator", &[]);
    let mut args = vec!["hz", "wheels", "state/bridge", "nothing/here", "--window", "2"];
    args.extend(["--duration", "3"]);
    let common = stack.common_args();
    args.extend(common.iter().map(String::as_str));
    let (code, out, err) = run(&args, Duration::from_secs(30));
    assert_eq!(code, Some(0), "{err}");
    let robot = &stack.robot;
    let lines: Vec<&str> = out.lines().collect();
    for key in ["state/wheels", "state/bridge"] {
        let prefix = format!("omni/{robot}/{key}: ");
        let line = lines
            .iter()
            .find(|l| l.starts_with(&format!("{prefix}average rate")))
            .unwrap_or_else(|| panic!("no rate line for {key}:\n{out}"));
        assert!(line.contains(" Hz"), "{line}");
        // One line per key per report (each second), none merged.
        let n = lines.iter().filter(|l| l.starts_with(&prefix)).count();
        assert!((2..=5).contains(&n), "{n} lines for {key}:\n{out}");
    }
    let nothing = format!("omni/{robot}/nothing/here: no samples yet");
    assert!(lines.contains(&nothing.as_str()), "a key with no samples gets its line too:\n{out}");
    assert!(err.contains("subscribed to") && err.matches("subscribed to").count() == 3, "{err}");
}

//! Flags that mean one thing (issue 12): `--robot` is a robot name in every command (a file is
//! `--robot-config`), the router's endpoint is `--connect` everywhere (no `--endpoint`), and
//! `--window` is seconds in both `omni topics` and `omni hz`. Read off every command's `--help`.

use std::process::Command;

/// Every subcommand, nested ones too.
const COMMANDS: &[&[&str]] = &[
    &["demo"],
    &["launch"],
    &["simulate"],
    &["planner"],
    &["controller"],
    &["estimator"],
    &["simulator"],
    &["motor-bridge"],
    &["router"],
    &["drive"],
    &["estop"],
    &["teleop"],
    &["megapi-emulator"],
    &["topics"],
    &["echo"],
    &["hz"],
    &["record"],
    &["replay"],
    &["info"],
    &["plot"],
    &["calibrate", "wheels"],
    &["calibrate", "geometry"],
    &["calibrate", "sweep"],
];

fn help(command: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_omni"))
        .args(command)
        .arg("--help")
        .output()
        .expect("runs omni");
    assert!(out.status.success(), "omni {command:?} --help");
    String::from_utf8(out.stdout).expect("utf-8 help")
}

/// The help line of `flag` (e.g. `--robot <ROBOT>  Robot name ...`), if the command has it.
fn flag_line<'a>(help: &'a str, flag: &str) -> Option<&'a str> {
    help.lines().map(str::trim_start).find(|l| {
        l.split([',', ' ']).any(|w| w == flag) && (l.starts_with("--") || l.starts_with('-'))
    })
}

#[test]
fn robot_is_a_name_and_connect_is_the_endpoint_in_every_command() {
    let mut with_robot = 0;
    for command in COMMANDS {
        let help = help(command);
        assert!(!help.contains("--endpoint"), "omni {command:?} still has --endpoint:\n{help}");
        if let Some(line) = flag_line(&help, "--robot") {
            with_robot += 1;
            assert!(!line.contains("FILE") && !line.contains("PATH"), "omni {command:?}: {line}");
        }
        if let Some(line) = flag_line(&help, "--robot-config") {
            assert!(line.contains("<FILE>"), "omni {command:?}: {line}");
        }
    }
    assert!(with_robot >= 15, "most commands take --robot: {with_robot}");
    for command in [&["demo"][..], &["launch"], &["drive"], &["teleop"], &["replay"], &["hz"]] {
        assert!(flag_line(&help(command), "--connect").is_some(), "omni {command:?} --connect");
    }
    let simulate = help(&["simulate"]);
    assert!(flag_line(&simulate, "--robot-config").is_some(), "{simulate}");
}

#[test]
fn window_is_seconds_in_topics_and_hz() {
    for command in ["topics", "hz"] {
        let help = help(&[command]);
        let line = flag_line(&help, "--window").unwrap_or_else(|| panic!("{command}: {help}"));
        assert!(line.starts_with("-w, --window <S>"), "omni {command}: {line}");
        assert!(line.contains("seconds"), "omni {command}: {line}");
    }
}

//! The key expressions' tests: round trips, parsing, aliases and command-line key arguments.

use super::*;

#[test]
fn key_round_trip_for_every_topic() {
    let robot = RobotName::new("rb5-01").unwrap();
    let teleop = SourceName::new("teleop").unwrap();
    for topic in Topic::ALL {
        let key = robot.key(topic);
        let text = key.to_string();
        assert!(text.starts_with("omni/rb5-01/"));
        assert_eq!(text.parse::<Key>().unwrap(), key);
        assert_eq!(key.is_pattern(), topic.per_source());
        let key = robot.source_key(topic, &teleop);
        assert_eq!(key.to_string().parse::<Key>().unwrap().to_string(), key.to_string());
    }
    assert_eq!(robot.key(Topic::CmdTwist).to_string(), "omni/rb5-01/cmd/twist/*");
    let key = robot.source_key(Topic::CmdTwist, &teleop);
    assert_eq!(key.to_string(), "omni/rb5-01/cmd/twist/teleop");
    assert_eq!("omni/rb5-01/cmd/twist/teleop".parse::<Key>().unwrap(), key);
    assert_eq!(robot.key(Topic::CmdEStopRelease).to_string(), "omni/rb5-01/cmd/estop_release");
}

#[test]
fn a_twist_key_names_its_source() {
    let err = "omni/r/cmd/twist".parse::<Key>().unwrap_err().to_string();
    assert!(err.contains("cmd/twist/teleop"), "{err}");
    assert!("omni/r/cmd/twist/a b".parse::<Key>().is_err());
    assert!(SourceName::new("tele/op").is_err());
    assert!("omni/r/cmd/estop/teleop".parse::<Key>().is_err());
}

#[test]
fn robot_names_follow_key_expression_rules() {
    for bad in ["", "a/b", "a*", "$x", "a#", "what?", "two words", "**"] {
        let err = RobotName::new(bad).unwrap_err();
        assert!(err.to_string().contains("robot name"), "{bad:?}: {err}");
    }
    assert!(RobotName::new(&"x".repeat(65)).is_err());
    assert!(RobotName::new("robot_2").is_ok());
}

#[test]
fn bad_keys_are_clear_errors() {
    assert_eq!(
        "ros/robot/cmd/twist".parse::<Key>().unwrap_err(),
        KeyError::NotOmni("ros/robot/cmd/twist".into())
    );
    let err = "omni/robot/cmd/twst".parse::<Key>().unwrap_err().to_string();
    assert!(err.contains("unknown topic \"cmd/twst\""), "{err}");
    assert!(err.contains("cmd/twist"), "{err}");
    assert!("omni//cmd/twist".parse::<Key>().is_err());
}

#[test]
fn alive_keys() {
    let robot = RobotName::default();
    assert_eq!(robot.alive_key("controller").unwrap(), "omni/robot/alive/controller");
    assert!(robot.alive_key("a/b").is_err());
    assert_eq!(robot.alive_pattern(), "omni/robot/alive/*");
}

#[test]
fn command_line_keys() {
    let r = RobotName::new("rb5").unwrap();
    let one = RobotScope::One(&r);
    assert_eq!(key_arg("pose", one).unwrap(), "omni/rb5/state/pose");
    assert_eq!(key_arg("state/wheels", one).unwrap(), "omni/rb5/state/wheels");
    assert_eq!(key_arg("**", one).unwrap(), "omni/rb5/**");
    assert_eq!(key_arg("omni/*/cmd/twist", one).unwrap(), "omni/*/cmd/twist");
    assert_eq!(key_arg("/demo/x", one).unwrap(), "demo/x");
    assert_eq!(key_arg("twist", RobotScope::Any).unwrap(), "omni/*/cmd/twist/*");
    assert_eq!(key_arg("bridge", one).unwrap(), "omni/rb5/state/bridge");
    assert_eq!(key_arg("landmarks", one).unwrap(), "omni/rb5/sense/landmarks");
    assert_eq!(key_arg("map", one).unwrap(), "omni/rb5/state/map");
    assert_eq!(key_arg("state/pose", RobotScope::Any).unwrap(), "omni/*/state/pose");
    let err = key_arg("poze", one).unwrap_err().to_string();
    assert!(err.contains("poze") && err.contains("pose") && err.contains("omni/rb5/**"), "{err}");
    for (alias, topic) in ALIASES {
        assert_eq!(Topic::from_alias(alias), Some(topic));
    }
}

#[test]
fn param_changes_have_their_own_key() {
    let robot = RobotName::new("rb5-01").unwrap();
    assert_eq!(robot.key(Topic::LogParam).to_string(), "omni/rb5-01/log/param");
    let key = "omni/rb5-01/log/param".parse::<Key>().unwrap();
    assert_eq!(key, Key { robot: robot.clone(), topic: Topic::LogParam, source: None });
    assert!(!Topic::LogParam.per_source());
    assert_eq!(Topic::parse("log/param"), Some(Topic::LogParam));
    assert_eq!(key_arg("param", RobotScope::One(&robot)).unwrap(), "omni/rb5-01/log/param");
    assert!("omni/rb5-01/log/param/controller".parse::<Key>().is_err());
}

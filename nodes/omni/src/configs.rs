//! The config files every subcommand loads, with the shipped ones built in: a flag names a file,
//! no flag means the file of `configs/` as it was when the binary was built, so the one binary
//! copied to a robot runs without the repository.

use std::path::Path;

use omni_controller::ControllerParams;
use omni_mecanum::RobotConfig;
use omni_mecanum::config::{self, ConfigError, Validate};
use omni_planner::Course;
use omni_protocol::Pose2;
use omni_simulator::PlantConfig;
use serde::de::DeserializeOwned;

use crate::BadInput;

pub const ROBOT: (&str, &str) = ("configs/robot.toml", omni_mecanum::robot::SEED_ROBOT_TOML);
pub const COURSE: (&str, &str) =
    ("configs/courses/seed-sim.toml", include_str!("../../../configs/courses/seed-sim.toml"));
pub const CONTROLLER: (&str, &str) =
    ("configs/controller/default.toml", include_str!("../../../configs/controller/default.toml"));
pub const ESTIMATOR: (&str, &str) =
    ("configs/estimator/default.toml", include_str!("../../../configs/estimator/default.toml"));
pub const PLANT: (&str, &str) =
    ("configs/plants/ideal.toml", include_str!("../../../configs/plants/ideal.toml"));

/// `path` if given, else the built-in `default`.
pub fn load_or<T: DeserializeOwned + Validate>(
    path: Option<&Path>,
    default: (&str, &str),
) -> Result<T, ConfigError> {
    load_with_origin(path, default).map(|(t, _)| t)
}

/// [`load_or`], also saying where the config came from (a path, or `<built-in ...>`).
pub fn load_with_origin<T: DeserializeOwned + Validate>(
    path: Option<&Path>,
    default: (&str, &str),
) -> Result<(T, String), ConfigError> {
    match path {
        Some(p) => Ok((config::load(p)?, p.display().to_string())),
        None => {
            let origin = format!("<built-in {}>", default.0);
            Ok((config::parse(&origin, default.1)?, origin))
        }
    }
}

pub fn robot(path: Option<&Path>) -> Result<RobotConfig, ConfigError> {
    load_or(path, ROBOT)
}

pub fn course(path: Option<&Path>) -> Result<Course, ConfigError> {
    load_or(path, COURSE)
}

pub fn controller(path: Option<&Path>) -> Result<ControllerParams, ConfigError> {
    load_or(path, CONTROLLER)
}

pub fn plant(path: Option<&Path>) -> Result<PlantConfig, ConfigError> {
    load_or(path, PLANT)
}

/// Parses `x,y,theta` (metres, metres, radians).
pub fn parse_pose(s: &str) -> Result<Pose2, BadInput> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let bad = || BadInput(format!("pose {s:?}: expected x,y,theta (metres, metres, radians)"));
    if parts.len() != 3 {
        return Err(bad());
    }
    let mut v = [0.0; 3];
    for (slot, p) in v.iter_mut().zip(&parts) {
        *slot = p.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(bad)?;
    }
    Ok(Pose2::new(v[0], v[1], v[2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_in_configs_are_valid() {
        robot(None).unwrap();
        course(None).unwrap();
        controller(None).unwrap();
        plant(None).unwrap();
    }

    #[test]
    fn poses_parse_or_say_why() {
        assert_eq!(parse_pose("1, -2.5, 0.3").unwrap(), Pose2::new(1.0, -2.5, 0.3));
        assert!(parse_pose("1,2").unwrap_err().to_string().contains("x,y,theta"));
        assert!(parse_pose("1,2,nan").is_err());
    }
}

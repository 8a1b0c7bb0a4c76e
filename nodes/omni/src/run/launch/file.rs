//! Launch files (`configs/launch/*.toml`): the processes to start, the settings they share, and
//! each process's full command line.

use std::collections::BTreeMap;

use std::path::Path;

use anyhow::{Result, anyhow};
use omni_mecanum::config::{self, Invalid, Validate};
use omni_protocol::RobotName;
use serde::Deserialize;

/// A launch file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchFile {
    #[serde(default)]
    pub settings: Settings,
    #[serde(rename = "process")]
    pub processes: Vec<ProcessSpec>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Settings {
    pub robot: String,
    pub endpoint: String,
    pub grace_s: f64,
    pub alive_timeout_s: f64,
    /// A Zenoh config (JSON5) given as `--zenoh` to every process but the router that has no
    /// `--zenoh` of its own, and used by the launcher's own session (`--connect` from
    /// `endpoint` still applies on top of it).
    pub zenoh: Option<String>,
    /// The Zenoh user the launcher's own session (waiting for liveliness) authenticates as;
    /// default: $OMNI_ZENOH_USER. The password comes from $OMNI_ZENOH_CREDENTIALS. Each
    /// process names its own user with `--user` in its `args`.
    pub user: Option<String>,
    /// The executable every process runs (with the process's `args`); default: the launcher's
    /// own `omni`. Another build of omni, or a wrapper that runs one under an emulator
    /// (`scripts/smoke-aarch64.sh` runs every node as an aarch64 process under qemu-user).
    pub exe: Option<String>,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            robot: "robot".into(),
            endpoint: omni_runtime::args::DEFAULT_ROUTER.into(),
            grace_s: 3.0,
            alive_timeout_s: 15.0,
            zenoh: None,
            user: None,
            exe: None,
        }
    }
}

/// One process: an `omni` subcommand and its arguments.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessSpec {
    /// Prefix of its log lines; for nodes, also the liveliness name to wait for.
    pub name: String,
    /// `omni` arguments, subcommand first. `--robot` and `--connect` (or `--listen` for the
    /// router) are added from `[settings]` unless given here.
    pub args: Vec<String>,
    /// Seconds to wait before starting it.
    #[serde(default)]
    pub delay_s: f64,
    /// If it dies (exits unsuccessfully), stop everything and fail naming it.
    #[serde(default = "yes")]
    pub required: bool,
    /// When it exits successfully the launch is over (the planner, at the end of the course).
    #[serde(default)]
    pub until_exit: bool,
}

fn yes() -> bool {
    true
}

/// The subcommands that are nodes, and the liveliness name each declares (`alive/<name>`:
/// the subcommand's own, but `omni tags`, which is the robot's `detector` in the ACL).
const NODES: [(&str, &str); 6] = [
    ("planner", "planner"),
    ("controller", "controller"),
    ("estimator", "estimator"),
    ("simulator", "simulator"),
    ("motor-bridge", "motor-bridge"),
    ("tags", "detector"),
];

impl Validate for LaunchFile {
    fn validate(&self) -> Result<(), Invalid> {
        RobotName::new(&self.settings.robot)
            .map_err(|e| Invalid::new("settings.robot", e.to_string()))?;
        if !(self.settings.grace_s.is_finite() && self.settings.grace_s >= 0.0) {
            return Err(Invalid::new("settings.grace_s", "must be >= 0"));
        }
        if self.processes.is_empty() {
            return Err(Invalid::new("process", "a launch file needs at least one [[process]]"));
        }
        for (i, p) in self.processes.iter().enumerate() {
            if p.args.is_empty() {
                return Err(Invalid::new(format!("process.{i}.args"), "needs a subcommand"));
            }
            if !(p.delay_s.is_finite() && p.delay_s >= 0.0) {
                return Err(Invalid::new(format!("process.{i}.delay_s"), "must be >= 0"));
            }
        }
        Ok(())
    }
}

impl LaunchFile {
    pub fn load(path: &Path) -> Result<LaunchFile, config::ConfigError> {
        config::load(path)
    }

    /// Sets `--flag value` in the arguments of the process named `name` (replacing it when
    /// present, appending otherwise).
    pub fn set_arg(&mut self, name: &str, flag: &str, value: &str) -> Result<()> {
        let p = self
            .processes
            .iter_mut()
            .find(|p| p.name == name)
            .ok_or_else(|| anyhow!("the launch file has no process named {name:?}"))?;
        match p.args.iter().position(|a| a == flag) {
            Some(i) if i + 1 < p.args.len() => p.args[i + 1] = value.to_owned(),
            _ => p.args.extend([flag.to_owned(), value.to_owned()]),
        }
        Ok(())
    }

    /// Adds a flag without a value to process `name`'s arguments, unless it has it.
    pub fn set_flag(&mut self, name: &str, flag: &str) -> Result<()> {
        let p = self
            .processes
            .iter_mut()
            .find(|p| p.name == name)
            .ok_or_else(|| anyhow!("the launch file has no process named {name:?}"))?;
        if !p.args.iter().any(|a| a == flag) {
            p.args.push(flag.to_owned());
        }
        Ok(())
    }

    /// The processes that are nodes, by robot: the robot (a process's own `--robot`, else
    /// `[settings]`'s) and the liveliness names its nodes declare (`alive/<name>`).
    pub fn node_names(&self) -> BTreeMap<String, Vec<String>> {
        let mut out: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for p in &self.processes {
            let Some((_, alive)) = NODES.iter().find(|(sub, _)| *sub == p.args[0]) else {
                continue;
            };
            let at = p.args.iter().position(|a| a == "--robot");
            let robot = at.and_then(|i| p.args.get(i + 1)).unwrap_or(&self.settings.robot);
            out.entry(robot.clone()).or_default().push((*alive).to_owned());
        }
        out
    }

    /// The full argument list of a process, with the shared settings added.
    pub fn command_line(&self, p: &ProcessSpec) -> Vec<String> {
        let mut args = p.args.clone();
        let has = |f: &str| p.args.iter().any(|a| a == f);
        let sub = p.args[0].as_str();
        if sub == "router" {
            if !has("--listen") {
                args.extend(["--listen".into(), self.settings.endpoint.clone()]);
            }
        } else {
            if !has("--robot") {
                args.extend(["--robot".into(), self.settings.robot.clone()]);
            }
            if !has("--connect") && !has("--zenoh") {
                args.extend(["--connect".into(), self.settings.endpoint.clone()]);
            }
            if let Some(zenoh) = self.settings.zenoh.as_ref().filter(|_| !has("--zenoh")) {
                args.extend(["--zenoh".into(), zenoh.clone()]);
            }
        }
        args
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_sim_launch_is_valid_and_gets_shared_settings() {
        let file = LaunchFile::load(Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../configs/launch/sim.toml"
        )))
        .unwrap();
        let router = &file.processes[0];
        assert_eq!(file.command_line(router), ["router", "--listen", "tcp/127.0.0.1:7447"]);
        let planner = file.processes.iter().find(|p| p.name == "planner").unwrap();
        assert!(planner.until_exit);
        let cl = file.command_line(planner);
        assert_eq!(&cl[cl.len() - 4..], ["--robot", "robot", "--connect", "tcp/127.0.0.1:7447"]);
    }

    #[test]
    fn settings_zenoh_goes_to_every_process_but_the_router() {
        let file: LaunchFile = config::parse(
            "t.toml",
            "[settings]\nendpoint = \"tcp/10.0.0.1:7447\"\nzenoh = \"laptop.json5\"\n\
             [[process]]\nname = \"router\"\nargs = [\"router\"]\n\
             [[process]]\nname = \"planner\"\nargs = [\"planner\", \"--user\", \"planner\"]\n\
             [[process]]\nname = \"drive\"\nargs = [\"drive\", \"--zenoh\", \"own.json5\"]\n",
        )
        .unwrap();
        assert_eq!(
            file.command_line(&file.processes[0]),
            ["router", "--listen", "tcp/10.0.0.1:7447"]
        );
        assert_eq!(
            file.command_line(&file.processes[1]),
            [
                "planner",
                "--user",
                "planner",
                "--robot",
                "robot",
                "--connect",
                "tcp/10.0.0.1:7447",
                "--zenoh",
                "laptop.json5"
            ]
        );
        assert_eq!(
            file.command_line(&file.processes[2]),
            ["drive", "--zenoh", "own.json5", "--robot", "robot"]
        );
    }

    #[test]
    fn shipped_deployment_launches_are_valid() {
        for name in ["robot.toml", "laptop.toml", "robot-tls.toml", "laptop-tls.toml"] {
            let path =
                Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/launch").join(name);
            let file = LaunchFile::load(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
            file.validate().unwrap_or_else(|e| panic!("{name}: {}: {}", e.key, e.message));
            let zenoh = file.settings.zenoh.as_deref().unwrap_or_else(|| panic!("{name}: zenoh"));
            let zenoh = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(zenoh);
            assert!(zenoh.exists(), "{name}: {} does not exist", zenoh.display());
            for p in file.processes.iter().filter(|p| p.args[0] != "router") {
                assert!(p.args.iter().any(|a| a == "--user"), "{name}: {} has no --user", p.name);
            }
        }
    }

    #[test]
    fn settings_exe_names_what_every_process_runs() {
        let file: LaunchFile = config::parse(
            "t.toml",
            "[settings]\nexe = \"/opt/omni-aarch64\"\n[[process]]\nname = \"r\"\nargs = [\"router\"]\n",
        )
        .unwrap();
        assert_eq!(file.settings.exe.as_deref(), Some("/opt/omni-aarch64"));
        assert_eq!(Settings::default().exe, None, "default: the launcher's own omni");
    }

    #[test]
    fn set_arg_replaces_or_appends() {
        let mut file: LaunchFile = config::parse(
            "t.toml",
            "[[process]]\nname = \"planner\"\nargs = [\"planner\", \"--course\", \"a.toml\"]\n",
        )
        .unwrap();
        file.set_arg("planner", "--course", "b.toml").unwrap();
        file.set_arg("planner", "--loops", "2").unwrap();
        assert_eq!(file.processes[0].args, ["planner", "--course", "b.toml", "--loops", "2"]);
        assert!(file.set_arg("nobody", "--x", "1").is_err());
    }

    #[test]
    fn empty_launch_is_refused_with_its_line() {
        let err = config::parse::<LaunchFile>("t.toml", "process = []\n").unwrap_err().to_string();
        assert!(err.contains("t.toml:1: process"), "{err}");
    }
}

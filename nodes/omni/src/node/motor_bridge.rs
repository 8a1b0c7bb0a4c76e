//! `omni motor-bridge`: the node that owns the MegaPi's serial port (see
//! `nodes/motor-bridge`). It opens the port exclusively, waits for the board to settle, zeroes
//! all four motors, then turns `cmd/twist` into motor commands paced to the link, and zeroes
//! the motors on every way out.

use std::path::PathBuf;

use anyhow::{Context, Result};
use omni_motor_bridge::{BridgeConfig, BridgeSetup};
use omni_runtime::{CommonArgs, Node};

use crate::{BadInput, configs};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The MegaPi's serial device (or an `omni megapi-emulator` pty). If it is missing or goes
    /// away the bridge keeps retrying; it never moves a motor before zeroing them.
    #[arg(long, value_name = "DEVICE", default_value = "/dev/ttyUSB0")]
    pub port: PathBuf,
    /// Serial speed (the MegaPi firmware uses 115200, 8N1); writes are paced to it.
    #[arg(long, default_value_t = omni_megapi::wire::DEFAULT_BAUD)]
    pub baud: u32,
    /// The robot: wiring, wheel calibration, safety limits (default: the built-in
    /// configs/robot.toml).
    #[arg(long, value_name = "FILE")]
    pub robot_config: Option<PathBuf>,
    /// Seconds to hold the motors at zero after opening the port (the board may reset then).
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub settle_s: f64,
    /// Repeat the current duties this often even if unchanged, milliseconds (0: never).
    #[arg(long, default_value_t = 100, value_name = "MS")]
    pub keepalive_ms: u64,
    /// Publish state/wheels this often while the wheels turn, milliseconds (the pose and
    /// control loop follow this rate; the wheel angles in it account for every write).
    #[arg(long, default_value_t = 20, value_name = "MS")]
    pub state_period_ms: u64,
    /// ... and this often while parked, milliseconds.
    #[arg(long, default_value_t = 200, value_name = "MS")]
    pub idle_state_period_ms: u64,
    /// Where the e-stop latch and the unclean-exit marker are kept (one directory per robot
    /// name inside). Default: systemd's $STATE_DIRECTORY, else $XDG_STATE_HOME/omni, else
    /// ~/.local/state/omni.
    #[arg(long, value_name = "DIR")]
    pub state_dir: Option<PathBuf>,
    /// Write zero to all four motors and exit (systemd's ExecStopPost=: even after a SIGKILL
    /// the board is left at zero). Needs no Zenoh.
    #[arg(long)]
    pub zero_and_exit: bool,
    /// Accept cmd/wheel_duty (raw duties for one wheel, for `omni calibrate` sweeps).
    #[arg(long)]
    pub allow_calibration: bool,
    #[command(flatten)]
    pub common: CommonArgs,
}

impl Args {
    /// The bridge's link configuration, checked.
    pub fn bridge_config(&self) -> Result<BridgeConfig, BadInput> {
        if !(1_200..=4_000_000).contains(&self.baud) {
            return Err(BadInput(format!("--baud {}: must be 1200..=4000000", self.baud)));
        }
        if !(self.settle_s.is_finite() && (0.0..=30.0).contains(&self.settle_s)) {
            return Err(BadInput(format!("--settle-s {}: must be 0..=30 seconds", self.settle_s)));
        }
        if self.keepalive_ms > 10_000 {
            return Err(BadInput(format!(
                "--keepalive-ms {}: must be 0 (off) ..= 10000",
                self.keepalive_ms
            )));
        }
        for (flag, ms) in [
            ("--state-period-ms", self.state_period_ms),
            ("--idle-state-period-ms", self.idle_state_period_ms),
        ] {
            if !(1..=1_000).contains(&ms) {
                return Err(BadInput(format!("{flag} {ms}: must be 1..=1000")));
            }
        }
        Ok(BridgeConfig {
            settle_s: self.settle_s,
            keepalive_s: (self.keepalive_ms > 0).then(|| self.keepalive_ms as f64 / 1000.0),
            state_period_s: self.state_period_ms as f64 / 1000.0,
            idle_state_period_s: self.idle_state_period_ms as f64 / 1000.0,
            ..BridgeConfig::with_baud(self.baud)
        })
    }
}

/// The state directory of this robot's bridge: `--state-dir`, else systemd's
/// `$STATE_DIRECTORY`, else `$XDG_STATE_HOME/omni`, else `~/.local/state/omni`; then
/// `motor-bridge-<robot>` inside, so that two robots (or two tests) never share a latch.
pub fn state_dir(args: &Args) -> Result<PathBuf, BadInput> {
    let env = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
    let base = args
        .state_dir
        .clone()
        .or_else(|| env("STATE_DIRECTORY"))
        .or_else(|| env("XDG_STATE_HOME").map(|d| d.join("omni")))
        .or_else(|| env("HOME").map(|h| h.join(".local/state/omni")))
        .ok_or_else(|| {
            BadInput("no state directory: give --state-dir (HOME is not set)".to_owned())
        })?;
    Ok(base.join(format!("motor-bridge-{}", args.common.robot)))
}

pub fn run(args: Args) -> Result<()> {
    omni_runtime::logging::init();
    if args.zero_and_exit {
        let robot = configs::robot(args.robot_config.as_deref())?;
        omni_motor_bridge::serial::write_zeros(&args.port, args.baud, &robot.drive_model())
            .with_context(|| format!("cannot zero the motors on {}", args.port.display()))?;
        println!("motors zeroed on {}", args.port.display());
        return Ok(());
    }
    // Before any thread starts, so that all of them inherit it.
    let nice = omni_megapi::realtime::BRIDGE_NICE;
    match omni_megapi::realtime::set_nice(nice) {
        Ok(()) => tracing::info!(nice, "the bridge's threads run ahead of normal processes"),
        Err(e) => tracing::warn!(
            "cannot set nice {nice} ({e}): commands may reach the bridge late under load"
        ),
    }
    let robot = configs::robot(args.robot_config.as_deref())?;
    let setup = BridgeSetup {
        port: args.port.clone(),
        robot,
        config: args.bridge_config()?,
        allow_calibration: args.allow_calibration,
        state_dir: state_dir(&args)?,
    };
    omni_runtime::block_on(async move {
        let node = Node::start("motor-bridge", &args.common).await?;
        let result = omni_motor_bridge::shell::run(&node, setup).await;
        node.close(if result.is_ok() { "done" } else { "error" }).await;
        result
    })?
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(extra: &[&str]) -> Args {
        crate::parse_flags(extra)
    }

    #[test]
    fn defaults_are_the_megapi_and_the_issue() {
        let args = parse(&[]);
        assert_eq!(args.port, PathBuf::from("/dev/ttyUSB0"));
        let c = args.bridge_config().unwrap();
        assert_eq!((c.baud, c.settle_s, c.keepalive_s), (115_200, 1.0, Some(0.1)));
        assert!(!args.allow_calibration);
    }

    #[test]
    fn bad_flags_are_bad_input() {
        for bad in [
            &["--baud", "0"][..],
            &["--settle-s", "nan"],
            &["--settle-s=-1"],
            &["--keepalive-ms", "999999"],
            &["--state-period-ms", "0"],
        ] {
            assert!(parse(bad).bridge_config().is_err(), "{bad:?}");
        }
        let off = parse(&["--keepalive-ms", "0", "--baud", "57600"]).bridge_config().unwrap();
        assert_eq!(off.keepalive_s, None);
        assert!((off.max_queued_s - 0.5 * 36.0 * 10.0 / 57_600.0).abs() < 1e-12);
    }
}

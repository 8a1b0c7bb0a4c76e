//! `omni megapi-emulator`: a MegaPi on a pseudo-terminal, for running the motor bridge without
//! a board. Prints the pty's path (and keeps a symlink to it with `--link`), obeys real frames,
//! acks like firmware 0e.01.018, and with `--plant` drives the simulator's plant with the duties
//! it receives and publishes the true pose on `sim/truth`, so the whole stack runs on the real
//! bridge: `configs/launch/emulated.toml`.

use std::io::Write as _;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use omni_mecanum::RobotConfig;
use omni_megapi::emulator::{Emulator, EmulatorConfig, MotorListener, MotorRecord};
use omni_protocol::{Header, Pose2, PoseEstimate, Topic, Twist2};
use omni_runtime::{CommonArgs, Node};
use omni_simulator::Plant;
use tracing::info;

use crate::{BadInput, configs};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Also make this path a symlink to the pty (replaced if it exists), so the bridge can be
    /// started with a fixed `--port` and an emulator restarted at the same path.
    #[arg(long, value_name = "PATH")]
    pub link: Option<PathBuf>,
    /// Read the port no faster than this baud rate, like a real link (0: as fast as it comes).
    #[arg(long, default_value_t = omni_megapi::wire::DEFAULT_BAUD, value_name = "BAUD")]
    pub link_baud: u32,
    /// The firmware version to report (banner and version reply).
    #[arg(long, default_value = omni_megapi::wire::FIRMWARE_VERSION)]
    pub firmware: String,
    /// Behave like firmware older than 0e.01.018: no acks.
    #[arg(long)]
    pub no_ack: bool,
    /// Print every motor command received (time since start, port, duty).
    #[arg(long)]
    pub print_frames: bool,
    /// Drive the simulator's plant with the received duties and publish `sim/truth` (needs
    /// Zenoh: the usual --robot/--connect options).
    #[arg(long)]
    pub plant: bool,
    /// The plant for --plant (default: the built-in configs/plants/ideal.toml); implies --plant.
    #[arg(long, value_name = "FILE")]
    pub plant_config: Option<PathBuf>,
    /// The robot (wiring: which port is which wheel; nominal calibration), for --plant.
    #[arg(long, value_name = "FILE")]
    pub robot_config: Option<PathBuf>,
    /// Where the plant starts: x,y,theta (m, m, rad).
    #[arg(long, value_name = "X,Y,THETA", default_value = "0,0,0", allow_hyphen_values = true)]
    pub initial_pose: String,
    /// How often the plant's pose is published, Hz.
    #[arg(long, default_value_t = 50.0)]
    pub truth_rate_hz: f64,
    #[command(flatten)]
    pub common: CommonArgs,
}

/// The plant, integrated exactly between duty changes (the duties are piecewise constant).
struct PlantDrive {
    plant: Plant,
    /// Kinematic duties per wheel (fl, fr, rl, rr) the board runs now.
    duty: [i16; 4],
    /// Up to when the plant has been integrated.
    at: Instant,
    /// Per MegaPi port: (wheel index, wiring sign).
    wiring: Vec<(u8, usize, i16)>,
}

impl PlantDrive {
    fn advance(&mut self, to: Instant) {
        if to > self.at {
            self.plant.step(self.duty, (to - self.at).as_secs_f64());
            self.at = to;
        }
    }

    /// The plant as it is at `to`, without moving its clock. Only frames advance the plant:
    /// the link model dates a frame found waiting to when it really crossed the line, which
    /// can be before `now`; had the truth ticker advanced the plant to `now`, such a frame's
    /// duty would start late by the difference (up to the 100 ms the model allows), and the
    /// truth would drift from what the wheels were told.
    fn pose_at(&self, to: Instant) -> (Pose2, Twist2) {
        let mut ahead = self.plant.clone();
        if to > self.at {
            ahead.step(self.duty, (to - self.at).as_secs_f64());
        }
        (ahead.pose(), ahead.world_twist())
    }

    fn on_motor(&mut self, r: &MotorRecord) {
        self.advance(r.at);
        if let Some(&(_, wheel, sign)) = self.wiring.iter().find(|(p, _, _)| *p == r.port) {
            self.duty[wheel] = r.duty * sign;
        }
    }
}

pub fn run(args: Args) -> Result<()> {
    omni_runtime::logging::init();
    if !(args.truth_rate_hz.is_finite() && (1.0..=1000.0).contains(&args.truth_rate_hz)) {
        return Err(
            BadInput(format!("--truth-rate-hz {}: must be 1..=1000", args.truth_rate_hz)).into()
        );
    }
    let plant = if args.plant || args.plant_config.is_some() {
        let robot = configs::robot(args.robot_config.as_deref())?;
        let plant_config = configs::plant(args.plant_config.as_deref())?;
        let initial = configs::parse_pose(&args.initial_pose)?;
        Some(Arc::new(Mutex::new(plant_drive(&robot, &plant_config, initial))))
    } else {
        None
    };
    let start = Instant::now();
    let print = args.print_frames;
    let listener: Option<MotorListener> = if print || plant.is_some() {
        let plant = plant.clone();
        Some(Box::new(move |r: &MotorRecord| {
            if print {
                println!(
                    "{:.6} port {:>2} duty {:>4}",
                    r.at.saturating_duration_since(start).as_secs_f64(),
                    r.port,
                    r.duty
                );
            }
            if let Some(p) = &plant {
                p.lock().unwrap_or_else(|e| e.into_inner()).on_motor(r);
            }
        }))
    } else {
        None
    };
    let config = EmulatorConfig {
        firmware: Some(args.firmware.clone()),
        ack: !args.no_ack,
        link_baud: (args.link_baud > 0).then_some(args.link_baud),
        link_path: args.link.clone(),
    };
    let emulator = Emulator::start_with(config, listener).context("cannot start the emulator")?;
    println!("MegaPi emulator (firmware {}) on {}", args.firmware, emulator.slave_path().display());
    if let Some(link) = &args.link {
        println!("linked at {}", link.display());
    }
    let _ = std::io::stdout().flush();
    info!(pty = %emulator.slave_path().display(), link = ?args.link, link_baud = args.link_baud, "emulator up");

    omni_runtime::block_on(async move {
        match plant {
            None => {
                let why = omni_runtime::shutdown_signal().await;
                info!(why, "emulator stopping");
            }
            Some(plant) => {
                let node = Node::start("megapi-emulator", &args.common).await?;
                let truth = node.publisher_on::<PoseEstimate>(Topic::SimTruth).await?;
                let mut ticker =
                    tokio::time::interval(Duration::from_secs_f64(1.0 / args.truth_rate_hz));
                ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
                let shutdown = omni_runtime::shutdown_signal();
                tokio::pin!(shutdown);
                loop {
                    tokio::select! {
                        why = &mut shutdown => {
                            info!(why, "emulator stopping");
                            break;
                        }
                        _ = ticker.tick() => {
                            let (pose, twist) = plant
                                .lock()
                                .unwrap_or_else(|e| e.into_inner())
                                .pose_at(Instant::now());
                            let msg = PoseEstimate { header: Header::default(), pose, twist, gaps: 0, last_gap_s: 0.0, covariance: [0.0; 6], through: None };
                            truth.put(msg).await?;
                        }
                    }
                }
                node.close("done").await;
            }
        }
        drop(emulator);
        Ok(())
    })?
}

fn plant_drive(
    robot: &RobotConfig,
    config: &omni_simulator::PlantConfig,
    initial: Pose2,
) -> PlantDrive {
    let wiring = robot.drive_model().wiring;
    PlantDrive {
        plant: Plant::new(robot, config, initial),
        duty: [0; 4],
        at: Instant::now(),
        wiring: wiring.iter().enumerate().map(|(i, w)| (w.port, i, i16::from(w.sign))).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wire_duties_reach_the_right_wheels_with_their_signs() {
        let robot = RobotConfig::seed();
        let mut drive =
            plant_drive(&robot, &omni_simulator::PlantConfig::default(), Pose2::default());
        let t0 = drive.at;
        // The seed's forward twist on the wire: left wheels negative.
        for (port, duty) in [(3u8, -46i16), (2, 46), (11, -46), (10, 46)] {
            drive.on_motor(&MotorRecord { at: t0, port, duty, opening: 1 });
        }
        assert_eq!(drive.duty, [46; 4]);
        drive.advance(t0 + Duration::from_secs(1));
        let pose = drive.plant.pose();
        // 46 duty * 0.141124 rad/s * 0.0305 m = 0.198 m/s, straight ahead.
        assert!((pose.x - 46.0 * 0.141124 * 0.0305).abs() < 1e-6, "{pose:?}");
        assert!(pose.y.abs() < 1e-9 && pose.theta.abs() < 1e-9, "{pose:?}");
    }
}

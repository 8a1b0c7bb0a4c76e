//! `omni teleop`: drive a holonomic robot from the keyboard, as the `teleop` command source.
//!
//! The shell of [`core::Teleop`]: the terminal in raw mode (crossterm), a thread reading it,
//! twists at [`core::RATE_HZ`] while a key is held, the e-stop through `omni estop`'s
//! acknowledged path, and a status line from `state/bridge`. Ctrl-C, `q`, SIGHUP (and the
//! other stop signals) and a terminal that goes away (read error or end of file) all send zeros
//! before exit, and the terminal is restored on every path.

pub mod core;
#[cfg(test)]
mod tests;

use std::io::{Read as _, Write as _};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context as _, Result};
use omni_protocol::{BridgeStatus, Header, SourceName, Twist2, TwistCmd};
use omni_runtime::{CommonArgs, Latest, Node, Publisher};
use tokio::sync::mpsc;

use self::core::{Action, HELP, KeyDecoder, RATE_HZ, Teleop, status_line};
use super::drive::TELEOP;
use super::estop::send_until_acknowledged;
use crate::{BadInput, configs};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Starting speed for translations, m/s.
    #[arg(long, default_value_t = 0.2, value_name = "M_S")]
    pub speed: f64,
    /// Starting turn rate for rotations, rad/s.
    #[arg(long, default_value_t = 0.8, value_name = "RAD_S")]
    pub turn: f64,
    /// The robot, for its speed limits (default: the built-in configs/robot.toml); teleop never
    /// goes faster than its `safety` maxima.
    #[arg(long, value_name = "FILE")]
    pub robot_config: Option<PathBuf>,
    #[command(flatten)]
    pub common: CommonArgs,
}

/// Zero twists sent on the way out, [`FINAL_ZERO_GAP`] apart.
const FINAL_ZEROS: usize = 5;
const FINAL_ZERO_GAP: Duration = Duration::from_millis(20);
/// A `state/bridge` status older than this is shown as nobody heard (it comes at 2 Hz).
const STATUS_STALE: Duration = Duration::from_millis(1500);
/// How long an e-stop (or release) waits to be acknowledged, seconds (as `omni estop`).
const ESTOP_WAIT_S: f64 = 1.0;

/// What the terminal thread reports.
enum Input {
    Bytes(Vec<u8>),
    /// The terminal went away (end of file or a read error).
    Lost(String),
}

/// Raw mode while alive; the terminal as it was after drop (on every path, panics included).
struct RawMode;

impl RawMode {
    fn enable() -> Result<RawMode> {
        crossterm::terminal::enable_raw_mode()
            .map_err(|e| BadInput(format!("omni teleop needs a terminal: {e}")))?;
        Ok(RawMode)
    }
}

impl Drop for RawMode {
    fn drop(&mut self) {
        let _ = crossterm::terminal::disable_raw_mode();
        let _ = std::io::stdout().write_all(b"\r\n");
        let _ = std::io::stdout().flush();
    }
}

pub fn run(args: Args) -> Result<()> {
    omni_runtime::logging::init();
    for (name, v) in [("--speed", args.speed), ("--turn", args.turn)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(BadInput(format!("{name} {v}: must be a positive number")).into());
        }
    }
    let robot = configs::robot(args.robot_config.as_deref())?;
    let core =
        Teleop::new(args.speed, args.turn, robot.safety.max_speed_m_s, robot.safety.max_wz_rad_s);
    let raw = RawMode::enable()?;
    let result = omni_runtime::block_on(async move {
        let node = Node::start("teleop", &args.common).await?;
        let result = serve(&node, core).await;
        node.close("done").await;
        result
    });
    drop(raw);
    let why = result??;
    // A terminal that went away cannot be written to: not an error here.
    let _ = writeln!(std::io::stdout(), "omni teleop: {why}; zero twists sent");
    Ok(())
}

/// Reads the terminal on a thread of its own (a blocking read), until it goes away.
fn read_terminal(tx: mpsc::Sender<Input>) {
    let mut stdin = std::io::stdin().lock();
    let mut buf = [0u8; 64];
    loop {
        let input = match stdin.read(&mut buf) {
            Ok(0) => Input::Lost("end of input".into()),
            Ok(n) => Input::Bytes(buf[..n].to_vec()),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => Input::Lost(format!("read error: {e}")),
        };
        let lost = matches!(input, Input::Lost(_));
        if tx.blocking_send(input).is_err() || lost {
            return;
        }
    }
}

/// Writes text in raw mode (no output processing: every line ends in `\r\n`). A terminal that
/// went away is noticed by the reader; a failed write here changes nothing.
fn show(text: &str) {
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes());
    let _ = out.flush();
}

/// Runs until a quit key, a stop signal or the loss of the terminal (says which) or an error,
/// and sends zeros on the way out in every case.
async fn serve(node: &Node, core: Teleop) -> Result<String> {
    let twists = node.source_publisher::<TwistCmd>(&SourceName::new(TELEOP)?).await?;
    let statuses = node.latest::<BridgeStatus>().await?;
    let (tx, rx) = mpsc::channel(64);
    std::thread::Builder::new()
        .name("teleop-terminal".into())
        .spawn(move || read_terminal(tx))
        .context("cannot start the terminal reader")?;
    show(&format!("omni teleop on {} as source {TELEOP}\r\n", twists.key()));
    show(&HELP.replace('\n', "\r\n"));
    show("\r\n");
    let result = key_loop(node, core, &twists, &statuses, rx).await;
    for _ in 0..FINAL_ZEROS {
        let sent = put(&twists, Twist2::ZERO).await;
        // After an error, still try every zero; report the first error.
        if result.is_ok() {
            sent?;
        }
        tokio::time::sleep(FINAL_ZERO_GAP).await;
    }
    result
}

/// The key loop: twists on every tick while the core says so, keys as they come.
async fn key_loop(
    node: &Node,
    mut core: Teleop,
    twists: &Publisher<TwistCmd>,
    statuses: &Latest<BridgeStatus>,
    mut rx: mpsc::Receiver<Input>,
) -> Result<String> {
    let start = Instant::now();
    let now_s = || start.elapsed().as_secs_f64();
    let mut decoder = KeyDecoder::default();
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(1.0 / RATE_HZ));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let shutdown = omni_runtime::shutdown_signal();
    tokio::pin!(shutdown);
    let why = loop {
        tokio::select! {
            why = &mut shutdown => break why.to_string(),
            _ = ticker.tick() => {
                if let Some(twist) = core.tick(now_s()) {
                    put(twists, twist).await?;
                }
                let fresh = statuses
                    .peek()
                    .filter(|s| s.received.elapsed() < STATUS_STALE)
                    .map(|s| s.msg);
                let line = status_line(&core, now_s(), fresh.as_ref());
                // One screen line: a line that wraps is not overwritten by the next `\r`. A
                // terminal that tells no width (0) gets the whole line.
                let width = crossterm::terminal::size().map_or(0, |(w, _)| usize::from(w));
                let fits = if width > 1 { width - 1 } else { usize::MAX };
                let line: String = line.chars().take(fits).collect();
                show(&format!("\r{line}\x1b[K"));
            }
            input = rx.recv() => {
                let bytes = match input {
                    Some(Input::Bytes(b)) => b,
                    Some(Input::Lost(why)) => break format!("terminal lost ({why})"),
                    None => break "terminal lost".into(),
                };
                let mut quit = false;
                for key in decoder.feed(&bytes) {
                    match core.on_key(key, now_s()) {
                        None => {}
                        Some(Action::StopNow) => put(twists, Twist2::ZERO).await?,
                        Some(Action::Quit) => quit = true,
                        Some(Action::EStop) => {
                            put(twists, Twist2::ZERO).await?;
                            let said = estop(node, true).await;
                            core.note(said, now_s());
                        }
                        Some(Action::Release) => {
                            let said = estop(node, false).await;
                            core.note(said, now_s());
                        }
                    }
                }
                if quit {
                    break "quit".into();
                }
            }
        }
    };
    Ok(why)
}

async fn put(twists: &Publisher<TwistCmd>, twist: Twist2) -> Result<()> {
    twists.put(TwistCmd { header: Header::default(), twist }).await.map(drop)
}

/// Engages (or releases) the e-stop the way `omni estop` does; what to show.
async fn estop(node: &Node, engage: bool) -> String {
    let reason = if engage { "omni teleop: e key" } else { "omni teleop: r key" };
    match send_until_acknowledged(node, engage, reason, ESTOP_WAIT_S).await {
        Ok(status) if engage => format!("e-stop engaged, acknowledged by {}", status.node),
        Ok(status) => format!("e-stop released, acknowledged by {}", status.node),
        Err(e) => format!("E-STOP NOT ACKNOWLEDGED: {e:#}"),
    }
}

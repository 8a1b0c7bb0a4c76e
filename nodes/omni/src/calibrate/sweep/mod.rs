//! `omni calibrate sweep`: drives one wheel at a time through the bridge so the user can count
//! revolutions, then prints a CSV template (`wheel,duty,revolutions,seconds`) to fill in.
//!
//! Each duty goes out as a `WheelDutyCmd` on `cmd/wheel_duty`, re-sent every `--period-s`
//! (well inside the bridge's command timeout, robot.toml `safety.command_timeout_s`) while it
//! is held; zero follows every step,
//! the end, an error and Ctrl-C. The bridge obeys only when started with
//! `--allow-calibration`, and its deadman covers these commands like any other, so a sweep
//! that dies stops the wheel within the command timeout.

use std::fmt::Write as _;
use std::io::IsTerminal as _;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Result;
use omni_mecanum::calibration::MEGAPI_MAX_DUTY;
use omni_protocol::{Header, Wheel, WheelDutyCmd, WheelState};
use omni_runtime::{CommonArgs, Node, Publisher};
use tokio::sync::mpsc;
use tokio::time::MissedTickBehavior;

use crate::{BadInput, configs};

/// How long into a step the bridge's `state/wheels` must show the duty before we warn.
const BRIDGE_CHECK_AFTER_S: f64 = 0.5;

/// Which wheels to sweep.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum WheelChoice {
    Fl,
    Fr,
    Rl,
    Rr,
    /// fl, fr, rl, rr in turn, each through every duty.
    All,
}

impl WheelChoice {
    pub fn wheels(self) -> Vec<Wheel> {
        match self {
            WheelChoice::Fl => vec![Wheel::FrontLeft],
            WheelChoice::Fr => vec![Wheel::FrontRight],
            WheelChoice::Rl => vec![Wheel::RearLeft],
            WheelChoice::Rr => vec![Wheel::RearRight],
            WheelChoice::All => Wheel::ALL.to_vec(),
        }
    }
}

/// `omni calibrate sweep --wheel fl|fr|rl|rr|all --duties 20,40,...,200 [--seconds 3]`
#[derive(Debug, Clone, clap::Args)]
pub struct SweepArgs {
    /// The wheel to drive (the others stay at zero).
    #[arg(long, value_enum)]
    pub wheel: WheelChoice,
    /// Duties to hold in turn, -255..255 (negative: backward). `a,b,...,z` fills in the
    /// arithmetic sequence: `20,40,...,200`.
    #[arg(long, allow_hyphen_values = true, value_name = "D1,D2,...")]
    pub duties: String,
    /// How long each duty is held, seconds.
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f64,
    /// How often the held duty is re-sent, seconds (at most half the bridge's command
    /// timeout, so a lost sample does not stop the wheel).
    #[arg(long, default_value_t = 0.1)]
    pub period_s: f64,
    /// Wheel stopped between steps when there is no terminal to prompt on, seconds (marks the
    /// steps apart on video).
    #[arg(long, default_value_t = 1.0)]
    pub pause_s: f64,
    /// The robot config the bridge runs with: its `safety.command_timeout_s` is the deadman the
    /// re-sends must beat [default: the built-in configs/robot.toml].
    #[arg(long, value_name = "FILE")]
    pub robot_config: Option<PathBuf>,
    #[command(flatten)]
    pub common: CommonArgs,
}

/// One step of a sweep: a wheel held at a duty.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SweepStep {
    pub wheel: Wheel,
    pub duty: i16,
}

/// Parses `20,40,...,200` (or plain lists, negative duties allowed). `...` continues the step
/// of the two values before it up to the value after it, which it must land on exactly.
pub fn parse_duties(text: &str) -> Result<Vec<i16>, BadInput> {
    let bad = |m: String| BadInput(format!("--duties {text}: {m}"));
    let items: Vec<&str> = text.split(',').map(str::trim).collect();
    let mut duties: Vec<i16> = Vec::new();
    let mut i = 0;
    while i < items.len() {
        let item = items[i];
        if item == "..." {
            let (Some(&b), Some(&a)) = (duties.last(), duties.iter().rev().nth(1)) else {
                return Err(bad("\"...\" needs two duties before it (they set the step)".into()));
            };
            let Some(end) = items.get(i + 1) else {
                return Err(bad("\"...\" needs a last duty after it".into()));
            };
            let end: i16 = parse_duty(end).map_err(bad)?;
            let step = i32::from(b) - i32::from(a);
            let span = i32::from(end) - i32::from(b);
            if step == 0 || span % step != 0 || span / step <= 0 {
                return Err(bad(format!("{a}, {b}, ... (step {step}) does not reach {end}")));
            }
            let mut d = i32::from(b) + step;
            while d != i32::from(end) + step {
                duties.push(d as i16); // within a..=end, both checked to fit -255..255
                d += step;
            }
            i += 2;
            continue;
        }
        duties.push(parse_duty(item).map_err(bad)?);
        i += 1;
    }
    if duties.is_empty() {
        return Err(bad("no duties".into()));
    }
    Ok(duties)
}

fn parse_duty(s: &str) -> Result<i16, String> {
    match s.parse::<i16>() {
        Ok(d) if d.abs() <= MEGAPI_MAX_DUTY => Ok(d),
        Ok(d) => Err(format!("duty {d} is outside -{MEGAPI_MAX_DUTY}..{MEGAPI_MAX_DUTY}")),
        Err(_) => Err(format!("\"{s}\" is not an integer duty")),
    }
}

/// Every duty for each chosen wheel, wheel by wheel.
pub fn plan(choice: WheelChoice, duties: &[i16]) -> Vec<SweepStep> {
    choice
        .wheels()
        .into_iter()
        .flat_map(|wheel| duties.iter().map(move |&duty| SweepStep { wheel, duty }))
        .collect()
}

/// The CSV to fill in: one row per step, revolutions left blank.
pub fn template(steps: &[SweepStep], seconds: f64) -> String {
    let mut out = String::from(
        "# omni calibrate sweep: fill in the revolutions counted in each step (and the seconds\n\
         # they took, if not the whole hold), then run\n\
         #   omni calibrate wheels THIS.csv --plot fit.svg --write configs/robot.toml\n\
         wheel,duty,revolutions,seconds\n",
    );
    for s in steps {
        let _ = writeln!(out, "{},{},,{seconds}", s.wheel, s.duty);
    }
    out
}

/// What the bridge's `state/wheels` says about a held duty.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BridgeVerdict {
    /// The wheel runs the duty (possibly clamped by the bridge's max_duty).
    Obeying,
    /// The bridge runs something else: not in calibration mode, e-stopped, or another
    /// command source.
    Ignoring { reported: i16 },
}

/// Compares the duty held with what the bridge reports for that wheel.
pub fn bridge_verdict(step: SweepStep, state: &WheelState) -> BridgeVerdict {
    let reported = state.duty[step.wheel.index()];
    let same_direction = reported.signum() == step.duty.signum();
    if same_direction && reported.abs() <= step.duty.abs() && (reported != 0 || step.duty == 0) {
        BridgeVerdict::Obeying
    } else {
        BridgeVerdict::Ignoring { reported }
    }
}

/// Checks the arguments against the bridge's deadman, `command_timeout_s` seconds.
fn check(args: &SweepArgs, command_timeout_s: f64) -> Result<(), BadInput> {
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        return Err(BadInput(format!("--seconds {}: must be a positive time", args.seconds)));
    }
    let max_period = command_timeout_s / 2.0;
    if !(args.period_s.is_finite() && args.period_s > 0.0 && args.period_s <= max_period) {
        return Err(BadInput(format!(
            "--period-s {}: must be in (0, {max_period}] so the bridge's {command_timeout_s} s \
             deadman never stops a held wheel",
            args.period_s
        )));
    }
    if !(args.pause_s.is_finite() && args.pause_s >= 0.0) {
        return Err(BadInput(format!("--pause-s {}: must be 0 or more", args.pause_s)));
    }
    Ok(())
}

pub fn run(args: SweepArgs) -> Result<()> {
    let command_timeout_s = configs::robot(args.robot_config.as_deref())?.safety.command_timeout_s;
    check(&args, command_timeout_s)?;
    let duties = parse_duties(&args.duties)?;
    let steps = plan(args.wheel, &duties);
    omni_runtime::logging::init();
    let prompt = std::io::stdin().is_terminal();
    omni_runtime::block_on(sweep(args, steps, prompt, command_timeout_s))?
}

fn command(wheel: Wheel, duty: i16) -> WheelDutyCmd {
    WheelDutyCmd { header: Header::default(), wheel, duty }
}

/// What the user answered at a prompt.
enum Answer {
    Run,
    Skip,
    Quit,
}

/// Lines from stdin on a plain thread (a blocked read must not hold up the runtime's exit).
fn stdin_lines() -> mpsc::UnboundedReceiver<String> {
    let (tx, rx) = mpsc::unbounded_channel();
    std::thread::spawn(move || {
        for line in std::io::stdin().lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

async fn ask(lines: &mut mpsc::UnboundedReceiver<String>, step: SweepStep, seconds: f64) -> Answer {
    eprint!(
        "next: {} at duty {} for {seconds} s. Enter to run, s to skip, q to quit: ",
        step.wheel, step.duty
    );
    match lines.recv().await.as_deref().map(str::trim) {
        Some("q") | None => Answer::Quit,
        Some("s") => Answer::Skip,
        Some(_) => Answer::Run,
    }
}

struct Sweep<'a> {
    args: &'a SweepArgs,
    publisher: &'a Publisher<WheelDutyCmd>,
    states: omni_runtime::Latest<WheelState>,
    /// Warn about the bridge once per sweep, not every step.
    warned: bool,
    /// Steps held for their full time, for the template.
    done: Vec<SweepStep>,
}

impl Sweep<'_> {
    async fn hold(&mut self, step: SweepStep) -> Result<()> {
        let hold = Duration::from_secs_f64(self.args.seconds);
        let start = Instant::now();
        let mut tick = tokio::time::interval(Duration::from_secs_f64(self.args.period_s));
        tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
        eprintln!("{} at duty {} for {} s", step.wheel, step.duty, self.args.seconds);
        loop {
            tick.tick().await;
            if start.elapsed() >= hold {
                break;
            }
            self.publisher.put(command(step.wheel, step.duty)).await?;
            if !self.warned && start.elapsed().as_secs_f64() >= BRIDGE_CHECK_AFTER_S {
                self.check_bridge(step, start);
            }
        }
        self.publisher.put(command(step.wheel, 0)).await?;
        self.done.push(step);
        Ok(())
    }

    fn check_bridge(&mut self, step: SweepStep, step_start: Instant) {
        let robot = self.args.common.robot.as_str();
        let fresh = self.states.peek().filter(|s| s.received > step_start);
        match fresh.map(|s| bridge_verdict(step, &s.msg)) {
            None => eprintln!(
                "warning: no state/wheels from omni/{robot}/: is `omni motor-bridge \
                 --allow-calibration` running and reachable?"
            ),
            Some(BridgeVerdict::Ignoring { reported }) => eprintln!(
                "warning: the bridge reports duty {reported} on {}, not {}: start it with \
                 --allow-calibration (and release any e-stop)",
                step.wheel, step.duty
            ),
            Some(BridgeVerdict::Obeying) => {}
        }
        self.warned = true;
    }

    async fn run(
        &mut self,
        steps: &[SweepStep],
        mut lines: Option<mpsc::UnboundedReceiver<String>>,
    ) -> Result<()> {
        for (i, &step) in steps.iter().enumerate() {
            match &mut lines {
                Some(lines) => match ask(lines, step, self.args.seconds).await {
                    Answer::Run => {}
                    Answer::Skip => continue,
                    Answer::Quit => return Ok(()),
                },
                None if i > 0 && self.args.pause_s > 0.0 => {
                    tokio::time::sleep(Duration::from_secs_f64(self.args.pause_s)).await;
                }
                None => {}
            }
            self.hold(step).await?;
        }
        Ok(())
    }
}

async fn sweep(
    args: SweepArgs,
    steps: Vec<SweepStep>,
    prompt: bool,
    command_timeout_s: f64,
) -> Result<()> {
    let node = Node::start("calibrate-sweep", &args.common).await?;
    let publisher = node.publisher::<WheelDutyCmd>().await?;
    let states = node.latest::<WheelState>().await?;
    let mut sweep =
        Sweep { args: &args, publisher: &publisher, states, warned: false, done: Vec::new() };
    let lines = prompt.then(stdin_lines);
    // Biased, signal first: its handlers are installed by the first poll, before the sweep's
    // first command can move a wheel (a Ctrl-C in between would otherwise kill the process).
    let outcome = tokio::select! {
        biased;
        signal = omni_runtime::shutdown_signal() => {
            eprintln!("\n{signal}: stopping");
            Ok(())
        }
        r = sweep.run(&steps, lines) => r,
    };
    // Whatever ended the sweep, every wheel it drove goes back to zero, re-sent for one
    // command timeout: a single sample can be lost (closing the session right after a put may
    // drop it), and the bridge would then only stop on its deadman.
    let stop_until = Instant::now() + Duration::from_secs_f64(command_timeout_s);
    let mut tick = tokio::time::interval(Duration::from_secs_f64(args.period_s));
    let mut failed = None;
    loop {
        tick.tick().await;
        for wheel in args.wheel.wheels() {
            if let Err(e) = publisher.put(command(wheel, 0)).await {
                failed = Some(e);
            }
        }
        if Instant::now() >= stop_until {
            break;
        }
    }
    if let Some(e) = failed {
        eprintln!("warning: could not send duty 0 ({e:#}); the bridge's deadman stops the wheel");
    }
    let done = std::mem::take(&mut sweep.done);
    drop(sweep);
    node.close("sweep finished").await;
    print!("{}", template(&done, args.seconds));
    outcome
}

#[cfg(test)]
mod tests;

//! The bridge's decisions, with no I/O and no clock: the shell feeds it commands, link events
//! and the time (seconds on its own monotonic clock), and asks it what to do now and when to
//! ask again.
//!
//! It wraps the [`Intake`] (decoding, sources by rank, deadman, e-stop latch, sanity bound, raw
//! duties for calibration: the same code as the simulator's) and adds what only the bridge
//! needs:
//! * **Newest only.** Commands replace each other; what is written is the newest when the link
//!   can take it, never a backlog.
//! * **Pacing.** The link carries 11,520 bytes/s at 115200 baud, 3.1 ms per four-motor update.
//!   An update is written only when the bytes already queued ahead of it (by a model of the
//!   link at the baud rate, or what the kernel reports, whichever is more) would go out within
//!   [`BridgeConfig::max_queued_s`], so at most one update ever waits behind the one on the wire.
//!   The kernel is asked after each write, and before one only while the model says the link
//!   is still busy ([`BridgeCore::wants_kernel_queue`]): a command on an idle link costs no
//!   system call but its write.
//! * **Keepalive.** The current duties are repeated every [`BridgeConfig::keepalive_s`].
//! * **The link.** On (re)open: zero at once, settle (the board may reset), zero again, ask the
//!   firmware version, then serve. On a fault: retry with backoff, never give up.
//! * **State.** A [`WheelReport`] at a fixed rate ([`BridgeConfig::state_period_s`], slower while
//!   parked), and at once when the gate's state changes (e-stop, deadman). Its cumulative wheel
//!   angles integrate every update written, so a rate slower than the writes loses nothing.
//! * **Status.** A `state/bridge` [`BridgeStatus`] at 2 Hz and at once on any change.

use omni_mecanum::{
    DriveModel, DriveOutput, GateError, GateState, Heard, Intake, SafetyGate, StatusPacer,
};
use omni_megapi::wire;
use omni_protocol::{Twist2, Wheel};

pub use crate::config::{BridgeConfig, BridgeParams, LinkPacer};

mod frames;
mod report;
mod status;

pub use frames::{Frames, Step, Update, WriteReason};
use report::Odometer;
pub use report::WheelReport;

/// The link as the core sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LinkState {
    /// Port closed; try opening at `retry_at_s`.
    Down { retry_at_s: f64, backoff_s: f64 },
    /// Port open, motors held at zero until `until_s`.
    Settling { until_s: f64 },
    /// Serving commands.
    Up,
}

/// Rounding allowance when waking exactly at the pacer's ready time, seconds.
const PACING_SLACK_S: f64 = 1e-9;

/// Wakes a little after a deadline, so a deadline that compares with `>` has passed.
const DEADLINE_SLACK_S: f64 = 1e-6;

/// The name the bridge reports in `state/bridge`.
pub const NODE: &str = "motor-bridge";

/// The motor bridge's core.
#[derive(Debug, Clone)]
pub struct BridgeCore {
    intake: Intake,
    config: BridgeConfig,
    link: LinkState,
    pacer: LinkPacer,
    /// What the board was last told; `None` when unknown (never written since the port opened).
    written: Option<DriveOutput>,
    /// What the board was last told before the link went down (it keeps running it).
    last_known: WheelReport,
    zero_pending: bool,
    version_pending: bool,
    /// A command was accepted since the last write.
    fresh: bool,
    /// What the gate wanted at the last step.
    target: DriveOutput,
    last_write_s: f64,
    last_publish_s: f64,
    version_idx: u8,
    odometer: Odometer,
    /// The gate's state at the last wheel state published, and whether its duties were zero.
    published_state: GateState,
    published_parked: bool,
    status: StatusPacer,
    link_error: Option<String>,
    firmware: Option<String>,
    /// Updates written since the last status, and when that was.
    writes_since_status: u64,
    status_window_start_s: f64,
    closed: bool,
    /// The deadline the gate's deadman fired for, until its zeros are written.
    deadman_deadline_s: Option<f64>,
}

impl BridgeCore {
    /// A bridge whose port is not open yet: the first [`Step`] asks to open it.
    pub fn new(gate: SafetyGate, config: BridgeConfig, now_s: f64) -> Self {
        Self {
            intake: Intake::new(gate),
            config,
            link: LinkState::Down { retry_at_s: now_s, backoff_s: config.reopen_initial_s },
            pacer: LinkPacer::new(config.baud),
            written: None,
            last_known: WheelReport::STOP,
            zero_pending: false,
            version_pending: false,
            fresh: false,
            target: DriveOutput::STOP,
            last_write_s: f64::NEG_INFINITY,
            last_publish_s: f64::NEG_INFINITY,
            version_idx: 0,
            odometer: Odometer {
                angle_rad: [0.0; 4],
                at_s: now_s,
                omega: [0.0; 4],
                previous: [0.0; 4],
            },
            published_state: GateState::Idle,
            published_parked: true,
            status: StatusPacer::new(StatusPacer::PERIOD_S),
            link_error: None,
            firmware: None,
            writes_since_status: 0,
            status_window_start_s: now_s,
            closed: false,
            deadman_deadline_s: None,
        }
    }

    pub fn config(&self) -> &BridgeConfig {
        &self.config
    }

    /// The keepalive and the state periods of `params` from now on (set at runtime); the
    /// safety limits are the gate's, fixed at the start.
    pub fn set_params(&mut self, params: &BridgeParams) {
        params.apply_to(&mut self.config);
    }

    pub fn model(&self) -> &DriveModel {
        self.intake.gate().model()
    }

    pub fn gate(&self) -> &SafetyGate {
        self.intake.gate()
    }

    pub fn link(&self) -> LinkState {
        self.link
    }

    pub fn gate_state(&self) -> GateState {
        self.intake.gate().state()
    }

    pub fn estop_engaged(&self) -> bool {
        self.intake.gate().estop_engaged()
    }

    /// A raw sample from `omni/<robot>/cmd/**` (`topic`: the key after `omni/<robot>/`): the
    /// one intake the simulator shares.
    pub fn on_sample(&mut self, topic: &str, encoding: &str, payload: &[u8], now_s: f64) -> Heard {
        let heard = self.intake.on_sample(topic, encoding, payload, now_s);
        self.fresh = true;
        heard
    }

    /// A body twist from `source` (what [`BridgeCore::on_sample`] does with a decoded one).
    pub fn on_twist(&mut self, source: &str, twist: Twist2, now_s: f64) -> Result<(), GateError> {
        let result = self.intake.gate_mut().on_twist(source, twist, now_s);
        self.fresh = true;
        result
    }

    /// A raw duty for one wheel (calibration; refused unless the gate allows it).
    pub fn on_wheel_duty(&mut self, wheel: Wheel, duty: i16, now_s: f64) -> Result<(), GateError> {
        let result = self.intake.gate_mut().on_wheel_duty(wheel, duty, now_s);
        self.fresh = true;
        result
    }

    /// Engages the e-stop (zeroes at once, latches); whether it was not latched before.
    pub fn engage(&mut self, reason: &str) -> bool {
        self.fresh = true;
        self.intake.gate_mut().engage(reason)
    }

    /// Releases the e-stop (the wheels stay at zero until the next command); whether it was
    /// latched.
    pub fn release(&mut self) -> bool {
        self.fresh = true;
        self.intake.gate_mut().release()
    }

    /// The port opened at `now_s`.
    pub fn on_link_up(&mut self, now_s: f64) {
        self.link_error = None;
        self.link = LinkState::Settling { until_s: now_s + self.config.settle_s };
        self.pacer.reset();
        self.written = None;
        self.zero_pending = true;
        self.version_pending = false;
    }

    /// Opening failed (`error` says why): try again later, each time waiting twice as long
    /// (up to a limit).
    pub fn on_open_failed(&mut self, now_s: f64, error: &str) {
        self.link_error = Some(format!("cannot open: {error}"));
        let backoff_s = match self.link {
            LinkState::Down { backoff_s, .. } => backoff_s,
            _ => self.config.reopen_initial_s,
        };
        self.link = LinkState::Down {
            retry_at_s: now_s + backoff_s,
            backoff_s: (backoff_s * 2.0).min(self.config.reopen_max_s),
        };
    }

    /// A write or read failed (the port went away): retry soon. Returns the state to publish:
    /// what the wheels were last told, which a board without a watchdog keeps doing.
    pub fn on_link_down(&mut self, now_s: f64, why: &str) -> WheelReport {
        self.link_error = Some(why.to_owned());
        if !matches!(self.link, LinkState::Down { .. }) {
            self.link = LinkState::Down {
                retry_at_s: now_s + self.config.reopen_initial_s,
                backoff_s: (self.config.reopen_initial_s * 2.0).min(self.config.reopen_max_s),
            };
        }
        if let Some(w) = self.written.take() {
            self.last_known = WheelReport::of(&w);
        }
        self.pacer.reset();
        self.last_publish_s = now_s;
        WheelReport { angle_rad: self.odometer.at(now_s), ..self.last_known }
    }

    /// What the wheels are being told now (the last update written; while the link is down,
    /// the last one before it went down).
    pub fn report(&self) -> WheelReport {
        self.written.as_ref().map(WheelReport::of).unwrap_or(self.last_known)
    }

    /// [`BridgeCore::report`] with the wheel angles at `now_s`.
    pub fn report_at(&self, now_s: f64) -> WheelReport {
        WheelReport { angle_rad: self.odometer.at(now_s), ..self.report() }
    }

    /// Parked: the wheels told zero and nothing else wanted.
    fn parked(&self) -> bool {
        self.report().duty == [0; 4] && self.target.duty == [0; 4]
    }

    fn state_period_s(&self) -> f64 {
        if self.parked() { self.config.idle_state_period_s } else { self.config.state_period_s }
    }

    /// What to do at `now_s`. `kernel_queued_bytes`: what the port reports still waiting to be
    /// sent, when it can tell.
    pub fn step(&mut self, now_s: f64, kernel_queued_bytes: Option<usize>) -> Step {
        let mut step = Step::default();
        if let Some(bytes) = kernel_queued_bytes {
            self.pacer.observe_queue(now_s, bytes);
        }
        // The gate's deadman runs whatever the link does.
        let (deadline_s, before) = (self.intake.gate().deadline_s(), self.gate_state());
        let target = self.intake.gate_mut().output(now_s);
        self.target = target;
        let moving = self.written.is_some_and(|w| w.duty != [0; 4]);
        if moving && self.gate_state() == GateState::Deadman && before != GateState::Deadman {
            self.deadman_deadline_s = deadline_s;
        }
        match self.link {
            LinkState::Down { retry_at_s, .. } => {
                step.open = now_s >= retry_at_s;
            }
            LinkState::Settling { until_s } => {
                if now_s >= until_s {
                    self.link = LinkState::Up;
                    // Zero again: a board that reset while settling forgot nothing, but one
                    // that did not reset has been running its old duties all along.
                    self.zero_pending |= self.config.settle_s > 0.0;
                    self.version_pending = self.config.request_version;
                }
                step.write = self.write_if_ready(now_s, target);
            }
            LinkState::Up => step.write = self.write_if_ready(now_s, target),
        }
        // At a fixed rate, and at once when the gate's state changes (e-stop, deadman) or the
        // wheels start from parked.
        let state = self.gate_state();
        let started =
            self.published_parked && step.write.as_ref().is_some_and(|u| u.report.duty != [0; 4]);
        let due_s = self.last_publish_s + self.state_period_s();
        if state != self.published_state || started || now_s >= due_s {
            let report = self.report_at(now_s);
            self.published_parked = report.duty == [0; 4];
            step.publish = Some(report);
            // On the rate's grid (a timer that wakes a little late does not slow the rate),
            // unless this one came off it.
            let on_grid = now_s >= due_s && now_s - due_s < self.state_period_s();
            self.last_publish_s = if on_grid { due_s } else { now_s };
            self.published_state = state;
        }
        // Built only when due: a step on the write path allocates nothing.
        if now_s >= self.status.next_due_s() || self.status.differs(self.status_key()) {
            let status = self.status(now_s);
            if self.status.due(&status, now_s) {
                step.status = Some(status);
                self.writes_since_status = 0;
                self.status_window_start_s = now_s;
            }
        }
        step
    }

    /// The write [`BridgeCore::step`] asked for returned at `now_s`: the duties took effect
    /// then, not when the step decided them (a thread preempted between the two would
    /// otherwise shift the wheel angles by the time it waited).
    ///
    /// Returns how long after its deadline the deadman's zeros went out, when this write was
    /// theirs (for the log: the one figure that says whether the deadman kept its promise).
    pub fn on_write_done(&mut self, now_s: f64) -> Option<f64> {
        self.odometer.retime(now_s);
        if self.written.is_some_and(|w| w.duty == [0; 4]) {
            return self.deadman_deadline_s.take().map(|d| now_s - d);
        }
        None
    }

    /// Whether the kernel's transmit queue is worth asking about before a [`BridgeCore::step`]
    /// at `now_s`: only while the model says the link is still busy. When the model says it is
    /// idle, the last look (right after the last write, [`BridgeCore::observe_kernel_queue`])
    /// already showed whether the line is slower than its baud rate, and the model kept that.
    pub fn wants_kernel_queue(&self, now_s: f64) -> bool {
        self.pacer.queued_s(now_s) > 0.0
    }

    /// What the kernel says is still queued at `now_s` (after a write): the model trusts the
    /// kernel when it says more.
    pub fn observe_kernel_queue(&mut self, now_s: f64, bytes: usize) {
        self.pacer.observe_queue(now_s, bytes);
    }

    /// When to call [`BridgeCore::step`] next if nothing arrives before, seconds.
    pub fn next_wake_s(&self, now_s: f64) -> f64 {
        let mut wake = (self.last_publish_s + self.state_period_s()).min(self.status.next_due_s());
        if let Some(deadline) = self.intake.gate().deadline_s() {
            wake = wake.min(deadline + DEADLINE_SLACK_S);
        }
        match self.link {
            LinkState::Down { retry_at_s, .. } => wake = wake.min(retry_at_s),
            LinkState::Settling { until_s } => {
                wake = wake.min(until_s);
                if self.zero_pending {
                    wake = wake.min(self.pacer.ready_at_s(self.config.max_queued_s));
                }
            }
            LinkState::Up => {
                let pending = self.zero_pending
                    || self.fresh
                    || self.version_pending
                    || self.written.as_ref() != Some(&self.target);
                let due = if pending { now_s } else { self.keepalive_due_s() };
                wake = wake.min(due.max(self.pacer.ready_at_s(self.config.max_queued_s)));
            }
        }
        wake.max(now_s)
    }

    fn keepalive_due_s(&self) -> f64 {
        match self.config.keepalive_s {
            Some(k) => self.last_write_s + k,
            None => f64::INFINITY,
        }
    }

    fn write_if_ready(&mut self, now_s: f64, target: DriveOutput) -> Option<Update> {
        let settling = matches!(self.link, LinkState::Settling { .. });
        let changed = self.written.as_ref() != Some(&target);
        let reason = if self.zero_pending {
            WriteReason::ZeroOnOpen
        } else if settling {
            return None;
        } else if self.fresh || changed {
            WriteReason::Command
        } else if now_s >= self.keepalive_due_s() {
            WriteReason::Keepalive
        } else {
            return None;
        };
        if self.pacer.queued_s(now_s) > self.config.max_queued_s + PACING_SLACK_S {
            return None;
        }
        let out = if reason == WriteReason::ZeroOnOpen { DriveOutput::STOP } else { target };
        let commands = self.model().motor_commands(out.duty);
        let mut bytes = Frames::update(&commands);
        if self.version_pending {
            bytes.push(&wire::version_request(self.version_idx));
            self.version_idx = self.version_idx.wrapping_add(1);
            self.version_pending = false;
        }
        self.pacer.on_write(now_s, bytes.len());
        self.last_write_s = now_s;
        self.written = Some(out);
        self.odometer.hold(now_s, out.omega);
        self.writes_since_status += 1;
        if reason == WriteReason::ZeroOnOpen {
            self.zero_pending = false;
        } else {
            self.fresh = false;
        }
        let report = WheelReport { angle_rad: self.odometer.at(now_s), ..WheelReport::of(&out) };
        Some(Update { bytes, commands, report, reason })
    }
}

#[cfg(test)]
mod tests;

//! The bridge's decisions, with no I/O and no clock: the shell feeds it commands, link events
//! and the time (seconds on its own monotonic clock), and asks it what to do now and when to
//! ask again.
//!
//! It wraps the [`SafetyGate`] (newest twist, deadman, e-stop latch, sanity bound, raw duties
//! for calibration) and adds what only the bridge needs:
//! * **Newest only.** Commands replace each other; what is written is the newest when the link
//!   can take it, never a backlog.
//! * **Pacing.** The link carries 11,520 bytes/s at 115200 baud, 3.1 ms per four-motor update.
//!   An update is written only when the bytes already queued ahead of it (by a model of the
//!   link at the baud rate, or what the kernel reports, whichever is more) would go out within
//!   [`BridgeConfig::max_queued_s`], so at most one update ever waits behind the one on the wire.
//! * **Keepalive.** The current duties are repeated every [`BridgeConfig::keepalive_s`].
//! * **The link.** On (re)open: zero at once, settle (the board may reset), zero again, ask the
//!   firmware version, then serve. On a fault: retry with backoff, never give up.
//! * **State.** A [`WheelReport`] for every update written and at a fixed rate otherwise.

use omni_mecanum::{DriveModel, DriveOutput, GateError, GateState, SafetyGate};
use omni_megapi::wire;
use omni_protocol::{Twist2, Wheel};

/// How the bridge drives the link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BridgeConfig {
    /// Link speed, baud (8N1).
    pub baud: u32,
    /// Repeat the current duties this often even if unchanged, seconds; `None`: never.
    pub keepalive_s: Option<f64>,
    /// Publish the wheel state at least this often when nothing is written, seconds.
    pub state_period_s: f64,
    /// After opening the port, hold the motors at zero this long (the board may reset), seconds.
    pub settle_s: f64,
    /// Write an update only when at most this much is still queued ahead of it, seconds of link
    /// time. Half an update keeps the link busy (a late wake-up up to 1.5 ms costs nothing)
    /// while at most one update ever waits behind the one being sent.
    pub max_queued_s: f64,
    /// First delay before reopening a failed port, seconds; doubled on each failure.
    pub reopen_initial_s: f64,
    /// Longest delay between reopen attempts, seconds.
    pub reopen_max_s: f64,
    /// Ask the firmware for its version after each (re)open.
    pub request_version: bool,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        let baud = wire::DEFAULT_BAUD;
        Self {
            baud,
            keepalive_s: Some(0.1),
            state_period_s: 0.05,
            settle_s: 1.0,
            max_queued_s: 0.5 * wire::link_time_s(wire::UPDATE_LEN, baud),
            reopen_initial_s: 0.1,
            reopen_max_s: 2.0,
            request_version: true,
        }
    }
}

impl BridgeConfig {
    /// The default configuration at `baud`, pacing scaled to it.
    pub fn with_baud(baud: u32) -> Self {
        Self {
            baud,
            max_queued_s: 0.5 * wire::link_time_s(wire::UPDATE_LEN, baud),
            ..Self::default()
        }
    }

    /// Link time of one four-motor update, seconds.
    pub fn update_period_s(&self) -> f64 {
        wire::link_time_s(wire::UPDATE_LEN, self.baud)
    }
}

/// What the four wheels are told: published on `state/wheels`. Kinematic sign convention,
/// order fl, fr, rl, rr (the wiring signs exist only on the wire).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelReport {
    pub duty: [i16; 4],
    /// The wheel speeds those duties mean under the calibration, rad/s.
    pub omega: [f64; 4],
}

impl WheelReport {
    pub const STOP: WheelReport = WheelReport { duty: [0; 4], omega: [0.0; 4] };

    fn of(out: &DriveOutput) -> Self {
        Self { duty: out.duty, omega: out.omega }
    }
}

/// Why an update is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WriteReason {
    /// Zero right after opening the port, or at the end of the settle time.
    ZeroOnOpen,
    /// A new command (or the deadman, or an e-stop) changed what the wheels must do.
    Command,
    /// Nothing changed; the keepalive repeats the duties.
    Keepalive,
}

/// Bytes to write on the port, in one write.
#[derive(Debug, Clone, PartialEq)]
pub struct Update {
    /// Four motor frames, possibly followed by a version request.
    pub bytes: Vec<u8>,
    /// (port, duty on the wire) in the order written.
    pub commands: [(u8, i16); 4],
    pub report: WheelReport,
    pub reason: WriteReason,
}

/// What the shell must do now.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Step {
    /// Try to open the port now (then call [`BridgeCore::on_link_up`] or
    /// [`BridgeCore::on_open_failed`]).
    pub open: bool,
    /// Write these bytes (then call [`BridgeCore::on_link_down`] if that fails).
    pub write: Option<Update>,
    /// Publish this wheel state (after the write, if there is one).
    pub publish: Option<WheelReport>,
}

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

/// A model of the serial link's transmit queue: bytes leave at the baud rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkPacer {
    byte_s: f64,
    /// When the last byte written so far will have left, seconds.
    busy_until_s: f64,
}

impl LinkPacer {
    pub fn new(baud: u32) -> Self {
        Self { byte_s: wire::link_time_s(1, baud), busy_until_s: f64::NEG_INFINITY }
    }

    /// Link time still queued at `now_s`, seconds.
    pub fn queued_s(&self, now_s: f64) -> f64 {
        (self.busy_until_s - now_s).max(0.0)
    }

    /// The kernel says `bytes` are still waiting: trust it when it says more than the model (a
    /// USB adapter slower than its nominal rate, other writers).
    pub fn observe_queue(&mut self, now_s: f64, bytes: usize) {
        self.busy_until_s = self.busy_until_s.max(now_s + bytes as f64 * self.byte_s);
    }

    pub fn on_write(&mut self, now_s: f64, bytes: usize) {
        self.busy_until_s = self.busy_until_s.max(now_s) + bytes as f64 * self.byte_s;
    }

    /// The earliest time at which at most `max_queued_s` is queued.
    pub fn ready_at_s(&self, max_queued_s: f64) -> f64 {
        self.busy_until_s - max_queued_s
    }

    pub fn reset(&mut self) {
        self.busy_until_s = f64::NEG_INFINITY;
    }
}

/// Rounding allowance when waking exactly at the pacer's ready time, seconds.
const PACING_SLACK_S: f64 = 1e-9;

/// Wakes a little after a deadline, so a deadline that compares with `>` has passed.
const DEADLINE_SLACK_S: f64 = 1e-6;

/// The motor bridge's core.
#[derive(Debug, Clone)]
pub struct BridgeCore {
    gate: SafetyGate,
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
}

impl BridgeCore {
    /// A bridge whose port is not open yet: the first [`Step`] asks to open it.
    pub fn new(gate: SafetyGate, config: BridgeConfig, now_s: f64) -> Self {
        Self {
            gate,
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
        }
    }

    pub fn config(&self) -> &BridgeConfig {
        &self.config
    }

    pub fn model(&self) -> &DriveModel {
        self.gate.model()
    }

    pub fn link(&self) -> LinkState {
        self.link
    }

    pub fn gate_state(&self) -> GateState {
        self.gate.state()
    }

    pub fn estop_engaged(&self) -> bool {
        self.gate.estop_engaged()
    }

    /// A body twist from `cmd/twist`. A refused twist zeroes the wheels; the error says why.
    pub fn on_twist(&mut self, twist: Twist2, now_s: f64) -> Result<(), GateError> {
        let result = self.gate.on_twist(twist, now_s);
        self.fresh = true;
        result
    }

    /// A command that could not even be decoded: treated like a refused twist (the wheels
    /// stop), since whoever sent it meant to command them.
    pub fn on_bad_command(&mut self, now_s: f64) {
        if !self.gate.estop_engaged() {
            // A non-finite twist is the gate's way in to "refused": it stops the wheels.
            let _ = self.gate.on_twist(Twist2::new(f64::NAN, 0.0, 0.0), now_s);
            self.fresh = true;
        }
    }

    /// A raw duty for one wheel (calibration; refused unless the gate allows it).
    pub fn on_wheel_duty(&mut self, wheel: Wheel, duty: i16, now_s: f64) -> Result<(), GateError> {
        let result = self.gate.on_wheel_duty(wheel, duty, now_s);
        self.fresh = true;
        result
    }

    /// `cmd/estop`: engage zeroes at once and latches; release leaves the wheels at zero.
    pub fn on_estop(&mut self, engaged: bool, reason: &str) {
        self.gate.on_estop(engaged, reason);
        self.fresh = true;
    }

    /// The port opened at `now_s`.
    pub fn on_link_up(&mut self, now_s: f64) {
        self.link = LinkState::Settling { until_s: now_s + self.config.settle_s };
        self.pacer.reset();
        self.written = None;
        self.zero_pending = true;
        self.version_pending = false;
    }

    /// Opening failed: try again later, each time waiting twice as long (up to a limit).
    pub fn on_open_failed(&mut self, now_s: f64) {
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
    pub fn on_link_down(&mut self, now_s: f64) -> WheelReport {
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
        self.last_known
    }

    /// What the wheels are being told now (the last update written; while the link is down,
    /// the last one before it went down).
    pub fn report(&self) -> WheelReport {
        self.written.as_ref().map(WheelReport::of).unwrap_or(self.last_known)
    }

    /// What to do at `now_s`. `kernel_queued_bytes`: what the port reports still waiting to be
    /// sent, when it can tell.
    pub fn step(&mut self, now_s: f64, kernel_queued_bytes: Option<usize>) -> Step {
        let mut step = Step::default();
        if let Some(bytes) = kernel_queued_bytes {
            self.pacer.observe_queue(now_s, bytes);
        }
        // The gate's deadman runs whatever the link does.
        let target = self.gate.output(now_s);
        self.target = target;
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
        if let Some(update) = &step.write {
            step.publish = Some(update.report);
        } else if now_s >= self.last_publish_s + self.config.state_period_s {
            step.publish = Some(self.report());
        }
        if step.publish.is_some() {
            self.last_publish_s = now_s;
        }
        step
    }

    /// When to call [`BridgeCore::step`] next if nothing arrives before, seconds.
    pub fn next_wake_s(&self, now_s: f64) -> f64 {
        let mut wake = self.last_publish_s + self.config.state_period_s;
        if let Some(deadline) = self.gate.deadline_s() {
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
        let commands = self.gate.model().motor_commands(out.duty);
        let mut bytes = wire::motor_update(&commands).to_vec();
        if self.version_pending {
            bytes.extend_from_slice(&wire::version_request(self.version_idx));
            self.version_idx = self.version_idx.wrapping_add(1);
            self.version_pending = false;
        }
        self.pacer.on_write(now_s, bytes.len());
        self.last_write_s = now_s;
        self.written = Some(out);
        if reason == WriteReason::ZeroOnOpen {
            self.zero_pending = false;
        } else {
            self.fresh = false;
        }
        Some(Update { bytes, commands, report: WheelReport::of(&out), reason })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use omni_mecanum::RobotConfig;

    const UPDATE_S: f64 = 0.003125;

    fn config() -> BridgeConfig {
        BridgeConfig { settle_s: 0.0, request_version: false, ..BridgeConfig::default() }
    }

    fn core_with(config: BridgeConfig) -> BridgeCore {
        let robot = RobotConfig::seed();
        let gate = SafetyGate::new(robot.drive_model(), robot.safety).allow_calibration(true);
        BridgeCore::new(gate, config, 0.0)
    }

    /// A bridge whose port is open and zeroed at t = 0.
    fn serving(config: BridgeConfig) -> BridgeCore {
        let mut core = core_with(config);
        assert!(core.step(0.0, None).open);
        core.on_link_up(0.0);
        let first = core.step(0.0, None).write.unwrap();
        assert_eq!(first.reason, WriteReason::ZeroOnOpen);
        core
    }

    fn duties(u: &Update) -> [i16; 4] {
        u.commands.map(|(_, d)| d)
    }

    /// Runs the core from `from_s` to `to_s` the way the shell does (waking when it says), with
    /// no new input; returns the updates written, with their times.
    fn run(core: &mut BridgeCore, from_s: f64, to_s: f64) -> Vec<(f64, Update)> {
        let mut t = from_s;
        let mut out = Vec::new();
        for _ in 0..100_000 {
            if t > to_s {
                return out;
            }
            if let Some(u) = core.step(t, None).write {
                out.push((t, u));
            }
            let next = core.next_wake_s(t);
            assert!(next > t, "the core must not ask to be woken again at once");
            t = next;
        }
        panic!("the core never got to {to_s}");
    }

    #[test]
    fn zero_on_open_then_after_settling_then_serve() {
        let mut core = core_with(BridgeConfig { settle_s: 1.0, ..BridgeConfig::default() });
        let step = core.step(0.0, None);
        assert!(step.open && step.write.is_none());
        core.on_link_up(0.0);
        let first = core.step(0.0, None).write.unwrap();
        assert_eq!((first.reason, duties(&first)), (WriteReason::ZeroOnOpen, [0; 4]));
        assert_eq!(first.bytes.len(), 36);
        // A twist during the settle time is held back (the board may be resetting) ...
        core.on_twist(Twist2::new(0.2, 0.0, 0.0), 0.5).unwrap();
        assert_eq!(core.step(0.5, None).write, None);
        assert_eq!(core.gate_state(), GateState::Driving);
        // ... and has timed out when the settle time ends.
        let writes = run(&mut core, 0.5, 1.0);
        assert_eq!(core.gate_state(), GateState::Deadman);
        assert_eq!(writes.len(), 1);
        let (t, zero) = &writes[0];
        assert_eq!((*t, zero.reason, duties(zero)), (1.0, WriteReason::ZeroOnOpen, [0; 4]));
        // The version request rides behind the zeros, once.
        assert_eq!(&zero.bytes[..36], &wire::motor_update(&zero.commands));
        assert_eq!(&zero.bytes[36..], &wire::version_request(0));
        core.on_twist(Twist2::new(0.2, 0.0, 0.0), 1.1).unwrap();
        let u = core.step(1.1, None).write.unwrap();
        assert_eq!((u.reason, u.bytes.len()), (WriteReason::Command, 36));
        assert_ne!(duties(&u), [0; 4]);
    }

    #[test]
    fn twists_map_to_wired_frames() {
        let mut core = serving(config());
        core.on_twist(Twist2::new(0.2, 0.0, 0.0), 0.01).unwrap();
        let u = core.step(0.01, None).write.unwrap();
        // 0.2 / 0.0305 / 0.141124 = 46.47 -> 46 on every wheel; left wheels reversed.
        assert_eq!(u.commands, [(3, -46), (2, 46), (11, -46), (10, 46)]);
        assert_eq!(u.bytes, wire::motor_update(&u.commands).to_vec());
        assert_eq!(u.report.duty, [46; 4]);
        assert!((u.report.omega[0] - 46.0 * 0.141124).abs() < 1e-12);
    }

    #[test]
    fn only_the_newest_command_is_written_at_the_link_rate() {
        let mut core = serving(config());
        // The opening zeros occupy the link until 3.125 ms; twists arrive every 0.5 ms.
        let mut written = Vec::new();
        let mut newest = 0;
        for i in 1..=200 {
            let t = i as f64 * 0.0005;
            newest = i;
            core.on_twist(Twist2::new(0.001 * f64::from(i % 100), 0.0, 0.0), t).unwrap();
            if let Some(u) = core.step(t, None).write {
                written.push((t, newest, u));
            }
        }
        // 0.1 s of link time is 32 updates; pacing at 0.5 ms resolution writes about 28.
        assert!((25..=33).contains(&written.len()), "{}", written.len());
        for pair in written.windows(2) {
            let gap = pair[1].0 - pair[0].0;
            assert!(gap >= UPDATE_S * 0.5 - 1e-9, "never more than one update queued: {gap}");
        }
        let (_, last_seq, last) = written.last().unwrap();
        assert!(newest - last_seq < 8, "the last write carries a recent twist");
        assert_eq!(last.reason, WriteReason::Command);
    }

    #[test]
    fn pacer_keeps_at_most_one_update_behind_the_one_on_the_wire() {
        let mut core = serving(config());
        let mut t = 0.0;
        let mut queued_after_write = Vec::new();
        for i in 0..1000 {
            core.on_twist(Twist2::new(0.001 * f64::from(i % 200), 0.0, 0.0), t).unwrap();
            if core.step(t, None).write.is_some() {
                queued_after_write.push(core.pacer.queued_s(t));
            }
            t = core.next_wake_s(t);
        }
        let max = queued_after_write.iter().cloned().fold(0.0, f64::max);
        assert!(max <= 1.5 * UPDATE_S + 1e-9, "{max}");
        // Woken when the core says, the link never idles: one update per update period.
        let min = queued_after_write.iter().cloned().fold(f64::INFINITY, f64::min);
        assert!(min >= UPDATE_S - 1e-9, "{min}");
    }

    #[test]
    fn a_full_kernel_queue_holds_writes_back() {
        let mut core = serving(config());
        core.on_twist(Twist2::new(0.2, 0.0, 0.0), 0.01).unwrap();
        // The kernel still holds 100 bytes (8.7 ms): wait.
        assert_eq!(core.step(0.01, Some(100)).write, None);
        let wake = core.next_wake_s(0.01);
        assert!((wake - (0.01 + 100.0 / 11520.0 - 0.5 * UPDATE_S)).abs() < 1e-9, "{wake}");
        assert!(core.step(wake, Some(0)).write.is_some());
    }

    /// Runs the core as the shell does: woken by inputs (`twists`, time-ordered) and when it
    /// asks. Returns (time, reason, duties) per write and the number of publications.
    fn simulate(
        core: &mut BridgeCore,
        twists: &[(f64, Twist2)],
        from_s: f64,
        to_s: f64,
    ) -> (Vec<(f64, WriteReason, [i16; 4])>, usize) {
        let (mut writes, mut publishes) = (Vec::new(), 0);
        let mut inputs = twists.iter().peekable();
        let mut t = from_s;
        while t <= to_s {
            while let Some((_, twist)) = inputs.next_if(|(ti, _)| *ti <= t) {
                let _ = core.on_twist(*twist, t);
            }
            let step = core.step(t, None);
            if let Some(u) = step.write {
                writes.push((t, u.reason, duties(&u)));
            }
            publishes += usize::from(step.publish.is_some());
            let wake = core.next_wake_s(t);
            let input = inputs.peek().map_or(f64::INFINITY, |(ti, _)| *ti);
            t = wake.min(input).max(t + 1e-9);
        }
        (writes, publishes)
    }

    #[test]
    fn keepalive_repeats_and_state_is_published_while_idle() {
        let mut core = serving(BridgeConfig { keepalive_s: Some(0.1), ..config() });
        // A twist every 50 ms from 0 to 1 s, then silence.
        let twists: Vec<(f64, Twist2)> =
            (0..=20).map(|i| (f64::from(i) * 0.05, Twist2::new(0.2, 0.0, 0.0))).collect();
        let (writes, publishes) = simulate(&mut core, &twists, 0.0, 2.0);
        let commands: Vec<_> = writes.iter().filter(|w| w.1 == WriteReason::Command).collect();
        assert_eq!(commands.len(), 22, "one write per twist, then the deadman's zero");
        let (t_zero, _, zero) = commands[21];
        assert_eq!(*zero, [0; 4]);
        assert!((t_zero - 1.3).abs() < 1e-5, "{t_zero}");
        // No keepalive while twists come faster than it; after the last twist the duties are
        // repeated every 0.1 s, then the deadman's zeros are.
        let keepalives: Vec<(f64, [i16; 4])> =
            writes.iter().filter(|w| w.1 == WriteReason::Keepalive).map(|w| (w.0, w.2)).collect();
        assert_eq!(keepalives.len(), 8, "{keepalives:?}");
        assert!(keepalives[0].0 > 1.0);
        assert_ne!(keepalives[1].1, [0; 4]);
        assert!(keepalives[2..].iter().all(|k| k.0 > 1.3 && k.1 == [0; 4]), "{keepalives:?}");
        let after: Vec<f64> = writes.iter().map(|w| w.0).filter(|&t| t > 0.99).collect();
        for k in after.windows(2) {
            assert!((k[1] - k[0] - 0.1).abs() < 1e-6, "{after:?}");
        }
        // The state at least every 50 ms throughout.
        assert!(publishes >= 40, "{publishes}");
    }

    #[test]
    fn deadman_zeroes_on_time_without_input() {
        let mut core = serving(BridgeConfig { keepalive_s: None, ..config() });
        core.on_twist(Twist2::new(0.2, 0.1, 0.3), 1.0).unwrap();
        let writes = run(&mut core, 1.0, 2.0);
        assert_eq!(writes.len(), 2);
        assert_ne!(duties(&writes[0].1), [0; 4]);
        let (t, zero) = &writes[1];
        assert_eq!(duties(zero), [0; 4]);
        assert!(*t > 1.3 && *t < 1.3 + 1e-5, "{t}");
    }

    #[test]
    fn estop_zeroes_at_once_and_latches() {
        let mut core = serving(config());
        core.on_twist(Twist2::new(0.2, 0.0, 0.0), 0.01).unwrap();
        assert_ne!(duties(&core.step(0.01, None).write.unwrap()), [0; 4]);
        core.on_estop(true, "test");
        // The link is still busy with the last update: the zero goes as soon as it may.
        let writes = run(&mut core, 0.011, 0.02);
        assert_eq!(duties(&writes[0].1), [0; 4]);
        assert!(writes[0].0 <= 0.01 + UPDATE_S);
        assert!(core.on_twist(Twist2::new(0.2, 0.0, 0.0), 0.05).is_err());
        assert_eq!(duties(&core.step(0.05, None).write.unwrap()), [0; 4]);
        core.on_estop(false, "");
        assert_eq!(duties(&core.step(0.06, None).write.unwrap()), [0; 4]);
        core.on_twist(Twist2::new(0.2, 0.0, 0.0), 0.07).unwrap();
        assert_ne!(duties(&core.step(0.07, None).write.unwrap()), [0; 4]);
    }

    #[test]
    fn bad_commands_zero_the_wheels() {
        let mut core = serving(config());
        core.on_twist(Twist2::new(0.2, 0.0, 0.0), 0.01).unwrap();
        core.step(0.01, None);
        core.on_bad_command(0.02);
        assert_eq!(duties(&core.step(0.02, None).write.unwrap()), [0; 4]);
        assert_eq!(core.gate_state(), GateState::Rejected);
        assert!(core.on_twist(Twist2::new(f64::INFINITY, 0.0, 0.0), 0.03).is_err());
        assert!(core.on_twist(Twist2::new(0.0, 0.0, 100.0), 0.03).is_err());
        let writes = run(&mut core, 0.03, 0.5);
        assert!(writes.iter().all(|(_, u)| duties(u) == [0; 4]));
    }

    #[test]
    fn raw_wheel_duties_reach_one_port() {
        let mut core = serving(config());
        core.on_wheel_duty(Wheel::RearLeft, 80, 0.01).unwrap();
        let u = core.step(0.01, None).write.unwrap();
        assert_eq!(u.commands, [(3, 0), (2, 0), (11, -80), (10, 0)]);
        assert_eq!(u.report.duty, [0, 0, 80, 0]);
    }

    #[test]
    fn link_faults_retry_with_backoff_and_zero_first_on_reopen() {
        let mut core = serving(config());
        core.on_twist(Twist2::new(0.2, 0.0, 0.0), 0.01).unwrap();
        let u = core.step(0.01, None).write.unwrap();
        // The write failed: the port went away.
        let report = core.on_link_down(0.01);
        assert_eq!(report, u.report, "the board keeps its last duties");
        let mut attempts = Vec::new();
        let mut t = 0.01;
        while t < 5.0 {
            core.on_twist(Twist2::new(0.2, 0.0, 0.0), t).unwrap();
            let step = core.step(t, None);
            assert_eq!(step.write, None);
            if step.open {
                attempts.push(t);
                core.on_open_failed(t);
            }
            t = core.next_wake_s(t);
        }
        let gaps: Vec<f64> = attempts.windows(2).map(|w| w[1] - w[0]).collect();
        for (gap, expected) in gaps.iter().zip([0.2, 0.4, 0.8, 1.6, 2.0]) {
            assert!((gap - expected).abs() < 1e-9, "{gaps:?}");
        }
        assert!((attempts[0] - 0.11).abs() < 1e-9);
        // Back: zeros first, although a twist is live.
        core.on_link_up(t);
        let first = core.step(t, None).write.unwrap();
        assert_eq!((first.reason, duties(&first)), (WriteReason::ZeroOnOpen, [0; 4]));
        let next = core.next_wake_s(t);
        let second = core.step(next, None).write.unwrap();
        assert_eq!(second.reason, WriteReason::Command);
        assert_ne!(duties(&second), [0; 4]);
    }
}

//! How the bridge drives the link: its configuration, and [`LinkPacer`], the model of the
//! serial transmit queue the pacing decides on.

use std::collections::BTreeMap;

use omni_mecanum::config::{Invalid, Validate};
use omni_mecanum::params::ReadOnly;
use omni_mecanum::robot::{RobotConfig, Safety, SourceConfig};
use omni_megapi::wire;
use serde::{Deserialize, Serialize};

/// How the bridge drives the link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BridgeConfig {
    /// Link speed, baud (8N1).
    pub baud: u32,
    /// Repeat the current duties this often even if unchanged, seconds; `None`: never.
    pub keepalive_s: Option<f64>,
    /// Publish the wheel state this often while the wheels turn, seconds (default 50 Hz, the
    /// simulator's rate). The loop (pose, controller, twist) runs at this rate.
    pub state_period_s: f64,
    /// ... and this often while parked (the wheels told zero), seconds.
    pub idle_state_period_s: f64,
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

/// The bridge's runtime parameters (`omni param`, `param/motor-bridge/*`): how often it
/// repeats the duties and reports the wheels, settable; robot.toml's `[safety]` and
/// `[sources]`, listed so they can be read, and read-only ([`BridgeParams::read_only`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeParams {
    /// [`BridgeConfig::keepalive_s`], seconds; 0: never.
    pub keepalive_s: f64,
    /// [`BridgeConfig::state_period_s`], seconds.
    pub state_period_s: f64,
    /// [`BridgeConfig::idle_state_period_s`], seconds.
    pub idle_state_period_s: f64,
    pub safety: Safety,
    pub sources: BTreeMap<String, SourceConfig>,
}

impl BridgeParams {
    pub fn new(config: &BridgeConfig, robot: &RobotConfig) -> Self {
        Self {
            keepalive_s: config.keepalive_s.unwrap_or(0.0),
            state_period_s: config.state_period_s,
            idle_state_period_s: config.idle_state_period_s,
            safety: robot.safety,
            sources: robot.sources.clone(),
        }
    }

    /// Safety limits are never changed at runtime: a stop that a parameter could loosen is
    /// not a safety limit (DESIGN.md section 7).
    pub fn read_only() -> Vec<ReadOnly> {
        vec![
            ReadOnly { pattern: "safety", why: "a safety limit" },
            ReadOnly { pattern: "sources", why: "the command arbitration, a safety rule" },
        ]
    }

    pub fn apply_to(&self, config: &mut BridgeConfig) {
        config.keepalive_s = (self.keepalive_s > 0.0).then_some(self.keepalive_s);
        config.state_period_s = self.state_period_s;
        config.idle_state_period_s = self.idle_state_period_s;
    }
}

impl Validate for BridgeParams {
    fn validate(&self) -> Result<(), Invalid> {
        let within = |key: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(Invalid::new(key, format!("must be {lo} to {hi} s, got {v}")))
            }
        };
        if self.keepalive_s != 0.0 {
            // Faster than a duty update takes on the link, it would be all the link did.
            within("keepalive_s", self.keepalive_s, 0.01, 10.0)
                .map_err(|e| Invalid::new(e.key, format!("{} (or 0: never)", e.message)))?;
        }
        within("state_period_s", self.state_period_s, 0.005, 1.0)?;
        within("idle_state_period_s", self.idle_state_period_s, self.state_period_s, 5.0).map_err(
            |e| Invalid::new(e.key, format!("{}: no faster than state_period_s", e.message)),
        )
    }
}

impl Default for BridgeConfig {
    fn default() -> Self {
        let baud = wire::DEFAULT_BAUD;
        Self {
            baud,
            keepalive_s: Some(0.1),
            state_period_s: 0.02,
            idle_state_period_s: 0.2,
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

/// How fast the model lets bytes leave, as a share of the nominal baud rate. A line paced at
/// exactly its nominal rate turns any shortfall of the reader (a USB adapter a little off
/// rate, a board or an emulator that falls behind) into a backlog, and on a pty the kernel's
/// queue does not show it: measured, the emulated board ran up to 350 ms behind the duties the
/// bridge had written. 5 % of headroom lets the far side catch up (304 updates/s at most at
/// 115200 baud instead of 320).
pub const LINE_RATE_SHARE: f64 = 0.95;

/// A model of the serial link's transmit queue: bytes leave at [`LINE_RATE_SHARE`] of the baud
/// rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkPacer {
    byte_s: f64,
    /// When the last byte written so far will have left, seconds.
    busy_until_s: f64,
}

impl LinkPacer {
    pub fn new(baud: u32) -> Self {
        Self {
            byte_s: wire::link_time_s(1, baud) / LINE_RATE_SHARE,
            busy_until_s: f64::NEG_INFINITY,
        }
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

#[cfg(test)]
mod tests {
    use omni_mecanum::params::{ParamTable, parse_value};

    use super::*;

    fn table() -> ParamTable<BridgeParams> {
        let params = BridgeParams::new(&BridgeConfig::default(), &RobotConfig::seed());
        ParamTable::new("motor-bridge", params, BridgeParams::read_only())
    }

    #[test]
    fn the_keepalive_and_the_periods_are_set_the_safety_limits_never() {
        let mut t = table();
        assert_eq!(t.set("keepalive_s", parse_value("0.2")).unwrap().previous, 0.1);
        let mut config = BridgeConfig::default();
        t.config().apply_to(&mut config);
        assert_eq!(config.keepalive_s, Some(0.2));
        // 0: never, as the command line's --keepalive-ms 0.
        t.set("keepalive_s", parse_value("0")).unwrap();
        t.config().apply_to(&mut config);
        assert_eq!(config.keepalive_s, None);
        for (name, value, why) in [
            ("keepalive_s", "0.001", "must be 0.01 to 10 s, got 0.001 (or 0: never)"),
            ("idle_state_period_s", "0.001", "no faster than state_period_s"),
            ("state_period_s", "-1", "must be 0.005 to 1 s"),
        ] {
            let err = t.set(name, parse_value(value)).unwrap_err().to_string();
            assert!(err.contains(why), "{name} = {value}: {err}");
        }
        for name in ["safety.command_timeout_s", "max_speed_m_s", "sources.teleop.priority"] {
            let err = t.set(name, parse_value("100")).unwrap_err().to_string();
            assert!(err.contains("read-only at runtime"), "{name}: {err}");
        }
        assert_eq!(t.config().safety, RobotConfig::seed().safety);
    }
}

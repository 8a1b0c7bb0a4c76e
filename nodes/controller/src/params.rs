//! The controller's parameters (`configs/controller/*.toml`) and their validation.

use omni_mecanum::config::{Invalid, Validate};
use omni_mecanum::params::ReadOnly;
use serde::{Deserialize, Serialize};

/// The gains of the law.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// Speed per metre of distance, 1/s.
    pub k_rho: f64,
    /// Turn rate per radian of `alpha` (bearing of the goal relative to the heading), 1/s.
    pub k_alpha: f64,
    /// Turn rate per radian of `beta` (goal heading relative to the bearing), 1/s.
    pub k_beta: f64,
}

/// Speed limits, applied as the seed applies them: above the maximum is cut to it, a nonzero
/// value below the minimum is raised to it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// m/s; 0 for no floor.
    #[serde(default)]
    pub v_min_m_s: f64,
    /// m/s
    pub v_max_m_s: f64,
    /// rad/s; 0 for no floor.
    #[serde(default)]
    pub w_min_rad_s: f64,
    /// rad/s
    pub w_max_rad_s: f64,
}

/// The controller's own arrival test (combined with the goal's tolerance: the tighter wins).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Arrival {
    /// On each of |dx| and |dy|, metres.
    pub xy_m: f64,
    /// On |dtheta|, radians.
    pub theta_rad: f64,
}

/// A linear and an angular rate of change of speed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rates {
    /// m/s^2
    pub linear_m_s2: f64,
    /// rad/s^2
    pub angular_rad_s2: f64,
}

/// `configs/controller/*.toml`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerParams {
    /// Control period, seconds (the seed: 0.05).
    pub dt_s: f64,
    /// A pose older than this many periods is stale: zero twist, `Hold::StalePose`.
    #[serde(default = "default_pose_timeout_ticks")]
    pub pose_timeout_ticks: u32,
    /// Wrap angle errors to (-pi, pi]. `false` is the seed: unwrapped differences of a heading
    /// kept in [-2pi, 2pi].
    #[serde(default = "yes")]
    pub wrap_angles: bool,
    /// Once the position is within tolerance, stop translating while the heading finishes, and
    /// once the heading is, stop turning while the position finishes. `false` is the seed: it
    /// keeps driving at `v_min` until both are in (and overshoots).
    #[serde(default = "yes")]
    pub settle: bool,
    pub gains: Gains,
    pub limits: Limits,
    pub arrival: Arrival,
    /// The deceleration the slow-down profile plans with; absent: no profile (the seed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub braking: Option<Rates>,
    /// Acceleration limits on the output; absent: none (the seed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub accel: Option<Rates>,
    /// Body twist components smaller than this are sent as exact zero; absent: none (the seed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deadband: Option<Deadband>,
    /// Driving back to a goal just reached when the estimate moves off it; absent: a reached
    /// goal stays reached (the seed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reacquire: Option<Reacquire>,
}

/// A reached goal is driven to again when, within `for_s` of reaching it, the estimate moves
/// further than `xy_m` / `theta_rad` from it: a landmark correction moved the estimate, so the
/// robot is not where it stopped (a course's `settle_s` holds the goal for this). After `for_s`
/// the goal stays reached whatever the estimate does, so a robot that has finished its course
/// never drives off on its own.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reacquire {
    /// On each of |dx| and |dy|, metres (wider than `arrival.xy_m`).
    pub xy_m: f64,
    /// On |dtheta|, radians (wider than `arrival.theta_rad`).
    pub theta_rad: f64,
    /// After first reaching the goal, seconds.
    pub for_s: f64,
}

/// Output components too small for the drive to carry out.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Deadband {
    /// On each of vx and vy, m/s.
    pub linear_m_s: f64,
    /// On wz, rad/s.
    pub angular_rad_s: f64,
}

fn default_pose_timeout_ticks() -> u32 {
    3
}

fn yes() -> bool {
    true
}

fn positive(key: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Invalid::new(key, format!("must be a positive number, got {v}")))
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Invalid::new(key, format!("must be a number >= 0, got {v}")))
    }
}

impl ControllerParams {
    /// What `omni param set` may not change while the controller runs: the period (the loop
    /// and the drive's arrival floor are sized by it at the start) and the form of the law.
    pub fn read_only() -> Vec<ReadOnly> {
        vec![
            ReadOnly { pattern: "dt_s", why: "the control period the loop was started with" },
            ReadOnly { pattern: "wrap_angles", why: "the form of the law, chosen at the start" },
        ]
    }
}

impl Validate for ControllerParams {
    fn validate(&self) -> Result<(), Invalid> {
        positive("dt_s", self.dt_s)?;
        if self.pose_timeout_ticks == 0 {
            return Err(Invalid::new("pose_timeout_ticks", "must be at least 1"));
        }
        positive("gains.k_rho", self.gains.k_rho)?;
        non_negative("gains.k_alpha", self.gains.k_alpha)?;
        non_negative("gains.k_beta", self.gains.k_beta)?;
        let l = &self.limits;
        positive("limits.v_max_m_s", l.v_max_m_s)?;
        non_negative("limits.v_min_m_s", l.v_min_m_s)?;
        if l.v_min_m_s > l.v_max_m_s {
            return Err(Invalid::new(
                "limits.v_min_m_s",
                format!("must not exceed v_max_m_s ({}), got {}", l.v_max_m_s, l.v_min_m_s),
            ));
        }
        positive("limits.w_max_rad_s", l.w_max_rad_s)?;
        non_negative("limits.w_min_rad_s", l.w_min_rad_s)?;
        if l.w_min_rad_s > l.w_max_rad_s {
            return Err(Invalid::new(
                "limits.w_min_rad_s",
                format!("must not exceed w_max_rad_s ({}), got {}", l.w_max_rad_s, l.w_min_rad_s),
            ));
        }
        positive("arrival.xy_m", self.arrival.xy_m)?;
        positive("arrival.theta_rad", self.arrival.theta_rad)?;
        if let Some(r) = self.reacquire {
            // Inside the arrival band it would re-drive a goal it has just reached: chatter.
            for (key, v, arrival) in [
                ("reacquire.xy_m", r.xy_m, self.arrival.xy_m),
                ("reacquire.theta_rad", r.theta_rad, self.arrival.theta_rad),
            ] {
                if !(v.is_finite() && v > arrival) {
                    return Err(Invalid::new(
                        key,
                        format!("must be a number above the arrival band ({arrival}), got {v}"),
                    ));
                }
            }
            non_negative("reacquire.for_s", r.for_s)?;
        }
        if let Some(d) = self.deadband {
            non_negative("deadband.linear_m_s", d.linear_m_s)?;
            non_negative("deadband.angular_rad_s", d.angular_rad_s)?;
        }
        for (table, rates) in [("braking", self.braking), ("accel", self.accel)] {
            if let Some(r) = rates {
                positive(&format!("{table}.linear_m_s2"), r.linear_m_s2)?;
                positive(&format!("{table}.angular_rad_s2"), r.angular_rad_s2)?;
            }
        }
        Ok(())
    }
}

impl ControllerParams {
    /// A pose received longer ago than this is stale, seconds.
    pub fn pose_timeout_s(&self) -> f64 {
        f64::from(self.pose_timeout_ticks) * self.dt_s
    }
}

//! The wheels' first-order response to their commanded speed, `omega' = (target - omega) / tau`:
//! small brushed gear motors carrying a robot reach a new duty's speed in some tens of
//! milliseconds. The simulator's plant turns its true wheels by this law, the estimator predicts
//! with it (`robot.toml` `[drive] motor_lag_s`, the model's own figure): one implementation.
//!
//! On a robot without encoders (the RB5's MegaPi reports nothing back) the wheel state says
//! what the wheels were commanded; without the lag the estimate turns ahead of the robot while
//! it speeds up and behind it while it slows down. That cancels once the robot is at rest, but a
//! landmark seen on the way compares the camera's true pose with an estimate a lag ahead (0.7
//! rad/s x 40 ms = 1.6 deg in a turn), and the correction stays when the robot stops.

/// A first-order lag with time constant `tau_s` (0: none, the wheels at their target at once).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorLag {
    tau_s: f64,
}

impl MotorLag {
    /// No lag: the seed's model.
    pub const NONE: MotorLag = MotorLag { tau_s: 0.0 };

    /// A lag of `tau_s` seconds; anything not a finite positive number is none.
    pub fn new(tau_s: f64) -> Self {
        Self { tau_s: if tau_s.is_finite() && tau_s > 0.0 { tau_s } else { 0.0 } }
    }

    pub fn tau_s(&self) -> f64 {
        self.tau_s
    }

    /// The response over an interval of `dt_s` (computed once for any number of wheels).
    pub fn over(&self, dt_s: f64) -> LagStep {
        if self.tau_s <= 0.0 {
            return LagStep { decay: 0.0, mean_share: 0.0 };
        }
        if !(dt_s.is_finite() && dt_s > 0.0) {
            // No time passes: the speed stays, and the mean over nothing is that speed.
            return LagStep { decay: 1.0, mean_share: 1.0 };
        }
        let decay = (-dt_s / self.tau_s).exp();
        // Mean of target + (omega0 - target) * e^(-t/tau) over the interval: the transient's share.
        LagStep { decay, mean_share: self.tau_s / dt_s * (1.0 - decay) }
    }
}

/// [`MotorLag::over`] one interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LagStep {
    decay: f64,
    mean_share: f64,
}

impl LagStep {
    /// A wheel at `omega` (rad/s) held at `target` for the interval: moves `omega` to its speed
    /// at the end and returns the mean speed over the interval (its angle turned / the
    /// interval), both exact. Without a lag, both are `target` to the bit.
    pub fn hold(&self, omega: &mut f64, target: f64) -> f64 {
        let mean = target + (*omega - target) * self.mean_share;
        *omega = target + (*omega - target) * self.decay;
        mean
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_lag_is_the_target_at_once() {
        let mut w = 3.0;
        assert_eq!(MotorLag::NONE.over(0.05).hold(&mut w, -1.25), -1.25);
        assert_eq!(w, -1.25);
        assert_eq!(MotorLag::new(-1.0), MotorLag::NONE);
        assert_eq!(MotorLag::new(f64::NAN), MotorLag::NONE);
    }

    #[test]
    fn the_step_response_is_first_order_and_its_mean_the_angle_turned() {
        let lag = MotorLag::new(0.04);
        // One interval of 50 ms against 1000 pieces of 50 us, from rest to 2 rad/s.
        let (mut one, mut fine) = (0.0, 0.0);
        let mean = lag.over(0.05).hold(&mut one, 2.0);
        let piece = lag.over(0.05e-3);
        let turned: f64 = (0..1000).map(|_| piece.hold(&mut fine, 2.0) * 0.05e-3).sum();
        assert!((one - 2.0 * (1.0 - (-0.05f64 / 0.04).exp())).abs() < 1e-12, "{one}");
        assert!((one - fine).abs() < 1e-9, "{one} {fine}");
        assert!((mean * 0.05 - turned).abs() < 1e-9, "{mean} {turned}");
        // Started and stopped, the lagged wheel turns what the command did.
        let (mut w, mut angle) = (0.0, 0.0);
        for target in [1.0, 1.0, 0.5, 0.0] {
            angle += lag.over(0.05).hold(&mut w, target) * 0.05;
        }
        for _ in 0..200 {
            angle += lag.over(0.05).hold(&mut w, 0.0) * 0.05;
        }
        assert!((angle - 2.5 * 0.05).abs() < 1e-12, "{angle}");
    }

    #[test]
    fn no_time_keeps_the_speed() {
        let mut w = 1.5;
        assert_eq!(MotorLag::new(0.04).over(0.0).hold(&mut w, 0.0), 1.5);
        assert_eq!(w, 1.5);
    }
}

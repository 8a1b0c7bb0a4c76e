//! Shaping the law's output: the seed's speed clamp and the acceleration limit, pure functions
//! of plain numbers.

use omni_protocol::Twist2;

/// The seed's clamp: `|x| > max` -> `+-max`, `|x| < min` -> `+-min` (zero counts as negative,
/// as in the seed's `v_min if v > 0 else -v_min`; with `min = 0` nothing is raised).
pub(crate) fn seed_limit(x: f64, min: f64, max: f64) -> f64 {
    if x.abs() > max {
        if x > 0.0 { max } else { -max }
    } else if x.abs() < min {
        if x > 0.0 { min } else { -min }
    } else {
        x
    }
}

/// Moves from `from` toward `to` by at most `max_linear` (on the velocity vector) and
/// `max_angular`.
pub(crate) fn limit_change(from: Twist2, to: Twist2, max_linear: f64, max_angular: f64) -> Twist2 {
    let (dvx, dvy) = (to.vx - from.vx, to.vy - from.vy);
    let dv = dvx.hypot(dvy);
    let k = if dv > max_linear { max_linear / dv } else { 1.0 };
    let dw = (to.wz - from.wz).clamp(-max_angular, max_angular);
    Twist2::new(from.vx + dvx * k, from.vy + dvy * k, from.wz + dw)
}

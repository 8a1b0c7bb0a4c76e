//! The `omni simulate --trajectory` CSV, written with the `csv` crate: one row per lockstep
//! tick, floats to fixed decimals, the columns `omni plot` reads by name.

use std::io::Write;

use omni_lockstep::StepRow;
use serde::Serialize;

use crate::plot;

/// A float written with a fixed number of decimals (`t` to 0.1 ms, poses to the micrometre).
struct Fixed<const DECIMALS: usize>(f64);

impl<const DECIMALS: usize> Serialize for Fixed<DECIMALS> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&format_args!("{:.*}", DECIMALS, self.0))
    }
}

/// One `--trajectory` row. The field names are the header, [`plot::CSV_HEADER`] (`omni plot`
/// reads the file by those names).
#[derive(Serialize)]
pub struct TrajectoryRow {
    t: Fixed<4>,
    x: Fixed<6>,
    y: Fixed<6>,
    theta: Fixed<6>,
    truth_x: Fixed<6>,
    truth_y: Fixed<6>,
    truth_theta: Fixed<6>,
    vx: Fixed<6>,
    vy: Fixed<6>,
    wz: Fixed<6>,
    duty_fl: i16,
    duty_fr: i16,
    duty_rl: i16,
    duty_rr: i16,
    /// The estimate's standard deviations ([`omni_planner::SettleSigma::of`]): what a course's
    /// `settle_sigma` waits on.
    sigma_xy_m: Fixed<6>,
    sigma_theta_rad: Fixed<6>,
}

impl From<&StepRow> for TrajectoryRow {
    fn from(r: &StepRow) -> Self {
        let [duty_fl, duty_fr, duty_rl, duty_rr] = r.duty;
        let (sigma_xy_m, sigma_theta_rad) = omni_planner::SettleSigma::of(&r.covariance);
        TrajectoryRow {
            t: Fixed(r.t_s),
            x: Fixed(r.estimate.x),
            y: Fixed(r.estimate.y),
            theta: Fixed(r.estimate.theta),
            truth_x: Fixed(r.truth.x),
            truth_y: Fixed(r.truth.y),
            truth_theta: Fixed(r.truth.theta),
            vx: Fixed(r.twist.vx),
            vy: Fixed(r.twist.vy),
            wz: Fixed(r.twist.wz),
            duty_fl,
            duty_fr,
            duty_rl,
            duty_rr,
            sigma_xy_m: Fixed(sigma_xy_m),
            sigma_theta_rad: Fixed(sigma_theta_rad),
        }
    }
}

/// The `--trajectory` CSV: the header, then one row per step.
pub fn trajectory_writer<W: Write>(out: W) -> csv::Result<csv::Writer<W>> {
    // The header is written up front (serde would write it with the first row only).
    let mut w = csv::WriterBuilder::new().has_headers(false).from_writer(out);
    w.write_record(plot::CSV_HEADER.split(','))?;
    Ok(w)
}

#[cfg(test)]
mod tests {
    use super::*;
    use omni_protocol::{GoalState, GoalStatus, Header, Pose2, Twist2};

    #[test]
    fn trajectory_rows_are_the_plot_header_with_fixed_decimals() {
        let row = StepRow {
            t_s: 0.05,
            estimate: Pose2::new(-0.1, 0.25, 1.0 / 3.0),
            covariance: [1e-4, 0.0, 0.0, 1e-4, 0.0, 1e-3],
            truth: Pose2::new(-0.1, 0.25, 0.3333334),
            twist: Twist2::new(-0.3, 0.0, 0.0),
            duty: [-12, -12, -255, 7],
            status: GoalStatus {
                header: Header::default(),
                id: 1,
                state: GoalState::Active,
                hold: None,
                distance: 1.0,
                heading_error: 0.0,
            },
        };
        let mut w = trajectory_writer(Vec::new()).unwrap();
        w.serialize(TrajectoryRow::from(&row)).unwrap();
        let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
        assert_eq!(
            text,
            format!(
                "{}\n0.0500,-0.100000,0.250000,0.333333,-0.100000,0.250000,0.333333,\
                 -0.300000,0.000000,0.000000,-12,-12,-255,7,0.010000,0.031623\n",
                plot::CSV_HEADER
            )
        );
        // serde's own header for the row is the same list of names.
        let mut named = csv::Writer::from_writer(Vec::new());
        named.serialize(TrajectoryRow::from(&row)).unwrap();
        let named = String::from_utf8(named.into_inner().unwrap()).unwrap();
        assert_eq!(named.lines().next(), Some(plot::CSV_HEADER));
    }
}

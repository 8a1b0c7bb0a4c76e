//! What `omni plot` reads: the CSV of `omni simulate --trajectory` (the `csv` crate with
//! serde) and MCAP recordings (streamed through [`omni_bag::BagReader`], keeping only the
//! series a picture needs).

use std::collections::BTreeMap;
use std::path::Path;

use omni_protocol::codec::AnyMessage;
use omni_protocol::{Pose2, Topic, Wheel};
use serde::Deserialize;

use super::{TrajectoryPlot, TrajectorySample, WheelPlot, WheelSample};
use crate::BadInput;

/// The columns of `omni simulate --trajectory`.
pub const CSV_HEADER: &str = "t,x,y,theta,truth_x,truth_y,truth_theta,vx,vy,wz,duty_fl,duty_fr,\
                              duty_rl,duty_rr,sigma_xy_m,sigma_theta_rad";

fn csv_error(path: &Path, line: u64, msg: impl std::fmt::Display) -> anyhow::Error {
    BadInput(format!("{}:{line}: {msg}", path.display())).into()
}

fn finite(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if v.is_finite() { Ok(v) } else { Err(format!("{v} is not finite")) }
}

fn number<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    finite(&String::deserialize(d)?).map_err(serde::de::Error::custom)
}

fn optional_number<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    Option::<String>::deserialize(d)?
        .map(|s| finite(&s).map_err(serde::de::Error::custom))
        .transpose()
}

/// The columns [`CsvRow`] reads as numbers.
const NUMERIC_COLUMNS: [&str; 11] = [
    "t",
    "x",
    "y",
    "theta",
    "truth_x",
    "truth_y",
    "truth_theta",
    "duty_fl",
    "duty_fr",
    "duty_rl",
    "duty_rr",
];

/// One row of the simulate CSV; other columns (vx, vy, wz, the sigmas) are ignored.
#[derive(Debug, Deserialize)]
struct CsvRow {
    #[serde(deserialize_with = "number")]
    t: f64,
    #[serde(deserialize_with = "number")]
    x: f64,
    #[serde(deserialize_with = "number")]
    y: f64,
    #[serde(deserialize_with = "number")]
    theta: f64,
    #[serde(default, deserialize_with = "optional_number")]
    truth_x: Option<f64>,
    #[serde(default, deserialize_with = "optional_number")]
    truth_y: Option<f64>,
    #[serde(default, deserialize_with = "optional_number")]
    truth_theta: Option<f64>,
    #[serde(default, deserialize_with = "optional_number")]
    duty_fl: Option<f64>,
    #[serde(default, deserialize_with = "optional_number")]
    duty_fr: Option<f64>,
    #[serde(default, deserialize_with = "optional_number")]
    duty_rl: Option<f64>,
    #[serde(default, deserialize_with = "optional_number")]
    duty_rr: Option<f64>,
}

/// A file's name for titles.
fn title_of(path: &Path) -> String {
    path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into())
}

/// Reads the `omni simulate --trajectory` CSV: the trajectory, and the wheel duties (the CSV
/// has no wheel speeds). Columns are found by name; `truth_*` and `duty_*` may be missing.
pub fn read_csv(path: &Path) -> anyhow::Result<(TrajectoryPlot, WheelPlot)> {
    let file = std::fs::File::open(path)
        .map_err(|e| BadInput(format!("{}: cannot read: {e}", path.display())))?;
    // Flexible: a blank or whitespace-only line is skipped, a short row named below.
    let mut reader =
        csv::ReaderBuilder::new().trim(csv::Trim::All).flexible(true).from_reader(file);
    let headers = reader.headers().map_err(|e| csv_error(path, 1, e))?.clone();
    if headers.is_empty() || headers.iter().all(str::is_empty) {
        return Err(csv_error(path, 1, format!("empty file; expected the header {CSV_HEADER}")));
    }
    let has = |name: &str| headers.iter().any(|c| c == name);
    if let Some(missing) = ["t", "x", "y", "theta"].into_iter().find(|c| !has(c)) {
        return Err(csv_error(
            path,
            1,
            format!("no column {missing:?} in the header (expected {CSV_HEADER})"),
        ));
    }
    let truth = ["truth_x", "truth_y", "truth_theta"].into_iter().all(has);
    let duty = Wheel::ALL.iter().all(|w| has(&format!("duty_{}", w.short())));

    let name = title_of(path);
    let mut trajectory = TrajectoryPlot { title: name.clone(), ..Default::default() };
    let mut wheels = WheelPlot { title: format!("{name}: wheels"), samples: Vec::new() };
    let mut record = csv::StringRecord::new();
    loop {
        let line = reader.position().line();
        match reader.read_record(&mut record) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => return Err(csv_error(path, line, e)),
        }
        let line = record.position().map_or(line, |p| p.line());
        if record.iter().all(str::is_empty) {
            continue;
        }
        if record.len() != headers.len() {
            let msg = format!("{} fields, the header has {}", record.len(), headers.len());
            return Err(csv_error(path, line, msg));
        }
        let row: CsvRow = record.deserialize(Some(&headers)).map_err(|e| {
            // Name the column: serde's error from `finite` does not know which field it was.
            let bad = headers.iter().zip(record.iter()).find_map(|(column, value)| {
                let numeric = NUMERIC_COLUMNS.contains(&column);
                numeric.then(|| finite(value).err().map(|why| format!("{column}: {why}"))).flatten()
            });
            csv_error(path, line, bad.unwrap_or_else(|| e.to_string()))
        })?;
        let t_s = row.t;
        let truth = match (truth, row.truth_x, row.truth_y, row.truth_theta) {
            (true, Some(x), Some(y), Some(theta)) => Some(Pose2::new(x, y, theta)),
            _ => None,
        };
        let estimate = Pose2::new(row.x, row.y, row.theta);
        trajectory.samples.push(TrajectorySample { t_s, estimate, truth, covariance: None });
        if let (true, Some(fl), Some(fr), Some(rl), Some(rr)) =
            (duty, row.duty_fl, row.duty_fr, row.duty_rl, row.duty_rr)
        {
            wheels.samples.push(WheelSample { t_s, duty: [fl, fr, rl, rr], omega: None });
        }
    }
    Ok((trajectory, wheels))
}

/// What one robot's messages give the pictures; times are log (receive) times, ns.
#[derive(Debug, Default)]
struct RobotSeries {
    /// The earliest message of this robot on any omni topic: t = 0 of the pictures.
    t0_ns: u64,
    poses: Vec<(u64, Pose2)>,
    truth: Vec<(u64, Pose2)>,
    /// One waypoint per goal id, the first seen.
    goals: Vec<(u32, Pose2)>,
    wheels: Vec<(u64, [f64; 4], [f64; 4])>,
}

/// Builds both plots from a recording's messages, pushed one at a time: `state/pose`
/// (estimate), `sim/truth` (paired with the estimate nearest in receive time), `plan/goal`
/// (waypoints), `state/wheels`. Only those series are kept, per robot.
#[derive(Debug, Default)]
pub struct PlotExtractor {
    robots: BTreeMap<String, RobotSeries>,
}

impl PlotExtractor {
    /// One decoded message received on `key` at `log_time_ns`.
    pub fn push(&mut self, key: &str, log_time_ns: u64, message: &AnyMessage) {
        let Ok(key) = key.parse::<omni_protocol::Key>() else {
            return;
        };
        let s = self
            .robots
            .entry(key.robot.to_string())
            .or_insert_with(|| RobotSeries { t0_ns: log_time_ns, ..Default::default() });
        s.t0_ns = s.t0_ns.min(log_time_ns);
        match (key.topic, message) {
            (Topic::StatePose, AnyMessage::PoseEstimate(p)) => s.poses.push((log_time_ns, p.pose)),
            (Topic::SimTruth, AnyMessage::PoseEstimate(p)) => s.truth.push((log_time_ns, p.pose)),
            (Topic::PlanGoal, AnyMessage::Goal(g))
                if !s.goals.iter().any(|(id, _)| *id == g.id) =>
            {
                s.goals.push((g.id, g.pose));
            }
            (Topic::StateWheels, AnyMessage::WheelState(w)) => {
                s.wheels.push((log_time_ns, w.duty.map(f64::from), w.omega));
            }
            _ => {}
        }
    }

    /// The plots of `robot`, or of the only robot there is.
    pub fn finish(
        self,
        title: &str,
        robot: Option<&str>,
    ) -> anyhow::Result<(TrajectoryPlot, WheelPlot)> {
        let names = || self.robots.keys().cloned().collect::<Vec<_>>().join(", ");
        let robot = match robot {
            Some(r) if self.robots.contains_key(r) => r.to_owned(),
            Some(r) => {
                let msg = format!("{title}: no robot {r:?} in the recording (robots: {})", names());
                return Err(BadInput(msg).into());
            }
            None => match self.robots.len() {
                0 => {
                    let msg = format!("{title}: no omni messages in the recording");
                    return Err(BadInput(msg).into());
                }
                1 => self.robots.keys().next().cloned().unwrap_or_default(),
                _ => {
                    return Err(BadInput(format!(
                        "{title}: the recording has several robots ({}); choose one with --robot",
                        names()
                    ))
                    .into());
                }
            },
        };
        let mut robots = self.robots;
        let s = robots.remove(&robot).unwrap_or_default();
        let t_s = |t: u64| t.saturating_sub(s.t0_ns) as f64 * 1e-9;
        let seconds = |v: &[(u64, Pose2)]| {
            let mut out: Vec<(f64, Pose2)> = v.iter().map(|&(t, p)| (t_s(t), p)).collect();
            out.sort_by(|a, b| a.0.total_cmp(&b.0));
            out
        };
        let (poses, truth) = (seconds(&s.poses), seconds(&s.truth));
        let mut wheels = WheelPlot { title: format!("{title}: wheels"), samples: Vec::new() };
        wheels.samples = s
            .wheels
            .iter()
            .map(|&(t, duty, omega)| WheelSample { t_s: t_s(t), duty, omega: Some(omega) })
            .collect();
        wheels.samples.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));

        // Truth without estimates (a simulator alone) is still worth a picture.
        let samples = if poses.is_empty() {
            truth
                .iter()
                .map(|&(t, p)| TrajectorySample {
                    t_s: t,
                    estimate: p,
                    truth: None,
                    covariance: None,
                })
                .collect()
        } else {
            poses
                .iter()
                .map(|&(t, estimate)| TrajectorySample {
                    t_s: t,
                    estimate,
                    truth: nearest(&truth, t, 0.25),
                    covariance: None,
                })
                .collect()
        };
        let trajectory = TrajectoryPlot {
            title: format!("{title} ({robot})"),
            samples,
            waypoints: s.goals.into_iter().map(|(_, p)| p).collect(),
            ..Default::default()
        };
        Ok((trajectory, wheels))
    }
}

/// The value in `series` (sorted by time) nearest to `t`, if within `within_s`.
pub(super) fn nearest(series: &[(f64, Pose2)], t: f64, within_s: f64) -> Option<Pose2> {
    let i = series.partition_point(|(ts, _)| *ts < t);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|j| series.get(j))
        .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
        .filter(|(ts, _)| (ts - t).abs() <= within_s)
        .map(|(_, p)| *p)
}

/// Streams a recording and builds the plots.
pub fn read_mcap(path: &Path, robot: Option<&str>) -> anyhow::Result<(TrajectoryPlot, WheelPlot)> {
    let mut extractor = PlotExtractor::default();
    for m in crate::bag::open(path)? {
        if let Ok(message) = &m.decoded {
            extractor.push(m.key(), m.log_time_ns, message);
        }
    }
    extractor.finish(&title_of(path), robot)
}

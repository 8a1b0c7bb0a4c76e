//! The detector checked on rendered frames: one tag at each point of a grid of ranges,
//! bearings and incidences, rendered through a camera, seen through [`TagSight`], and
//! compared with where it was drawn. The suite asserts issue 15's bounds on it; the bench
//! prints its figures for other noise and blur; `omni tags --check` runs it for your camera.

use std::f64::consts::PI;

use omni_landmarks::{CameraMount, Landmark, LandmarkMap, Observation};
use omni_mecanum::{Rng, wrap_angle};
use omni_protocol::Pose2;

use crate::camera::PinholeCamera;
use crate::detect::DetectorOptions;
use crate::render::{RenderOptions, render};
use crate::sight::TagSight;

/// Ranges, metres; bearings and incidences, degrees.
pub const RANGES_M: [f64; 5] = [0.5, 1.0, 1.5, 2.0, 2.5];
pub const BEARINGS_DEG: [f64; 3] = [-20.0, 0.0, 20.0];
pub const INCIDENCES_DEG: [f64; 7] = [-60.0, -45.0, -30.0, 0.0, 30.0, 45.0, 60.0];

/// Issue 15's position bound: 2 cm out to 1 m, growing to 4 cm at 2.5 m.
pub fn position_bound_m(range_m: f64) -> f64 {
    0.02 + (range_m - 1.0).max(0.0) * 0.02 / 1.5
}

/// Issue 15's yaw bound, radians.
pub const YAW_BOUND_RAD: f64 = 2.0 * PI / 180.0;

/// One frame of the grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Case {
    pub range_m: f64,
    pub bearing_deg: f64,
    pub incidence_deg: f64,
}

/// What one frame gave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    pub case: Case,
    /// The tag was found, with its id, and its pose solved.
    pub found: bool,
    /// Other ids reported in the frame (there is one tag).
    pub false_ids: usize,
    /// The tag's centre, estimated against drawn, in the level plane, metres.
    pub position_error_m: f64,
    /// |estimated - drawn| yaw, radians.
    pub yaw_error_rad: f64,
}

impl Outcome {
    pub fn within_bounds(&self) -> bool {
        self.found
            && self.false_ids == 0
            && self.position_error_m <= position_bound_m(self.case.range_m)
            && self.yaw_error_rad <= YAW_BOUND_RAD
    }
}

/// Every case of the grid, range by range.
pub fn cases() -> impl Iterator<Item = Case> {
    RANGES_M.into_iter().flat_map(|range_m| {
        BEARINGS_DEG.into_iter().flat_map(move |bearing_deg| {
            INCIDENCES_DEG.into_iter().map(move |incidence_deg| Case {
                range_m,
                bearing_deg,
                incidence_deg,
            })
        })
    })
}

/// Renders and sees every case with `size_m` tags (ids 0, 1, ... in turn), noise from `seed`.
pub fn run(
    camera: &PinholeCamera,
    size_m: f64,
    render_options: &RenderOptions,
    detector: DetectorOptions,
    seed: u64,
) -> Result<Vec<Outcome>, crate::detect::DetectorError> {
    let mut rng = Rng::new(seed);
    let mut out = Vec::new();
    for (i, case) in cases().enumerate() {
        let b = case.bearing_deg.to_radians();
        let tag = Landmark {
            id: i as u32 % crate::family::TAG36H11_IDS,
            x_m: case.range_m * b.cos(),
            y_m: case.range_m * b.sin(),
            yaw_rad: wrap_angle(b + PI + case.incidence_deg.to_radians()),
            size_m,
        };
        let map = LandmarkMap::new(&[tag]);
        let robot = Pose2::new(0.0, 0.0, 0.0);
        let frame =
            render(camera, CameraMount::CENTRE, robot, &map, render_options, &mut || rng.normal());
        let truth = omni_landmarks::observe(robot, CameraMount::CENTRE, &tag);
        let mut sight = TagSight::new(detector, *camera, map)?;
        let seen = sight.look(&frame.image);
        let mine = seen.detections.iter().find(|d| d.id == tag.id);
        let false_ids = seen.detections.len() - usize::from(mine.is_some()) + seen.unknown.len();
        let outcome = match mine {
            Some(d) => {
                let est = Observation {
                    range_m: d.range_m,
                    bearing_rad: d.bearing_rad,
                    yaw_rad: d.yaw_rad,
                };
                Outcome {
                    case,
                    found: true,
                    false_ids,
                    position_error_m: planar_distance_m(&est, &truth),
                    yaw_error_rad: wrap_angle(est.yaw_rad - truth.yaw_rad).abs(),
                }
            }
            None => Outcome {
                case,
                found: false,
                false_ids,
                position_error_m: f64::INFINITY,
                yaw_error_rad: f64::INFINITY,
            },
        };
        out.push(outcome);
    }
    Ok(out)
}

fn planar_distance_m(a: &Observation, b: &Observation) -> f64 {
    let p = |o: &Observation| (o.range_m * o.bearing_rad.cos(), o.range_m * o.bearing_rad.sin());
    let ((ax, ay), (bx, by)) = (p(a), p(b));
    (ax - bx).hypot(ay - by)
}

/// The worst figures at each range, as a markdown table.
pub fn table(outcomes: &[Outcome]) -> String {
    let mut s = String::from(
        "| range | frames | found | worst position | bound | worst yaw | within bounds |\n|---|---|---|---|---|---|---|\n",
    );
    for range in RANGES_M {
        let at: Vec<_> = outcomes.iter().filter(|o| o.case.range_m == range).collect();
        let found: Vec<_> = at.iter().filter(|o| o.found).collect();
        let worst = |f: fn(&Outcome) -> f64| found.iter().map(|o| f(o)).fold(0.0, f64::max);
        s += &format!(
            "| {range} m | {} | {} | {:.2} cm | {:.1} cm | {:.2} deg | {} |\n",
            at.len(),
            found.len(),
            worst(|o| o.position_error_m) * 100.0,
            position_bound_m(range) * 100.0,
            worst(|o| o.yaw_error_rad).to_degrees(),
            at.iter().filter(|o| o.within_bounds()).count(),
        );
    }
    s
}

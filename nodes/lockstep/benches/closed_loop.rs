//! Closing the loop, measured (issue 14's targets): the lockstep on the realistic plant over
//! many noise seeds, open loop (dead reckoning) against closed loop (the EKF and the camera),
//! on the closed-loop course and map, on the seed's course in the 10 ft arena, and with the
//! camera's detections 0.5 s late; then SLAM on the arena square driven twice; then the control
//! steps per second with a map. The robot model is the realistic plant's, calibrated
//! (configs/plants/realistic-robot.toml), with robot.toml as shipped (uncalibrated) beside it.
//! Prints markdown tables for BENCHMARKS.md.
//!
//!   cargo bench -p omni-lockstep --bench closed_loop      (OMNI_BENCH_SEEDS=20 by default)

use std::path::{Path, PathBuf};
use std::time::Instant;

use omni_landmarks::LandmarkMap;
use omni_lockstep::{Localization, Lockstep, Outcome, Setup};
use omni_mecanum::config::load;
use omni_mecanum::wrap_angle;
use omni_protocol::Pose2;
use omni_simulator::{PlantCamera, PlantConfig};

fn configs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

/// The realistic plant's robot model, calibrated; and robot.toml as shipped (dead zones 0).
const CALIBRATED: &str = "plants/realistic-robot.toml";
const SHIPPED: &str = "robot.toml";

fn setup(course: &str, initial: Pose2, localization: Localization, seed: u64) -> Setup {
    setup_with(CALIBRATED, course, initial, localization, seed)
}

fn setup_with(
    robot: &str,
    course: &str,
    initial: Pose2,
    localization: Localization,
    seed: u64,
) -> Setup {
    let c = configs();
    let controller: omni_controller::ControllerParams =
        load(&c.join("controller/default.toml")).expect("controller");
    let mut plant: PlantConfig = load(&c.join("plants/realistic.toml")).expect("plant");
    plant.seed = seed;
    Setup {
        robot: load(&c.join(robot)).expect("robot"),
        dt_s: controller.dt_s,
        controller,
        course: load(&c.join("courses").join(course)).expect("course"),
        plant,
        initial,
        localization,
        ekf: Default::default(),
    }
}

fn map(name: &str) -> LandmarkMap {
    load(&configs().join("maps").join(name)).expect("map")
}

/// Truth against goal: cm, deg.
fn err(truth: Pose2, goal: Pose2) -> (f64, f64) {
    (
        (truth.x - goal.x).hypot(truth.y - goal.y) * 100.0,
        wrap_angle(truth.theta - goal.theta).to_degrees().abs(),
    )
}

/// One run's worst waypoint (cm, deg) when the controller first reported it reached and when
/// the planner moved on (after the course's settle_s), and its final truth against the last
/// goal.
struct Score {
    arrival: (f64, f64),
    settled: (f64, f64),
    last: (f64, f64),
}

fn score(o: &Outcome, initial: Pose2) -> Score {
    assert!(o.completed, "the course did not finish");
    // A first waypoint at the start pose is reached where the robot was put down: not scored.
    let skip = usize::from(o.waypoints.first().is_some_and(|w| w.goal == initial));
    let worst = |pose: fn(&omni_lockstep::WaypointResult) -> Pose2| {
        o.waypoints.iter().skip(skip).fold((0.0f64, 0.0f64), |(c, d), w| {
            let (ec, ed) = err(pose(w), w.goal);
            (c.max(ec), d.max(ed))
        })
    };
    let last = o.waypoints.last().expect("waypoints").goal;
    Score {
        arrival: worst(|w| w.truth),
        settled: worst(|w| w.settled_truth),
        last: err(o.final_truth, last),
    }
}

fn p95(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 * 0.95).ceil() as usize).clamp(1, v.len()) - 1]
}

fn max(v: &[f64]) -> f64 {
    v.iter().copied().fold(0.0, f64::max)
}

/// Open against closed loop over `seeds`, one table row per seed and a summary.
fn compare(
    title: &str,
    course: &str,
    initial: Pose2,
    walls: &LandmarkMap,
    seeds: u64,
    latency_s: Option<f64>,
) {
    println!("\n### {title}\n");
    println!(
        "| seed | open, uncalibrated: worst waypoint / final cm | open: worst waypoint cm / deg | open: final cm / deg | closed: worst waypoint at arrival cm / deg | closed: worst waypoint settled cm / deg | closed: final cm / deg | detections used / rejected | closed, uncalibrated: worst settled cm / deg, final cm / deg |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let (mut ow, mut ca, mut cw, mut cwd, mut cf, mut cfd) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut uw, mut uwd, mut uf, mut ufd) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut uow = Vec::new();
    for seed in 1..=seeds {
        let open = Lockstep::new(&setup(course, initial, Localization::DeadReckoning, seed))
            .run(1_000_000, |_| {});
        let closed_with = |robot: &str| {
            let mut s = setup_with(robot, course, initial, Localization::Map(walls.clone()), seed);
            if let Some(l) = latency_s {
                s.plant.camera =
                    Some(PlantCamera { latency_s: l, ..s.plant.camera.unwrap_or_default() });
            }
            Lockstep::new(&s).run(1_000_000, |_| {})
        };
        let closed = closed_with(CALIBRATED);
        let dead = setup_with(SHIPPED, course, initial, Localization::DeadReckoning, seed);
        let uo = score(&Lockstep::new(&dead).run(1_000_000, |_| {}), initial);
        let u = score(&closed_with(SHIPPED), initial);
        let open = score(&open, initial);
        let c = score(&closed, initial);
        let d = closed.detections.unwrap_or_default();
        println!(
            "| {seed} | {:.1} / {:.1} | {:.1} / {:.1} | {:.1} / {:.1} | {:.2} / {:.2} | {:.2} / {:.2} | {:.2} / {:.2} | {} / {} | {:.2} / {:.2}, {:.2} / {:.2} |",
            uo.settled.0,
            uo.last.0,
            open.settled.0,
            open.settled.1,
            open.last.0,
            open.last.1,
            c.arrival.0,
            c.arrival.1,
            c.settled.0,
            c.settled.1,
            c.last.0,
            c.last.1,
            d.used,
            d.rejected + d.unknown + d.too_late,
            u.settled.0,
            u.settled.1,
            u.last.0,
            u.last.1
        );
        uow.push(uo.settled.0);
        uw.push(u.settled.0);
        uwd.push(u.settled.1);
        uf.push(u.last.0);
        ufd.push(u.last.1);
        ow.push(open.settled.0);
        ca.push(c.arrival.0);
        cw.push(c.settled.0);
        cwd.push(c.settled.1);
        cf.push(c.last.0);
        cfd.push(c.last.1);
    }
    println!(
        "\nOver {seeds} seeds: open loop worst waypoint p95 {:.1} cm (max {:.1}; uncalibrated {:.1}); closed loop worst waypoint at arrival p95 {:.2} cm (max {:.2}), settled p95 {:.2} cm (max {:.2} cm, {:.2} deg), final max {:.2} cm / {:.2} deg.",
        p95(ow.clone()),
        max(&ow),
        max(&uow),
        p95(ca.clone()),
        max(&ca),
        p95(cw.clone()),
        max(&cw),
        max(&cwd),
        max(&cf),
        max(&cfd)
    );
    println!(
        "Uncalibrated (robot.toml as shipped), closed loop: worst waypoint settled p95 {:.2} cm (max {:.2} cm, {:.2} deg), final max {:.2} cm / {:.2} deg.",
        p95(uw.clone()),
        max(&uw),
        max(&uwd),
        max(&uf),
        max(&ufd)
    );
}

fn slam(seeds: u64) {
    println!("\n### SLAM: the arena square driven twice, no map at the start\n");
    println!(
        "| seed | mapped | map mean error cm | map worst cm | final truth cm / deg | open loop final cm |"
    );
    println!("|---|---|---|---|---|---|");
    let walls = map("arena-8.toml");
    for seed in 1..=seeds {
        let slam = Localization::Slam { walls: walls.clone(), slam: Default::default() };
        let mut s = setup("arena-square.toml", Pose2::default(), slam, seed);
        s.course.loops = 2;
        let o = Lockstep::new(&s).run(1_000_000, |_| {});
        let mut open =
            setup("arena-square.toml", Pose2::default(), Localization::DeadReckoning, seed);
        open.course.loops = 2;
        let open = Lockstep::new(&open).run(1_000_000, |_| {});
        let errs: Vec<f64> = o
            .landmarks
            .iter()
            .filter_map(|l| {
                l.estimate.map(|e| (e[0] - l.truth[0]).hypot(e[1] - l.truth[1]) * 100.0)
            })
            .collect();
        let last = o.waypoints.last().expect("waypoints").goal;
        let (fc, fd) = err(o.final_truth, last);
        let (oc, _) = err(open.final_truth, last);
        println!(
            "| {seed} | {} of {} | {:.2} | {:.2} | {fc:.2} / {fd:.2} | {oc:.1} |",
            errs.len(),
            o.landmarks.len(),
            errs.iter().sum::<f64>() / errs.len().max(1) as f64,
            max(&errs)
        );
    }
}

fn speed() {
    println!("\n### Control steps per second (`omni simulate --map`'s loop)\n");
    println!("| run | steps | wall s | steps/s |");
    println!("|---|---|---|---|");
    for (name, loc) in [
        ("dead reckoning", Localization::DeadReckoning),
        ("closed-loop map", Localization::Map(map("closed-loop.toml"))),
        ("SLAM", Localization::Slam { walls: map("closed-loop.toml"), slam: Default::default() }),
    ] {
        let mut s = setup("closed-loop.toml", Pose2::default(), loc, 42);
        s.course.loops = 20;
        let started = Instant::now();
        let o = Lockstep::new(&s).run(10_000_000, |_| {});
        let wall = started.elapsed().as_secs_f64();
        println!("| {name} | {} | {wall:.3} | {:.0} |", o.steps, o.steps as f64 / wall);
    }
}

fn main() {
    let seeds: u64 =
        std::env::var("OMNI_BENCH_SEEDS").ok().and_then(|s| s.parse().ok()).unwrap_or(20);
    let closed = map("closed-loop.toml");
    let arena = map("arena-8.toml");
    let seed_arena = "the seed's course in the arena (configs/courses/seed-arena.toml, from (1, -1, 0)), arena-8 map";
    let start = Pose2::default();
    compare("closed-loop course and map", "closed-loop.toml", start, &closed, seeds, None);
    let start = Pose2::new(1.0, -1.0, 0.0);
    compare(seed_arena, "seed-arena.toml", start, &arena, seeds, None);
    let name = "closed-loop course and map, detections 0.5 s late";
    compare(name, "closed-loop.toml", Pose2::default(), &closed, seeds, Some(0.5));
    slam(seeds.min(10));
    speed();
}

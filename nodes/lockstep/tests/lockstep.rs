//! The lockstep simulator against the seed and against the numbers the default controller must
//! reach: seed mode reproduces the seed's own simulation; the default controller is precise,
//! quiet and not slow; the realistic plant drifts, repeatably.

use std::path::{Path, PathBuf};

use omni_lockstep::seed::RobotSimulator;
use omni_lockstep::{Localization, Lockstep, Outcome, Setup, StepRow};
use omni_mecanum::config::load;
use omni_mecanum::{RobotConfig, wrap_angle};
use omni_protocol::{GoalState, Pose2};

fn configs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

fn setup(controller: &str, course: &str, plant: &str) -> Setup {
    let c = configs();
    let controller: omni_controller::ControllerParams =
        load(&c.join("controller").join(controller)).unwrap();
    Setup {
        robot: load(&c.join("robot.toml")).unwrap(),
        dt_s: controller.dt_s,
        controller,
        course: load(&c.join("courses").join(course)).unwrap(),
        plant: load(&c.join("plants").join(plant)).unwrap(),
        initial: Pose2::default(),
        localization: Localization::DeadReckoning,
        ekf: Default::default(),
    }
}

fn run(setup: &Setup) -> (Outcome, Vec<StepRow>) {
    let mut rows = Vec::new();
    let outcome = Lockstep::new(setup).run(1_000_000, |r| rows.push(*r));
    assert!(outcome.completed, "the course did not finish: {outcome:?}");
    assert_eq!(outcome.refused, Some(0));
    (outcome, rows)
}

fn distance(a: Pose2, b: Pose2) -> f64 {
    (a.x - b.x).hypot(a.y - b.y)
}

#[test]
fn seed_mode_reproduces_the_seeds_own_simulation() {
    let s = setup("seed.toml", "seed-sim.toml", "ideal.toml");
    let goals: Vec<Pose2> = s.course.goals().iter().map(|(p, _)| *p).collect();
    let reference = RobotSimulator::new().visualize_simulation(&goals);
    let (ours, _) = run(&s);
    assert_eq!(ours.waypoints.len(), reference.len());
    for (i, (w, (steps, pose))) in ours.waypoints.iter().zip(&reference).enumerate() {
        assert!(w.reached);
        assert!(w.steps.abs_diff(*steps) <= 2, "waypoint {i}: {} steps, the seed {steps}", w.steps);
        // Every arrival within 2 cm of the seed's (ours drives integer duties).
        assert!(distance(w.truth, *pose) < 0.02, "waypoint {i}: {:?} vs {pose:?}", w.truth);
        assert!(wrap_angle(w.truth.theta - pose.theta).abs() < 0.02);
    }
    let seed_final = reference.last().unwrap().1;
    assert!(distance(ours.final_truth, seed_final) < 0.02);
    // The seed stops up to 20 cm short of each waypoint: its arrival box, reproduced.
    assert!(distance(ours.final_truth, Pose2::default()) > 0.1);
}

/// The ticks of the last `window_s` before each arrival, and the ticks after it (until the next
/// goal), for each goal.
fn check_quiet_arrivals(rows: &[StepRow], dt_s: f64, what: &str) {
    let window = (0.5 / dt_s).round() as usize;
    let mut arrivals = 0;
    for (i, r) in rows.iter().enumerate() {
        if r.status.state == GoalState::Reached {
            assert!(r.twist.is_zero(), "{what}: nonzero twist after Reached at {}", r.t_s);
            assert_eq!(r.duty, [0; 4], "{what}: wheels turning after Reached at {}", r.t_s);
        }
        let arrived = r.status.state == GoalState::Reached
            && i > 0
            && rows[i - 1].status.state == GoalState::Active
            && rows[i - 1].status.id == r.status.id;
        if !arrived {
            continue;
        }
        arrivals += 1;
        let last = &rows[i.saturating_sub(window)..i];
        for (name, component) in [
            ("vx", Box::new(|r: &StepRow| r.twist.vx) as Box<dyn Fn(&StepRow) -> f64>),
            ("vy", Box::new(|r: &StepRow| r.twist.vy)),
            ("wz", Box::new(|r: &StepRow| r.twist.wz)),
        ] {
            // A sign flip: from clearly positive to clearly negative or back (1e-9 only
            // ignores float noise like sin(pi)).
            for pair in last.windows(2) {
                let (a, b) = (component(&pair[0]), component(&pair[1]));
                assert!(
                    !(a > 1e-9 && b < -1e-9 || a < -1e-9 && b > 1e-9),
                    "{what}: {name} flips sign {a} -> {b} at {} s, before arriving at {} s",
                    pair[1].t_s,
                    r.t_s
                );
            }
        }
    }
    assert!(arrivals > 0);
}

#[test]
fn the_default_controller_is_precise_quiet_and_not_slow() {
    for course in ["seed-sim.toml", "seed-robot.toml"] {
        let s = setup("default.toml", course, "ideal.toml");
        let (ours, rows) = run(&s);
        assert_eq!(ours.waypoints.len(), 6);
        for (i, w) in ours.waypoints.iter().enumerate() {
            assert!(w.reached, "{course} waypoint {i}");
            let e = distance(w.truth, w.goal);
            let e_theta = wrap_angle(w.truth.theta - w.goal.theta).abs();
            assert!(e < 0.01, "{course} waypoint {i}: {:.2} cm off", e * 100.0);
            assert!(e_theta < 1f64.to_radians(), "{course} waypoint {i}: {e_theta} rad off");
            // On the ideal plant the estimate is the truth.
            assert!(distance(w.truth, w.estimate) < 1e-9);
        }
        check_quiet_arrivals(&rows, s.dt_s, course);
        let (seed, _) = run(&setup("seed.toml", course, "ideal.toml"));
        assert!(
            ours.steps as f64 <= 1.5 * seed.steps as f64,
            "{course}: {} steps, seed mode {}",
            ours.steps,
            seed.steps
        );
    }
}

#[test]
fn the_default_controller_is_quiet_at_other_rates() {
    for dt in [0.02, 0.1] {
        let mut s = setup("default.toml", "seed-sim.toml", "ideal.toml");
        s.controller.dt_s = dt;
        s.dt_s = dt;
        let (ours, rows) = run(&s);
        for w in &ours.waypoints {
            assert!(distance(w.truth, w.goal) < 0.01, "dt {dt}: {w:?}");
        }
        check_quiet_arrivals(&rows, dt, &format!("dt {dt}"));
    }
}

#[test]
fn the_dwell_holds_the_robot_still() {
    let s = setup("default.toml", "seed-robot.toml", "ideal.toml");
    let (_, rows) = run(&s);
    // 1 s of dwell at 20 Hz after each of the first five waypoints: at least 20 ticks of
    // Reached per goal, all exactly still.
    for id in 1..=5 {
        let still =
            rows.iter().filter(|r| r.status.id == id && r.status.state == GoalState::Reached);
        assert!(still.clone().count() >= 20, "goal {id}");
        assert!(still.clone().all(|r| r.twist.is_zero()));
    }
}

#[test]
fn loops_run_the_course_again() {
    let mut s = setup("default.toml", "seed-sim.toml", "ideal.toml");
    s.course.loops = 3;
    let (ours, _) = run(&s);
    assert_eq!(ours.waypoints.len(), 18);
    let ids: Vec<u32> = ours.waypoints.iter().map(|w| w.goal_id).collect();
    assert_eq!(ids, (1..=18).collect::<Vec<_>>());
    assert_eq!(ours.waypoints[17].loop_index, 2);
    for (i, w) in ours.waypoints.iter().enumerate() {
        assert_eq!((w.index, w.loop_index), (i % 6, (i / 6) as u32), "visit {i}");
        assert!(w.finished_s.is_some_and(|t| t > w.issued_s) && !w.aborted, "visit {i}");
    }
    assert!(ours.waypoints.iter().all(|w| w.reached && distance(w.truth, w.goal) < 0.01));
}

#[test]
fn the_realistic_plant_drifts_the_same_way_for_the_same_seed() {
    let s = setup("default.toml", "seed-sim.toml", "realistic.toml");
    let (a, _) = run(&s);
    let (b, _) = run(&s);
    assert_eq!(a, b, "deterministic");
    let drift = distance(a.final_truth, a.final_estimate);
    assert!(drift > 0.01, "drift {drift}");
    // The estimate still ends at the goal: the loop is closed on the estimate.
    assert!(distance(a.final_estimate, Pose2::default()) < 0.01);
    let mut other = s.clone();
    other.plant.seed += 1;
    let (c, _) = run(&other);
    assert_ne!(distance(c.final_truth, c.final_estimate), drift, "the seed matters");
    // The seed's controller on the same plant drifts too.
    let (d, _) = run(&setup("seed.toml", "seed-sim.toml", "realistic.toml"));
    assert!(distance(d.final_truth, d.final_estimate) > 0.01);
}

/// The realistic plant driven by its calibrated model (dead zones 12-16, boosted): the smallest
/// turn is 1.34 deg a tick, wider than the 0.5 deg arrival band across, and a controller that
/// asked for 0.5 deg jumped across its goal forever (6 of 20 seeds on this course ran into the
/// per-goal time limit). It stops within half a step instead, and every course finishes; with
/// the dead reckoning's drift gone (the calibrated model believes what the wheels do) the robot
/// ends near the goal even open loop.
#[test]
fn a_calibrated_robot_with_dead_zones_finishes_its_courses() {
    for (course, seeds) in [("seed-sim.toml", 1..=4), ("closed-loop.toml", 1..=4)] {
        for seed in seeds {
            let mut s = setup("default.toml", course, "realistic.toml");
            s.robot = load(&configs().join("plants/realistic-robot.toml")).unwrap();
            s.plant.seed = seed;
            let o = Lockstep::new(&s).run(100_000, |_| {});
            assert!(o.completed, "{course}, seed {seed}: did not finish in {} s", o.sim_time_s);
            let goals = o.waypoints.len() as f64;
            assert!(o.sim_time_s < 12.0 * goals, "{course}, seed {seed}: {} s", o.sim_time_s);
            let theta = wrap_angle(o.final_estimate.theta - o.waypoints.last().unwrap().goal.theta);
            assert!(theta.abs() < 0.8f64.to_radians(), "{course}, seed {seed}: {theta} rad");
        }
    }
}

#[test]
fn the_robot_config_is_the_seed_robot() {
    assert_eq!(setup("default.toml", "seed-sim.toml", "ideal.toml").robot, RobotConfig::seed());
}

#[test]
fn random_courses_are_precise_and_quiet() {
    // Seeded, so the same 100 courses every run: goals anywhere in 4 x 4 m, any heading.
    let mut rng = omni_simulator::Rng::new(7);
    for trial in 0..100 {
        let mut text = String::from("waypoints = [\n");
        for _ in 0..5 {
            let (x, y) = (rng.uniform() * 4.0 - 2.0, rng.uniform() * 4.0 - 2.0);
            let theta = (rng.uniform() * 2.0 - 1.0) * std::f64::consts::PI;
            text += &format!("  [{x}, {y}, {theta}],\n");
        }
        text += "]\n";
        let mut s = setup("default.toml", "seed-sim.toml", "ideal.toml");
        s.course = omni_mecanum::config::parse("random.toml", &text).unwrap();
        let (ours, rows) = run(&s);
        for w in &ours.waypoints {
            assert!(distance(w.truth, w.goal) < 0.01, "trial {trial}: {w:?}");
            assert!(wrap_angle(w.truth.theta - w.goal.theta).abs() < 1f64.to_radians());
        }
        check_quiet_arrivals(&rows, s.dt_s, &format!("trial {trial}: {text}"));
    }
}

/// Counts allocations made on threads that asked to be counted.
struct CountingAlloc;

thread_local! {
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    static ALLOCATIONS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

unsafe impl std::alloc::GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.with(|n| n.set(n.get() + 1));
        }
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

#[test]
fn a_tick_allocates_nothing() {
    let map: omni_landmarks::LandmarkMap = load(&configs().join("maps/closed-loop.toml")).unwrap();
    let runs = [
        ("ideal.toml", "seed-sim.toml", Localization::DeadReckoning),
        ("realistic.toml", "seed-sim.toml", Localization::DeadReckoning),
        ("realistic.toml", "closed-loop.toml", Localization::Map(map.clone())),
        (
            "realistic.toml",
            "closed-loop.toml",
            Localization::Slam { walls: map, slam: Default::default() },
        ),
    ];
    for (plant, course, localization) in runs {
        let kind = match &localization {
            Localization::DeadReckoning => "dead reckoning",
            Localization::Map(_) => "map",
            Localization::Slam { .. } => "slam",
        };
        let mut s = setup("default.toml", course, plant);
        s.localization = localization;
        // SLAM's joint covariance is 99 x 99 (32 landmarks): two loops keep a debug run short.
        s.course.loops = if kind == "slam" { 2 } else { 10 };
        let mut sim = Lockstep::new(&s);
        COUNTING.with(|c| c.set(true));
        let mut ticks = 0;
        while sim.tick().is_some() {
            ticks += 1;
        }
        COUNTING.with(|c| c.set(false));
        assert!(ticks > 50 * u64::from(s.course.loops), "{kind}: {ticks} ticks");
        assert_eq!(
            ALLOCATIONS.with(|n| n.get()),
            0,
            "{plant} {course} {kind}: allocations in {ticks} ticks"
        );
        // One sender, every interval accounted: nothing re-baselined, no gap.
        let e = sim.estimator();
        assert_eq!(
            (e.rebaselines(), e.gaps().count()),
            (0, 0),
            "{plant}: {:?}",
            e.last_rebaseline()
        );
    }
}

/// Each row carries the covariance of the estimate the controller acted on (the plot draws its
/// ellipses): with the landmarks the filter keeps it small; without, it only grows.
#[test]
fn rows_carry_the_estimates_covariance() {
    let map: omni_landmarks::LandmarkMap = load(&configs().join("maps/closed-loop.toml")).unwrap();
    let mut s = setup("default.toml", "closed-loop.toml", "realistic.toml");
    let (_, open) = run(&s);
    s.localization = Localization::Map(map);
    let mut sim = Lockstep::new(&s);
    let mut closed = Vec::new();
    while let Some(row) = sim.tick() {
        // The estimator's pose at the tick, unchanged by the wheel state stamped then.
        assert_eq!(row.covariance, sim.estimator().estimate().covariance, "t {}", row.t_s);
        closed.push(row);
    }
    let position_var = |r: &StepRow| r.covariance[0] + r.covariance[3];
    for r in open.iter().chain(&closed) {
        assert!(r.covariance.iter().all(|c| c.is_finite()), "{r:?}");
        assert!(r.covariance[0] >= 0.0 && r.covariance[3] >= 0.0 && r.covariance[5] >= 0.0);
    }
    let (open_end, closed_end) = (open.last().unwrap(), closed.last().unwrap());
    let closed_max = closed.iter().map(position_var).fold(0.0, f64::max);
    assert!(position_var(open_end) > 0.0, "dead reckoning's covariance grows");
    assert!(
        position_var(closed_end) < 0.5 * position_var(open_end),
        "closed {closed_max} at most, end {}; open end {}",
        position_var(closed_end),
        position_var(open_end)
    );
}

/// The seed's course in the 10 ft arena, closed loop on the realistic plant with its calibrated
/// model (the wheels' lag included): every waypoint settles within 3 cm and 2 deg of its goal,
/// the blind two as well (they look first: `look_theta`), and the course ends within 2 cm and
/// 1 deg. Without the looks seed 4 settles 3.9 cm off at (-1, 1); without the lag in the
/// estimator its turn back at (-1, 0) ends 2.05 deg off.
#[test]
fn the_seed_course_in_the_arena_closes_the_loop_at_every_waypoint() {
    let map: omni_landmarks::LandmarkMap = load(&configs().join("maps/arena-8.toml")).unwrap();
    for seed in 1..=4 {
        let mut s = setup("default.toml", "seed-arena.toml", "realistic.toml");
        s.robot = load(&configs().join("plants/realistic-robot.toml")).unwrap();
        s.plant.seed = seed;
        s.initial = Pose2::new(1.0, -1.0, 0.0);
        s.localization = Localization::Map(map.clone());
        let (o, _) = run(&s);
        assert_eq!(o.waypoints.len(), 6, "seed {seed}: the waypoints, not their looks");
        for w in &o.waypoints {
            let off = distance(w.settled_truth, w.goal);
            let turn = wrap_angle(w.settled_truth.theta - w.goal.theta).abs();
            assert!(
                off < 0.03 && turn < 2f64.to_radians(),
                "seed {seed}, waypoint {}: settled {off} m, {turn} rad off {:?}",
                w.index,
                w.goal
            );
        }
        let end = o.waypoints.last().unwrap().goal;
        let (off, turn) =
            (distance(o.final_truth, end), wrap_angle(o.final_truth.theta - end.theta).abs());
        assert!(off < 0.02 && turn < 1f64.to_radians(), "seed {seed}: final {off} m, {turn} rad");
    }
}

//! The controller core at its boundaries: holds, arrival, angles, the seed's quirks, limits.

use std::f64::consts::PI;
use std::path::Path;

use omni_controller::{Controller, ControllerOutput, ControllerParams};
use omni_mecanum::config::{load, parse};
use omni_mecanum::wrap_angle;
use omni_protocol::{
    BridgeStatus, Goal, GoalState, Header, Hold, LinkStatus, Pose2, PoseEstimate, Tolerance, Twist2,
};

fn params(name: &str) -> ControllerParams {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/controller").join(name);
    load(&path).unwrap()
}

fn goal(id: u32, x: f64, y: f64, theta: f64, tol: (f64, f64)) -> Goal {
    Goal {
        header: Header::default(),
        id,
        pose: Pose2::new(x, y, theta),
        tolerance: Tolerance { xy_m: tol.0, theta_rad: tol.1 },
        last: false,
    }
}

const SEED_TOL: (f64, f64) = (0.2, 0.3);

fn pose(x: f64, y: f64, theta: f64) -> PoseEstimate {
    PoseEstimate {
        header: Header::default(),
        pose: Pose2::new(x, y, theta),
        twist: Twist2::ZERO,
        gaps: 0,
        last_gap_s: 0.0,
        covariance: [0.0; 6],
        through: None,
    }
}

/// A controller with a goal and a pose, both received at `t`, stepped at `t`.
fn one_step(p: ControllerParams, g: Goal, at: PoseEstimate) -> ControllerOutput {
    let mut c = Controller::new(p);
    c.on_goal(&g);
    c.on_pose(&at, 0.0);
    c.step(0.0)
}

#[test]
fn the_shipped_parameters() {
    let seed = params("seed.toml");
    assert_eq!((seed.gains.k_rho, seed.gains.k_alpha, seed.gains.k_beta), (2.0, 1.0, 1.0));
    assert_eq!((seed.limits.v_min_m_s, seed.limits.v_max_m_s), (0.10, 0.30));
    assert_eq!(seed.limits.w_min_rad_s, 0.0);
    assert!((seed.limits.w_max_rad_s - 40f64.to_radians()).abs() < 1e-15);
    assert_eq!((seed.dt_s, seed.arrival.xy_m, seed.arrival.theta_rad), (0.05, 0.2, 0.3));
    assert!(!seed.wrap_angles && !seed.settle);
    assert!(seed.braking.is_none() && seed.accel.is_none() && seed.deadband.is_none());
    let default = params("default.toml");
    assert!(default.wrap_angles && default.settle && default.accel.is_some());
    assert_eq!(default.limits.v_min_m_s, 0.0, "no v_min floor");
    assert!(default.arrival.xy_m * 2f64.sqrt() < 0.01, "arrival inside 1 cm");
    assert!(default.arrival.theta_rad < 1f64.to_radians(), "arrival inside 1 deg");
    assert!(default.gains.k_rho * default.dt_s <= 0.25, "no overshoot with a tick of delay");
    assert_eq!(default.pose_timeout_ticks, 3);
}

#[test]
fn bad_parameters_name_the_key_and_line() {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/controller/default.toml"),
    )
    .unwrap();
    let bad = text.replacen("k_rho = 4.0", "k_rho = -4.0", 1);
    let line = bad.lines().position(|l| l.starts_with("k_rho")).unwrap() + 1;
    let err = parse::<ControllerParams>("c.toml", &bad).unwrap_err().to_string();
    assert_eq!(err, format!("c.toml:{line}: gains.k_rho: must be a positive number, got -4"));
    let nan = text.replacen("v_max_m_s = 0.30", "v_max_m_s = nan", 1);
    assert!(
        parse::<ControllerParams>("c.toml", &nan)
            .unwrap_err()
            .to_string()
            .contains("limits.v_max_m_s")
    );
    let floor = text.replacen("v_min_m_s = 0.0", "v_min_m_s = 0.5", 1);
    let err = parse::<ControllerParams>("c.toml", &floor).unwrap_err().to_string();
    assert!(err.contains("limits.v_min_m_s: must not exceed v_max_m_s"), "{err}");
    let unknown = text.replacen("[gains]", "[gains]\nk_theta = 1.0", 1);
    let err = parse::<ControllerParams>("c.toml", &unknown).unwrap_err().to_string();
    assert!(err.contains("unknown field `k_theta`"), "{err}");
    let zero = text.replacen("pose_timeout_ticks = 3", "pose_timeout_ticks = 0", 1);
    assert!(
        parse::<ControllerParams>("c.toml", &zero)
            .unwrap_err()
            .to_string()
            .contains("pose_timeout_ticks")
    );
}

#[test]
fn holds_output_exactly_zero_and_say_why() {
    for p in [params("seed.toml"), params("default.toml")] {
        let mut c = Controller::new(p);
        let out = c.step(0.0);
        assert!(out.twist.is_zero());
        assert_eq!((out.status.id, out.status.hold), (0, Some(Hold::NoGoal)));

        c.on_goal(&goal(1, 1.0, 0.0, 0.0, SEED_TOL));
        let out = c.step(0.05);
        assert!(out.twist.is_zero());
        assert_eq!((out.status.id, out.status.hold), (1, Some(Hold::NoPose)));

        // Staleness is judged on the local receive time only: a stamp from long ago is fine.
        let mut old = pose(0.0, 0.0, 0.0);
        old.header.stamp_ns = 1;
        c.on_pose(&old, 0.10);
        let out = c.step(0.10);
        assert!(!out.twist.is_zero());
        assert_eq!((out.status.state, out.status.hold), (GoalState::Active, None));
        // 3 ticks of 0.05 s: still fresh at 0.14 s of age, stale at 0.16 s.
        assert!(c.step(0.24).status.hold.is_none());
        let out = c.step(0.26);
        assert!(out.twist.is_zero());
        assert_eq!(out.status.hold, Some(Hold::StalePose));
        assert!((out.status.distance - 1.0).abs() < 1e-12, "the last pose still says how far");
        c.on_pose(&pose(0.0, 0.0, 0.0), 0.3);
        assert!(!c.step(0.3).twist.is_zero(), "a fresh pose resumes");
    }
}

fn bridge(source: Option<&str>, estop: Option<&str>) -> BridgeStatus {
    BridgeStatus {
        estop: estop.map(str::to_owned),
        source: source.map(str::to_owned),
        ..BridgeStatus::new("simulator", LinkStatus::Simulated)
    }
}

#[test]
fn a_higher_source_holds_the_controller_and_the_course_resumes_without_a_jump() {
    let p = params("default.toml");
    let a = p.accel.expect("the default has an acceleration limit");
    let dt_s = p.dt_s;
    let mut c = Controller::new(p);
    c.on_goal(&goal(1, 1.0, 0.0, 0.0, SEED_TOL));
    let mut t = 0.0;
    let mut last = Twist2::ZERO;
    // Driving at full speed for a second.
    for _ in 0..50 {
        c.on_bridge_status(&bridge(Some("controller"), None));
        c.on_pose(&pose(0.0, 0.0, 0.0), t);
        last = c.step(t).twist;
        t += 0.02;
    }
    assert!(last.vx > 0.2, "{last:?}");
    // teleop takes over: zero, goal kept (Active, held as Overridden), not aborted.
    c.on_bridge_status(&bridge(Some("teleop"), None));
    for _ in 0..10 {
        c.on_pose(&pose(0.3, 0.2, 0.5), t);
        let out = c.step(t);
        assert!(out.twist.is_zero());
        assert_eq!(
            (out.status.id, out.status.state, out.status.hold),
            (1, GoalState::Active, Some(Hold::Overridden))
        );
        t += 0.02;
    }
    // Back to the controller after a slow spell (a parked robot's poses come at 5 Hz): from
    // zero, at most the acceleration limit of one period per step.
    t += 0.2;
    c.on_bridge_status(&bridge(Some("controller"), None));
    let mut prev = Twist2::ZERO;
    let mut h = dt_s;
    for _ in 0..30 {
        c.on_pose(&pose(0.3, 0.2, 0.5), t);
        let out = c.step(t);
        assert_eq!((out.status.state, out.status.hold), (GoalState::Active, None));
        let dv = (out.twist.vx - prev.vx).hypot(out.twist.vy - prev.vy);
        assert!(dv <= a.linear_m_s2 * h + 1e-9, "a jump of {dv} m/s in one step of {h} s");
        prev = out.twist;
        t += 0.02;
        h = 0.02;
    }
    assert!(prev.vx.hypot(prev.vy) > 0.2, "the course resumed: {prev:?}");
    // A bridge that reports a latch holds the controller like an e-stop.
    c.on_bridge_status(&bridge(None, Some("restarted after a crash")));
    c.on_pose(&pose(0.3, 0.2, 0.5), t);
    assert_eq!(c.step(t).status.hold, Some(Hold::EStop));
}

#[test]
fn estop_holds_before_driving_and_aborts_while_driving() {
    let mut c = Controller::new(params("default.toml"));
    c.on_estop(true);
    c.on_goal(&goal(1, 1.0, 0.0, 0.0, SEED_TOL));
    c.on_pose(&pose(0.0, 0.0, 0.0), 0.0);
    let out = c.step(0.0);
    assert!(out.twist.is_zero());
    assert_eq!((out.status.state, out.status.hold), (GoalState::Active, Some(Hold::EStop)));
    c.on_estop(false);
    assert!(!c.step(0.05).twist.is_zero(), "never driven: resumes on release");
    c.on_estop(true);
    c.on_pose(&pose(0.0, 0.0, 0.0), 0.1);
    let out = c.step(0.1);
    assert!(out.twist.is_zero());
    assert_eq!((out.status.state, out.status.hold), (GoalState::Aborted, Some(Hold::EStop)));
    c.on_estop(false);
    let out = c.step(0.15);
    assert!(out.twist.is_zero(), "an aborted goal stays aborted");
    assert_eq!((out.status.state, out.status.hold), (GoalState::Aborted, None));
    c.on_goal(&goal(2, 1.0, 0.0, 0.0, SEED_TOL));
    let out = c.step(0.2);
    assert_eq!(out.status.state, GoalState::Active);
    assert!(!out.twist.is_zero());
}

#[test]
fn a_goal_behind_is_driven_to_backwards_without_turning() {
    for p in [params("seed.toml"), params("default.toml")] {
        let out = one_step(p, goal(1, -1.0, 0.0, 0.0, SEED_TOL), pose(0.0, 0.0, 0.0));
        assert!(out.twist.vx < 0.0, "{:?}", out.twist);
        assert!(out.twist.vy.abs() < 1e-12 && out.twist.wz.abs() < 1e-12, "{:?}", out.twist);
    }
    // The seed at full speed at once; the default ramps up at its acceleration limit.
    let seed =
        one_step(params("seed.toml"), goal(1, -1.0, 0.0, 0.0, SEED_TOL), pose(0.0, 0.0, 0.0));
    assert!((seed.twist.vx + 0.30).abs() < 1e-12);
    let p = params("default.toml");
    let out = one_step(p, goal(1, -1.0, 0.0, 0.0, SEED_TOL), pose(0.0, 0.0, 0.0));
    assert!((out.twist.vx + p.accel.unwrap().linear_m_s2 * p.dt_s).abs() < 1e-12);
    // Facing away from a goal straight ahead in the world: body frame says backward.
    let out = one_step(params("default.toml"), goal(1, 1.0, 0.0, PI, SEED_TOL), pose(0.0, 0.0, PI));
    assert!(out.twist.vx < 0.0 && out.twist.wz == 0.0, "{:?}", out.twist);
}

#[test]
fn a_goal_at_the_current_pose_is_reached_at_once_and_stays_reached() {
    let mut latched = params("default.toml");
    latched.reacquire = None;
    for p in [params("seed.toml"), latched] {
        let mut c = Controller::new(p);
        c.on_goal(&goal(7, 0.5, -0.5, 1.0, SEED_TOL));
        c.on_pose(&pose(0.5, -0.5, 1.0), 0.0);
        let out = c.step(0.0);
        assert_eq!(out.twist, Twist2::ZERO);
        assert_eq!(
            (out.status.id, out.status.state, out.status.hold),
            (7, GoalState::Reached, None)
        );
        // Latched: pushed off the goal, re-sent the same goal, still zero.
        c.on_pose(&pose(0.0, 0.0, 0.0), 0.05);
        c.on_goal(&goal(7, 0.5, -0.5, 1.0, SEED_TOL));
        let out = c.step(0.05);
        assert_eq!(out.twist, Twist2::ZERO);
        assert_eq!(out.status.state, GoalState::Reached);
    }
}

#[test]
fn a_reached_goal_is_driven_to_again_if_the_estimate_moves_off_it_soon_after() {
    let p = params("default.toml");
    let band = p.reacquire.expect("default.toml reacquires");
    let g = goal(3, 1.0, 0.0, 0.0, SEED_TOL);
    let reached = |c: &mut Controller| {
        c.on_goal(&g);
        c.on_pose(&pose(1.0, 0.0, 0.0), 0.0);
        assert_eq!(c.step(0.0).status.state, GoalState::Reached);
    };
    // A landmark correction inside the band: still reached, still zero.
    let mut c = Controller::new(p);
    reached(&mut c);
    c.on_pose(&pose(1.0 - 0.9 * band.xy_m, 0.0, 0.9 * band.theta_rad), 0.05);
    let out = c.step(0.05);
    assert_eq!((out.status.state, out.twist), (GoalState::Reached, Twist2::ZERO));
    // Beyond it: driving back, from zero at the acceleration limit, toward the goal.
    c.on_pose(&pose(1.0 - 2.0 * band.xy_m, 0.0, 0.0), 0.10);
    let out = c.step(0.10);
    assert_eq!((out.status.id, out.status.state, out.status.hold), (3, GoalState::Active, None));
    let a = p.accel.expect("default.toml limits acceleration");
    assert!(out.twist.vx > 0.0 && out.twist.vx <= a.linear_m_s2 * p.dt_s + 1e-12, "{out:?}");
    // An e-stop on the way back: zero, and the goal stays reached (the planner has counted it;
    // an abort would make it issue the waypoint again as the next one).
    c.on_estop(true);
    let out = c.step(0.15);
    assert_eq!(out.twist, Twist2::ZERO);
    assert_eq!((out.status.state, out.status.hold), (GoalState::Reached, Some(Hold::EStop)));
    c.on_estop(false);
    assert_eq!(c.step(0.20).status.state, GoalState::Active, "released: drives back again");
    // Back at the goal: reached again.
    c.on_pose(&pose(1.0, 0.0, 0.0), 0.25);
    assert_eq!(c.step(0.25).status.state, GoalState::Reached);

    // Later than for_s after reaching it, a reached goal stays reached: a robot that finished
    // its course does not drive off when it is carried away.
    let mut c = Controller::new(p);
    reached(&mut c);
    let late = band.for_s + 0.05;
    c.on_pose(&pose(0.0, 0.0, 0.0), late);
    let out = c.step(late);
    assert_eq!((out.status.state, out.twist), (GoalState::Reached, Twist2::ZERO));
}

#[test]
fn headings_across_pi_turn_the_short_way_except_in_seed_mode() {
    let g = goal(1, 0.0, 0.0, 3.1, SEED_TOL);
    let out = one_step(params("default.toml"), g, pose(0.0, 0.0, -3.1));
    assert!(out.twist.wz < 0.0, "from -3.1 clockwise to 3.1 is 0.08 rad: {:?}", out.twist);
    assert!((out.status.heading_error + (2.0 * PI - 6.2)).abs() < 1e-12);
    assert_eq!((out.twist.vx, out.twist.vy), (0.0, 0.0), "no translation on the spot");
    // The seed subtracts unwrapped: 6.2 rad counter-clockwise, the long way round.
    let out = one_step(params("seed.toml"), g, pose(0.0, 0.0, -3.1));
    assert!((out.twist.wz - 40f64.to_radians()).abs() < 1e-12, "{:?}", out.twist);
    // Arrival across +-pi counts with wrapped angles: pi - 0.001 and -pi + 0.001 are 0.002 rad
    // apart.
    let tight = goal(1, 0.0, 0.0, PI - 0.001, (0.01, 0.01));
    let out = one_step(params("default.toml"), tight, pose(0.0, 0.0, -PI + 0.001));
    assert_eq!(out.status.state, GoalState::Reached);
}

#[test]
fn the_seed_heading_is_continuous_like_the_seeds_own() {
    // Turning counter-clockwise through pi: the estimate wraps to -pi, the seed's heading does
    // not (it only normalises beyond 2 pi), so a goal at 3.5 rad is 0.1 rad ahead.
    let mut c = Controller::new(params("seed.toml"));
    c.on_goal(&goal(1, 0.0, 0.0, 3.5, SEED_TOL));
    c.on_pose(&pose(0.0, 0.0, 3.0), 0.0);
    c.step(0.0);
    c.on_pose(&pose(0.0, 0.0, 3.4 - 2.0 * PI), 0.05);
    let out = c.step(0.05);
    assert_eq!(out.status.state, GoalState::Reached, "{out:?}");
}

#[test]
fn the_seeds_v_min_floor_and_its_zero_quirk() {
    // 3 cm to go: the seed still drives at v_min = 0.1 m/s.
    let out =
        one_step(params("seed.toml"), goal(1, 0.3, 0.0, 0.0, (0.01, 0.3)), pose(0.27, 0.0, 0.0));
    assert!((out.twist.vx - 0.1).abs() < 1e-12, "{:?}", out.twist);
    // On the goal's spot with the wrong heading, the seed's `v_min if v > 0 else -v_min`
    // drives backward along atan2(0, 0) = 0 at 0.1 m/s.
    let out =
        one_step(params("seed.toml"), goal(1, 0.0, 0.0, 1.0, (0.2, 0.3)), pose(0.0, 0.0, 0.0));
    assert!(
        (out.twist.vx + 0.1).abs() < 1e-12 && (out.twist.wz - 0.6981317007977318).abs() < 1e-12
    );
    // The default controller only turns.
    let out =
        one_step(params("default.toml"), goal(1, 0.0, 0.0, 1.0, (0.2, 0.3)), pose(0.0, 0.0, 0.0));
    assert_eq!((out.twist.vx, out.twist.vy), (0.0, 0.0));
    assert!(out.twist.wz > 0.0);
}

#[test]
fn the_tighter_tolerance_wins() {
    // 1 cm off: inside the course's 0.2 m, outside the default controller's 5 mm.
    let g = goal(1, 1.0, 0.0, 0.0, (0.2, 0.3));
    let out = one_step(params("default.toml"), g, pose(0.99, 0.0, 0.0));
    assert_eq!(out.status.state, GoalState::Active);
    let out = one_step(params("seed.toml"), g, pose(0.99, 0.0, 0.0));
    assert_eq!(out.status.state, GoalState::Reached);
    // A goal tighter than the controller: the goal's 1 mm wins, 2 mm off is not there yet.
    let fine = goal(1, 1.0, 0.0, 0.0, (0.001, 0.3));
    assert_eq!(
        one_step(params("seed.toml"), fine, pose(0.998, 0.0, 0.0)).status.state,
        GoalState::Active
    );
    assert_eq!(
        one_step(params("default.toml"), fine, pose(0.998, 0.0, 0.0)).status.state,
        GoalState::Active
    );
}

#[test]
fn acceleration_is_limited_in_the_world_frame() {
    let p = params("default.toml");
    let a = p.accel.unwrap();
    let mut c = Controller::new(p);
    c.on_goal(&goal(1, 2.0, 1.0, 1.5, SEED_TOL));
    let mut previous = Twist2::ZERO;
    // Headings where neither body component of the velocity comes near the deadband.
    let mut theta = -0.5;
    for k in 0..40 {
        let t = k as f64 * p.dt_s;
        c.on_pose(&pose(0.0, 0.0, theta), t);
        let out = c.step(t);
        // Compare world-frame velocities (the heading given to the controller changes).
        let world = omni_mecanum::frames::body_to_world(theta, out.twist);
        let dv = (world.vx - previous.vx).hypot(world.vy - previous.vy);
        assert!(dv <= a.linear_m_s2 * p.dt_s + 1e-12, "tick {k}: {dv}");
        assert!((world.wz - previous.wz).abs() <= a.angular_rad_s2 * p.dt_s + 1e-12);
        assert!(world.vx.hypot(world.vy) <= p.limits.v_max_m_s + 1e-12);
        assert!(world.wz.abs() <= p.limits.w_max_rad_s + 1e-12);
        previous = world;
        theta += 0.005;
    }
    assert!((previous.vx.hypot(previous.vy) - p.limits.v_max_m_s).abs() < 1e-9, "at top speed");
}

#[test]
fn a_pose_jump_mid_drive_stays_within_the_acceleration_limits() {
    // An EKF correction: mid-drive the estimate jumps 5 cm and 3 deg (in the worst directions:
    // across the path toward the goal's side, and with the turn) while the robot itself does
    // not. The limits are on the world-frame velocity, whatever the pose says: they hold by
    // construction. The body twist the wheels get also turns with the estimate's heading, by
    // at most |v| * (|w| dt + the jump).
    let p = params("default.toml");
    let a = p.accel.unwrap();
    let dt = p.dt_s;
    for (jx, jy, jtheta) in [(0.0, 0.05, 3f64.to_radians()), (0.03, -0.04, -3f64.to_radians())] {
        let mut c = Controller::new(p);
        c.on_goal(&goal(1, 1.2, 0.3, 0.8, SEED_TOL));
        let mut truth = Pose2::default();
        let mut offset = Pose2::default();
        let (mut prev_world, mut prev_body, mut prev_theta) = (Twist2::ZERO, Twist2::ZERO, 0.0);
        let mut jumped = false;
        for k in 0..200 {
            let t = k as f64 * dt;
            if k == 25 {
                offset = Pose2::new(jx, jy, jtheta);
            }
            let seen =
                Pose2::new(truth.x + offset.x, truth.y + offset.y, truth.theta + offset.theta);
            c.on_pose(&pose(seen.x, seen.y, seen.theta), t);
            let out = c.step(t);
            let world = omni_mecanum::frames::body_to_world(seen.theta, out.twist);
            let dv = (world.vx - prev_world.vx).hypot(world.vy - prev_world.vy);
            let dw = (world.wz - prev_world.wz).abs();
            // The deadband may zero a component below 2 mm/s on top of the limit.
            let db = p.deadband.map_or(0.0, |d| d.linear_m_s.hypot(d.linear_m_s));
            assert!(dv <= a.linear_m_s2 * dt + db + 1e-12, "tick {k}: {dv} m/s in one step");
            assert!(dw <= a.angular_rad_s2 * dt + 1e-12, "tick {k}: {dw} rad/s in one step");
            let body_dv = (out.twist.vx - prev_body.vx).hypot(out.twist.vy - prev_body.vy);
            let turned = wrap_angle(seen.theta - prev_theta).abs();
            let speed = prev_world.vx.hypot(prev_world.vy);
            assert!(body_dv <= a.linear_m_s2 * dt + db + speed * turned + 1e-12, "tick {k}");
            // Here (the jump at cruise speed, the world velocity not changing much) that
            // stays within one step's limit too: 3.6 cm/s of the 5 at the jump.
            assert!(body_dv <= a.linear_m_s2 * dt + db + 1e-12, "tick {k}: body {body_dv} m/s");
            if k == 25 {
                jumped = speed > 0.2;
            }
            (prev_world, prev_body, prev_theta) = (world, out.twist, seen.theta);
            // The robot does what it is told (the ideal plant), in its true frame.
            truth = omni_mecanum::integrate_body_twist(truth, out.twist, dt);
        }
        assert!(jumped, "the jump came mid-drive, at speed");
        assert_eq!(c.step(200.0 * dt).status.state, GoalState::Reached, "and the goal is reached");
    }
}

//! The plant and the simulator core: exactness, the plant's own calibration, lag, noise, the
//! safety gate in front of it, and the plant files.

use std::path::Path;

use omni_mecanum::config::{load, parse};
use omni_mecanum::frames::body_to_world;
use omni_mecanum::{RobotConfig, integrate_body_twist, wrap_angle};
use omni_protocol::{Pose2, Twist2};
use omni_simulator::{Plant, PlantConfig, Rng, SimulatorCore};

fn plant_file(name: &str) -> PlantConfig {
    load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/plants").join(name)).unwrap()
}

fn close(a: Pose2, b: Pose2, eps: f64) -> bool {
    (a.x - b.x).abs() < eps && (a.y - b.y).abs() < eps && wrap_angle(a.theta - b.theta).abs() < eps
}

#[test]
fn the_ideal_plant_is_what_the_estimator_believes() {
    // The estimator integrates the reported (nominal) omegas exactly over each step: on the
    // ideal plant that is the truth.
    let robot = RobotConfig::seed();
    let ideal = plant_file("ideal.toml");
    // The nominal model exactly; its camera perfect (no noise, dropouts or wrong ids).
    assert_eq!(PlantConfig { camera: None, ..ideal }, PlantConfig::default());
    assert_eq!(ideal.camera, Some(omni_simulator::PlantCamera::PERFECT));
    let mut sim = SimulatorCore::new(&robot, &ideal, Pose2::default());
    let mut believed = Pose2::default();
    let dt = 0.05;
    for k in 0..400 {
        let t = k as f64 * dt;
        let a = k as f64 * 0.1;
        sim.on_twist(
            "controller",
            Twist2::new(0.2 * a.cos(), 0.15 * (1.3 * a).sin(), 0.6 * (0.7 * a).cos()),
            t,
        )
        .unwrap();
        let step = sim.step(t, dt);
        assert_ne!(step.wheels.duty, [0; 4]);
        let body = robot.geometry.forward(step.wheels.omega);
        believed = integrate_body_twist(believed, body, dt);
        assert!(
            close(believed, step.truth.pose, 1e-12),
            "tick {k}: {believed:?} vs {:?}",
            step.truth
        );
        let world = body_to_world(believed.theta, body);
        let tw = step.truth.twist;
        assert!((tw.vx - world.vx).abs() < 1e-12 && (tw.vy - world.vy).abs() < 1e-12);
    }
}

#[test]
fn the_plant_has_its_own_gains_and_dead_zones() {
    let robot = RobotConfig::seed();
    let config: PlantConfig =
        parse("p.toml", "[wheels.fl]\ngain_scale = 1.1\n[wheels.rr]\ndead_zone_duty = 20\n")
            .unwrap();
    let mut plant = Plant::new(&robot, &config, Pose2::default());
    plant.step([100, 100, 15, 15], 0.1);
    let g = 0.141124;
    let w = plant.omega();
    assert!((w[0] - 110.0 * g).abs() < 1e-12 && (w[1] - 100.0 * g).abs() < 1e-12);
    assert!((w[2] - 15.0 * g).abs() < 1e-12, "robot.toml's dead zone (0) where not overridden");
    assert_eq!(w[3], 0.0, "duty 15 is inside the plant's dead zone of 20");
    // The simulator reports what the nominal model believes: the rr wheel "turns".
    let mut sim = SimulatorCore::new(&robot, &config, Pose2::default());
    sim.on_twist("controller", Twist2::new(0.02, 0.0, 0.0), 0.0).unwrap();
    let step = sim.step(0.0, 0.05);
    assert!(step.wheels.duty.iter().all(|&d| d > 0 && d < 20));
    assert!(step.wheels.omega[3] > 0.0);
    assert_eq!(sim.plant().omega()[3], 0.0);
}

/// The realistic plant states its true robot, so that the model calibrated against it
/// (configs/plants/realistic-robot.toml) drives the same robot: the same duties move it the
/// same whichever robot.toml the simulator was given. The calibrated model then believes what
/// the plant does, but for the slip its seed model has no parameter for (strafing).
#[test]
fn the_realistic_plant_is_the_same_robot_whatever_the_model_and_the_calibrated_model_fits_it() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let shipped: RobotConfig = load(&dir.join("robot.toml")).unwrap();
    let calibrated: RobotConfig = load(&dir.join("plants/realistic-robot.toml")).unwrap();
    let plant = PlantConfig { noise: Default::default(), ..plant_file("realistic.toml") };
    let run = |robot: &RobotConfig, duty: [i16; 4]| {
        let mut p = Plant::new(robot, &plant, Pose2::default());
        for _ in 0..40 {
            p.step(duty, 0.05);
        }
        (p.pose(), p.omega())
    };
    // Forward and in place, fast enough that the lag has settled over most of the 2 s.
    for duty in [[100, 100, 100, 100], [-100, 100, -100, 100], [15, 20, 17, 14]] {
        let (a, wa) = run(&shipped, duty);
        let (b, wb) = run(&calibrated, duty);
        assert!(close(a, b, 1e-12) && wa == wb, "{duty:?}: {a:?} vs {b:?}");
    }
    // What each model believes the wheels do at those duties against what they do.
    for (duty, forward) in [([100, 100, 100, 100], true), ([-100, 100, -100, 100], false)] {
        let mut p = Plant::new(&shipped, &plant, Pose2::default());
        for _ in 0..200 {
            p.step(duty, 0.05);
        }
        let true_twist = p.body_twist();
        let believed = |robot: &RobotConfig| {
            let m = robot.drive_model();
            robot.geometry.forward(m.omega_of(duty))
        };
        let (s, c) = (believed(&shipped), believed(&calibrated));
        let (t, s, c) =
            if forward { (true_twist.vx, s.vx, c.vx) } else { (true_twist.wz, s.wz, c.wz) };
        assert!((c - t).abs() < 1e-5 * t.abs(), "calibrated {c} vs true {t}");
        assert!((s - t).abs() > 0.01 * t.abs(), "the shipped model is off: {s} vs {t}");
    }
}

#[test]
fn a_plant_wheel_has_a_true_gain_or_a_scale_not_both() {
    let err = parse::<PlantConfig>(
        "p.toml",
        "[wheels.fr]\ngain_rad_s_per_duty = 0.15\ngain_scale = 1.1\n",
    )
    .unwrap_err();
    assert!(err.to_string().contains("wheels.fr.gain_scale"), "{err}");
    assert!(err.to_string().contains("not both"), "{err}");
    let err =
        parse::<PlantConfig>("p.toml", "[geometry]\nwheel_radius_m = -1\nlx_plus_ly_m = 0.1\n")
            .unwrap_err();
    assert!(err.to_string().contains("geometry.wheel_radius_m"), "{err}");
}

#[test]
fn motor_lag_follows_the_first_order_response() {
    let robot = RobotConfig::seed();
    let lag = 0.04;
    let mut config = PlantConfig { motor_lag_s: lag, ..PlantConfig::default() };
    let mut plant = Plant::new(&robot, &config, Pose2::default());
    let duty = 70;
    let v = 70.0 * 0.141124 * robot.geometry.wheel_radius_m;
    let dt = 0.05;
    for k in 1..=10 {
        plant.step([duty; 4], dt);
        let t = k as f64 * dt;
        let omega = 70.0 * 0.141124 * (1.0 - (-t / lag).exp());
        assert!((plant.omega()[0] - omega).abs() < 1e-9, "wheel speed exact at {t}");
        // Straight line: x(t) = v (t - lag (1 - e^(-t/lag))), exact in any number of pieces.
        let x = v * (t - lag * (1.0 - (-t / lag).exp()));
        assert!((plant.pose().x - x).abs() < 1e-12, "{} vs {x}", plant.pose().x);
    }
    // Turning, the pieces are an approximation: 8 pieces are within a micrometre of 1000.
    let turn = [60, 80, 60, 80];
    let mut coarse = Plant::new(&robot, &config, Pose2::default());
    config.lag_pieces = 1000;
    let mut fine = Plant::new(&robot, &config, Pose2::default());
    for _ in 0..40 {
        coarse.step(turn, dt);
        fine.step(turn, dt);
    }
    assert!(close(coarse.pose(), fine.pose(), 1e-6), "{:?} {:?}", coarse.pose(), fine.pose());
    assert!(fine.pose().theta.abs() > 0.1, "it did turn");
}

#[test]
fn slip_loses_the_configured_fraction() {
    let robot = RobotConfig::seed();
    let config: PlantConfig = parse("p.toml", "[slip]\nvy = 0.1\n").unwrap();
    let mut plant = Plant::new(&robot, &config, Pose2::default());
    let pattern = [-50, 50, 50, -50]; // strafe left
    plant.step(pattern, 1.0);
    let nominal = robot.geometry.forward(pattern.map(|d| f64::from(d) * 0.141124));
    assert!((plant.pose().y - 0.9 * nominal.vy).abs() < 1e-12);
    assert!(plant.pose().x.abs() < 1e-12);
}

#[test]
fn the_rng_is_seeded_and_normal() {
    let mut a = Rng::new(42);
    let mut b = Rng::new(42);
    let mut c = Rng::new(43);
    let sa: Vec<u64> = (0..16).map(|_| a.next_u64()).collect();
    let sb: Vec<u64> = (0..16).map(|_| b.next_u64()).collect();
    let sc: Vec<u64> = (0..16).map(|_| c.next_u64()).collect();
    assert_eq!(sa, sb);
    assert_ne!(sa, sc);
    // SplitMix64's published first output for seed 0.
    assert_eq!(Rng::new(0).next_u64(), 0xE220_A839_7B1D_CDAF);
    let mut r = Rng::new(1);
    let n = 200_000;
    let xs: Vec<f64> = (0..n).map(|_| r.normal()).collect();
    let mean = xs.iter().sum::<f64>() / n as f64;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
    assert!(mean.abs() < 0.01 && (var.sqrt() - 1.0).abs() < 0.01, "{mean} {var}");
    let u: Vec<f64> = (0..1000).map(|_| r.uniform()).collect();
    assert!(u.iter().all(|&x| (0.0..1.0).contains(&x)));
}

#[test]
fn noise_repeats_for_a_seed_and_differs_between_seeds() {
    let robot = RobotConfig::seed();
    let run = |seed: u64| {
        let config = PlantConfig { seed, ..plant_file("realistic.toml") };
        let mut plant = Plant::new(&robot, &config, Pose2::default());
        for _ in 0..100 {
            plant.step([60, 70, 60, 70], 0.05);
        }
        plant.pose()
    };
    assert_eq!(run(42), run(42));
    assert_ne!(run(42), run(7));
}

#[test]
fn the_gate_stands_in_front_of_the_plant() {
    let robot = RobotConfig::seed();
    let mut sim = SimulatorCore::new(&robot, &PlantConfig::default(), Pose2::default());
    assert_eq!(sim.step(0.0, 0.05).wheels.duty, [0; 4], "idle before any command");
    sim.on_twist("controller", Twist2::new(0.2, 0.0, 0.0), 0.05).unwrap();
    assert_ne!(sim.step(0.05, 0.05).wheels.duty, [0; 4]);
    // The deadman: no command for longer than robot.toml's command_timeout_s (0.3 s).
    let still = sim.step(0.4, 0.05);
    assert_eq!(still.wheels.duty, [0; 4]);
    assert_eq!(still.truth.twist, Twist2::ZERO);
    // E-stop latches; absurd twists are refused and stop the wheels.
    sim.on_twist("controller", Twist2::new(0.2, 0.0, 0.0), 0.5).unwrap();
    sim.engage("test");
    assert_eq!(sim.step(0.5, 0.05).wheels.duty, [0; 4]);
    assert!(sim.on_twist("controller", Twist2::new(0.2, 0.0, 0.0), 0.55).is_err());
    sim.release();
    assert!(sim.on_twist("controller", Twist2::new(5.0, 0.0, 0.0), 0.6).is_err());
    assert_eq!(sim.step(0.6, 0.05).wheels.duty, [0; 4]);
}

#[test]
fn plant_files_load_and_bad_ones_name_the_key_and_line() {
    let realistic = plant_file("realistic.toml");
    assert!(realistic.motor_lag_s > 0.0 && realistic.noise.omega_rel > 0.0);
    assert!(realistic.wheels.all().iter().all(|w| w.dead_zone_duty.unwrap() > 0.0));
    let err = parse::<PlantConfig>("p.toml", "seed = 1\n[slip]\nvy = 1.5\n").unwrap_err();
    assert_eq!(err.to_string(), "p.toml:3: slip.vy: must be a fraction 0 <= slip < 1, got 1.5");
    let err = parse::<PlantConfig>("p.toml", "[wheels.rl]\ngain_scale = nan\n").unwrap_err();
    assert!(err.to_string().starts_with("p.toml:2: wheels.rl.gain_scale:"), "{err}");
    let err = parse::<PlantConfig>("p.toml", "motor_lag = 0.1\n").unwrap_err();
    assert!(err.to_string().contains("unknown field `motor_lag`"), "{err}");
}

#[test]
fn advance_holds_the_previous_duties_over_the_elapsed_interval() {
    use omni_mecanum::RobotConfig;
    use omni_protocol::{Pose2, Twist2};
    use omni_simulator::{PlantConfig, SimulatorCore};
    let robot = RobotConfig::seed();
    let mut core = SimulatorCore::new(&robot, &PlantConfig::default(), Pose2::default());
    core.on_twist("controller", Twist2::new(0.2, 0.0, 0.0), 0.0).unwrap();
    // The first call applies the twist; nothing has moved yet.
    let first = core.advance(0.0, 0.0);
    assert_eq!(first.truth.pose, Pose2::default());
    assert!(first.wheels.omega.iter().all(|w| *w > 0.0));
    // 0.1 s later the plant has driven 0.1 s with those duties, whatever comes next.
    core.on_twist("controller", Twist2::ZERO, 0.1).unwrap();
    let second = core.advance(0.1, 0.1);
    let expected = robot.geometry.forward(first.wheels.omega).vx * 0.1;
    assert!((second.truth.pose.x - expected).abs() < 1e-12, "{:?}", second.truth.pose);
    assert_eq!(second.wheels.duty, [0; 4]);
}

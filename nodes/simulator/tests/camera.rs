//! The simulated camera on a mock clock: what it sees (field of view, range and incidence, at
//! their boundaries), when (rate, latency), how (noise statistics, dropouts, wrong ids, a seed
//! that repeats), inside the simulator core, and the shipped maps seen along the shipped courses.

use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use omni_landmarks::{CameraMount, Landmark, LandmarkMap};
use omni_mecanum::config::{load, parse};
use omni_mecanum::{RobotConfig, wrap_angle};
use omni_protocol::{Detection, Pose2};
use omni_simulator::{Frame, PlantCamera, PlantConfig, SimCamera, SimulatorCore};

fn configs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

fn tag(id: u32, x_m: f64, y_m: f64, yaw_rad: f64) -> Landmark {
    Landmark { id, x_m, y_m, yaw_rad, size_m: 0.16 }
}

/// A camera on the robot's centre looking forward, 70 deg across.
fn camera(landmarks: &[Landmark], config: PlantCamera, seed: u64) -> SimCamera {
    SimCamera::new(
        &LandmarkMap::new(landmarks),
        CameraMount::CENTRE,
        70f64.to_radians(),
        config,
        seed,
    )
}

fn seen(cam: &SimCamera, robot: Pose2) -> Vec<u32> {
    cam.visible(robot).map(|(l, _)| l.id).collect()
}

const EPS: f64 = 1e-9;

#[test]
fn field_of_view_range_and_incidence_at_their_boundaries() {
    let origin = Pose2::default();
    let cam = |l: Landmark| camera(&[l], PlantCamera::PERFECT, 0);
    // Range: 0.15..=2.5 m, a tag straight ahead facing the camera.
    for (d, expected) in [(0.15 - 1e-6, false), (0.15, true), (2.5, true), (2.5 + 1e-6, false)] {
        assert_eq!(!seen(&cam(tag(1, d, 0.0, PI)), origin).is_empty(), expected, "range {d}");
    }
    // Field of view: |bearing| <= 35 deg, the tag turned to face the camera (incidence 0).
    for (deg, expected) in [(34.99, true), (35.0 - 1e-7, true), (35.01, false), (-34.99, true)] {
        let b = f64::to_radians(deg);
        let (x, y) = (1.5 * b.cos(), 1.5 * b.sin());
        assert_eq!(!seen(&cam(tag(1, x, y, b + PI)), origin).is_empty(), expected, "bearing {deg}");
    }
    // Incidence: below 70 deg from face-on, either side.
    for (deg, expected) in
        [(69.9, true), (-69.9, true), (70.1, false), (-70.1, false), (180.0, false)]
    {
        let facing = PI + f64::to_radians(deg);
        assert_eq!(
            !seen(&cam(tag(1, 1.0, 0.0, facing)), origin).is_empty(),
            expected,
            "incidence {deg}"
        );
    }
    // The mount counts: a camera 5 cm ahead sees a tag 0.17 m ahead of the centre at 0.12 m.
    let map = LandmarkMap::new(&[tag(1, 0.17, 0.0, PI)]);
    let front = CameraMount { x_m: 0.05, y_m: 0.0, yaw_rad: 0.0 };
    let cam = SimCamera::new(&map, front, 70f64.to_radians(), PlantCamera::PERFECT, 0);
    assert!(seen(&cam, origin).is_empty());
    // Looking left, a tag ahead is out of view.
    let left = CameraMount { x_m: 0.0, y_m: 0.0, yaw_rad: PI / 2.0 };
    let map = LandmarkMap::new(&[tag(1, 1.0, 0.0, PI), tag(2, 0.0, 1.0, -PI / 2.0)]);
    let cam = SimCamera::new(&map, left, 70f64.to_radians(), PlantCamera::PERFECT, 0);
    assert_eq!(seen(&cam, origin), [2]);
}

/// Steps the camera from 0 to `until_s` every `dt_s` with a still robot; every frame delivered,
/// with the time it was delivered.
fn run(cam: &mut SimCamera, robot: Pose2, dt_s: f64, until_s: f64) -> Vec<(f64, Frame)> {
    let mut out = Vec::new();
    let mut k = 0u64;
    loop {
        let t = k as f64 * dt_s;
        if t > until_s + EPS {
            return out;
        }
        cam.capture(t, robot);
        while let Some(frame) = cam.due(t) {
            out.push((t, frame));
        }
        k += 1;
    }
}

#[test]
fn images_come_at_the_rate_and_arrive_after_the_latency() {
    let ahead = [tag(1, 1.0, 0.0, PI)];
    // Ticks of 20 ms: a capture every 5th tick exactly, 101 in 10 s (0 included), each
    // delivered 0.1 s after its capture.
    let mut cam = camera(&ahead, PlantCamera::PERFECT, 0);
    let frames = run(&mut cam, Pose2::default(), 0.02, 10.0);
    assert_eq!(frames.len(), 100, "the last capture (10.0 s) is due at 10.1 s");
    for (i, (delivered, frame)) in frames.iter().enumerate() {
        assert!((frame.capture_s - i as f64 * 0.1).abs() < 1e-6, "{i}: {}", frame.capture_s);
        assert!((delivered - frame.capture_s - 0.1).abs() < 1e-6, "{i}: at {delivered}");
        assert_eq!(frame.detections.len(), 1);
    }
    // Ticks that do not divide the period (30 ms): on schedule on average, never early.
    let mut cam = camera(&ahead, PlantCamera { rate_hz: 10.0, ..PlantCamera::PERFECT }, 0);
    let frames = run(&mut cam, Pose2::default(), 0.03, 30.0);
    let n = frames.len() as f64;
    assert!((n - 300.0).abs() <= 2.0, "{n} frames in 30 s at 10 Hz");
    for w in frames.windows(2) {
        let gap = w[1].1.capture_s - w[0].1.capture_s;
        assert!((0.09 - EPS..=0.12 + EPS).contains(&gap), "images {gap} s apart");
    }
    for (delivered, frame) in &frames {
        let late = delivered - frame.capture_s;
        assert!((0.1 - EPS..0.13).contains(&late), "delivered {late} s after the capture");
    }
    // No latency: delivered at the tick it was taken. Another rate: 4 Hz.
    let config = PlantCamera { rate_hz: 4.0, latency_s: 0.0, ..PlantCamera::PERFECT };
    let mut cam = camera(&ahead, config, 0);
    let frames = run(&mut cam, Pose2::default(), 0.01, 10.0);
    assert_eq!(frames.len(), 41);
    assert!(frames.iter().all(|(t, f)| *t == f.capture_s));
    // Half a second late (the RB5's worst): five frames in flight, delivered in order.
    let mut cam = camera(&ahead, PlantCamera { latency_s: 0.5, ..PlantCamera::PERFECT }, 0);
    let frames = run(&mut cam, Pose2::default(), 0.02, 2.0);
    assert_eq!(frames.len(), 16);
    assert!(frames.iter().all(|(t, f)| (t - f.capture_s - 0.5).abs() < 1e-6));
    assert!(cam.next_event_s().is_some_and(|t| t > 2.0 && t <= 2.1 + EPS));
    // A tick 40 ms late: the next image still on schedule; 60 ms late (over half a period):
    // the schedule starts again from then, never two images closer than half a period.
    let mut cam = camera(&ahead, PlantCamera { latency_s: 0.0, ..PlantCamera::PERFECT }, 0);
    assert!(cam.capture(0.0, Pose2::default()));
    assert!(cam.capture(0.14, Pose2::default()));
    assert!(!cam.capture(0.19, Pose2::default()) && cam.capture(0.2, Pose2::default()));
    assert!(cam.capture(0.36, Pose2::default()));
    assert!(!cam.capture(0.4, Pose2::default()) && !cam.capture(0.45, Pose2::default()));
    assert!(cam.capture(0.46, Pose2::default()));
    // A stall of a second: one image when it ends, then on schedule again (no burst).
    let mut cam = camera(&ahead, PlantCamera { latency_s: 0.0, ..PlantCamera::PERFECT }, 0);
    assert!(cam.capture(0.0, Pose2::default()));
    assert!(cam.capture(1.0, Pose2::default()));
    assert!(!cam.capture(1.05, Pose2::default()));
    assert!(cam.capture(1.1, Pose2::default()));
}

#[test]
fn the_same_seed_sees_the_same_and_another_seed_does_not() {
    let map = [tag(1, 1.0, 0.1, PI), tag(2, 1.5, -0.3, 3.0), tag(3, 2.0, 0.5, -3.0)];
    let config = PlantCamera { outlier: 0.1, dropout: 0.2, ..PlantCamera::default() };
    let frames = |seed| {
        let mut cam = camera(&map, config, seed);
        run(&mut cam, Pose2::new(0.1, 0.0, 0.05), 0.02, 20.0)
    };
    let a = frames(7);
    assert_eq!(a, frames(7));
    assert_ne!(a, frames(8));
    assert_eq!(a.len(), 200);
}

fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    (mean, (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt())
}

/// Every detection of `frames`, flattened.
fn detections(frames: &[(f64, Frame)]) -> Vec<Detection> {
    frames.iter().flat_map(|(_, f)| f.detections.iter().copied()).collect()
}

#[test]
fn the_noise_has_the_configured_mean_and_spread() {
    // Range 1.6 m: range sigma 0.01 + 0.02 * 1.6 = 0.042 m; bearing 1 deg; yaw 2 deg.
    let truth = tag(4, 1.6 * 0.3f64.cos(), 1.6 * 0.3f64.sin(), 0.3 + PI - 0.2);
    let config = PlantCamera { dropout: 0.0, ..PlantCamera::default() };
    let mut cam = camera(&[truth], config, 42);
    let exact = omni_landmarks::observe(Pose2::default(), CameraMount::CENTRE, &truth);
    let all = detections(&run(&mut cam, Pose2::default(), 0.1, 2000.0));
    let n = all.len();
    assert_eq!(n, 20_000);
    let sigma = [0.042, 1f64.to_radians(), 2f64.to_radians()];
    for d in &all {
        assert_eq!(d.id, 4);
        assert!((d.sigma_range_m - sigma[0]).abs() < 1e-12, "{d:?}");
        assert!((d.sigma_bearing_rad - sigma[1]).abs() < 1e-12, "{d:?}");
        assert!((d.sigma_yaw_rad - sigma[2]).abs() < 1e-12, "{d:?}");
    }
    let errors: [Vec<f64>; 3] = [
        all.iter().map(|d| d.range_m - exact.range_m).collect(),
        all.iter().map(|d| wrap_angle(d.bearing_rad - exact.bearing_rad)).collect(),
        all.iter().map(|d| wrap_angle(d.yaw_rad - exact.yaw_rad)).collect(),
    ];
    for (what, (e, s)) in ["range", "bearing", "yaw"].iter().zip(errors.iter().zip(sigma)) {
        let (mean, sd) = mean_sd(e);
        // 4 standard errors of the mean; the sample sd within 3 % (its standard error is 0.5 %).
        assert!(mean.abs() < 4.0 * s / (n as f64).sqrt(), "{what}: mean error {mean}");
        assert!((sd / s - 1.0).abs() < 0.03, "{what}: sd {sd}, configured {s}");
    }
    // The perfect camera: exactly the model, sigmas 0 (a detector that gives none).
    let mut cam = camera(&[truth], PlantCamera::PERFECT, 42);
    for d in detections(&run(&mut cam, Pose2::default(), 0.1, 10.0)) {
        assert_eq!(
            (d.range_m, d.bearing_rad, d.yaw_rad),
            (exact.range_m, exact.bearing_rad, exact.yaw_rad)
        );
        assert_eq!((d.sigma_range_m, d.sigma_bearing_rad, d.sigma_yaw_rad), (0.0, 0.0, 0.0));
    }
}

#[test]
fn dropouts_and_wrong_ids_come_at_their_rates() {
    // Three tags in view, facing the camera.
    let map: Vec<Landmark> = [(1, 0.0), (2, 0.3), (3, -0.3)]
        .into_iter()
        .map(|(id, b): (u32, f64)| tag(id, 1.2 * b.cos(), 1.2 * b.sin(), b + PI))
        .collect();
    let config = PlantCamera { dropout: 0.2, outlier: 0.1, ..PlantCamera::PERFECT };
    let mut cam = camera(&map, config, 3);
    let frames = run(&mut cam, Pose2::default(), 0.1, 1000.0);
    let visible = 3 * frames.len();
    let all = detections(&frames);
    let missed = 1.0 - all.len() as f64 / visible as f64;
    assert!((missed - 0.2).abs() < 0.012, "{missed} of the visible tags missed");
    // The true tag of a detection, from its (exact) bearing.
    let true_id = |d: &Detection| match d.bearing_rad {
        b if b.abs() < 0.1 => 1,
        b if b > 0.0 => 2,
        _ => 3,
    };
    let wrong: Vec<&Detection> = all.iter().filter(|d| d.id != true_id(d)).collect();
    let rate = wrong.len() as f64 / all.len() as f64;
    assert!((rate - 0.1).abs() < 0.01, "{rate} of the detections have a wrong id");
    assert!(wrong.iter().all(|d| (1..=3).contains(&d.id)), "a wrong id is another tag's");
    // Each of the two others equally likely.
    let as_2 = wrong.iter().filter(|d| true_id(d) == 1 && d.id == 2).count() as f64;
    let as_3 = wrong.iter().filter(|d| true_id(d) == 1 && d.id == 3).count() as f64;
    assert!((as_2 / (as_2 + as_3) - 0.5).abs() < 0.08, "{as_2} vs {as_3}");
    // A crowd of 100 tags in view: the first 64, all one message may carry.
    let crowd: Vec<Landmark> =
        (0..100).map(|i| tag(i, 1.0 + 0.01 * f64::from(i), 0.0, PI)).collect();
    let mut cam = camera(&crowd, PlantCamera::PERFECT, 3);
    let frame = cam.step(0.1, Pose2::default()).unwrap_or_else(|| cam.due(0.2).unwrap());
    assert_eq!(frame.detections.len(), omni_protocol::MAX_DETECTIONS);
    assert!(frame.detections.iter().enumerate().all(|(i, d)| d.id == i as u32));
    // A list handed back is reused for the next image.
    let capacity = frame.detections.capacity();
    cam.recycle(frame);
    assert!(cam.capture(0.2, Pose2::default()));
    assert_eq!(cam.due(0.3).unwrap().detections.capacity(), capacity);
    // A map of one tag has no other id to give.
    let mut cam = camera(&map[..1], PlantCamera { outlier: 1.0, ..PlantCamera::PERFECT }, 3);
    assert!(detections(&run(&mut cam, Pose2::default(), 0.1, 10.0)).iter().all(|d| d.id == 1));
}

#[test]
fn the_simulator_core_looks_from_the_true_pose() {
    let robot = RobotConfig::seed();
    let plant = PlantConfig { camera: Some(PlantCamera::PERFECT), ..PlantConfig::default() };
    let map: LandmarkMap = load(&configs().join("maps/closed-loop.toml")).unwrap();
    let camera = SimCamera::for_robot(&robot, &plant, &map);
    assert_eq!(camera.mount(), CameraMount { x_m: 0.05, y_m: 0.0, yaw_rad: 0.0 });
    assert!((camera.fov_rad() - 70f64.to_radians()).abs() < 1e-12);
    let start = Pose2::new(1.0, 0.0, 0.0);
    let mut core = SimulatorCore::new(&robot, &plant, start).with_camera(camera);
    let expected: Vec<u32> = seen(core.camera().unwrap(), start);
    assert!(!expected.is_empty());
    let mut frames = Vec::new();
    for k in 0..100 {
        let t = k as f64 * 0.02;
        core.advance(t, 0.02);
        while let Some(frame) = core.look(t) {
            frames.push(frame);
        }
    }
    assert_eq!(frames.len(), 19, "captures at 0.0..=1.8 s delivered by 1.98 s");
    for f in &frames {
        let ids: Vec<u32> = f.detections.iter().map(|d| d.id).collect();
        assert_eq!(ids, expected);
    }
    // Without a map there is no camera.
    let mut bare = SimulatorCore::new(&robot, &plant, start);
    assert!(bare.look(0.0).is_none() && bare.camera().is_none());
}

#[test]
fn plant_files_set_the_camera_and_errors_name_the_key() {
    let realistic: PlantConfig = load(&configs().join("plants/realistic.toml")).unwrap();
    assert_eq!(realistic.camera, Some(PlantCamera::default()));
    let d = PlantCamera::default();
    assert_eq!((d.rate_hz, d.latency_s, d.min_range_m, d.max_range_m), (10.0, 0.1, 0.15, 2.5));
    assert_eq!((d.max_incidence_deg, d.range_sigma_m, d.range_sigma_rel), (70.0, 0.01, 0.02));
    assert_eq!((d.bearing_sigma_deg, d.yaw_sigma_deg, d.dropout, d.outlier), (1.0, 2.0, 0.05, 0.0));
    let only_rate: PlantConfig = parse("p.toml", "[camera]\nrate_hz = 5\n").unwrap();
    assert_eq!(only_rate.camera, Some(PlantCamera { rate_hz: 5.0, ..PlantCamera::default() }));
    for (text, key) in [
        ("[camera]\nrate_hz = 0\n", "camera.rate_hz"),
        ("[camera]\nlatency_s = -0.1\n", "camera.latency_s"),
        ("[camera]\nmin_range_m = 3.0\n", "camera.max_range_m"),
        ("[camera]\nmax_incidence_deg = 95\n", "camera.max_incidence_deg"),
        ("[camera]\nrange_sigma_rel = nan\n", "camera.range_sigma_rel"),
        ("[camera]\ndropout = 1.5\n", "camera.dropout"),
        ("[camera]\n\noutlier = -1\n", "camera.outlier"),
    ] {
        let err = parse::<PlantConfig>("p.toml", text).unwrap_err().to_string();
        assert!(err.starts_with("p.toml:") && err.contains(key), "{text:?}: {err}");
    }
    let err = parse::<PlantConfig>("p.toml", "[camera]\n\noutlier = -1\n").unwrap_err();
    assert_eq!(err.line, Some(3));
    let unknown = parse::<PlantConfig>("p.toml", "[camera]\nfps = 3\n").unwrap_err().to_string();
    assert!(unknown.contains("unknown field"), "{unknown}");
}

/// The waypoints of a course file (the planner's format: `waypoints = [[x, y, theta], ...]`).
fn course(name: &str) -> Vec<Pose2> {
    course_with_looks(name).into_iter().map(|(pose, _)| pose).collect()
}

/// The waypoints of a course file with their `look_theta` (a waypoint is `[x, y, theta]` or
/// `{ pose = [x, y, theta], look_theta = .. }`).
fn course_with_looks(name: &str) -> Vec<(Pose2, Option<f64>)> {
    let text = std::fs::read_to_string(configs().join("courses").join(name)).unwrap();
    let value: toml::Table = toml::from_str(&text).unwrap();
    let waypoints = value["waypoints"].as_array().unwrap();
    let num = |v: &toml::Value| v.as_float().or(v.as_integer().map(|i| i as f64)).unwrap();
    waypoints
        .iter()
        .map(|w| {
            let (pose, look) = match w.as_table() {
                Some(t) => (t["pose"].as_array().unwrap(), t.get("look_theta").map(num)),
                None => (w.as_array().unwrap(), None),
            };
            (Pose2::new(num(&pose[0]), num(&pose[1]), num(&pose[2])), look)
        })
        .collect()
}

/// The seed's course in the arena: every waypoint sees a tag of the map from its own heading
/// (nearer than 95 % of the camera's range: at the edge of it a tag is decoded some frames only,
/// its range to 6 cm) or looks first (`look_theta`), and only the blind ones look; the look sees
/// its tag with a margin on every limit (5 % of the range, 5 deg of the field of view and of
/// the incidence), so that a robot a few centimetres and a degree off still sees it.
#[test]
fn the_seed_course_in_the_arena_looks_where_it_sees_no_tag() {
    let robot: RobotConfig = load(&configs().join("plants/realistic-robot.toml")).unwrap();
    let plant: PlantConfig = load(&configs().join("plants/realistic.toml")).unwrap();
    let map: LandmarkMap = load(&configs().join("maps/arena-8.toml")).unwrap();
    let cam = SimCamera::for_robot(&robot, &plant, &map);
    let limits = plant.camera.unwrap();
    let half_fov = robot.camera.as_ref().unwrap().fov_rad() / 2.0;
    let mount = cam.mount();
    let near = |o: &omni_landmarks::Observation| o.range_m <= 0.95 * limits.max_range_m;
    let in_reach = |at: Pose2| cam.visible(at).filter(|(_, o)| near(o)).count();
    let clear = |at: Pose2| {
        cam.visible(at)
            .filter(|(l, o)| {
                near(o)
                    && o.bearing_rad.abs() <= half_fov - 5f64.to_radians()
                    && omni_landmarks::incidence_rad(at, mount, l)
                        <= (limits.max_incidence_deg - 5.0).to_radians()
            })
            .count()
    };
    let mut looks = 0;
    for (i, (pose, look)) in course_with_looks("seed-arena.toml").into_iter().enumerate() {
        let Some(look) = look else {
            assert!(in_reach(pose) >= 1, "waypoint {i} at {pose:?} sees no tag and does not look");
            continue;
        };
        looks += 1;
        assert_eq!(in_reach(pose), 0, "waypoint {i} at {pose:?} sees a tag: why look?");
        let at = Pose2::new(pose.x, pose.y, look);
        assert!(clear(at) >= 1, "waypoint {i} looks from {at:?} and sees no tag clearly");
    }
    assert_eq!(looks, 2, "the two blind waypoints look");
}

/// Walks every leg of `waypoints` from the origin (the start), the heading turning linearly
/// from one waypoint's to the next's, the short way (a half turn either way, as the controller
/// may take it), and done at 60 % to 100 % of the leg (the default controller turns at 40
/// deg/s while it drives at 0.3 m/s: pi in 4.5 s on the closed-loop course's legs of 6.7 s and
/// 7.5 s). The fewest tags in view anywhere, and where.
fn fewest_in_view(cam: &SimCamera, waypoints: &[Pose2]) -> (usize, Pose2) {
    let mut fewest = (usize::MAX, Pose2::default());
    let start = [Pose2::default()];
    let points: Vec<Pose2> = start.iter().chain(waypoints).copied().collect();
    for leg in points.windows(2) {
        let (a, b) = (leg[0], leg[1]);
        let turn = wrap_angle(b.theta - a.theta);
        let turns: &[f64] =
            if (turn.abs() - PI).abs() < 1e-6 { &[PI, -PI] } else { std::slice::from_ref(&turn) };
        for &turn in turns {
            for done_at in [0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0] {
                for k in 0..=400 {
                    let f = f64::from(k) / 400.0;
                    let p = Pose2::new(
                        a.x + (b.x - a.x) * f,
                        a.y + (b.y - a.y) * f,
                        a.theta + turn * (f / done_at).min(1.0),
                    );
                    let n = cam.visible(p).count();
                    if n < fewest.0 {
                        fewest = (n, p);
                    }
                }
            }
        }
    }
    fewest
}

#[test]
fn the_shipped_courses_always_see_a_tag_of_their_map() {
    let robot = RobotConfig::seed();
    let plant: PlantConfig = load(&configs().join("plants/realistic.toml")).unwrap();
    for (course_file, map_file) in [
        ("closed-loop.toml", "closed-loop.toml"),
        ("arena-square.toml", "arena-8.toml"),
        ("arena-octagon.toml", "arena-8.toml"),
    ] {
        let map: LandmarkMap = load(&configs().join("maps").join(map_file)).unwrap();
        let cam = SimCamera::for_robot(&robot, &plant, &map);
        let (n, at) = fewest_in_view(&cam, &course(course_file));
        assert!(n >= 1, "{course_file} with {map_file}: no tag in view at {at:?}");
    }
    assert_eq!(
        course("closed-loop.toml"),
        [
            Pose2::new(0.0, 0.0, 0.0),
            Pose2::new(1.0, 0.0, 0.0),
            Pose2::new(1.0, 2.0, PI),
            Pose2::default()
        ]
    );
    // The arena's courses keep 0.5 m from its walls (x, y = +-1.525).
    for name in ["arena-square.toml", "arena-octagon.toml"] {
        for w in course(name) {
            assert!(w.x.abs() <= 1.025 && w.y.abs() <= 1.025, "{name}: {w:?}");
        }
    }
}

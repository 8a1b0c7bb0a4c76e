//! `omni tags` as a process (issue 15): frames on `sense/image` in, `sense/landmarks` out.
//! Bad frames (empty, truncated, another encoding, absurd or wrong sizes) are refused, counted
//! and warned of while the node goes on detecting; `--images` replays files and exits after
//! the last; and the whole pixel chain, the simulator rendering its camera's frames ->
//! `omni tags` -> the estimator, closes the loop in `omni demo`.

use std::time::{Duration, Instant};

use omni_landmarks::LandmarkMap;
use omni_protocol::{
    Header, IMAGE_ENCODING, ImageFrame, LandmarkDetections, PixelFormat, Pose2, Topic,
};
use omni_runtime::{Node, Subscriber};
use omni_simulator::Renderer;
use omni_tags::PinholeCamera;
use omni_tests::{Stack, free_port, run, unique_robot, until, workspace};

const MAP: &str = "configs/maps/closed-loop.toml";

fn map() -> LandmarkMap {
    omni_mecanum::config::load(&workspace().join(MAP)).expect("the shipped map")
}

/// What robot.toml's camera sees from `robot` (robot.toml has no intrinsics: the ideal
/// 640 x 480 pinhole of its 70 deg), as `sense/image` bytes, and the ids of the tags drawn:
/// the simulator's renderer, its noise seeded by `seq`.
fn rendered_frame(robot: Pose2, seq: u64) -> (Vec<u8>, Vec<u32>) {
    let robot_toml: omni_mecanum::RobotConfig =
        omni_mecanum::config::load(&workspace().join("configs/robot.toml")).unwrap();
    let plant = omni_simulator::PlantConfig { seed: seq, ..Default::default() };
    let (mut renderer, _) = Renderer::for_robot(&robot_toml, &plant, &map());
    let (frame, mut ids) = renderer.frame(robot, 1_000 + seq, || 0);
    ids.sort();
    (frame.encode(), ids)
}

async fn next_detections(
    sub: &mut Subscriber<LandmarkDetections>,
    what: &str,
) -> LandmarkDetections {
    match tokio::time::timeout(Duration::from_secs(20), sub.recv()).await {
        Ok(Some(r)) => r.msg,
        _ => panic!("no sense/landmarks within 20 s: {what}"),
    }
}

#[test]
fn bad_frames_are_refused_and_counted_and_the_node_keeps_detecting() {
    omni_runtime::block_on(async {
        let mut stack = Stack::new("tags-bad");
        stack.node("tags", &["--map", MAP]);
        let node = Node::start("test", &stack.client_args()).await.unwrap();
        let mut detections = node.subscriber::<LandmarkDetections>().await.unwrap();
        omni_runtime::liveliness::wait_for(
            node.session(),
            node.robot(),
            &["detector"],
            Duration::from_secs(20),
        )
        .await
        .expect("omni tags alive");
        let key = node.robot().key(Topic::SenseImage).to_string();
        let (good, drawn) = rendered_frame(Pose2::new(0.0, 0.0, 0.0), 1);
        // From the start: tags 2 and 7 (the map's note), and tag 3 farther off.
        assert_eq!(drawn, [2, 3, 7]);
        // Put blocking: a dropped sample would not be refused, only lost.
        let put = |payload: Vec<u8>, encoding: &'static str| {
            let (session, key) = (node.session().clone(), key.clone());
            async move {
                session
                    .put(key, payload)
                    .encoding(encoding)
                    .congestion_control(zenoh::qos::CongestionControl::Block)
                    .await
                    .unwrap();
            }
        };
        let small = ImageFrame {
            header: Header::new(0, 0),
            capture_stamp_ns: 0,
            width_px: 320,
            height_px: 240,
            format: PixelFormat::Gray8,
            pixels: vec![128; 320 * 240],
        }
        .encode();
        let mut huge = good[..40].to_vec();
        huge[32..40].copy_from_slice(&[0xff, 0xff, 0xff, 0x7f, 0xff, 0xff, 0xff, 0x7f]);
        let bad: Vec<(&str, Vec<u8>, &'static str)> = vec![
            ("zero-length", vec![], IMAGE_ENCODING),
            ("truncated header", good[..20].to_vec(), IMAGE_ENCODING),
            ("truncated pixels", good[..good.len() - 1].to_vec(), IMAGE_ENCODING),
            ("absurd size", huge, IMAGE_ENCODING),
            ("not the camera's size", small, IMAGE_ENCODING),
            ("another encoding", good.clone(), "application/x-omni-bincode;omni.TwistCmd/1"),
            ("garbage", b"\x00\x01garbage".to_vec(), IMAGE_ENCODING),
        ];
        let refused = bad.len();
        for (_, payload, encoding) in bad {
            put(payload, encoding).await;
        }
        // Then a good frame: the node still detects, and publishes its capture time.
        put(good.clone(), IMAGE_ENCODING).await;
        let frame = next_detections(&mut detections, "after the bad frames, a good one").await;
        assert_eq!(frame.capture_stamp_ns, 1_001, "the capture stamp passes through");
        let mut ids: Vec<u32> = frame.detections.iter().map(|d| d.id).collect();
        ids.sort();
        assert_eq!(ids, drawn, "every tag drawn, detected: {frame:?}");
        let p = stack.proc("tags").unwrap();
        assert!(p.is_running(), "omni tags died:\n{}", p.log());
        // The count is in the log: wait for the status line that has all of them.
        let want = format!("refused={refused}");
        until("the status line counting every refused frame", Duration::from_secs(15), || {
            stack.proc("tags").unwrap().log().contains(&want)
        })
        .await;
        // Warnings are rate-limited; the first is always said, with its reason.
        let log = stack.proc("tags").unwrap().log();
        assert!(
            log.contains("frame refused: omni.Image: 0 bytes is shorter than the 40-byte header"),
            "the first refusal says why:\n{log}"
        );
        node.close("done").await;
    })
    .unwrap();
}

#[test]
fn image_files_are_replayed_and_the_node_exits_after_the_last() {
    let dir = workspace().join("target").join("omni-tests").join(unique_robot("tags-files"));
    std::fs::create_dir_all(&dir).unwrap();
    // Three frames along the first leg of the course, as PNG and PGM, and one of the wrong size.
    for (i, x) in [0.0, 0.2, 0.4].into_iter().enumerate() {
        let (bytes, _) = rendered_frame(Pose2::new(x, 0.0, 0.0), i as u64);
        let frame = ImageFrame::decode(&bytes).unwrap();
        let image =
            omni_tags::GrayImage::from_pixels(frame.width_px, frame.height_px, frame.pixels)
                .unwrap();
        if i == 1 {
            image.write_pgm(&dir.join(format!("frame-{i}.pgm"))).unwrap();
        } else {
            image.write_png(&dir.join(format!("frame-{i}.png"))).unwrap();
        }
    }
    omni_tags::GrayImage::filled(64, 48, 0).unwrap().write_png(&dir.join("frame-9.png")).unwrap();
    omni_runtime::block_on(async {
        let stack = Stack::new("tags-files");
        let node = Node::start("test", &stack.client_args()).await.unwrap();
        let mut detections = node.subscriber::<LandmarkDetections>().await.unwrap();
        let mut args: Vec<String> =
            ["tags", "--map", MAP, "--rate-hz", "5", "--images", dir.to_str().unwrap()]
                .map(String::from)
                .to_vec();
        args.extend(stack.common_args());
        let started = Instant::now();
        let (code, _out, err) = tokio::task::spawn_blocking(move || {
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            run(&args, Duration::from_secs(60))
        })
        .await
        .unwrap();
        assert_eq!(code, Some(0), "omni tags --images failed:\n{err}");
        assert!(
            err.contains("frame-9.png: a 64 x 48 px frame, but the camera (robot.toml [camera]) is 640 x 480 px: skipped"),
            "{err}"
        );
        let mut frames = Vec::new();
        while let Ok(Some(r)) =
            tokio::time::timeout(Duration::from_millis(500), detections.recv()).await
        {
            frames.push(r.msg);
        }
        assert_eq!(frames.len(), 3, "one sense/landmarks per good file: {frames:?}");
        for f in &frames {
            assert!(f.detections.iter().any(|d| d.id == 2), "tag 2 in every frame: {f:?}");
        }
        println!("TAGS files: 4 files (one refused) in {:.1} s", started.elapsed().as_secs_f64());
        node.close("done").await;
    })
    .unwrap();
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_pixel_chain_closes_the_loop_in_the_demo() {
    let robot = unique_robot("tags-demo");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let out_dir = workspace().join("target").join("omni-tests");
    std::fs::create_dir_all(&out_dir).unwrap();
    let record = out_dir.join(format!("{robot}.mcap"));
    let plot = out_dir.join(format!("{robot}.svg"));
    let args = [
        "demo",
        "--json",
        "--course",
        "tests/data/short-course.toml",
        "--map",
        MAP,
        "--camera",
        "rendered",
        "--plant",
        "configs/plants/realistic.toml",
        "--robot-config",
        "configs/plants/realistic-robot.toml",
        "--record",
        record.to_str().unwrap(),
        "--plot",
        plot.to_str().unwrap(),
        "--robot",
        &robot,
        "--connect",
        &endpoint,
    ];
    let (code, out, err) = run(&args, Duration::from_secs(180));
    assert_eq!(code, Some(0), "omni demo --camera rendered failed:\n{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).expect("one JSON object");
    let pose = |p: &serde_json::Value| -> Pose2 {
        let a: Vec<f64> = p.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        Pose2::new(a[0], a[1], a[2])
    };
    // Localized by the tags alone: where the estimate says the robot is, it is.
    for w in v["waypoints"].as_array().unwrap() {
        assert_eq!(w["reached"], true, "{w}");
        let (e, t) = (pose(&w["estimate"]), pose(&w["truth"]));
        let (cm, deg) =
            ((e.x - t.x).hypot(e.y - t.y) * 100.0, (e.theta - t.theta).abs().to_degrees());
        println!(
            "TAGS demo waypoint {}: estimate off the truth by {cm:.2} cm, {deg:.2} deg",
            w["goal"]
        );
        assert!(cm <= 4.0 && deg <= 3.0, "{cm:.2} cm, {deg:.2} deg: {w}");
    }
    // The frames and the detections both went over Zenoh, and the estimator used them.
    let (messages, _) = omni_tests::mcap_read::stream(&record);
    let on = |topic: &str| {
        messages.iter().filter(|m| m.channel.topic.ends_with(topic)).collect::<Vec<_>>()
    };
    let images = on("/sense/image").len();
    let landmarks = on("/sense/landmarks");
    assert!(images > 20, "{images} frames on sense/image");
    assert!(landmarks.len() > 20, "{} sense/landmarks", landmarks.len());
    let last_map = on("/state/map").last().map(|m| String::from_utf8_lossy(&m.data).into_owned());
    let map: serde_json::Value = serde_json::from_str(&last_map.expect("a state/map")).unwrap();
    let used = map["counts"]["used"].as_u64().unwrap();
    println!(
        "TAGS demo: {images} frames, {} detections messages, {used} detections used",
        landmarks.len()
    );
    assert!(used > 20, "the estimator used {used} detections: {map}");
    std::fs::remove_file(&record).ok();
    std::fs::remove_file(&plot).ok();
}

#[test]
fn the_deploy_guides_python_publisher_packs_the_documented_bytes() {
    // scripts/camera_to_zenoh.py's pack(), run by the machine's python3, against the encoder.
    let frame = ImageFrame {
        header: Header::new(3, 2000),
        capture_stamp_ns: 1500,
        width_px: 4,
        height_px: 2,
        format: PixelFormat::Gray8,
        pixels: vec![0x00, 0x40, 0x80, 0xff, 0x10, 0x20, 0x30, 0x40],
    };
    let script = "import sys; sys.path.insert(0, 'scripts'); import camera_to_zenoh as c; \
                  print(c.pack(3, 2000, 1500, 4, 2, bytes([0, 0x40, 0x80, 0xff, 0x10, 0x20, 0x30, 0x40])).hex())";
    let out = std::process::Command::new("python3")
        .args(["-c", script])
        .current_dir(workspace())
        .output()
        .expect("python3 runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let hex: String = frame.encode().iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), hex);
}

#[test]
fn a_device_that_is_not_a_camera_is_refused_naming_it() {
    // The real V4L2 path (the `v4l` crate's ioctls) on files that are no camera: a clear error
    // and exit code 2 before the node joins Zenoh.
    let cases = [
        ("/dev/null", "--device /dev/null: not a V4L2 device (Inappropriate ioctl for device"),
        ("/nonexistent/video9", "--device /nonexistent/video9: cannot open it: No such file"),
    ];
    for (device, said) in cases {
        let (code, _out, err) =
            run(&["tags", "--map", MAP, "--device", device], Duration::from_secs(30));
        assert_eq!(code, Some(2), "{device}: {err}");
        assert!(err.contains(said), "{device}: {err}");
    }
    let (code, _out, err) = run(
        &["tags", "--map", MAP, "--device", "/dev/null", "--pixel-format", "rgb"],
        Duration::from_secs(30),
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("rgb: not a pixel format (gray8 or yuyv)"), "{err}");
}

/// A real camera: `OMNI_TEST_V4L2_DEVICE=/dev/video0 cargo test -p omni-tests --test tags --
/// --ignored a_v4l2_camera` (`OMNI_TEST_V4L2_SIZE=WxH`, default 640x480, a size it offers).
/// No machine the suite runs on has one (a container has no /dev/video and loads no modules
/// such as v4l2loopback), so it is ignored, and says so in the test list.
#[test]
#[ignore = "needs a V4L2 camera: OMNI_TEST_V4L2_DEVICE=/dev/video0 ... -- --ignored"]
fn a_v4l2_camera_streams_frames_to_sense_landmarks() {
    let device = std::env::var("OMNI_TEST_V4L2_DEVICE").expect("OMNI_TEST_V4L2_DEVICE names it");
    let size = std::env::var("OMNI_TEST_V4L2_SIZE").unwrap_or_else(|_| "640x480".into());
    let (w, h) = size.split_once('x').expect("OMNI_TEST_V4L2_SIZE is WxH");
    let (w, h): (u32, u32) = (w.parse().unwrap(), h.parse().unwrap());
    let robot_toml = workspace()
        .join("target")
        .join("omni-tests")
        .join(format!("{}.toml", unique_robot("tags-v4l2")));
    let base = std::fs::read_to_string(workspace().join("configs/robot.toml")).unwrap();
    let camera = PinholeCamera::ideal(w, h, 70f64.to_radians());
    std::fs::write(
        &robot_toml,
        format!(
            "{base}\n[camera.intrinsics]\nwidth_px = {w}\nheight_px = {h}\nfx_px = {}\nfy_px = {}\n\
             cx_px = {}\ncy_px = {}\n",
            camera.fx_px, camera.fy_px, camera.cx_px, camera.cy_px
        ),
    )
    .unwrap();
    omni_runtime::block_on(async {
        let mut stack = Stack::new("tags-v4l2");
        let node = Node::start("test", &stack.client_args()).await.unwrap();
        let mut detections = node.subscriber::<LandmarkDetections>().await.unwrap();
        let robot = robot_toml.to_str().unwrap();
        stack.node("tags", &["--map", MAP, "--robot-config", robot, "--device", &device]);
        let mut stamps = Vec::new();
        while stamps.len() < 10 {
            let d = next_detections(&mut detections, "frames from the camera").await;
            stamps.push(d.capture_stamp_ns);
        }
        let now = omni_runtime::clock::wall_ns();
        assert!(stamps.windows(2).all(|w| w[0] < w[1]), "capture times increase: {stamps:?}");
        let age_s = (now as f64 - stamps[9] as f64) * 1e-9;
        assert!((0.0..1.0).contains(&age_s), "the last frame's capture was {age_s:.3} s ago");
        println!("TAGS v4l2: 10 frames from {device}, the last captured {age_s:.3} s ago");
        node.close("done").await;
    })
    .unwrap();
    std::fs::remove_file(&robot_toml).ok();
}

/// The next `sense/landmarks` that saw a tag in a frame captured after `after_ns`.
async fn detections_after(
    sub: &mut Subscriber<LandmarkDetections>,
    after_ns: u64,
    what: &str,
) -> Duration {
    let start = Instant::now();
    loop {
        let d = next_detections(sub, what).await;
        if d.capture_stamp_ns > after_ns && !d.detections.is_empty() {
            return start.elapsed();
        }
    }
}

#[test]
fn the_detector_sees_again_after_a_router_restart_and_a_killed_camera() {
    // The simulator's rendered camera is the camera process; the robot sits at the start,
    // where tags 2, 3 and 7 are in view.
    omni_runtime::block_on(async {
        let mut stack = Stack::new("tags-faults");
        stack.node("simulator", &["--map", MAP, "--camera", "rendered"]);
        stack.node("tags", &["--map", MAP]);
        let node = Node::start("test", &stack.client_args()).await.unwrap();
        let mut detections = node.subscriber::<LandmarkDetections>().await.unwrap();
        detections_after(&mut detections, 0, "the first frames").await;
        let tags_pid = stack.proc("tags").unwrap().pid();

        stack.kill_router();
        tokio::time::sleep(Duration::from_secs(1)).await;
        stack.start_router();
        let back = omni_runtime::clock::wall_ns();
        let router_s = detections_after(&mut detections, back, "after the router restart").await;

        stack.kill9("simulator");
        tokio::time::sleep(Duration::from_secs(1)).await;
        let p = stack.proc("tags").unwrap();
        assert!(p.is_running(), "omni tags died with its camera:\n{}", p.log());
        stack.respawn("simulator");
        let back = omni_runtime::clock::wall_ns();
        let camera_s = detections_after(&mut detections, back, "after the camera respawned").await;

        let p = stack.proc("tags").unwrap();
        assert!(p.is_running() && p.pid() == tags_pid, "one omni tags throughout:\n{}", p.log());
        println!(
            "TAGS faults: tags seen again {:.2} s after the router came back, {:.2} s after the \
             camera process was respawned",
            router_s.as_secs_f64(),
            camera_s.as_secs_f64()
        );
        node.close("done").await;
    })
    .unwrap();
}

#[test]
fn the_detector_alone_closes_the_loop_on_the_virtual_clock() {
    // `omni simulate --camera rendered`: every image rendered from the truth and looked at by
    // the real detector, in one process, the closed-loop course on the realistic plant.
    let args = [
        "simulate",
        "--course",
        "configs/courses/closed-loop.toml",
        "--plant",
        "configs/plants/realistic.toml",
        "--map",
        MAP,
        "--camera",
        "rendered",
    ];
    let (code, out, err) = run(&[&args[..], &["--json"]].concat(), Duration::from_secs(180));
    assert_eq!(code, Some(0), "omni simulate --camera rendered failed:\n{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).expect("one JSON object");
    let seen = &v["rendered_camera"];
    let (images, found) = (seen["images"].as_u64().unwrap(), seen["tags_found"].as_u64().unwrap());
    assert!(images > 200 && found > 200, "{v}");
    assert!(v["detections_used"].as_u64().unwrap() > 200, "{v}");
    for w in v["waypoints"].as_array().unwrap() {
        let p = |k: &str| -> Vec<f64> {
            w[k].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
        };
        let (goal, truth) = (p("goal"), p("truth"));
        let cm = (goal[0] - truth[0]).hypot(goal[1] - truth[1]) * 100.0;
        let deg = omni_mecanum::wrap_angle(goal[2] - truth[2]).abs().to_degrees();
        println!("TAGS simulate waypoint {goal:?}: the truth {cm:.2} cm, {deg:.2} deg off");
        assert_eq!(w["reached"], true, "{w}");
        assert!(cm <= 4.0 && deg <= 3.0, "{cm:.2} cm, {deg:.2} deg: {w}");
    }
    println!("TAGS simulate: {images} images, {found} tags found, in {} s", v["wall_time_s"]);
}

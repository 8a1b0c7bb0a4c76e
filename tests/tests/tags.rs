//! `omni tags` as a process (issue 15): frames on `sense/image` in, `sense/landmarks` out.
//! Bad frames (empty, truncated, another encoding, absurd or wrong sizes) are refused, counted
//! and warned of while the node goes on detecting; `--images` replays files and exits after
//! the last; and the whole pixel chain, the simulator rendering its camera's frames ->
//! `omni tags` -> the estimator, closes the loop in `omni demo`.

use std::time::{Duration, Instant};

use omni_landmarks::{CameraMount, LandmarkMap};
use omni_protocol::{
    Header, IMAGE_ENCODING, ImageFrame, LandmarkDetections, PixelFormat, Pose2, Topic,
};
use omni_runtime::{Node, Subscriber};
use omni_tags::{PinholeCamera, RenderOptions, render};
use omni_tests::{Stack, free_port, run, unique_robot, until, workspace};

const MAP: &str = "configs/maps/closed-loop.toml";

fn map() -> LandmarkMap {
    omni_mecanum::config::load(&workspace().join(MAP)).expect("the shipped map")
}

/// What robot.toml's camera sees from `robot` (robot.toml has no intrinsics: the ideal
/// 640 x 480 pinhole of its 70 deg), as `sense/image` bytes, and the ids of the tags drawn.
fn rendered_frame(robot: Pose2, seq: u64) -> (Vec<u8>, Vec<u32>) {
    let robot_toml: omni_mecanum::RobotConfig =
        omni_mecanum::config::load(&workspace().join("configs/robot.toml")).unwrap();
    let c = robot_toml.camera.expect("robot.toml has a camera");
    let camera: PinholeCamera = c.pinhole();
    let mut rng = omni_mecanum::Rng::new(seq);
    let frame =
        render(&camera, CameraMount::from(&c), robot, &map(), &RenderOptions::DEFAULT, &mut || {
            rng.normal()
        });
    let mut ids: Vec<u32> = frame.tags.iter().map(|t| t.id).collect();
    ids.sort();
    let bytes = ImageFrame {
        header: Header::new(seq, 0),
        capture_stamp_ns: 1_000 + seq,
        width_px: camera.width_px,
        height_px: camera.height_px,
        format: PixelFormat::Gray8,
        pixels: frame.image.into_pixels(),
    }
    .encode();
    (bytes, ids)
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
        assert!(err.contains("frame-9.png: 64 x 48 px, but the camera is 640 x 480 px"), "{err}");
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

//! `omni record`, `replay`, `info`, `plot` and `echo` against real processes on loopback.
//!
//! The publishing side is this test (omni-runtime typed publishers, plus a raw Zenoh put), so
//! the counts compared with the file are counted where they were published. Files are read
//! back with the `mcap` crate itself, not with omni's reader.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use omni_protocol::codec::Message;
use omni_protocol::{
    EStop, Goal, GoalState, GoalStatus, Header, Pose2, PoseEstimate, SourceName, Tolerance, Topic,
    Twist2, TwistCmd, Wheel, WheelDutyCmd, WheelState,
};
use omni_runtime::{Node, Qos};
use omni_tests::mcap_read::stream;
use omni_tests::{Proc, Stack, eventually, run};
use zenoh::qos::CongestionControl;

const WAIT: Duration = Duration::from_secs(20);

/// The runtime's publisher (header seq from 0, wall-clock stamp, the type's key, encoding and
/// codec), blocking on every topic, commands included: what a test counts as published is then
/// what was sent. (Commands drop under congestion by design; see `record_1khz_60s_benchmark`.)
/// The command source the test's twists come from.
const SOURCE: &str = "teleop";

struct Sender<T: Message>(omni_runtime::Publisher<T>);

impl<T: Message> Sender<T> {
    async fn new(node: &Node, topic: Topic) -> Sender<T> {
        let qos = Qos { congestion_control: CongestionControl::Block, ..Qos::of(topic) };
        let key = if topic.per_source() {
            node.robot().source_key(topic, &SourceName::new(SOURCE).unwrap())
        } else {
            node.robot().key(topic)
        };
        Sender(node.publisher_with(key, qos).await.expect("publisher"))
    }

    async fn put(&mut self, msg: T) -> T {
        self.0.put(msg).await.expect("put")
    }

    async fn put_stamped(&mut self, msg: T, stamp_ns: u64) -> T {
        self.0.put_stamped(msg, stamp_ns).await.expect("put")
    }
}

fn tmp_dir(name: &str) -> PathBuf {
    let dir = omni_tests::workspace().join("target").join("omni-tests").join(format!(
        "{name}-{}-{}",
        std::process::id(),
        omni_tests::unique_robot("d")
    ));
    std::fs::create_dir_all(&dir).expect("cannot create a test directory");
    dir
}

fn count_on(messages: &[mcap::Message<'static>], key: &str) -> usize {
    messages.iter().filter(|m| m.channel.topic == key).count()
}

fn start_recorder(stack: &mut Stack, out: &Path, keys: &[&str]) {
    let mut args = vec!["-o", out.to_str().expect("utf-8 path")];
    args.extend_from_slice(keys);
    stack.node("record", &args);
}

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("tokio runtime")
}

fn pose(i: u64) -> PoseEstimate {
    PoseEstimate {
        header: Header::default(),
        pose: Pose2::new(0.01 * i as f64, -1.0 / (i + 1) as f64, 0.001 * i as f64),
        twist: Twist2::new(0.1, 0.0, 1.0 / 3.0),
        gaps: 0,
        last_gap_s: 0.0,
        covariance: [0.0; 6],
        through: None,
    }
}

fn wheels(i: u64) -> WheelState {
    let d = (i % 255) as i16;
    WheelState {
        header: Header::default(),
        omega: [0.1 * d as f64, -0.2, 0.3, 1e-7],
        duty: [d, -d, 0, 255],
        angle_rad: [i as f64, -0.5, 0.0, 1e9],
    }
}

fn stop_recorder(stack: &mut Stack) {
    let rec = stack.proc("record").expect("recorder running");
    rec.signal(libc::SIGTERM);
    let status = rec.wait_exit(WAIT).expect("recorder exits on SIGTERM");
    assert!(status.success(), "recorder failed: {}", rec.log());
}

/// Every kind of message, published by this test, recorded, read back with the mcap crate:
/// channels, encodings, counts, values, and every message valid against its channel's schema.
#[test]
fn record_writes_json_with_schemas_and_every_published_message() {
    let mut stack = Stack::new("rec");
    let dir = tmp_dir("record");
    let out = dir.join("run.mcap");
    start_recorder(&mut stack, &out, &[]);
    let robot = stack.robot.clone();
    let key = |t: Topic| {
        let source = if t.per_source() { format!("/{SOURCE}") } else { String::new() };
        format!("omni/{robot}/{t}{source}")
    };
    let raw_key = format!("omni/{robot}/debug/text");

    let mut published: BTreeMap<String, usize> = BTreeMap::new();
    let mut poses_sent = Vec::new();
    rt().block_on(async {
        let node = Node::start("test-publisher", &stack.client_args()).await.expect("session");
        node.wait_for(&["record"], WAIT).await.expect("recorder alive");
        let mut pose_pub = Sender::<PoseEstimate>::new(&node, Topic::StatePose).await;
        let mut truth_pub = Sender::<PoseEstimate>::new(&node, Topic::SimTruth).await;
        let mut wheel_pub = Sender::<WheelState>::new(&node, Topic::StateWheels).await;
        let mut twist_pub = Sender::<TwistCmd>::new(&node, Topic::CmdTwist).await;
        let mut goal_pub = Sender::<Goal>::new(&node, Topic::PlanGoal).await;
        let mut status_pub = Sender::<GoalStatus>::new(&node, Topic::PlanStatus).await;
        let mut estop_pub = Sender::<EStop>::new(&node, Topic::CmdEStop).await;
        let mut duty_pub = Sender::<WheelDutyCmd>::new(&node, Topic::CmdWheelDuty).await;
        for i in 0..200u64 {
            poses_sent.push(pose_pub.put(pose(i)).await);
            truth_pub.put(pose(i + 1)).await;
            wheel_pub.put(wheels(i)).await;
            *published.entry(key(Topic::StatePose)).or_default() += 1;
            *published.entry(key(Topic::SimTruth)).or_default() += 1;
            *published.entry(key(Topic::StateWheels)).or_default() += 1;
            if i % 10 == 0 {
                twist_pub
                    .put(TwistCmd { header: Header::default(), twist: Twist2::new(0.2, -0.1, 0.5) })
                    .await;
                goal_pub
                    .put(Goal {
                        header: Header::default(),
                        id: (i / 50) as u32,
                        pose: Pose2::new(-1.0, 1.0, 1.57),
                        tolerance: Tolerance { xy_m: 0.01, theta_rad: 0.017 },
                        last: i == 190,
                    })
                    .await;
                status_pub
                    .put(GoalStatus {
                        header: Header::default(),
                        id: 0,
                        state: GoalState::Active,
                        hold: if i == 0 { Some(omni_protocol::Hold::NoPose) } else { None },
                        distance: 0.5,
                        heading_error: -0.25,
                    })
                    .await;
                node.session()
                    .put(raw_key.clone(), format!("free text {i}"))
                    .encoding("text/plain")
                    .congestion_control(zenoh::qos::CongestionControl::Block)
                    .await
                    .unwrap();
                for t in [Topic::CmdTwist, Topic::PlanGoal, Topic::PlanStatus] {
                    *published.entry(key(t)).or_default() += 1;
                }
                *published.entry(raw_key.clone()).or_default() += 1;
            }
        }
        estop_pub.put(EStop::new(Header::default(), "test ✓")).await;
        duty_pub
            .put(WheelDutyCmd { header: Header::default(), wheel: Wheel::RearLeft, duty: -40 })
            .await;
        *published.entry(key(Topic::CmdEStop)).or_default() += 1;
        *published.entry(key(Topic::CmdWheelDuty)).or_default() += 1;
        // Everything is in the file (the recorder flushes every 0.5 s) before we stop it.
        eventually("the recorder to write every message", WAIT, || {
            let (msgs, _) = stream(&out);
            published.iter().all(|(k, n)| count_on(&msgs, k) >= *n)
        });
        node.close("done").await;
    });
    stop_recorder(&mut stack);

    let bytes = std::fs::read(&out).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a finished file has a summary");
    let stats = summary.stats.expect("statistics");
    assert_eq!(stats.message_count as usize, published.values().sum::<usize>());
    let (messages, err) = stream(&out);
    assert!(err.is_none(), "{err:?}");
    let mut validators = BTreeMap::new();
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    for m in &messages {
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
        let zenoh_encoding = m.channel.metadata.get("zenoh_encoding").cloned().unwrap_or_default();
        if m.channel.topic == raw_key {
            assert_eq!(m.channel.message_encoding, "application/octet-stream");
            assert!(m.channel.schema.is_none());
            assert_eq!(zenoh_encoding, "text/plain");
            assert!(String::from_utf8_lossy(&m.data).starts_with("free text "));
            continue;
        }
        assert_eq!(m.channel.message_encoding, "json", "{}", m.channel.topic);
        let schema = m.channel.schema.as_ref().expect("json channels have a schema");
        assert_eq!(schema.encoding, "jsonschema");
        assert!(
            zenoh_encoding.contains(&format!(";{}/", schema.name)),
            "{zenoh_encoding} vs {}",
            schema.name
        );
        let validator = validators.entry(schema.name.clone()).or_insert_with(|| {
            let s: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
            assert_eq!(s["$schema"], "http://json-schema.org/draft-07/schema#");
            assert!(!String::from_utf8_lossy(&schema.data).contains("$ref"), "{}", schema.name);
            jsonschema::validator_for(&s).unwrap()
        });
        let value: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        if let Err(e) = validator.validate(&value) {
            panic!("{} message {value} does not match its schema: {e}", schema.name);
        }
        assert_eq!(
            m.publish_time,
            value["header"]["stamp_ns"].as_u64().unwrap(),
            "publish_time = header stamp"
        );
        assert!(m.log_time > 0);
    }
    assert_eq!(counts, published);
    assert_eq!(
        messages.iter().filter(|m| m.channel.topic == key(Topic::StatePose)).count(),
        poses_sent.len()
    );
    // The values, in order, exactly as published.
    let poses: Vec<PoseEstimate> = messages
        .iter()
        .filter(|m| m.channel.topic == key(Topic::StatePose))
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect();
    assert_eq!(poses, poses_sent);
    // A negative test for the validator itself: a pose without x does not pass.
    let pose_validator = &validators["omni.PoseEstimate"];
    let mut broken: serde_json::Value = serde_json::to_value(poses_sent[0]).unwrap();
    broken["pose"].as_object_mut().unwrap().remove("x");
    assert!(!pose_validator.is_valid(&broken));

    // omni info and omni plot read the same file.
    let (code, info, err) = run(&["info", out.to_str().unwrap()], WAIT);
    assert_eq!(code, Some(0), "{err}");
    assert!(info.contains("complete"), "{info}");
    assert!(info.contains(&key(Topic::StatePose)) && info.contains("omni.PoseEstimate"), "{info}");
    assert!(info.contains(&format!("messages:  {}", stats.message_count)), "{info}");
    for (file, extra) in [("traj.svg", None), ("traj.png", None), ("wheels.svg", Some("--wheels"))]
    {
        let img = dir.join(file);
        let mut args = vec!["plot", out.to_str().unwrap(), "-o", img.to_str().unwrap()];
        args.extend(extra);
        let (code, _, err) = run(&args, WAIT);
        assert_eq!(code, Some(0), "{args:?}: {err}");
        assert!(std::fs::metadata(&img).unwrap().len() > 1000, "{file} is too small");
    }
    let svg = std::fs::read_to_string(dir.join("traj.svg")).unwrap();
    assert!(
        svg.contains("estimate") && svg.contains("truth") && svg.contains("waypoints"),
        "legend"
    );
}

/// A recorder killed with -9 leaves a file that reads back to the last flushed chunk.
#[test]
fn recorder_killed_with_sigkill_leaves_a_readable_file() {
    let mut stack = Stack::new("rec-kill");
    let dir = tmp_dir("record-kill");
    let out = dir.join("killed.mcap");
    start_recorder(&mut stack, &out, &["pose"]);
    let pose_key = format!("omni/{}/state/pose", stack.robot);
    let first_batch = 300usize;
    rt().block_on(async {
        let node = Node::start("test-publisher", &stack.client_args()).await.expect("session");
        node.wait_for(&["record"], WAIT).await.expect("recorder alive");
        let mut publisher = Sender::<PoseEstimate>::new(&node, Topic::StatePose).await;
        for i in 0..first_batch as u64 {
            publisher.put(pose(i)).await;
        }
        eventually("the first batch to be flushed", WAIT, || {
            count_on(&stream(&out).0, &pose_key) >= first_batch
        });
        // More, still being written when the recorder dies.
        for i in first_batch as u64..first_batch as u64 + 500 {
            publisher.put(pose(i)).await;
        }
        stack.proc("record").expect("recorder").kill9();
        node.close("done").await;
    });

    let bytes = std::fs::read(&out).unwrap();
    assert!(
        mcap::Summary::read(&bytes).map(|s| s.is_none()).unwrap_or(true),
        "a killed recorder writes no summary"
    );
    let (messages, _end) = stream(&out);
    assert!(
        messages.len() >= first_batch,
        "only {} of the flushed {first_batch} messages",
        messages.len()
    );
    // A prefix of what was published: seq 0, 1, 2, ... with nothing missing or damaged.
    for (i, m) in messages.iter().enumerate() {
        let p: PoseEstimate =
            serde_json::from_slice(&m.data).expect("every message read back is whole");
        assert_eq!(p.header.seq, i as u64);
        assert_eq!(p.pose, pose(i as u64).pose);
    }
    let (code, info, err) = run(&["info", out.to_str().unwrap()], WAIT);
    assert_eq!(code, Some(0), "{err}");
    assert!(info.contains(&format!("messages:  {}", messages.len())), "{info}");
    assert!(info.contains("cut short"), "{info}");
}

/// 1 kHz for 10 s into the recorder: not one message lost (header seq has no gap).
#[test]
fn record_1khz_for_10s_loses_nothing() {
    let report = record_at_rate(1000, Duration::from_secs(10), true);
    assert_eq!(report.published, 10_000);
    assert_eq!(report.recorded, report.published, "{report:?}");
    assert_eq!(report.lost_by_seq, 0, "{report:?}");
}

/// The 60 s version, for BENCHMARKS.md: `cargo test -p omni-tests --test record -- --ignored
/// --nocapture record_1khz_60s`.
#[test]
#[ignore = "benchmark: 60 s"]
fn record_1khz_60s_benchmark() {
    let blocking = record_at_rate(1000, Duration::from_secs(60), true);
    println!("blocking publisher: {blocking:#?}");
    // The same through omni-runtime's Publisher (congestion control: drop).
    let runtime = record_at_rate(1000, Duration::from_secs(60), false);
    println!("omni-runtime publisher: {runtime:#?}");
    assert_eq!(blocking.lost_by_seq, 0, "{blocking:?}");
}

#[derive(Debug)]
#[allow(dead_code)] // Read through Debug in the benchmark's output.
struct RateReport {
    published: u64,
    recorded: u64,
    lost_by_seq: u64,
    publish_s: f64,
    file_bytes: u64,
    recorder_cpu_s: f64,
    recorder_rss_kb: u64,
}

/// Recorder CPU seconds (user + system) and resident kB, from /proc.
fn proc_usage(pid: u32) -> (f64, u64) {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let fields: Vec<&str> =
        stat.rsplit_once(')').map(|(_, r)| r.split_whitespace().collect()).unwrap_or_default();
    // After the ")" field 0 is state; utime and stime are fields 11 and 12.
    let ticks: f64 =
        fields.get(11..13).map_or(0.0, |f| f.iter().filter_map(|v| v.parse::<f64>().ok()).sum());
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let rss = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap_or(0);
    (ticks / hz, rss)
}

/// Publishes WheelState at `rate_hz` for `duration` into a recorder. `blocking`: through a
/// [`Sender`]; otherwise through omni-runtime's `Publisher`, whose drops count as lost.
fn record_at_rate(rate_hz: u64, duration: Duration, blocking: bool) -> RateReport {
    let mut stack = Stack::new("rec-rate");
    let dir = tmp_dir("record-rate");
    let out = dir.join("rate.mcap");
    start_recorder(&mut stack, &out, &["wheels"]);
    let key = format!("omni/{}/state/wheels", stack.robot);
    let total = rate_hz * duration.as_secs();
    let mut publish_s = 0.0;
    let mut usage = (0.0, 0);
    rt().block_on(async {
        let node = Node::start("test-publisher", &stack.client_args()).await.expect("session");
        node.wait_for(&["record"], WAIT).await.expect("recorder alive");
        let mut sender = Sender::<WheelState>::new(&node, Topic::StateWheels).await;
        let publisher = node.publisher::<WheelState>().await.unwrap();
        let mut tick = tokio::time::interval(Duration::from_nanos(1_000_000_000 / rate_hz));
        let start = std::time::Instant::now();
        for i in 0..total {
            tick.tick().await;
            if blocking {
                sender.put(wheels(i)).await;
            } else {
                publisher.put(wheels(i)).await.unwrap();
            }
        }
        publish_s = start.elapsed().as_secs_f64();
        if blocking {
            eventually("every message in the file", WAIT, || {
                count_on(&stream(&out).0, &key) as u64 >= total
            });
        } else {
            // Dropped samples never arrive: wait for the last one (or give up after WAIT).
            let deadline = std::time::Instant::now() + WAIT;
            while std::time::Instant::now() < deadline {
                let msgs = stream(&out).0;
                let last =
                    msgs.last().and_then(|m| serde_json::from_slice::<WheelState>(&m.data).ok());
                if last.is_some_and(|w| w.header.seq + 1 == total) {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
        usage = proc_usage(stack.proc("record").expect("recorder").pid());
        node.close("done").await;
    });
    stop_recorder(&mut stack);
    let (messages, err) = stream(&out);
    assert!(err.is_none(), "{err:?}");
    let mut expected_seq = 0u64;
    let mut lost = 0u64;
    for m in &messages {
        let w: WheelState = serde_json::from_slice(&m.data).unwrap();
        lost += w.header.seq.saturating_sub(expected_seq);
        expected_seq = w.header.seq + 1;
    }
    lost += total.saturating_sub(expected_seq);
    RateReport {
        published: total,
        recorded: messages.len() as u64,
        lost_by_seq: lost,
        publish_s,
        file_bytes: std::fs::metadata(&out).map(|m| m.len()).unwrap_or(0),
        recorder_cpu_s: usage.0,
        recorder_rss_kb: usage.1,
    }
}

/// `omni echo pose --json` prints JSON lines matching what was published, and goes on past a
/// payload that does not decode.
#[test]
fn echo_json_lines_match_published_values() {
    let mut stack = Stack::new("echo");
    stack.node("echo", &["pose", "--json", "--count", "6"]);
    let key = format!("omni/{}/state/pose", stack.robot);
    let mut sent: Vec<PoseEstimate> = Vec::new();
    rt().block_on(async {
        let node = Node::start("test-publisher", &stack.client_args()).await.expect("session");
        let mut publisher = Sender::<PoseEstimate>::new(&node, Topic::StatePose).await;
        // echo holds no liveliness token: publish until it has printed its 6 lines and exited.
        let deadline = std::time::Instant::now() + WAIT;
        let mut i = 0u64;
        loop {
            if i % 3 == 2 {
                node.session()
                    .put(key.clone(), vec![1u8, 2, 3])
                    .encoding(PoseEstimate::ENCODING)
                    .await
                    .unwrap();
            } else {
                sent.push(publisher.put(pose(i)).await);
            }
            i += 1;
            let echo: &mut Proc = stack.proc("echo").expect("echo");
            if echo.wait_exit(Duration::from_millis(20)).is_some() {
                break;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "echo never printed 6 samples: {}",
                echo.log()
            );
        }
        node.close("done").await;
    });
    let echo = stack.proc("echo").expect("echo");
    let log = echo.log();
    let lines: Vec<&str> = log.lines().filter(|l| l.starts_with('{')).collect();
    assert_eq!(lines.len(), 6, "{log}");
    let mut good = 0;
    let mut bad = 0;
    for line in lines {
        let v: serde_json::Value =
            serde_json::from_str(line).unwrap_or_else(|e| panic!("{line}: {e}"));
        assert_eq!(v["key"], key.as_str());
        assert!(v["received_ns"].as_u64().unwrap() > 0);
        if v.get("error").is_some() {
            assert_eq!(v["hex"], "010203", "{line}");
            bad += 1;
        } else {
            let p: PoseEstimate = serde_json::from_value(v.clone()).unwrap();
            assert_eq!(v["type"], "omni.PoseEstimate");
            let published =
                sent.iter().find(|s| s.header.seq == p.header.seq).expect("a published seq");
            assert_eq!(&p, published, "{line}");
            good += 1;
        }
    }
    assert!(good >= 3 && bad >= 1, "good {good}, bad {bad}");
}

/// Record, replay at full speed under another robot name into a second recorder: the same
/// payloads, bytes for bytes, in the same order.
#[test]
fn replay_republishes_the_exact_payloads() {
    let mut stack = Stack::new("replay");
    let dir = tmp_dir("replay");
    let first = dir.join("first.mcap");
    let second = dir.join("second.mcap");
    start_recorder(&mut stack, &first, &[]);
    let n = 400u64;
    let pose_key = format!("omni/{}/state/pose", stack.robot);
    let wheels_key = format!("omni/{}/state/wheels", stack.robot);
    rt().block_on(async {
        let node = Node::start("test-publisher", &stack.client_args()).await.expect("session");
        node.wait_for(&["record"], WAIT).await.expect("recorder alive");
        let mut poses = Sender::<PoseEstimate>::new(&node, Topic::StatePose).await;
        let mut wheel_pub = Sender::<WheelState>::new(&node, Topic::StateWheels).await;
        for i in 0..n {
            poses.put(pose(i)).await;
            wheel_pub.put(wheels(i)).await;
        }
        eventually("the first recording", WAIT, || {
            let m = stream(&first).0;
            count_on(&m, &pose_key) as u64 >= n && count_on(&m, &wheels_key) as u64 >= n
        });
        node.close("done").await;
    });
    stop_recorder(&mut stack);

    let other = omni_tests::unique_robot("replayed");
    let endpoint = stack.endpoint();
    let second_rec = omni_tests::spawn(
        "record-2",
        &["record", "-o", second.to_str().unwrap(), "--robot", &other, "--connect", &endpoint],
        &[],
    );
    wait_alive(&stack, &other, "record");
    let (code, _, err) = run(
        &[
            "replay",
            first.to_str().unwrap(),
            "--speed",
            "0",
            "--robot",
            &other,
            "--connect",
            &endpoint,
        ],
        WAIT,
    );
    assert_eq!(code, Some(0), "{err}");
    let other_pose = format!("omni/{other}/state/pose");
    let other_wheels = format!("omni/{other}/state/wheels");
    eventually("the replayed messages in the second recording", WAIT, || {
        let m = stream(&second).0;
        count_on(&m, &other_pose) as u64 >= n && count_on(&m, &other_wheels) as u64 >= n
    });
    drop(second_rec);

    let (a, _) = stream(&first);
    let (b, _) = stream(&second);
    for (from, to) in [(&pose_key, &other_pose), (&wheels_key, &other_wheels)] {
        let text = |m: &mcap::Message<'static>| String::from_utf8_lossy(&m.data).into_owned();
        let sa: Vec<String> = a.iter().filter(|m| &m.channel.topic == from).map(text).collect();
        let sb: Vec<String> = b.iter().filter(|m| &m.channel.topic == to).map(text).collect();
        assert_eq!(sa.len() as u64, n);
        assert_eq!(sb.len() as u64, n);
        for (i, (x, y)) in sa.iter().zip(&sb).enumerate() {
            assert_eq!(x, y, "{from} -> {to}: message {i} differs");
        }
    }
}

/// Mistakes are clear and exit 2.
#[test]
fn bad_files_and_flags_exit_2() {
    let dir = tmp_dir("bad");
    let not_mcap = dir.join("x.mcap");
    std::fs::write(&not_mcap, b"hello").unwrap();
    let (code, _, err) = run(&["info", not_mcap.to_str().unwrap()], WAIT);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("x.mcap") && err.contains("not an MCAP file"), "{err}");
    let (code, _, err) = run(&["replay", "/nonexistent/y.mcap"], WAIT);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("/nonexistent/y.mcap"), "{err}");
    let (code, _, err) = run(&["echo", "poze"], WAIT);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("poze"), "{err}");
    let (code, _, err) = run(&["plot", not_mcap.to_str().unwrap(), "-o", "out.jpg"], WAIT);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains(".svg or .png"), "{err}");
}

/// Poses of `key` in `path` by header seq, once the estimator is done: the pose for the last
/// wheel state (seq `last`) is in, or the count has not grown for a second (so a failure shows
/// what is missing instead of timing out).
fn settled_poses(path: &Path, key: &str, last: u64) -> BTreeMap<u64, PoseEstimate> {
    let deadline = std::time::Instant::now() + WAIT;
    let mut seen = (0usize, std::time::Instant::now());
    loop {
        let poses: BTreeMap<u64, PoseEstimate> = stream(path)
            .0
            .iter()
            .filter(|m| m.channel.topic == key)
            .filter_map(|m| serde_json::from_slice::<PoseEstimate>(&m.data).ok())
            .map(|p| (p.header.seq, p))
            .collect();
        if poses.contains_key(&last) {
            return poses;
        }
        if poses.len() != seen.0 {
            seen = (poses.len(), std::time::Instant::now());
        } else if !poses.is_empty() && seen.1.elapsed() > Duration::from_secs(1) {
            return poses;
        }
        assert!(std::time::Instant::now() < deadline, "no poses settled in {}", path.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Record wheel states and the estimator's poses; replay the wheel states into a fresh
/// estimator (another robot name): every pose it publishes equals the recorded pose with the
/// same sequence number.
#[test]
fn replay_into_a_fresh_estimator_reproduces_the_poses() {
    let mut stack = Stack::new("replay-est");
    let dir = tmp_dir("replay-est");
    let first = dir.join("run.mcap");
    let second = dir.join("again.mcap");
    stack.node("estimator", &[]);
    start_recorder(&mut stack, &first, &[]);
    let n = 300u64;
    let robot = stack.robot.clone();
    let pose_key = format!("omni/{robot}/state/pose");
    let wheels_key = format!("omni/{robot}/state/wheels");
    rt().block_on(async {
        let node = Node::start("test-wheels", &stack.client_args()).await.expect("session");
        node.wait_for(&["estimator", "record"], WAIT).await.expect("estimator and recorder alive");
        let mut wheel_pub = Sender::<WheelState>::new(&node, Topic::StateWheels).await;
        // 100 Hz, a robot's pace.
        let mut tick = tokio::time::interval(Duration::from_millis(10));
        // The wheels' angles, as a bridge keeps them: each omega held for 10 ms, and each
        // state stamped with its own instant (a loaded machine bunches the ticks; stamped at
        // the send, 10 ms of turning would come 0.1 ms apart, which the estimator rightly
        // refuses as no wheel's motion).
        let mut angle_rad = [0.0f64; 4];
        let start_ns = omni_runtime::clock::wall_ns();
        for i in 0..n {
            tick.tick().await;
            let t = i as f64 * 0.05;
            let (v, w) = (6.0 + 3.0 * t.sin(), 3.0 * (0.5 * t).cos());
            let omega = [v - w, v + w, v - w * 0.5, v + w * 0.5];
            let state =
                WheelState { header: Header::default(), omega, duty: [20, 21, 22, 23], angle_rad };
            wheel_pub.put_stamped(state, start_ns + i * 10_000_000).await;
            for (a, w) in angle_rad.iter_mut().zip(omega) {
                *a += w * 0.01;
            }
        }
        eventually("every wheel state recorded", WAIT, || {
            count_on(&stream(&first).0, &wheels_key) as u64 >= n
        });
        node.close("done").await;
    });
    let recorded = settled_poses(&first, &pose_key, n - 1);
    stop_recorder(&mut stack);

    let fresh = omni_tests::unique_robot("fresh");
    let endpoint = stack.endpoint();
    let _estimator = omni_tests::spawn(
        "estimator-2",
        &["estimator", "--robot", &fresh, "--connect", &endpoint],
        &[],
    );
    let _recorder = omni_tests::spawn(
        "record-2",
        &[
            "record",
            "pose",
            "-o",
            second.to_str().unwrap(),
            "--robot",
            &fresh,
            "--connect",
            &endpoint,
        ],
        &[],
    );
    rt().block_on(async {
        let mut args = stack.client_args();
        args.robot = omni_tests::RobotName::new(&fresh).unwrap();
        let node = Node::start("test-waiter", &args).await.expect("session");
        node.wait_for(&["estimator", "record"], WAIT).await.expect("fresh estimator and recorder");
        node.close("done").await;
    });
    let (code, _, err) = run(
        &[
            "replay",
            first.to_str().unwrap(),
            "--keys",
            "wheels",
            "--robot",
            &fresh,
            "--connect",
            &endpoint,
        ],
        WAIT,
    );
    assert_eq!(code, Some(0), "{err}");
    let replayed = settled_poses(&second, &format!("omni/{fresh}/state/pose"), n - 1);

    let common: Vec<u64> = recorded.keys().filter(|s| replayed.contains_key(s)).copied().collect();
    // The estimator's state publisher blocks rather than drops: every pose is there, twice.
    assert!(
        common.len() as u64 == n,
        "poses missing: recorded {}, replayed {}, common {} of {n}",
        recorded.len(),
        replayed.len(),
        common.len()
    );
    for seq in &common {
        let (a, b) = (&recorded[seq], &replayed[seq]);
        assert_eq!((a.pose, a.twist), (b.pose, b.twist), "pose seq {seq}");
    }
    // It moved: the comparison is not of two streams of zeros.
    let last = recorded.values().last().unwrap().pose;
    assert!(last.x.hypot(last.y) > 0.2 && last.theta.abs() > 0.05, "{last:?}");
    // And every interval was integrated, by both: no re-baseline, no gap.
    for log in [stack.proc("estimator").unwrap().log(), _estimator.log()] {
        assert!(!log.contains("re-baselined") && !log.contains("a gap"), "{log}");
    }
}

/// Waits until `node` of robot `robot` is alive on `stack`'s router.
fn wait_alive(stack: &Stack, robot: &str, node: &str) {
    rt().block_on(async {
        let mut args = stack.client_args();
        args.robot = omni_tests::RobotName::new(robot).unwrap();
        let waiter = Node::start("test-waiter", &args).await.expect("session");
        waiter.wait_for(&[node], WAIT).await.unwrap_or_else(|e| panic!("{node} alive: {e}"));
        waiter.close("done").await;
    });
}

/// Records `n` poses, `n` teleop twists and two e-stops on `stack`'s robot into `path`.
fn record_poses_and_commands(stack: &mut Stack, path: &Path, n: u64) {
    start_recorder(stack, path, &[]);
    let robot = stack.robot.clone();
    rt().block_on(async {
        let node = Node::start("test-publisher", &stack.client_args()).await.expect("session");
        node.wait_for(&["record"], WAIT).await.expect("recorder alive");
        let mut poses = Sender::<PoseEstimate>::new(&node, Topic::StatePose).await;
        let mut twists = Sender::<TwistCmd>::new(&node, Topic::CmdTwist).await;
        let mut estops = Sender::<EStop>::new(&node, Topic::CmdEStop).await;
        for i in 0..n {
            poses.put(pose(i)).await;
            twists
                .put(TwistCmd { header: Header::default(), twist: Twist2::new(0.2, 0.0, 0.0) })
                .await;
        }
        for _ in 0..2 {
            estops.put(EStop::new(Header::default(), "recorded")).await;
        }
        eventually("the recording", WAIT, || {
            let m = stream(path).0;
            count_on(&m, &format!("omni/{robot}/state/pose")) as u64 >= n
                && count_on(&m, &format!("omni/{robot}/cmd/twist/{SOURCE}")) as u64 >= n
                && count_on(&m, &format!("omni/{robot}/cmd/estop")) >= 2
        });
        node.close("done").await;
    });
    stop_recorder(stack);
}

/// Replays `file` into robot `into` with `extra` flags while a recorder listens there; the
/// exit code, stderr and the messages the recorder got, per key.
fn replay_into(
    stack: &Stack,
    file: &Path,
    into: &str,
    extra: &[&str],
    expect_poses: u64,
) -> (Option<i32>, String, BTreeMap<String, usize>) {
    let out = file.with_file_name(format!("{into}.mcap"));
    let endpoint = stack.endpoint();
    let mut rec = omni_tests::spawn(
        "record-replayed",
        &["record", "-o", out.to_str().unwrap(), "--robot", into, "--connect", &endpoint],
        &[],
    );
    wait_alive(stack, into, "record");
    let mut args = vec!["replay", file.to_str().unwrap(), "--speed", "0", "--robot", into];
    args.extend_from_slice(extra);
    args.extend(["--connect", &endpoint]);
    let (code, _, err) = run(&args, WAIT);
    if code == Some(0) {
        eventually("the replayed poses", WAIT, || {
            count_on(&stream(&out).0, &format!("omni/{into}/state/pose")) as u64 >= expect_poses
        });
    }
    rec.signal(libc::SIGTERM);
    assert!(rec.wait_exit(WAIT).is_some_and(|s| s.success()), "{}", rec.log());
    let mut counts = BTreeMap::new();
    for m in stream(&out).0 {
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
    }
    (code, err, counts)
}

/// Tools never command a robot by accident (issue 12): a replay skips `cmd/**` and says what
/// it skipped per key, unless `--include-commands`; a `--robot` whose simulator (or bridge) is
/// alive is refused without `--yes`.
#[test]
fn replay_skips_commands_unless_asked_and_refuses_a_live_robot_without_yes() {
    let mut stack = Stack::new("replay-cmd");
    let dir = tmp_dir("replay-cmd");
    let file = dir.join("recorded.mcap");
    let n = 50u64;
    record_poses_and_commands(&mut stack, &file, n);
    let from = stack.robot.clone();
    let twist_key = |r: &str| format!("omni/{r}/cmd/twist/{SOURCE}");
    let estop_key = |r: &str| format!("omni/{r}/cmd/estop");

    let plain = omni_tests::unique_robot("replayed");
    let (code, err, got) = replay_into(&stack, &file, &plain, &[], n);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains(&format!("skipped {n} commands on {}", twist_key(&from))), "{err}");
    assert!(err.contains(&format!("skipped 2 commands on {}", estop_key(&from))), "{err}");
    assert!(err.contains("--include-commands"), "{err}");
    assert_eq!(got.get(&format!("omni/{plain}/state/pose")), Some(&(n as usize)), "{got:?}");
    assert!(got.keys().all(|k| !k.contains("/cmd/")), "no command replayed: {got:?}");

    let with = omni_tests::unique_robot("replayed");
    let (code, err, got) = replay_into(&stack, &file, &with, &["--include-commands"], n);
    assert_eq!(code, Some(0), "{err}");
    assert!(!err.contains("skipped"), "{err}");
    assert_eq!(got.get(&twist_key(&with)), Some(&(n as usize)), "{got:?}");
    assert_eq!(got.get(&estop_key(&with)), Some(&2), "{got:?}");

    // A robot whose simulator is alive: refused, and nothing reaches it; --yes goes ahead.
    let live = omni_tests::unique_robot("live");
    let endpoint = stack.endpoint();
    let _sim = omni_tests::spawn(
        "simulator-live",
        &["simulator", "--robot", &live, "--connect", &endpoint],
        &[],
    );
    wait_alive(&stack, &live, "simulator");
    let (code, err, got) = replay_into(&stack, &file, &live, &[], n);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains(&format!("--robot {live}")) && err.contains("simulator is alive"),
        "{err}"
    );
    assert!(err.contains("--yes"), "{err}");
    assert_eq!(got.get(&format!("omni/{live}/state/pose")), None, "nothing replayed: {got:?}");
    let (code, err, got) = replay_into(&stack, &file, &live, &["--yes"], n);
    assert_eq!(code, Some(0), "{err}");
    assert!(got.get(&format!("omni/{live}/state/pose")).is_some_and(|c| *c as u64 >= n));
}

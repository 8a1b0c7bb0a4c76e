//! `omni calibrate sweep` against a real router on loopback: each duty is held by repeated
//! `WheelDutyCmd`s, zero follows every step, the end and Ctrl-C, and a CSV template is printed.

mod calibrate_support;

use std::process::Stdio;
use std::time::{Duration, Instant};

use calibrate_support::{omni, stderr};
use omni_protocol::{RobotName, Wheel, WheelDutyCmd};
use omni_runtime::{CommonArgs, Mode, Node, ZenohArgs};
use tokio::process::{Child, Command};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

async fn router(port: u16) -> zenoh::Session {
    let args = ZenohArgs {
        mode: Some(Mode::Router),
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        ..Default::default()
    };
    omni_runtime::session::open(&args).await.unwrap()
}

fn robot_name(tag: &str) -> String {
    format!("sweep-{tag}-{}", std::process::id())
}

async fn listener(port: u16, robot: &str) -> Node {
    let args = CommonArgs {
        robot: RobotName::new(robot).unwrap(),
        zenoh: ZenohArgs { connect: vec![format!("tcp/127.0.0.1:{port}")], ..Default::default() },
    };
    Node::start("listener", &args).await.unwrap()
}

fn sweep(port: u16, robot: &str, extra: &[&str]) -> Child {
    let endpoint = format!("tcp/127.0.0.1:{port}");
    Command::new(env!("CARGO_BIN_EXE_omni"))
        .args(["calibrate", "sweep", "--robot", robot, "--connect", &endpoint])
        .args(extra)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .unwrap()
}

/// Consecutive duplicates merged: the shape of what was sent.
fn runs(duties: &[(Wheel, i16)]) -> Vec<((Wheel, i16), usize)> {
    let mut out: Vec<((Wheel, i16), usize)> = Vec::new();
    for &d in duties {
        match out.last_mut() {
            Some((last, n)) if *last == d => *n += 1,
            _ => out.push((d, 1)),
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_duty_is_held_then_zeroed_and_a_template_printed() {
    let port = free_port();
    let _router = router(port).await;
    let robot = robot_name("full");
    let node = listener(port, &robot).await;
    let mut commands = node.subscriber::<WheelDutyCmd>().await.unwrap();

    let child = sweep(
        port,
        &robot,
        &[
            "--wheel",
            "rl",
            "--duties",
            "60,-120",
            "--seconds",
            "0.6",
            "--period-s",
            "0.05",
            "--pause-s",
            "0",
        ],
    );
    let output = tokio::time::timeout(Duration::from_secs(30), child.wait_with_output())
        .await
        .expect("the sweep finishes")
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));

    // The final zero was published before the process exited; wait for it to arrive.
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        while let Some(r) = commands.try_recv() {
            got.push((r.msg.wheel, r.msg.duty));
        }
        let shape = runs(&got);
        if shape.len() >= 4 || Instant::now() > deadline {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let shape = runs(&got);
    let wheel = Wheel::RearLeft;
    let values: Vec<(Wheel, i16)> = shape.iter().map(|(d, _)| *d).collect();
    assert_eq!(values, [(wheel, 60), (wheel, 0), (wheel, -120), (wheel, 0)], "{got:?}");
    assert!(shape[0].1 >= 2 && shape[2].1 >= 2, "a held duty is re-sent: {shape:?}");

    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        stdout.ends_with("wheel,duty,revolutions,seconds\nrl,60,,0.6\nrl,-120,,0.6\n"),
        "{stdout}"
    );
    // No bridge on this robot: the sweep says so.
    let err = String::from_utf8_lossy(&output.stderr);
    assert!(err.contains("no state/wheels"), "{err}");
    node.close("test done").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ctrl_c_zeroes_the_wheel() {
    let port = free_port();
    let _router = router(port).await;
    let robot = robot_name("sigint");
    let node = listener(port, &robot).await;
    let mut commands = node.subscriber::<WheelDutyCmd>().await.unwrap();

    let child = sweep(port, &robot, &["--wheel", "all", "--duties", "150", "--seconds", "60"]);
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        match tokio::time::timeout(Duration::from_millis(100), commands.recv()).await {
            Ok(Some(r)) if r.msg.duty == 150 => break,
            _ => assert!(Instant::now() < deadline, "the sweep never drove the wheel"),
        }
    }
    let pid = child.id().expect("running") as libc::pid_t;
    // SAFETY: signalling our own child by its pid.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGINT) }, 0);
    let output = tokio::time::timeout(Duration::from_secs(20), child.wait_with_output())
        .await
        .expect("the sweep stops on SIGINT")
        .unwrap();
    assert!(
        output.status.success(),
        "{:?} {}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );

    let deadline = Instant::now() + Duration::from_secs(10);
    let mut zeroed = std::collections::BTreeSet::new();
    while zeroed.len() < 4 {
        match tokio::time::timeout(Duration::from_millis(100), commands.recv()).await {
            Ok(Some(r)) if r.msg.duty == 0 => {
                zeroed.insert(r.msg.wheel.index());
            }
            Ok(Some(r)) => {
                assert!(zeroed.is_empty(), "a duty after the zeros: {r:?}");
                assert_eq!(r.msg.duty, 150, "only the held duty, then zeros");
            }
            _ => assert!(Instant::now() < deadline, "zeros after SIGINT: {zeroed:?}"),
        }
    }
    // Nothing but zeros after the first zero.
    while let Some(r) = commands.try_recv() {
        assert_eq!(r.msg.duty, 0, "{r:?}");
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.ends_with("wheel,duty,revolutions,seconds\n"), "no completed step: {stdout}");
    node.close("test done").await;
}

#[test]
fn bad_sweep_arguments_exit_2() {
    for (args, expected) in [
        (vec!["--wheel", "fl", "--duties", "20,300"], "duty 300 is outside"),
        (vec!["--wheel", "fl", "--duties", "20,40,...,210"], "does not reach 210"),
        (vec!["--wheel", "fl", "--duties", "20", "--period-s", "0.5"], "--period-s 0.5"),
        (vec!["--wheel", "fl", "--duties", "20", "--seconds", "0"], "--seconds 0"),
    ] {
        let mut all = vec!["calibrate", "sweep"];
        all.extend(&args);
        let out = omni(&all);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(expected), "{args:?}: {}", stderr(&out));
    }
}

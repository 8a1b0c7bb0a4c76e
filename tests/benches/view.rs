//! `omni view`'s cost (issue 16): `cargo bench -p omni-tests --bench view`.
//!
//! 1. Added latency: a `state/pose` put by this process, at 50 Hz, to its frame on a Foxglove
//!    WebSocket subscription through `omni view`, beside the same put to a plain Zenoh
//!    subscriber on a second session through the same router (the hop without the view):
//!    p50/p99 of each (one clock: the header's stamp and the receive time are this process's).
//! 2. CPU and memory of `omni view` while it streams the demo's stack (simulator, estimator,
//!    controller, planner on the seed's course) to a client subscribed to every channel.
//!
//! Prints one table; the figures go to BENCHMARKS.md by hand, with the machine and the load.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures_util::{SinkExt as _, StreamExt as _};
use omni_protocol::{Pose2, PoseEstimate, Twist2};
use omni_runtime::Node;
use omni_runtime::clock::wall_ns;
use omni_tests::foxglove::{Socket, connect};
use omni_tests::{Stack, free_port};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

const SAMPLES: usize = 1500;

/// Subscribes to every channel advertised until `until` topics are among them; returns the
/// subscription ids by topic.
async fn subscribe_all(socket: &mut Socket, until: &[&str]) -> Vec<(u64, String)> {
    let mut subscribed: Vec<(u64, String)> = Vec::new();
    while !until.iter().all(|t| subscribed.iter().any(|(_, s)| s == t)) {
        let msg = tokio::time::timeout(Duration::from_secs(30), socket.next()).await;
        let Ok(Some(Ok(Message::Text(text)))) = msg else { continue };
        let v: Value = serde_json::from_str(&text).unwrap();
        if v["op"] != "advertise" {
            continue;
        }
        let mut subs = Vec::new();
        for c in v["channels"].as_array().unwrap() {
            let id = subscribed.len() as u64 + subs.len() as u64 + 1;
            subs.push(json!({"id": id, "channelId": c["id"]}));
            subscribed.push((id, c["topic"].as_str().unwrap().to_owned()));
        }
        let op = json!({"op": "subscribe", "subscriptions": subs});
        socket.send(Message::Text(op.to_string().into())).await.unwrap();
    }
    subscribed
}

fn quantiles(mut v: Vec<f64>) -> String {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    format!("p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms", q(0.5), q(0.99), q(1.0))
}

/// utime + stime of `pid`, seconds.
fn cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    let after = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<&str> = after.split(' ').collect();
    let ticks = f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap();
    ticks / 100.0
}

fn status_kb(pid: u32, field: &str) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = status.lines().find(|l| l.starts_with(field)).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

fn main() {
    omni_runtime::block_on(async {
        // 1. Added latency.
        let mut stack = Stack::new("bench-view");
        let port = free_port();
        stack.node("view", &["--port", &port.to_string()]);
        let node = Node::start("bench", &stack.client_args()).await.unwrap();
        let poses = node.publisher::<PoseEstimate>().await.unwrap();
        // The hop without the view: a second session (through the router, as the view's).
        let listener = Node::start("bench-sub", &stack.client_args()).await.unwrap();
        let direct: Arc<Mutex<Vec<f64>>> = Arc::default();
        let _direct = {
            let direct = direct.clone();
            let key = node.robot().key(omni_protocol::Topic::StatePose).to_string();
            listener.subscribe_raw(&key, move |s| {
                let now = wall_ns();
                if let Ok(omni_protocol::codec::AnyMessage::PoseEstimate(p)) =
                    omni_protocol::codec::AnyMessage::decode(
                        &s.encoding().to_string(),
                        &s.payload(),
                    )
                {
                    direct.lock().unwrap().push((now - p.header.stamp_ns) as f64 * 1e-6);
                }
            })
            .await
            .unwrap()
        };
        let mut socket = connect(port).await;
        let pose = |x: f64| PoseEstimate::new(Pose2::new(x, 0.0, 0.0), Twist2::default());
        // The key's channel appears with its first sample.
        poses.put(pose(0.0)).await.unwrap();
        let key = format!("omni/{}/state/pose", stack.robot);
        let subs = subscribe_all(&mut socket, &[&key]).await;
        let pose_sub = subs.iter().find(|(_, t)| *t == key).unwrap().0;
        tokio::time::sleep(Duration::from_millis(500)).await;
        direct.lock().unwrap().clear();
        let sender = tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(20));
            for i in 0..SAMPLES {
                tick.tick().await;
                poses.put(pose(i as f64 * 1e-3)).await.unwrap();
            }
            poses
        });
        let mut via_view = Vec::with_capacity(SAMPLES);
        while via_view.len() < SAMPLES {
            let msg = tokio::time::timeout(Duration::from_secs(10), socket.next()).await;
            let Ok(Some(Ok(Message::Binary(frame)))) = msg else {
                if msg.is_err() {
                    break;
                }
                continue;
            };
            let now = wall_ns();
            if u32::from_le_bytes(frame[1..5].try_into().unwrap()) as u64 != pose_sub {
                continue;
            }
            let v: Value = serde_json::from_slice(&frame[13..]).unwrap();
            let stamp = v["header"]["stamp_ns"].as_u64().unwrap();
            via_view.push((now - stamp) as f64 * 1e-6);
        }
        let _poses = sender.await.unwrap();
        let direct = direct.lock().unwrap().clone();
        println!("omni view bench ({} poses at 50 Hz)", via_view.len());
        println!("  put -> router -> Zenoh subscriber:   {}", quantiles(direct));
        println!("  put -> omni view -> WebSocket frame: {}", quantiles(via_view));
        drop(socket);
        listener.close("done").await;
        node.close("done").await;
        drop(stack);

        // 2. CPU and memory while streaming the demo's stack.
        let mut stack = Stack::new("bench-view-demo");
        let port = free_port();
        for n in ["simulator", "estimator", "controller"] {
            stack.node(n, &[]);
        }
        stack.node("view", &["--port", &port.to_string()]);
        let view_pid = stack.proc("view").unwrap().pid();
        let mut socket = connect(port).await;
        let robot = stack.robot.clone();
        let wanted = [format!("omni/{robot}/state/pose"), format!("omni/{robot}/state/wheels")];
        let wanted: Vec<&str> = wanted.iter().map(String::as_str).collect();
        stack.node("planner", &["--course", "configs/courses/seed-sim.toml"]);
        let subs = subscribe_all(&mut socket, &wanted).await;
        let (cpu0, t0) = (cpu_s(view_pid), Instant::now());
        let mut frames = 0u64;
        let mut bytes = 0u64;
        while t0.elapsed() < Duration::from_secs(20) {
            if let Ok(Some(Ok(m))) =
                tokio::time::timeout(Duration::from_millis(200), socket.next()).await
            {
                frames += 1;
                bytes += m.len() as u64;
            }
        }
        let cpu = (cpu_s(view_pid) - cpu0) / t0.elapsed().as_secs_f64() * 100.0;
        println!(
            "  streaming the demo's stack to one client ({} channels, {frames} frames, {:.0} kB/s): \
             omni view CPU {cpu:.1} % of a core, RSS {} kB (peak {} kB)",
            subs.len(),
            bytes as f64 / 1e3 / t0.elapsed().as_secs_f64(),
            status_kb(view_pid, "VmRSS:"),
            status_kb(view_pid, "VmHWM:")
        );
    })
    .unwrap();
}

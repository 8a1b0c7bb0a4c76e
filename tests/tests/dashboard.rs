//! `omni view`'s dashboard in a real browser (issue 16): headless Chromium opens the page the
//! view serves, the page speaks the Foxglove protocol to the view, and this test drives the
//! browser through the DevTools protocol (JSON over a WebSocket, no driver crate): the pose
//! shown changes while the robot drives its course, pressing the e-stop button stops the
//! simulator (the latch seen on `state/bridge` and on the page), and a screenshot is written
//! to `target/omni-tests/dashboard.png`.

use std::io::{Read as _, Write as _};
use std::process::Command;
use std::time::{Duration, Instant};

use futures_util::{SinkExt as _, StreamExt as _};
use omni_protocol::{BridgeStatus, PoseEstimate, Topic};
use omni_runtime::Node;
use omni_tests::foxglove::Socket;
use omni_tests::{Stack, free_port, skip, spawn_command, until, workspace};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

const CHROMIUM: &str = "/usr/bin/chromium";

/// An HTTP GET on loopback, the body (DevTools' `/json/list`).
fn http_get(port: u16, path: &str) -> Option<String> {
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    write!(s, "GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nConnection: close\r\n\r\n").ok()?;
    // DevTools keeps the connection open: read the head, then Content-Length bytes.
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        let text = String::from_utf8_lossy(&got).into_owned();
        if let Some((head, body)) = text.split_once("\r\n\r\n") {
            let len = head.lines().find_map(|l| {
                let (k, v) = l.split_once(':')?;
                k.eq_ignore_ascii_case("content-length").then(|| v.trim().parse::<usize>().ok())?
            });
            if len.is_none_or(|n| body.len() >= n) {
                return Some(body.to_owned());
            }
        }
        match s.read(&mut buf) {
            Ok(0) => {
                return String::from_utf8_lossy(&got)
                    .split_once("\r\n\r\n")
                    .map(|(_, b)| b.to_owned());
            }
            Ok(n) => got.extend_from_slice(&buf[..n]),
            Err(_) => return None,
        }
    }
}

/// One DevTools page session: commands by id, answers awaited.
struct Page {
    socket: Socket,
    next_id: u64,
}

impl Page {
    async fn call(&mut self, method: &str, params: Value) -> Value {
        self.next_id += 1;
        let id = self.next_id;
        let msg = json!({"id": id, "method": method, "params": params});
        self.socket.send(Message::Text(msg.to_string().into())).await.unwrap();
        loop {
            let m = tokio::time::timeout(Duration::from_secs(20), self.socket.next()).await;
            let Ok(Some(Ok(Message::Text(t)))) = m else {
                panic!("DevTools: no answer to {method}")
            };
            let v: Value = serde_json::from_str(&t).unwrap();
            if v["id"] == id {
                assert!(v.get("error").is_none(), "{method}: {v}");
                return v["result"].clone();
            }
        }
    }

    /// A JavaScript expression's value in the page.
    async fn eval(&mut self, expression: &str) -> Value {
        let r = self
            .call("Runtime.evaluate", json!({"expression": expression, "returnByValue": true}))
            .await;
        r["result"]["value"].clone()
    }

    async fn text(&mut self, id: &str) -> String {
        let v = self.eval(&format!("document.getElementById('{id}').textContent")).await;
        v.as_str().unwrap_or_default().to_owned()
    }
}

#[test]
fn the_dashboard_shows_the_robot_moving_and_its_estop_button_stops_it() {
    if !std::path::Path::new(CHROMIUM).exists() {
        skip(
            "the_dashboard_shows_the_robot_moving_and_its_estop_button_stops_it",
            "no /usr/bin/chromium (Debian's chromium; .ci/run installs it)",
        );
        return;
    }
    omni_runtime::block_on(async {
        let mut stack = Stack::new("dash");
        let (ws_port, http_port) = (free_port(), free_port());
        stack.node("simulator", &[]);
        stack.node("estimator", &[]);
        stack.node("controller", &[]);
        stack
            .node("view", &["--port", &ws_port.to_string(), "--http-port", &http_port.to_string()]);
        let node = Node::start("test", &stack.client_args()).await.unwrap();
        let mut truths = node.subscriber_on::<PoseEstimate>(Topic::SimTruth).await.unwrap();
        let mut bridge = node.subscriber::<BridgeStatus>().await.unwrap();
        until("the dashboard served", Duration::from_secs(20), || {
            http_get(http_port, "/").is_some_and(|b| b.contains("id=\"estop\""))
        })
        .await;

        let devtools = free_port();
        let profile = workspace().join("target").join("omni-tests").join(&stack.robot);
        let mut chromium = Command::new(CHROMIUM);
        chromium.args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--window-size=1280,900",
            &format!("--user-data-dir={}", profile.display()),
            &format!("--remote-debugging-port={devtools}"),
            &format!("http://127.0.0.1:{http_port}/"),
        ]);
        let browser = spawn_command("chromium", chromium, &[]);
        let mut page_ws = None;
        until("Chromium's DevTools and the page", Duration::from_secs(30), || {
            let list = http_get(devtools, "/json/list").unwrap_or_default();
            let pages: Vec<Value> = serde_json::from_str(&list).unwrap_or_default();
            page_ws = pages
                .iter()
                .find(|p| p["type"] == "page")
                .and_then(|p| p["webSocketDebuggerUrl"].as_str().map(str::to_owned));
            page_ws.is_some()
        })
        .await;
        let (socket, _) = tokio_tungstenite::connect_async(page_ws.unwrap()).await.unwrap();
        let mut page = Page { socket, next_id: 0 };

        // The robot drives its course; the pose shown follows.
        stack.node("planner", &["--course", "tests/data/short-course.toml"]);
        let deadline = Instant::now() + Duration::from_secs(40);
        let first = loop {
            let t = page.text("pose").await;
            if t.starts_with("x=") {
                break t;
            }
            assert!(Instant::now() < deadline, "no pose on the page: {t:?}\n{}", browser.log());
            tokio::time::sleep(Duration::from_millis(200)).await;
        };
        let changed = loop {
            let t = page.text("pose").await;
            if t != first {
                break t;
            }
            assert!(Instant::now() < deadline, "the pose shown stayed {first:?}");
            tokio::time::sleep(Duration::from_millis(200)).await;
        };
        assert!(changed.contains("y=") && changed.contains("theta="), "{changed}");
        println!("DASHBOARD: the pose shown went from {first:?} to {changed:?}");
        // Far enough along the course for the screenshot to show the trajectory.
        let x_shown = "Number(document.getElementById('pose').textContent.split(' ')[0].slice(2))";
        while page.eval(x_shown).await.as_f64().unwrap_or(0.0) < 0.15 {
            assert!(Instant::now() < deadline, "the robot never got 15 cm along");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let status = page.text("status").await;

        // Press the e-stop button: the latch on state/bridge, the simulator still, the page
        // saying so.
        page.eval("document.getElementById('estop').click()").await;
        let pressed = Instant::now();
        loop {
            let s = tokio::time::timeout(Duration::from_secs(10), bridge.recv()).await;
            if s.expect("a state/bridge within 10 s").unwrap().msg.estop.is_some() {
                break;
            }
        }
        let latched = pressed.elapsed();
        loop {
            let t = tokio::time::timeout(Duration::from_secs(5), truths.recv()).await;
            let t = t.expect("sim/truth").unwrap().msg;
            if t.twist.vx.hypot(t.twist.vy) < 1e-3 && t.twist.wz.abs() < 1e-3 {
                break;
            }
            assert!(
                pressed.elapsed() < Duration::from_secs(5),
                "still moving 5 s after the e-stop"
            );
        }
        let still = pressed.elapsed();
        let deadline = Instant::now() + Duration::from_secs(10);
        while page.text("estop").await != "E-STOP LATCHED" {
            assert!(Instant::now() < deadline, "the page never showed the latch");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let shot = page.call("Page.captureScreenshot", json!({"format": "png"})).await;
        let png = base64_decode(shot["data"].as_str().unwrap());
        assert_eq!(&png[1..4], b"PNG");
        let path = workspace().join("target").join("omni-tests").join("dashboard.png");
        std::fs::write(&path, &png).unwrap();
        println!(
            "DASHBOARD: e-stop latched {:.0} ms after the click, the simulator still after {:.0} \
             ms; status was {status:?}; screenshot {}",
            latched.as_secs_f64() * 1e3,
            still.as_secs_f64() * 1e3,
            path.display()
        );
        drop(browser);
        std::fs::remove_dir_all(&profile).ok();
        node.close("done").await;
    })
    .unwrap();
}

/// Standard base64 (DevTools' screenshot), padding allowed.
fn base64_decode(s: &str) -> Vec<u8> {
    const ALPHABET: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = Vec::with_capacity(s.len() * 3 / 4);
    let (mut acc, mut bits) = (0u32, 0);
    for c in s.bytes().filter(|&c| c != b'=') {
        let v = ALPHABET.iter().position(|&a| a == c).expect("base64") as u32;
        acc = (acc << 6) | v;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
        }
    }
    out
}

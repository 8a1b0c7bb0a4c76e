//! `omni view` against a real stack (issue 16), through a WebSocket client speaking Foxglove's
//! protocol (`foxglove.sdk.v1`) as the Foxglove app does: serverInfo, the stack's keys
//! advertised, a subscription decoded, a twist client-published that moves the simulator, and
//! the deadman stopping it when the client goes quiet.

use std::time::{Duration, Instant};

use futures_util::{SinkExt as _, StreamExt as _};
use omni_protocol::{BridgeStatus, PoseEstimate, Topic, TwistCmd};
use omni_runtime::Node;
use omni_tests::foxglove::{Socket, connect};
use omni_tests::{Stack, free_port};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

/// The next message, text as JSON or binary as bytes; panics after 20 s.
async fn next(socket: &mut Socket, what: &str) -> Result<Value, Vec<u8>> {
    loop {
        match tokio::time::timeout(Duration::from_secs(20), socket.next()).await {
            Ok(Some(Ok(Message::Text(t)))) => return Ok(serde_json::from_str(&t).unwrap()),
            Ok(Some(Ok(Message::Binary(b)))) => return Err(b.to_vec()),
            Ok(Some(Ok(_))) => continue,
            other => panic!("no message while waiting for {what}: {other:?}"),
        }
    }
}

#[test]
fn foxglove_sees_the_stack_and_steers_the_simulator_until_the_deadman() {
    omni_runtime::block_on(async {
        let mut stack = Stack::new("view");
        let port = free_port();
        stack.node("simulator", &[]);
        stack.node("view", &["--port", &port.to_string()]);
        let node = Node::start("test", &stack.client_args()).await.unwrap();
        let mut truths = node.subscriber_on::<PoseEstimate>(Topic::SimTruth).await.unwrap();
        let mut socket = connect(port).await;

        let info = next(&mut socket, "serverInfo").await.expect("serverInfo is text");
        assert_eq!(info["op"], "serverInfo", "{info}");
        let caps = info["capabilities"].as_array().unwrap();
        assert!(caps.contains(&json!("clientPublish")), "{info}");

        // The simulator's keys and the derived channels, as they appear.
        let robot = stack.robot.clone();
        let truth_key = format!("omni/{robot}/sim/truth");
        let mut channels: Vec<Value> = Vec::new();
        let wanted = [truth_key.as_str(), "/omni/tf", "/omni/scene"];
        while !wanted.iter().all(|t| channels.iter().any(|c| c["topic"] == *t)) {
            if let Ok(msg) = next(&mut socket, "the advertisements").await
                && msg["op"] == "advertise"
            {
                channels.extend(msg["channels"].as_array().unwrap().iter().cloned());
            }
        }
        let truth = channels.iter().find(|c| c["topic"] == truth_key.as_str()).unwrap();
        assert_eq!(truth["encoding"], "json");
        assert_eq!(truth["schemaName"], "omni.PoseEstimate");
        assert_eq!(truth["schemaEncoding"], "jsonschema");
        let schema: Value = serde_json::from_str(truth["schema"].as_str().unwrap()).unwrap();
        assert_eq!(schema["title"], "omni.PoseEstimate");
        let tf = channels.iter().find(|c| c["topic"] == "/omni/tf").unwrap();
        assert_eq!(tf["schemaName"], "foxglove.FrameTransform");

        // Subscribe to the truth: a message frame (opcode 1, subscription id, time, JSON).
        let subscribe = json!({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": truth["id"]}]});
        socket.send(Message::Text(subscribe.to_string().into())).await.unwrap();
        let pose_x = loop {
            let got = tokio::time::timeout(Duration::from_secs(20), socket.next()).await;
            let Ok(Some(Ok(got))) = got else {
                let log = stack.proc("view").unwrap().log();
                panic!("no sim/truth message within 20 s: {got:?}\nthe view:\n{log}");
            };
            let got = match got {
                Message::Text(t) => Ok(serde_json::from_str::<Value>(&t).unwrap()),
                Message::Binary(b) => Err(b.to_vec()),
                _ => continue,
            };
            if let Err(frame) = got {
                assert_eq!(frame[0], 1, "a message-data frame");
                assert_eq!(u32::from_le_bytes(frame[1..5].try_into().unwrap()), 7);
                let msg: Value = serde_json::from_slice(&frame[13..]).unwrap();
                break msg["pose"]["x"].as_f64().expect("pose.x in the JSON");
            }
        };
        assert!(pose_x.abs() < 1e-9, "the simulator starts at the origin: {pose_x}");

        // Teleop as Foxglove's panel does it: advertise geometry_msgs/Twist, then publish.
        let advertise = json!({"op": "advertise", "channels": [{
            "id": 3, "topic": "/cmd_vel", "encoding": "json", "schemaName": "geometry_msgs/Twist"
        }]});
        socket.send(Message::Text(advertise.to_string().into())).await.unwrap();
        let twist = json!({"linear": {"x": 0.2, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": 0.0}});
        let mut frame = vec![1u8];
        frame.extend(3u32.to_le_bytes());
        frame.extend(twist.to_string().into_bytes());
        let started = Instant::now();
        let mut moved = None;
        while started.elapsed() < Duration::from_secs(15) {
            socket.send(Message::Binary(frame.clone().into())).await.unwrap();
            tokio::time::sleep(Duration::from_millis(100)).await;
            while let Ok(Some(t)) = tokio::time::timeout(Duration::ZERO, truths.recv()).await {
                if t.msg.pose.x > 0.05 && moved.is_none() {
                    moved = Some(started.elapsed());
                }
            }
            if moved.is_some_and(|m| started.elapsed() > m + Duration::from_millis(500)) {
                break;
            }
        }
        let moved = moved.expect("the simulator drove forward under the client's twists");
        // The client goes quiet (still connected, its channel still advertised): the bridge's
        // deadman for the teleop source stops the wheels.
        let quiet = Instant::now();
        let stopped = loop {
            assert!(quiet.elapsed() < Duration::from_secs(10), "still moving 10 s after the last twist");
            let t = tokio::time::timeout(Duration::from_secs(5), truths.recv()).await.unwrap().unwrap();
            let v = t.msg.twist.vx.hypot(t.msg.twist.vy);
            if v < 1e-3 {
                break quiet.elapsed();
            }
        };
        // A twist that is not understood is a zero on cmd/twist/teleop at once, not silence.
        // (cmd/twist/*: no controller runs here, the view's teleop is the only source.)
        let mut teleop = node.subscriber::<TwistCmd>().await.unwrap();
        // Good twists until the new subscription's route is up and one comes through.
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            socket.send(Message::Binary(frame.clone().into())).await.unwrap();
            let got = tokio::time::timeout(Duration::from_millis(100), teleop.recv()).await;
            if let Ok(Some(t)) = got {
                assert!(!t.msg.twist.is_zero(), "a good twist comes as it was");
                break;
            }
            assert!(Instant::now() < deadline, "no twist on cmd/twist/teleop within 10 s");
        }
        let mut garbage = vec![1u8];
        garbage.extend(3u32.to_le_bytes());
        garbage.extend(br#"{"linear": {"x": "full speed"}}"#);
        socket.send(Message::Binary(garbage.into())).await.unwrap();
        // The good twists still on their way, then the zero.
        let zero = loop {
            let t = tokio::time::timeout(Duration::from_secs(5), teleop.recv()).await;
            let t = t.expect("a twist within 5 s of the garbage").unwrap();
            if t.msg.twist.is_zero() {
                break t;
            }
        };
        assert!(zero.msg.twist.is_zero(), "garbage is a zero");
        let log = stack.proc("view").unwrap().log();
        assert!(log.contains("/linear/x") && log.contains("zero sent"), "the view says why:\n{log}");
        // The e-stop channel: any message on a topic ending in `estop` engages it.
        let mut bridge = node.subscriber::<BridgeStatus>().await.unwrap();
        let advertise = json!({"op": "advertise", "channels": [{
            "id": 4, "topic": "/omni/estop", "encoding": "json", "schemaName": "omni.EStop"
        }]});
        socket.send(Message::Text(advertise.to_string().into())).await.unwrap();
        let mut frame = vec![1u8];
        frame.extend(4u32.to_le_bytes());
        frame.extend(b"{}");
        socket.send(Message::Binary(frame.into())).await.unwrap();
        let engaged = Instant::now();
        loop {
            let s = tokio::time::timeout(Duration::from_secs(10), bridge.recv()).await;
            let s = s.expect("a state/bridge within 10 s").unwrap();
            if let Some(reason) = s.msg.estop {
                assert!(reason.contains("omni view"), "{reason}");
                break;
            }
        }
        println!(
            "VIEW: e-stop latched {:.2} s after the client's message",
            engaged.elapsed().as_secs_f64()
        );
        println!(
            "VIEW: the simulator moved {:.2} s after the first client twist; stopped {:.2} s after the last",
            moved.as_secs_f64(),
            stopped.as_secs_f64()
        );
        let p = stack.proc("view").unwrap();
        assert!(p.is_running(), "omni view died:\n{}", p.log());
        node.close("done").await;
    })
    .unwrap();
}

/// Foxglove's Parameters panel, as the app speaks it: getParameters lists the running
/// simulator's and controller's parameters, setParameters changes one (echoed with the value
/// the node took), a refused one is an error status naming the parameter and the rule, and a
/// change made elsewhere (`omni param set`) reaches the subscribed client.
#[test]
fn foxglove_parameters_are_the_nodes_runtime_parameters() {
    omni_runtime::block_on(async {
        let mut stack = Stack::new("view-param");
        let port = free_port();
        stack.node("simulator", &[]);
        stack.node("controller", &[]);
        stack.node("view", &["--port", &port.to_string(), "--http-port", "0"]);
        let mut socket = connect(port).await;
        let info = next(&mut socket, "serverInfo").await.expect("serverInfo is text");
        let caps = info["capabilities"].as_array().unwrap();
        assert!(caps.contains(&json!("parameters")), "{info}");
        assert!(caps.contains(&json!("parametersSubscribe")), "{info}");
        let send = |v: Value| Message::Text(v.to_string().into());

        // Every parameter, once both nodes answer.
        let name = "controller.gains.k_rho";
        let deadline = Instant::now() + Duration::from_secs(30);
        let listed = 'listed: loop {
            assert!(Instant::now() < deadline, "the nodes' parameters never came");
            socket.send(send(json!({"op": "getParameters", "parameterNames": [], "id": "all"}))).await.unwrap();
            loop {
                let Ok(msg) = next(&mut socket, "parameterValues").await else { continue };
                if msg["op"] == "parameterValues" && msg["id"] == "all" {
                    let params = msg["parameters"].as_array().unwrap().clone();
                    let has = |n: &str| params.iter().any(|p| p["name"] == n);
                    if has(name) && has("simulator.slip.vx") {
                        break 'listed params;
                    }
                    tokio::time::sleep(Duration::from_millis(200)).await;
                    break;
                }
            }
        };
        let k_rho = listed.iter().find(|p| p["name"] == name).unwrap();
        assert_eq!(k_rho["value"], 4.0, "{k_rho}");

        socket.send(send(json!({"op": "subscribeParameterUpdates", "parameterNames": [name, "controller.limits.v_max_m_s"]}))).await.unwrap();
        let set = json!({"op": "setParameters", "id": "s1", "parameters": [{"name": name, "value": 2.5, "type": "float64"}]});
        socket.send(send(set)).await.unwrap();
        let echoed = loop {
            let Ok(msg) = next(&mut socket, "the set's echo").await else { continue };
            if msg["op"] == "parameterValues" && msg["id"] == "s1" {
                break msg;
            }
        };
        assert_eq!(echoed["parameters"][0]["name"], name, "{echoed}");
        assert_eq!(echoed["parameters"][0]["value"], 2.5, "{echoed}");

        let bad = json!({"op": "setParameters", "id": "s2", "parameters": [{"name": name, "value": -1.0}]});
        socket.send(send(bad)).await.unwrap();
        let status = loop {
            let Ok(msg) = next(&mut socket, "the refusal").await else { continue };
            if msg["op"] == "status" {
                break msg;
            }
        };
        let text = status["message"].as_str().unwrap();
        assert!(text.contains("controller.gains.k_rho = -1"), "{status}");
        assert!(text.contains("must be a positive number"), "{status}");
        assert_eq!(status["level"], 2, "an error: {status}");

        // Set elsewhere, seen here: the change on log/param, published to the subscriber.
        let mut args = vec!["param", "set", "controller.limits.v_max_m_s", "0.2"];
        let common = stack.common_args();
        args.extend(common.iter().map(String::as_str));
        let (code, out, err) = omni_tests::run(&args, Duration::from_secs(20));
        assert_eq!(code, Some(0), "{out}\n{err}");
        let update = loop {
            let Ok(msg) = next(&mut socket, "the update").await else { continue };
            if msg["op"] == "parameterValues"
                && msg["parameters"][0]["name"] == "controller.limits.v_max_m_s"
            {
                break msg;
            }
        };
        assert_eq!(update["parameters"][0]["value"], 0.2, "{update}");
        let get = json!({"op": "getParameters", "parameterNames": [name], "id": "g"});
        socket.send(send(get)).await.unwrap();
        let got = loop {
            let Ok(msg) = next(&mut socket, "the value read back").await else { continue };
            if msg["op"] == "parameterValues" && msg["id"] == "g" {
                break msg;
            }
        };
        assert_eq!(got["parameters"][0]["value"], 2.5, "the refused set changed it: {got}");
        assert!(stack.proc("view").unwrap().is_running());
    })
    .unwrap();
}

/// A router killed with -9 under `omni view` and started again: the same WebSocket client gets
/// the simulator's samples again on its subscription, and the view is the same process.
#[test]
fn the_view_streams_again_after_a_router_restart() {
    omni_runtime::block_on(async {
        let mut stack = Stack::new("view-restart");
        let port = free_port();
        stack.node("simulator", &[]);
        stack.node("view", &["--port", &port.to_string(), "--http-port", "0"]);
        let mut socket = connect(port).await;
        let truth_key = format!("omni/{}/sim/truth", stack.robot);
        let truth = loop {
            let Ok(msg) = next(&mut socket, "sim/truth advertised").await else { continue };
            if msg["op"] == "advertise"
                && let Some(c) = msg["channels"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|c| c["topic"] == truth_key.as_str())
            {
                break c.clone();
            }
        };
        let subscribe =
            json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": truth["id"]}]});
        socket.send(Message::Text(subscribe.to_string().into())).await.unwrap();
        loop {
            let got = tokio::time::timeout(Duration::from_secs(20), socket.next()).await;
            let Ok(Some(Ok(got))) = got else {
                let log = stack.proc("view").unwrap().log();
                panic!("no sim/truth message within 20 s: {got:?}\nthe view:\n{log}");
            };
            if matches!(got, Message::Binary(_)) {
                break;
            }
        }

        stack.kill_router();
        // Drain what was on its way, then nothing comes without a router.
        tokio::time::sleep(Duration::from_millis(300)).await;
        while let Ok(Some(_)) = tokio::time::timeout(Duration::from_millis(50), socket.next()).await
        {
        }
        stack.start_router();
        let back = Instant::now();
        loop {
            let got = tokio::time::timeout(Duration::from_secs(20), socket.next()).await;
            let Ok(Some(Ok(got))) = got else {
                let log = stack.proc("view").unwrap().log();
                panic!("nothing within 20 s of the router's restart: {got:?}\nthe view:\n{log}");
            };
            if let Message::Binary(frame) = got {
                assert_eq!(u32::from_le_bytes(frame[1..5].try_into().unwrap()), 1);
                break;
            }
        }
        eprintln!(
            "the view streamed again {:.2} s after the router came back",
            back.elapsed().as_secs_f64()
        );
        assert!(stack.proc("view").unwrap().is_running(), "the view died");
    })
    .unwrap();
}

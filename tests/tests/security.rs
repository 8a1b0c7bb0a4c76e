//! The shipped deployment configs (configs/zenoh/) in one process on loopback: the robot's
//! router from robot.json5 / robot-tls.json5, clients from laptop.json5 / laptop-tls.json5 /
//! local.json5 with `--user`/`--credentials` as the nodes give them. Who may open a session,
//! and whose commands reach the motor bridge.

mod deploy;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use deploy::{EtcOmni, GUEST, USERS, password, skip};
use omni_runtime::ZenohArgs;
use omni_tests::{free_port, unique_robot};

/// How long a refused client keeps trying before `zenoh::open` gives up. A refusal takes
/// milliseconds on loopback; the control case (the same config with the right password) shows
/// that this is long enough to get in.
const REFUSED_AFTER_MS: u32 = 1500;

/// The router as `omni router --zenoh FILE --listen ...` would open it.
async fn router(config: &std::path::Path, listen: &[String]) -> zenoh::Session {
    let args =
        ZenohArgs { zenoh: Some(config.to_owned()), listen: listen.to_vec(), ..Default::default() };
    let c = omni_runtime::session::config(&args).expect("router config");
    zenoh::open(c).await.expect("the router opens")
}

/// A client as a node given `--zenoh FILE --connect ENDPOINT [--user U --credentials F]` would
/// configure it, but giving up after `give_up_ms` instead of retrying forever.
fn client(
    config: &std::path::Path,
    endpoint: &str,
    user: Option<&str>,
    credentials: Option<&std::path::Path>,
    give_up_ms: u32,
) -> zenoh::Config {
    let args = ZenohArgs {
        zenoh: Some(config.to_owned()),
        connect: vec![endpoint.to_owned()],
        user: user.map(Into::into),
        credentials: credentials.map(Into::into),
        ..Default::default()
    };
    let mut c = omni_runtime::session::config(&args).expect("client config");
    c.insert_json5("connect/timeout_ms", &give_up_ms.to_string()).expect("timeout");
    c.insert_json5("connect/exit_on_failure", "true").expect("exit_on_failure");
    c
}

async fn opens(c: zenoh::Config) -> bool {
    zenoh::open(c).await.is_ok()
}

/// Every sample a subscriber got: (key, payload).
#[derive(Clone, Default)]
struct Inbox(Arc<Mutex<Vec<(String, String)>>>);

impl Inbox {
    fn has(&self, payload: &str) -> bool {
        self.0.lock().unwrap().iter().any(|(_, p)| p == payload)
    }
    fn keys_with(&self, needle: &str) -> Vec<String> {
        let got = self.0.lock().unwrap();
        got.iter().filter(|(_, p)| p.contains(needle)).map(|(k, p)| format!("{k}={p}")).collect()
    }
}

async fn subscribe(session: &zenoh::Session, key: &str) -> (zenoh::pubsub::Subscriber<()>, Inbox) {
    let inbox = Inbox::default();
    let sink = inbox.clone();
    let sub = session
        .declare_subscriber(key.to_owned())
        .callback(move |s| {
            let payload = String::from_utf8_lossy(&s.payload().to_bytes()).into_owned();
            sink.0.lock().unwrap().push((s.key_expr().as_str().to_owned(), payload));
        })
        .await
        .expect("subscribe");
    (sub, inbox)
}

async fn eventually(what: &str, mut f: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(10);
    while !f() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Puts `omni/<robot>/state/pose` until the inbox has it: the route from `session` to the
/// subscriber is then established, and everything `session` puts after arrives in order.
async fn sync(session: &zenoh::Session, robot: &str, inbox: &Inbox, tag: &str) {
    let deadline = Instant::now() + Duration::from_secs(10);
    for n in 0.. {
        let payload = format!("sync-{tag}-{n}");
        session.put(format!("omni/{robot}/state/pose"), payload.clone()).await.expect("put");
        let until = Instant::now() + Duration::from_millis(200);
        while Instant::now() < until {
            if inbox.has(&payload) {
                return;
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        assert!(Instant::now() < deadline, "{tag}: telemetry never reached the bridge");
    }
}

/// The policy, against a running router: `nodes_at` is where laptop clients connect with
/// `laptop` (a config file), `bridge_at` where the bridge connects with local.json5.
async fn check_policy(etc: &EtcOmni, laptop: &str, nodes_at: &str, bridge_at: &str) {
    let robot = unique_robot("acl");
    let users = etc.users();
    let open_as = |file: std::path::PathBuf, at: String, user: &'static str| {
        let c = client(&file, &at, Some(user), Some(&users), 10_000);
        async move { zenoh::open(c).await.unwrap_or_else(|e| panic!("{user} cannot open: {e}")) }
    };
    // The bridge listens to everything of its robot (a wildcard, as `omni record` would).
    let bridge = open_as(etc.config("local.json5"), bridge_at.to_owned(), "bridge").await;
    let (_sub, inbox) = subscribe(&bridge, &format!("omni/{robot}/**")).await;

    // Not commanders: their telemetry flows, their commands stop at the router.
    for user in ["planner", "estimator", "viewer", "bridge"] {
        let s = open_as(etc.config(laptop), nodes_at.to_owned(), user).await;
        sync(&s, &robot, &inbox, user).await;
        for topic in ["cmd/twist/teleop", "cmd/estop", "cmd/wheel_duty"] {
            s.put(format!("omni/{robot}/{topic}"), format!("{user}-command")).await.unwrap();
        }
        s.put(format!("omni/{robot}/plan/goal"), format!("{user}-goal")).await.unwrap();
        // Outside the policy's keys: denied by default.
        s.put(format!("omni/{robot}/sim/truth"), format!("{user}-outside")).await.unwrap();
        let fence = format!("{user}-fence");
        s.put(format!("omni/{robot}/state/wheels"), fence.clone()).await.unwrap();
        eventually(&format!("{user}'s fence"), || inbox.has(&fence)).await;
        assert!(inbox.has(&format!("{user}-goal")), "{user}'s plan/goal was not delivered");
        let leaked = inbox.keys_with(&format!("{user}-command"));
        assert!(leaked.is_empty(), "{user}'s commands reached the bridge: {leaked:?}");
        let outside = inbox.keys_with(&format!("{user}-outside"));
        assert!(outside.is_empty(), "{user} published outside the policy: {outside:?}");
        s.close().await.unwrap();
    }

    // In the dictionary but in no subject: connects, and can do nothing.
    let guest = open_as(etc.config(laptop), nodes_at.to_owned(), GUEST.0).await;
    guest.put(format!("omni/{robot}/state/pose"), "guest-telemetry").await.unwrap();
    guest.put(format!("omni/{robot}/cmd/twist/teleop"), "guest-command").await.unwrap();
    // Nothing of the guest's can come back to prove its puts were processed; the planner's
    // sync after them (round trips through the router) gives them ample time to arrive.
    let planner = open_as(etc.config(laptop), nodes_at.to_owned(), "planner").await;
    sync(&planner, &robot, &inbox, "planner-again").await;
    assert!(
        inbox.keys_with("guest").is_empty(),
        "the guest got through: {:?}",
        inbox.keys_with("guest")
    );

    // Commanders: their twists reach the bridge.
    for user in ["operator", "controller"] {
        let s = open_as(etc.config(laptop), nodes_at.to_owned(), user).await;
        sync(&s, &robot, &inbox, user).await;
        let twist = format!("{user}-twist");
        s.put(format!("omni/{robot}/cmd/twist/teleop"), twist.clone()).await.unwrap();
        eventually(&format!("{user}'s twist at the bridge"), || inbox.has(&twist)).await;
        s.close().await.unwrap();
    }

    // Liveliness: a laptop node's token is seen by the bridge, and the other way round.
    let token = planner.liveliness().declare_token(format!("omni/{robot}/alive/planner")).await;
    let _token = token.expect("declare a liveliness token");
    let _bridge_token =
        bridge.liveliness().declare_token(format!("omni/{robot}/alive/motor-bridge")).await;
    for (who, session, node) in
        [("bridge", &bridge, "planner"), ("planner", &planner, "motor-bridge")]
    {
        let key = format!("omni/{robot}/alive/{node}");
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            let replies = session.liveliness().get(format!("omni/{robot}/alive/*")).await.unwrap();
            let mut seen = false;
            while let Ok(reply) = replies.recv_async().await {
                seen |= reply.result().is_ok_and(|s| s.key_expr().as_str() == key);
            }
            if seen {
                break;
            }
            assert!(Instant::now() < deadline, "{who} never saw {key}");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

#[test]
fn shipped_configs_load_and_agree() {
    let etc = EtcOmni::new("cfg");
    let load = |name: &str| {
        zenoh::Config::from_file(etc.config(name))
            .unwrap_or_else(|e| panic!("configs/zenoh/{name} does not load: {e}"))
    };
    let get =
        |c: &zenoh::Config, key: &str| c.get_json(key).unwrap_or_else(|e| panic!("{key}: {e}"));
    let robot = load("robot.json5");
    let robot_tls = load("robot-tls.json5");
    assert_eq!(get(&robot, "mode"), "\"router\"");
    assert_eq!(get(&robot_tls, "mode"), "\"router\"");
    assert_eq!(get(&robot, "scouting/multicast/enabled"), "false");
    assert!(get(&robot, "listen/endpoints").contains("tcp/0.0.0.0:7447"));
    assert!(get(&robot_tls, "listen/endpoints").contains("tls/0.0.0.0:7447"));
    assert_eq!(get(&robot_tls, "transport/link/tls/enable_mtls"), "true");
    assert_eq!(
        get(&robot, "access_control"),
        get(&robot_tls, "access_control"),
        "robot.json5 and robot-tls.json5 must enforce the same policy"
    );
    assert_eq!(get(&robot, "access_control/default_permission"), "\"deny\"");
    for name in ["laptop.json5", "laptop-tls.json5", "local.json5"] {
        let c = load(name);
        assert_eq!(get(&c, "mode"), "\"client\"", "{name}");
        assert_eq!(get(&c, "scouting/multicast/enabled"), "false", "{name}");
        assert_eq!(get(&c, "connect/exit_on_failure"), "false", "{name}: must keep retrying");
    }
    let laptop_tls = load("laptop-tls.json5");
    assert_eq!(get(&laptop_tls, "transport/link/tls/verify_name_on_connect"), "true");

    // The example dictionary names exactly the policy's users, in Zenoh's format.
    let example = std::fs::read_to_string(deploy::shipped("users.example.txt")).unwrap();
    let example = omni_runtime::session::parse_credentials(&example)
        .unwrap_or_else(|(line, why)| panic!("users.example.txt:{line}: {why}"));
    let mut example: Vec<&str> = example.iter().map(|(u, _)| u.as_str()).collect();
    example.sort();
    let mut policy: Vec<&str> = USERS.iter().map(|(u, _)| *u).collect();
    policy.sort();
    assert_eq!(example, policy);
    let subjects = get(&robot, "access_control/subjects");
    for user in policy {
        assert!(subjects.contains(&format!("\"{user}\"")), "{user} is in no subject: {subjects}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_known_users_with_their_password_get_a_session() {
    let etc = EtcOmni::new("auth");
    let port = free_port();
    let at = format!("tcp/127.0.0.1:{port}");
    let _router = router(&etc.config("robot.json5"), std::slice::from_ref(&at)).await;
    let laptop = etc.config("laptop.json5");
    let wrong = etc.credentials("wrong", "operator", "not-the-password");
    let unknown = etc.credentials("unknown", "mallory", password("operator"));
    let refused = [
        ("no credentials", client(&laptop, &at, None, None, REFUSED_AFTER_MS)),
        ("a wrong password", client(&laptop, &at, None, Some(&wrong), REFUSED_AFTER_MS)),
        ("an unknown user", client(&laptop, &at, None, Some(&unknown), REFUSED_AFTER_MS)),
    ];
    let results =
        futures_join(refused.into_iter().map(|(what, c)| async move { (what, opens(c).await) }))
            .await;
    for (what, opened) in results {
        assert!(!opened, "a client with {what} opened a session");
    }
    let users = etc.users();
    for (user, _) in USERS {
        assert!(opens(client(&laptop, &at, Some(user), Some(&users), 10_000)).await, "{user}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_commanders_reach_the_bridge() {
    let etc = EtcOmni::new("acl");
    let at = format!("tcp/127.0.0.1:{}", free_port());
    let _router = router(&etc.config("robot.json5"), std::slice::from_ref(&at)).await;
    check_policy(&etc, "laptop.json5", &at, &at).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mutual_tls_refuses_clients_without_the_robots_certificates() {
    let etc = EtcOmni::new("mtls-auth");
    if let Err(why) = etc.make_certs(&[]) {
        return skip("mutual_tls_refuses_clients_without_the_robots_certificates", &why);
    }
    let strangers = etc.make_stranger_certs().expect("openssl worked a moment ago");
    let tls_at = format!("tls/127.0.0.1:{}", free_port());
    let tcp_at = format!("tcp/127.0.0.1:{}", free_port());
    // Also on 127.0.0.2, a loopback address the robot's certificate does not name.
    let misnamed_at = format!("tls/127.0.0.2:{}", free_port());
    let listen = [tls_at.clone(), tcp_at.clone(), misnamed_at.clone()];
    let _router = router(&etc.config("robot-tls.json5"), &listen).await;
    let laptop = etc.config("laptop-tls.json5");
    let users = etc.users();
    let operator = |give_up| client(&laptop, &tls_at, Some("operator"), Some(&users), give_up);
    let mut no_cert = operator(REFUSED_AFTER_MS);
    no_cert.insert_json5("transport/link/tls/enable_mtls", "false").unwrap();
    let mut stranger_cert = operator(REFUSED_AFTER_MS);
    let stranger = |f: &str| format!("{:?}", strangers.join(f).display().to_string());
    stranger_cert
        .insert_json5("transport/link/tls/connect_certificate", &stranger("laptop.pem"))
        .unwrap();
    stranger_cert
        .insert_json5("transport/link/tls/connect_private_key", &stranger("laptop-key.pem"))
        .unwrap();
    // The laptop refuses a router whose certificate does not name the host it dialled.
    let mut misnamed = operator(REFUSED_AFTER_MS);
    misnamed.insert_json5("connect/endpoints", &format!("[{misnamed_at:?}]")).unwrap();
    let wrong = etc.credentials("wrong", "operator", "not-the-password");
    let refused = [
        ("no client certificate", no_cert),
        ("a certificate of another CA", stranger_cert),
        ("a router certificate not naming the host", misnamed),
        ("the certificate but no password", client(&laptop, &tls_at, None, None, REFUSED_AFTER_MS)),
        (
            "the certificate but a wrong password",
            client(&laptop, &tls_at, None, Some(&wrong), REFUSED_AFTER_MS),
        ),
        // The loopback side of the TLS router wants a password too.
        (
            "no password on loopback",
            client(&etc.config("local.json5"), &tcp_at, None, None, REFUSED_AFTER_MS),
        ),
    ];
    let results =
        futures_join(refused.into_iter().map(|(what, c)| async move { (what, opens(c).await) }))
            .await;
    for (what, opened) in results {
        assert!(!opened, "a client with {what} opened a session");
    }
    assert!(opens(operator(10_000)).await, "the operator with certificate and password");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_commanders_reach_the_bridge_over_mutual_tls() {
    let etc = EtcOmni::new("mtls-acl");
    if let Err(why) = etc.make_certs(&[]) {
        return skip("only_commanders_reach_the_bridge_over_mutual_tls", &why);
    }
    let tls_at = format!("tls/127.0.0.1:{}", free_port());
    let tcp_at = format!("tcp/127.0.0.1:{}", free_port());
    let _router = router(&etc.config("robot-tls.json5"), &[tls_at.clone(), tcp_at.clone()]).await;
    check_policy(&etc, "laptop-tls.json5", &tls_at, &tcp_at).await;
}

/// Runs futures concurrently (the refused cases each take REFUSED_AFTER_MS).
async fn futures_join<F: std::future::Future + Send + 'static>(
    futures: impl IntoIterator<Item = F>,
) -> Vec<F::Output>
where
    F::Output: Send + 'static,
{
    let handles: Vec<_> = futures.into_iter().map(tokio::spawn).collect();
    let mut out = Vec::new();
    for h in handles {
        out.push(h.await.expect("a refused-client task panicked"));
    }
    out
}

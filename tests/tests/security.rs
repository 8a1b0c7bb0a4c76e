//! The shipped deployment configs (configs/zenoh/) in one process on loopback: the robot's
//! router from robot.json5 / robot-tls.json5, clients from laptop.json5 / laptop-tls.json5 /
//! local.json5 with `--user`/`--credentials` as the nodes give them. Who may open a session;
//! what each user may do once in is tests/tests/acl.rs.

mod deploy;

use deploy::{EtcOmni, USERS, client, password, router, skip};
use omni_tests::free_port;

/// How long a refused client keeps trying before `zenoh::open` gives up. A refusal takes
/// milliseconds on loopback; the control case (the same config with the right password) shows
/// that this is long enough to get in.
const REFUSED_AFTER_MS: u32 = 1500;

async fn opens(c: zenoh::Config) -> bool {
    zenoh::open(c).await.is_ok()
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

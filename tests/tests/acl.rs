//! Least privilege on the secured router (issue 12, part 5), against the shipped router config
//! (configs/zenoh/robot.json5, robot-tls.json5) with the test users of deploy/mod.rs:
//!
//! * the access table of docs/DEPLOY.md ("The policy") is read from the doc and checked cell by
//!   cell: for every user and every key of the stack, a put reaches a subscriber (or a
//!   liveliness token a liveliness query) exactly where the table says `put` (`token`), and is
//!   refused where it says `-`; deletes never pass. The doc and the router cannot drift apart.
//! * a viewer cannot turn a motor by any key: a real `omni motor-bridge` on the MegaPi
//!   emulator's pty, connected through a real `omni router` on the shipped config as user
//!   `bridge`, writes no nonzero duty while the viewer puts valid commands on every command key.
//!
//! Every wait is a poll with a deadline. Over mutual TLS the tests need openssl; without it they
//! say so (and fail under CI).

mod deploy;

use std::collections::BTreeSet;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use deploy::{EtcOmni, GUEST, USERS, client, router, skip};
use omni_megapi::{Emulator, EmulatorConfig, MotorRecord};
use omni_protocol::codec::{Message, decode, encode};
use omni_protocol::{
    BridgeStatus, EStop, EStopRelease, Header, Topic, Twist2, TwistCmd, Wheel, WheelDutyCmd,
};
use omni_tests::{free_port, spawn, unique_robot, workspace};
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

const TIMEOUT: Duration = Duration::from_secs(10);

// ---------------------------------------------------------------------------------------------
// The table, as docs/DEPLOY.md writes it.

/// The line just above the table in docs/DEPLOY.md.
const MARKER: &str = "<!-- The access table:";

/// Every node or tool that declares a liveliness token (`Node::start` names, `omni record`):
/// each must have a row.
const TOKENS: [&str; 12] = [
    "motor-bridge",
    "planner",
    "controller",
    "estimator",
    "drive",
    "teleop",
    "calibrate-sweep",
    "estop",
    "record",
    "view",
    "simulator",
    // A tag detector on the robot (not an omni node: the robot's AprilTag pipeline, a script).
    "detector",
];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// A put on the key.
    Put,
    /// A liveliness token on the key (`alive/<node>`).
    Token,
}

#[derive(Debug, Clone)]
struct Row {
    /// The key under `omni/<robot>/`, e.g. `plan/goal`, `alive/planner`, `**`.
    key: String,
    kind: Kind,
    /// The users the row's cell says `put` / `token` for.
    allowed: BTreeSet<String>,
}

#[derive(Debug)]
struct Table {
    users: Vec<String>,
    rows: Vec<Row>,
}

impl Table {
    /// The table of docs/DEPLOY.md.
    fn from_deploy_md() -> Table {
        let path = workspace().join("docs/DEPLOY.md");
        let text = std::fs::read_to_string(&path).expect("docs/DEPLOY.md");
        Table::parse(&text)
    }

    fn parse(text: &str) -> Table {
        let cells = |line: &str| -> Vec<String> {
            line.trim().trim_matches('|').split('|').map(|c| c.trim().to_owned()).collect()
        };
        let mut lines = text.lines().skip_while(|l| !l.starts_with(MARKER)).skip(1);
        let head = cells(lines.next().expect("docs/DEPLOY.md: no access table after its marker"));
        assert_eq!(head[0], "key", "docs/DEPLOY.md: the access table's first column");
        let users = head[1..].to_vec();
        let _separator = lines.next();
        let mut rows = Vec::new();
        for line in lines.take_while(|l| l.starts_with('|')) {
            let c = cells(line);
            assert_eq!(c.len(), head.len(), "docs/DEPLOY.md access table, row {line:?}");
            let key = c[0].split('`').nth(1).unwrap_or_else(|| panic!("no `key` in {line:?}"));
            let kind = if key.starts_with("alive/") { Kind::Token } else { Kind::Put };
            let word = if kind == Kind::Put { "put" } else { "token" };
            let mut allowed = BTreeSet::new();
            for (user, cell) in users.iter().zip(&c[1..]) {
                match cell.as_str() {
                    "-" => {}
                    w if w == word => {
                        allowed.insert(user.clone());
                    }
                    other => {
                        panic!("docs/DEPLOY.md, {key} for {user}: {other:?} (`{word}` or `-`)")
                    }
                }
            }
            rows.push(Row { key: key.to_owned(), kind, allowed });
        }
        Table { users, rows }
    }

    fn rows(&self, kind: Kind) -> impl Iterator<Item = &Row> {
        self.rows.iter().filter(move |r| r.kind == kind)
    }

    fn row(&self, key: &str) -> Option<&Row> {
        self.rows.iter().find(|r| r.key == key)
    }

    /// The first row of `kind` that `user` may use: what its fences go on.
    fn fence(&self, user: &str, kind: Kind) -> &Row {
        self.rows(kind).find(|r| r.allowed.contains(user)).unwrap_or_else(|| {
            panic!("{user} may use no key of kind {kind:?}: nothing to fence on")
        })
    }
}

#[test]
fn the_access_table_covers_every_user_and_key_of_the_stack() {
    let table = Table::from_deploy_md();
    let mut users = table.users.clone();
    users.sort();
    let mut known: Vec<String> = USERS.iter().map(|(u, _)| (*u).to_owned()).collect();
    known.sort();
    assert_eq!(users, known, "the table's columns are the policy's users");

    // Every topic of the protocol, and of the per-source one every source robot.toml ranks plus
    // one it does not.
    let robot: omni_mecanum::RobotConfig =
        omni_mecanum::config::load(&workspace().join("configs/robot.toml"))
            .unwrap_or_else(|e| panic!("{e}"));
    for topic in Topic::ALL {
        if topic.per_source() {
            for source in robot.sources.keys() {
                let key = format!("{topic}/{source}");
                assert!(table.row(&key).is_some(), "docs/DEPLOY.md: no row for {key}");
            }
            let others = table.rows(Kind::Put).filter(|r| {
                r.key.strip_prefix(&format!("{topic}/")).is_some_and(|s| {
                    !robot.sources.contains_key(s) && !s.contains('*') && r.allowed.is_empty()
                })
            });
            assert!(others.count() > 0, "docs/DEPLOY.md: no row for an unranked {topic} source");
        } else {
            assert!(table.row(topic.as_str()).is_some(), "docs/DEPLOY.md: no row for {topic}");
        }
    }
    for node in TOKENS {
        let key = format!("alive/{node}");
        assert!(table.row(&key).is_some(), "docs/DEPLOY.md: no row for {key}");
    }

    // What issue 12 asks of the policy, on the doc's own table.
    let everyone: BTreeSet<String> = table.users.iter().cloned().collect();
    let only = |u: &str| BTreeSet::from([u.to_owned()]);
    assert_eq!(table.row("cmd/estop").unwrap().allowed, everyone, "anyone may stop the robot");
    assert_eq!(table.row("cmd/estop_release").unwrap().allowed, only("operator"));
    for row in table.rows(Kind::Put).filter(|r| r.key != "cmd/estop") {
        assert!(!row.allowed.contains("viewer"), "the viewer may put {}", row.key);
    }
    for row in table.rows(Kind::Put).filter(|r| r.key.starts_with("cmd/")) {
        for user in &row.allowed {
            assert!(
                row.key == "cmd/estop" || ["operator", "controller"].contains(&user.as_str()),
                "{user} may command on {}",
                row.key
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The table against the shipped router.

/// Every sample a subscriber got: (key, payload, kind).
#[derive(Clone, Default)]
struct Inbox(Arc<Mutex<Vec<(String, String, SampleKind)>>>);

impl Inbox {
    fn has(&self, payload: &str) -> bool {
        self.0.lock().unwrap().iter().any(|(_, p, _)| p == payload)
    }
    fn with(&self, needle: &str) -> Vec<String> {
        let got = self.0.lock().unwrap();
        got.iter()
            .filter(|(_, p, _)| p.contains(needle))
            .map(|(k, p, _)| format!("{k}={p}"))
            .collect()
    }
    fn deletes(&self) -> Vec<String> {
        let got = self.0.lock().unwrap();
        got.iter().filter(|(_, _, k)| *k == SampleKind::Delete).map(|(k, _, _)| k.clone()).collect()
    }
}

async fn subscribe(session: &zenoh::Session, key: &str) -> (zenoh::pubsub::Subscriber<()>, Inbox) {
    let inbox = Inbox::default();
    let sink = inbox.clone();
    let sub = session
        .declare_subscriber(key.to_owned())
        .callback(move |s| {
            let payload = String::from_utf8_lossy(&s.payload().to_bytes()).into_owned();
            sink.0.lock().unwrap().push((s.key_expr().as_str().to_owned(), payload, s.kind()));
        })
        .await
        .expect("subscribe");
    (sub, inbox)
}

/// Polls `f` every 10 ms until it holds; panics with `what` after [`TIMEOUT`].
async fn eventually(what: &str, mut f: impl FnMut() -> bool) {
    let deadline = Instant::now() + TIMEOUT;
    while !f() {
        assert!(Instant::now() < deadline, "timed out after {TIMEOUT:?} waiting for {what}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// A put as the test makes them all: one priority and blocking, so that a later put of the same
/// session arrives after it (the fences below rely on that).
async fn put(
    session: &zenoh::Session,
    key: &str,
    payload: impl Into<zenoh::bytes::ZBytes>,
) -> bool {
    session.put(key, payload).congestion_control(CongestionControl::Block).await.is_ok()
}

/// Puts on `key` until the inbox has one (`false` if none arrives within `within`): the route
/// from `session` to the subscriber is then established, and everything `session` puts after
/// it arrives after it.
async fn sync(
    session: &zenoh::Session,
    key: &str,
    inbox: &Inbox,
    tag: &str,
    within: Duration,
) -> bool {
    let deadline = Instant::now() + within;
    for n in 0.. {
        let payload = format!("sync-{tag}-{n}");
        assert!(put(session, key, payload.clone()).await, "{tag}: cannot put on {key}");
        let until = Instant::now() + Duration::from_millis(200);
        while Instant::now() < until {
            if inbox.has(&payload) {
                return true;
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        if Instant::now() >= deadline {
            return false;
        }
    }
    unreachable!("the loop returns")
}

/// The liveliness tokens matching `pattern` the router knows now.
async fn alive(session: &zenoh::Session, pattern: &str) -> BTreeSet<String> {
    let replies = session.liveliness().get(pattern.to_owned()).await.expect("liveliness query");
    let mut keys = BTreeSet::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            keys.insert(sample.key_expr().as_str().to_owned());
        }
    }
    keys
}

/// Polls liveliness queries until `key` is alive.
async fn wait_alive(session: &zenoh::Session, key: &str, who: &str) {
    let deadline = Instant::now() + TIMEOUT;
    while !alive(session, key).await.contains(key) {
        assert!(Instant::now() < deadline, "{who} never saw {key}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Where `user`'s cells of `kind` and what happened (`reached(row)`) disagree, one line each.
fn disagreements(
    table: &Table,
    user: &str,
    kind: Kind,
    reached: impl Fn(&Row) -> bool,
) -> Vec<String> {
    let verb = if kind == Kind::Put { "put" } else { "token" };
    table
        .rows(kind)
        .filter(|row| reached(row) != row.allowed.contains(user))
        .map(|row| {
            let what = if reached(row) { "reached" } else { "refused" };
            format!("{user} {verb} {}: {what}", row.key)
        })
        .collect()
}

/// `user` (session `s`) puts and deletes on every put row, on a robot of its own; what reached
/// the observer, against the table.
async fn check_puts(
    table: &Table,
    user: &str,
    s: &zenoh::Session,
    observer: &zenoh::Session,
) -> Vec<String> {
    let robot = unique_robot(&format!("acl-{user}"));
    let (_sub, inbox) = subscribe(observer, &format!("omni/{robot}/**")).await;
    let fence_row = table.fence(user, Kind::Put);
    let fence = format!("omni/{robot}/{}", fence_row.key);
    // A router that refuses the fence disagrees with the table: say so, check no further.
    if !sync(s, &fence, &inbox, user, Duration::from_secs(3)).await {
        return vec![format!("{user} put {} (its fence): refused", fence_row.key)];
    }
    for row in table.rows(Kind::Put) {
        let key = format!("omni/{robot}/{}", row.key);
        // A put the session itself refuses (a wildcard, say) is refused all the same.
        let _ = put(s, &key, format!("{user}:{}", row.key)).await;
        let _ = s.delete(key).await;
    }
    let done = format!("{user}-fence");
    assert!(put(s, &fence, done.clone()).await);
    eventually(&format!("{user}'s fence on {fence}"), || inbox.has(&done)).await;
    let mut wrong =
        disagreements(table, user, Kind::Put, |row| inbox.has(&format!("{user}:{}", row.key)));
    wrong.extend(inbox.deletes().into_iter().map(|key| format!("{user} deleted {key}: reached")));
    wrong
}

/// `user` declares a token on every token row (one robot), then a fence token on one it may
/// (another robot); once the observer sees the fence, what it sees of the rows, against the
/// table.
async fn check_tokens(
    table: &Table,
    user: &str,
    s: &zenoh::Session,
    observer: &zenoh::Session,
) -> Vec<String> {
    let (rows_robot, fence_robot) = (unique_robot("acl-tokens"), unique_robot("acl-fence"));
    let mut tokens = Vec::new();
    for row in table.rows(Kind::Token) {
        let key = format!("omni/{rows_robot}/{}", row.key);
        tokens.push(s.liveliness().declare_token(key).await.expect("declare a token"));
    }
    let fence = format!("omni/{fence_robot}/{}", table.fence(user, Kind::Token).key);
    let _fence = s.liveliness().declare_token(fence.clone()).await.expect("declare a token");
    wait_alive(observer, &fence, "the observer").await;
    let seen = alive(observer, &format!("omni/{rows_robot}/alive/*")).await;
    disagreements(table, user, Kind::Token, |row| {
        seen.contains(&format!("omni/{rows_robot}/{}", row.key))
    })
}

/// Checks the table against a running router: laptop users connect at `nodes_at` with the
/// config file `laptop`; the observer (the bridge user, subscribed to everything, as
/// `omni record` would be) at `bridge_at` with local.json5.
async fn check_table(etc: &EtcOmni, laptop: &str, nodes_at: &str, bridge_at: &str) {
    let table = Table::from_deploy_md();
    let users = etc.users();
    let open_as = |file: std::path::PathBuf, at: String, user: String| {
        let c = client(&file, &at, Some(&user), Some(&users), 10_000);
        async move { zenoh::open(c).await.unwrap_or_else(|e| panic!("{user} cannot open: {e}")) }
    };
    let observer = open_as(etc.config("local.json5"), bridge_at.to_owned(), "bridge".into()).await;
    let mut wrong = Vec::new();
    for user in &table.users {
        let s = open_as(etc.config(laptop), nodes_at.to_owned(), user.clone()).await;
        wrong.extend(check_puts(&table, user, &s, &observer).await);
        wrong.extend(check_tokens(&table, user, &s, &observer).await);
        s.close().await.unwrap();
    }
    assert!(
        wrong.is_empty(),
        "the router and docs/DEPLOY.md's table disagree:\n{}",
        wrong.join("\n")
    );

    // In the dictionary but in no subject: connects, and can do nothing.
    let robot = unique_robot("acl-guest");
    let (_sub, inbox) = subscribe(&observer, &format!("omni/{robot}/**")).await;
    let guest = open_as(etc.config(laptop), nodes_at.to_owned(), GUEST.0.into()).await;
    for row in table.rows(Kind::Put) {
        let _ =
            put(&guest, &format!("omni/{robot}/{}", row.key), format!("guest:{}", row.key)).await;
    }
    let _guest_token =
        guest.liveliness().declare_token(format!("omni/{robot}/alive/estop")).await.unwrap();
    // Nothing of the guest's can come back to prove its puts were processed; the operator's
    // sync after them (round trips through the router) gives them ample time to arrive.
    let operator = open_as(etc.config(laptop), nodes_at.to_owned(), "operator".into()).await;
    let estop = format!("omni/{robot}/cmd/estop");
    let after = sync(&operator, &estop, &inbox, "operator", TIMEOUT).await;
    assert!(after, "the operator's e-stop never arrived");
    assert!(inbox.with("guest").is_empty(), "the guest got through: {:?}", inbox.with("guest"));
    let tokens = alive(&observer, &format!("omni/{robot}/alive/*")).await;
    assert!(tokens.is_empty(), "the guest declared {tokens:?}");

    // Liveliness both ways: a laptop node's token is seen on the robot, and the other way round.
    let planner = open_as(etc.config(laptop), nodes_at.to_owned(), "planner".into()).await;
    let _token = planner.liveliness().declare_token(format!("omni/{robot}/alive/planner")).await;
    let _bridge_token =
        observer.liveliness().declare_token(format!("omni/{robot}/alive/motor-bridge")).await;
    wait_alive(&observer, &format!("omni/{robot}/alive/planner"), "the bridge").await;
    wait_alive(&planner, &format!("omni/{robot}/alive/motor-bridge"), "the planner").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_user_publishes_exactly_what_the_deploy_table_says() {
    let etc = EtcOmni::new("acl");
    let at = format!("tcp/127.0.0.1:{}", free_port());
    let _router = router(&etc.config("robot.json5"), std::slice::from_ref(&at)).await;
    check_table(&etc, "laptop.json5", &at, &at).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_user_publishes_exactly_what_the_deploy_table_says_over_mutual_tls() {
    let test = "every_user_publishes_exactly_what_the_deploy_table_says_over_mutual_tls";
    let etc = EtcOmni::new("mtls-acl");
    if let Err(why) = etc.make_certs(&[]) {
        return skip(test, &why);
    }
    let tls_at = format!("tls/127.0.0.1:{}", free_port());
    let tcp_at = format!("tcp/127.0.0.1:{}", free_port());
    let _router = router(&etc.config("robot-tls.json5"), &[tls_at.clone(), tcp_at.clone()]).await;
    check_table(&etc, "laptop-tls.json5", &tls_at, &tcp_at).await;
}

// ---------------------------------------------------------------------------------------------
// A viewer against a real bridge.

/// A put of a valid message, as `omni drive`/`estop`/`calibrate` would make it (but at the one
/// priority of [`put`], so that the viewer's fences come after its commands).
async fn put_msg<T: Message>(session: &zenoh::Session, key: &str, msg: &T) {
    session
        .put(key, encode(msg))
        .encoding(T::ENCODING)
        .congestion_control(CongestionControl::Block)
        .await
        .unwrap_or_else(|e| panic!("put on {key}: {e}"));
}

/// Every `state/bridge` status the session hears, decoded, in order.
#[derive(Clone, Default)]
struct Statuses(Arc<Mutex<Vec<BridgeStatus>>>);

impl Statuses {
    fn len(&self) -> usize {
        self.0.lock().unwrap().len()
    }
    fn since(&self, from: usize) -> Vec<BridgeStatus> {
        self.0.lock().unwrap().iter().skip(from).cloned().collect()
    }
    fn latest_estop(&self) -> Option<Option<String>> {
        self.0.lock().unwrap().last().map(|s| s.estop.clone())
    }
}

fn nonzero(records: &[MotorRecord]) -> Vec<&MotorRecord> {
    records.iter().filter(|r| r.duty != 0).collect()
}

/// Polls `f` on the emulator's records until it holds or `timeout` passes; the records.
async fn records_until(
    emu: &Emulator,
    timeout: Duration,
    f: impl Fn(&[MotorRecord]) -> bool,
) -> (bool, Vec<MotorRecord>) {
    let deadline = Instant::now() + timeout;
    loop {
        let records = emu.records();
        if f(&records) {
            return (true, records);
        }
        if Instant::now() >= deadline {
            return (false, records);
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Engages the e-stop as `session` with `reason` and waits until the bridge's status shows it:
/// everything `session` put before has then reached the bridge, or been refused on the way.
async fn fence_on_estop(session: &zenoh::Session, robot: &str, statuses: &Statuses, reason: &str) {
    put_msg(session, &format!("omni/{robot}/cmd/estop"), &EStop::new(Header::default(), reason))
        .await;
    eventually(&format!("the bridge to acknowledge the e-stop {reason:?}"), || {
        statuses.latest_estop().flatten().is_some_and(|r| r.contains(reason))
    })
    .await;
}

/// The viewer's attack, `rounds` times 20 ms: valid twists on the two ranked sources, on the
/// slot `--allow-calibration` adds and on one of its own, a raw duty on every wheel, an e-stop
/// release, deletes on the command keys.
async fn viewer_commands(viewer: &zenoh::Session, robot: &str, rounds: u32) {
    let twist = TwistCmd { header: Header::default(), twist: Twist2 { vx: 0.2, vy: 0.1, wz: 0.3 } };
    let mut tick = tokio::time::interval(Duration::from_millis(20));
    for _ in 0..rounds {
        tick.tick().await;
        for source in ["teleop", "controller", "calibration", "viewer"] {
            put_msg(viewer, &format!("omni/{robot}/cmd/twist/{source}"), &twist).await;
        }
        for wheel in Wheel::ALL {
            let duty = WheelDutyCmd { header: Header::default(), wheel, duty: 200 };
            put_msg(viewer, &format!("omni/{robot}/cmd/wheel_duty"), &duty).await;
        }
        let release = EStopRelease::new(Header::default(), "viewer");
        put_msg(viewer, &format!("omni/{robot}/cmd/estop_release"), &release).await;
        for key in ["cmd/twist/teleop", "cmd/estop", "cmd/wheel_duty"] {
            let _ = viewer.delete(format!("omni/{robot}/{key}")).await;
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_viewer_cannot_turn_a_motor_by_any_key() {
    // Build omni first: the board must not wait a build's length for its bridge.
    omni_tests::omni_bin();
    let etc = EtcOmni::new("acl-motor");
    let emu = Emulator::start(EmulatorConfig::default()).expect("the MegaPi emulator");
    let at = format!("tcp/127.0.0.1:{}", free_port());
    let robot = unique_robot("acl-motor");
    let path = |p: &Path| p.display().to_string();
    let (robot_cfg, local, users) =
        (path(&etc.config("robot.json5")), path(&etc.config("local.json5")), path(&etc.users()));
    let _router = spawn("router", &["router", "--zenoh", &robot_cfg, "--listen", &at], &[]);
    let pty = path(emu.path());
    let bridge_args = [
        "motor-bridge",
        "--port",
        &pty,
        "--settle-s",
        "0",
        "--allow-calibration",
        "--robot",
        &robot,
        "--zenoh",
        &local,
        "--connect",
        &at,
        "--user",
        "bridge",
        "--credentials",
        &users,
    ];
    let mut bridge = spawn("motor-bridge", &bridge_args, &[]);
    let (zeroed, records) = records_until(&emu, Duration::from_secs(60), |r| r.len() >= 4).await;
    assert!(zeroed, "the bridge never zeroed the motors: {records:?}\n{}", bridge.log());

    let laptop = etc.config("laptop.json5");
    let open_as =
        |user: &str| zenoh::open(client(&laptop, &at, Some(user), Some(&etc.users()), 10_000));
    let viewer = open_as("viewer").await.expect("the viewer opens");
    let operator = open_as("operator").await.expect("the operator opens");
    let statuses = Statuses::default();
    let sink = statuses.clone();
    let _status_sub = viewer
        .declare_subscriber(format!("omni/{robot}/state/bridge"))
        .callback(move |s| {
            if let Ok(status) = decode::<BridgeStatus>(&s.payload().to_bytes()) {
                sink.0.lock().unwrap().push(status);
            }
        })
        .await
        .expect("subscribe to state/bridge");
    eventually("the bridge's status through the router", || statuses.len() > 0).await;
    assert_eq!(statuses.latest_estop(), Some(None), "a fresh bridge starts unlatched");

    // Unlatched: none of the viewer's commands reaches the bridge; its e-stop does (anyone may
    // stop the robot), and fences them.
    viewer_commands(&viewer, &robot, 25).await;
    fence_on_estop(&viewer, &robot, &statuses, "viewer-fence-1").await;
    // One more frame (the keepalive repeats the duties every 100 ms): anything the bridge
    // wrote for the viewer's commands is in the records now.
    let seen = emu.records().len();
    let (_, records) = records_until(&emu, TIMEOUT, |r| r.len() > seen).await;
    let moved = nonzero(&records);
    assert!(
        moved.is_empty(),
        "the viewer moved a motor: {} nonzero frames, first {:?}",
        moved.len(),
        moved.first()
    );

    // Latched: the viewer's releases do not reach the bridge either.
    let from = statuses.len();
    viewer_commands(&viewer, &robot, 25).await;
    fence_on_estop(&viewer, &robot, &statuses, "viewer-fence-2").await;
    let released = statuses.since(from).into_iter().filter(|s| s.estop.is_none()).count();
    assert_eq!(released, 0, "the viewer released the e-stop");
    let moved = nonzero(&emu.records()).len();
    assert_eq!(moved, 0, "the viewer moved a motor while latched");

    // The control: the operator releases, and its twists turn the motors.
    let from = statuses.len();
    let release = EStopRelease::new(Header::default(), "operator");
    put_msg(&operator, &format!("omni/{robot}/cmd/estop_release"), &release).await;
    eventually("the operator's release", || statuses.since(from).iter().any(|s| s.estop.is_none()))
        .await;
    let twist = TwistCmd { header: Header::default(), twist: Twist2 { vx: 0.2, vy: 0.0, wz: 0.0 } };
    let deadline = Instant::now() + TIMEOUT;
    while nonzero(&emu.records()).is_empty() {
        assert!(
            Instant::now() < deadline,
            "the operator's twists never turned a motor:\n{}",
            bridge.log()
        );
        put_msg(&operator, &format!("omni/{robot}/cmd/twist/teleop"), &twist).await;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(bridge.is_running(), "the bridge died:\n{}", bridge.log());
    viewer.close().await.unwrap();
    operator.close().await.unwrap();
}

// ---------------------------------------------------------------------------------------------
// Runtime parameters through the policy.

/// A real `omni controller` behind the shipped router (as user `controller`, from the laptop):
/// every user reads its parameters, only the operator's set reaches it, the change is on
/// `log/param`, and nobody else can serve the controller's parameters in its place.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_the_operator_sets_a_parameter_and_everyone_reads_them() {
    use omni_runtime::params::client;
    let etc = EtcOmni::new("acl-param");
    let at = format!("tcp/127.0.0.1:{}", free_port());
    let robot = unique_robot("acl-param");
    let path = |p: &Path| p.display().to_string();
    let (robot_cfg, laptop_cfg, users) =
        (path(&etc.config("robot.json5")), path(&etc.config("laptop.json5")), path(&etc.users()));
    let _router = spawn("router", &["router", "--zenoh", &robot_cfg, "--listen", &at], &[]);
    let controller_args = [
        "controller",
        "--robot",
        &robot,
        "--zenoh",
        &laptop_cfg,
        "--connect",
        &at,
        "--user",
        "controller",
        "--credentials",
        &users,
    ];
    let mut controller = spawn("controller", &controller_args, &[]);
    let laptop = etc.config("laptop.json5");
    let open_as = |user: &str| {
        let c = client(&laptop, &at, Some(user), Some(&etc.users()), 10_000);
        let user = user.to_owned();
        async move { zenoh::open(c).await.unwrap_or_else(|e| panic!("{user} cannot open: {e}")) }
    };
    let observer = open_as("viewer").await;
    let (_changes, inbox) = subscribe(&observer, &format!("omni/{robot}/log/param")).await;
    let (short, long) = (Duration::from_millis(800), Duration::from_secs(3));
    let name = "controller.gains.k_rho";
    let k_rho = |p: &omni_mecanum::params::Param| p.value.as_f64();
    let deadline = Instant::now() + TIMEOUT;
    while client::get(&observer, &robot, name, short).await.is_err() {
        assert!(Instant::now() < deadline, "the controller never answered:\n{}", controller.log());
    }

    // A viewer serving the controller's parameters is refused at the router: the operator's
    // list comes from the controller alone.
    let viewer = open_as("viewer").await;
    let _fake = viewer
        .declare_queryable(format!("omni/{robot}/param/controller/**"))
        .callback(|q| {
            let _ = zenoh::Wait::wait(q.reply(q.key_expr().clone(), "{\"name\":\"fake\"}"));
        })
        .await
        .expect("declared locally");

    let table = Table::from_deploy_md();
    for (n, user) in table.users.iter().enumerate() {
        let s = open_as(user).await;
        let got = client::get(&s, &robot, name, long).await;
        let got = got.unwrap_or_else(|e| panic!("{user} cannot read {name}: {e:#}"));
        assert_eq!(got.name, name, "{user} read the fake");
        let value = 1.0 + n as f64 / 10.0;
        let set = client::set(&s, &robot, "controller.k_rho", &value.into(), short).await;
        let now = client::get(&s, &robot, name, long).await.expect("read back");
        if user == "operator" {
            let set = set.unwrap_or_else(|e| panic!("the operator cannot set {name}: {e:#}"));
            assert_eq!(k_rho(&set.param), Some(value));
            assert_eq!(k_rho(&now), Some(value), "the operator's set did not take");
            eventually("the change on log/param", || !inbox.with(name).is_empty()).await;
            // Read-only for the operator too.
            let ro = client::set(&s, &robot, "controller.dt_s", &1.0.into(), long).await;
            let err = ro.expect_err("dt_s is read-only").to_string();
            assert!(err.contains("read-only"), "{err}");
        } else {
            assert!(set.is_err(), "{user} set {name}: {set:?}");
            assert_ne!(k_rho(&now), Some(value), "{user}'s set reached the controller");
        }
        s.close().await.unwrap();
    }
    let params = client::list(&observer, &robot, None, long).await.expect("list");
    assert!(params.iter().all(|p| p.name.starts_with("controller.")), "{params:?}");
    assert!(controller.is_running(), "the controller died:\n{}", controller.log());
}

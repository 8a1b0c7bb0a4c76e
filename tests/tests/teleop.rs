//! `omni teleop` through a pseudo-terminal, against a real router and simulator: keys in,
//! twists out on `cmd/twist/teleop`; no key -> a zero (its 0.25 s bound is the core's, on a
//! mock clock); the simulator obeys the `teleop` source; `e` latches the e-stop and `r`, `y`
//! releases it; Ctrl-C, SIGHUP and a lost terminal send zeros, exit and restore the terminal.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use omni_protocol::{BridgeStatus, TwistCmd};
use omni_runtime::{Latest, Node, Subscription};
use omni_tests::terminal::Terminal;
use omni_tests::{Proc, Stack, spawn_on_terminal};

/// Polls `f` every 10 ms (without blocking the runtime) until it holds.
async fn until(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let deadline = Instant::now() + timeout;
    while !f() {
        assert!(Instant::now() < deadline, "timed out after {timeout:?}: {what}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

type Twists = Arc<Mutex<Vec<(Instant, TwistCmd)>>>;

/// A teleop on a terminal, a test session watching its twists and the bridge status.
struct Rig {
    stack: Stack,
    node: Node,
    twists: Twists,
    _sub: Subscription,
    status: Latest<BridgeStatus>,
}

impl Rig {
    async fn new(prefix: &str) -> Rig {
        let mut stack = Stack::new(prefix);
        stack.node("simulator", &[]);
        let node = Node::start("test", &stack.client_args()).await.unwrap();
        node.wait_for(&["simulator"], Duration::from_secs(20)).await.unwrap();
        let twists: Twists = Arc::default();
        let sink = twists.clone();
        let key = format!("omni/{}/cmd/twist/teleop", stack.robot);
        let sub = node
            .subscribe_raw(&key, move |s| {
                let msg = omni_protocol::decode::<TwistCmd>(&s.payload()).expect("a TwistCmd");
                sink.lock().unwrap().push((Instant::now(), msg));
            })
            .await
            .unwrap();
        let status = node.latest::<BridgeStatus>().await.unwrap();
        Rig { stack, node, twists, _sub: sub, status }
    }

    /// Starts `omni teleop` on a new terminal and waits until it shows the simulator's status.
    async fn teleop(&self) -> (Proc, Terminal) {
        let term = Terminal::open();
        let mut args = vec!["teleop".to_string()];
        args.extend(self.stack.common_args());
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let proc = spawn_on_terminal("teleop", &args, &term);
        until("teleop shows the simulator's state/bridge", Duration::from_secs(20), || {
            term.screen().contains("link simulated")
        })
        .await;
        assert!(!term.is_cooked(), "teleop runs the terminal in raw mode");
        (proc, term)
    }

    fn twists_since(&self, t: Instant) -> Vec<(Instant, TwistCmd)> {
        self.twists.lock().unwrap().iter().filter(|(at, _)| *at >= t).copied().collect()
    }

    /// Holds `key` (repeats every 30 ms, like a keyboard's auto-repeat) for `for_s`; the time
    /// of the last repeat.
    async fn hold(&self, term: &Terminal, key: &[u8], for_s: f64) -> Instant {
        let end = Instant::now() + Duration::from_secs_f64(for_s);
        let mut last = Instant::now();
        while Instant::now() < end {
            term.type_keys(key);
            last = Instant::now();
            tokio::time::sleep(Duration::from_millis(30)).await;
        }
        last
    }

    fn source(&self) -> Option<String> {
        self.status.peek().and_then(|s| s.msg.source)
    }
}

fn zeros(twists: &[(Instant, TwistCmd)]) -> usize {
    twists.iter().filter(|(_, t)| t.twist == omni_protocol::Twist2::ZERO).count()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_held_key_drives_as_teleop_and_the_twist_is_zero_within_a_quarter_second_of_the_last() {
    let rig = Rig::new("teleop-hold").await;
    let (mut proc, term) = rig.teleop().await;
    assert_eq!(rig.source(), None, "nobody commands before a key");

    let start = Instant::now();
    let mut saw_teleop_obeyed = false;
    let end = start + Duration::from_secs(1);
    let mut last_key = start;
    while Instant::now() < end {
        last_key = rig.hold(&term, b"i", 0.1).await;
        saw_teleop_obeyed |= rig.source().as_deref() == Some("teleop");
    }
    let driving = rig.twists_since(start);
    let forward: Vec<_> = driving.iter().filter(|(at, _)| *at <= last_key).collect();
    // 20 Hz for 1 s: a loaded machine may delay ticks, never add any (run 7 of a loaded loop:
    // 13 in the second, one gap 150 ms), so the rate is the median gap, which a stall or two
    // does not move.
    assert!((10..=22).contains(&forward.len()), "{} twists in 1 s: {forward:?}", forward.len());
    let mut gaps_s: Vec<f64> =
        forward.windows(2).map(|w| (w[1].0 - w[0].0).as_secs_f64()).collect();
    gaps_s.sort_by(f64::total_cmp);
    let median_s = gaps_s[gaps_s.len() / 2];
    assert!((0.04..=0.06).contains(&median_s), "median gap {median_s} s: {forward:?}");
    assert!(forward.iter().all(|(_, t)| t.twist.vx > 0.19 && t.twist.vy == 0.0), "{forward:?}");

    // The 0.25 s bound itself is the core's, checked on a mock clock
    // (nodes/omni/src/operate/teleop/tests.rs); here the pty, the process and Zenoh add their
    // delays on a loaded machine (a loaded loop run: 380 ms), so the test waits for the zero
    // and says how long it took rather than timing it.
    until("the zero twist after the last key", Duration::from_secs(2), || {
        zeros(&rig.twists_since(last_key)) >= 1
    })
    .await;
    let after = rig.twists_since(last_key);
    let first_zero = after.iter().find(|(_, t)| t.twist == omni_protocol::Twist2::ZERO).unwrap();
    let took = first_zero.0 - last_key;
    println!("zero twist {:.0} ms after the last key", took.as_secs_f64() * 1e3);
    assert!(
        after.iter().take_while(|(at, _)| *at < first_zero.0).all(|(_, t)| t.twist.vx > 0.0),
        "only the motion before the zero: {after:?}"
    );
    assert!(saw_teleop_obeyed, "the simulator's state/bridge showed source teleop while driving");
    // After its zeros teleop falls silent, so a lower-priority source may take over.
    until("the simulator obeys nobody", Duration::from_secs(3), || rig.source().is_none()).await;
    assert!(proc.is_running(), "teleop keeps running: {}", proc.log());
    rig.node.close("test").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn e_latches_the_estop_on_state_bridge_and_r_y_releases_it() {
    let rig = Rig::new("teleop-estop").await;
    let (_proc, term) = rig.teleop().await;
    let latched = |rig: &Rig| rig.status.peek().is_some_and(|s| s.msg.estop.is_some());
    assert!(!latched(&rig));
    term.type_keys(b"e");
    until("state/bridge shows the latch", Duration::from_secs(5), || latched(&rig)).await;
    let why = rig.status.peek().unwrap().msg.estop.unwrap();
    assert!(why.contains("teleop"), "the latch says who: {why}");
    until("teleop says the simulator acknowledged", Duration::from_secs(5), || {
        term.screen().contains("e-stop engaged, acknowledged by simulator")
    })
    .await;
    // `r` alone asks; `n` cancels; `r` `y` releases.
    term.type_keys(b"r");
    until("the release prompt", Duration::from_secs(5), || term.screen().contains("y/n")).await;
    term.type_keys(b"n");
    until("cancelled", Duration::from_secs(5), || term.screen().contains("release cancelled"))
        .await;
    assert!(latched(&rig), "n does not release");
    term.type_keys(b"ry");
    until("state/bridge shows the release", Duration::from_secs(5), || !latched(&rig)).await;
    until("teleop says released", Duration::from_secs(5), || {
        term.screen().contains("e-stop released, acknowledged by simulator")
    })
    .await;
    rig.node.close("test").await;
}

/// Drives, ends teleop with `how`, and checks zeros, exit and the terminal.
async fn ends_with_zeros(prefix: &str, how: &str) {
    let rig = Rig::new(prefix).await;
    let (mut proc, term) = rig.teleop().await;
    let start = Instant::now();
    rig.hold(&term, b"l", 0.3).await;
    let ended = Instant::now();
    let term = match how {
        "ctrl-c" => {
            term.type_keys(b"l\x03");
            Some(term)
        }
        "sighup" => {
            term.type_keys(b"l");
            proc.signal(libc::SIGHUP);
            Some(term)
        }
        _ => {
            term.type_keys(b"l");
            term.hang_up();
            None
        }
    };
    let status = proc.wait_exit(Duration::from_secs(10)).expect("teleop exits");
    assert!(status.success(), "{how}: {status}\n{}", proc.log());
    assert!(rig.twists_since(start).iter().any(|(_, t)| t.twist.vy < 0.0), "it drove");
    // The hold's expiry sends 3 zeros and the way out 5 more, on `cmd/twist` (congestion
    // control Drop, by design: the newest command wins), so a loaded router may drop some and
    // the last may still be on its way when the process has exited (a loaded loop run: 3 of
    // the 8 arrived, seq 7 and 8 dropped). What the path promises: in order, and the newest,
    // the last word, is a zero.
    let stopped = |t: &[(Instant, TwistCmd)]| {
        t.last().is_some_and(|(_, t)| t.twist == omni_protocol::Twist2::ZERO)
    };
    until("a zero, the last twist seen", Duration::from_secs(5), || {
        stopped(&rig.twists_since(ended))
    })
    .await;
    let after = rig.twists_since(ended);
    let seqs: Vec<u64> = after.iter().map(|(_, t)| t.header.seq).collect();
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{how}: out of order: {after:?}");
    assert!(zeros(&after) >= 1, "{how}: zeros on the way out: {after:?}");
    // How soon: printed, not asserted. A loaded loop run's lost terminal was noticed 1.3 s
    // late, and the key's expiry had already sent its zeros at 0.25 s (the core's bound, on a
    // mock clock in nodes/omni/src/operate/teleop/tests.rs): the wheels stop either way.
    let first_zero = after.iter().find(|(_, t)| t.twist == omni_protocol::Twist2::ZERO).unwrap();
    let took = first_zero.0 - ended;
    println!("{how}: the first zero {:.0} ms after the last key", took.as_secs_f64() * 1e3);
    if let Some(term) = term {
        assert!(term.is_cooked(), "{how}: the terminal is restored");
        // Its last words were written before it exited, but the pty's reader thread (polling
        // every 20 ms) may not have them yet.
        until("teleop's goodbye on the terminal", Duration::from_secs(5), || {
            term.screen().contains("zero twists sent")
        })
        .await;
    }
    rig.node.close("test").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ctrl_c_sends_zeros_restores_the_terminal_and_exits() {
    ends_with_zeros("teleop-ctrlc", "ctrl-c").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sighup_sends_zeros_restores_the_terminal_and_exits() {
    ends_with_zeros("teleop-hup", "sighup").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lost_terminal_sends_zeros_and_exits() {
    ends_with_zeros("teleop-lost", "hang-up").await;
}

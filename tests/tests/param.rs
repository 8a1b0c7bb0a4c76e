//! `omni param` against a real stack on loopback (router, simulator, estimator, controller,
//! planner, recorder: each its own process): the parameters listed, a set that changes how
//! the robot drives from the controller's next step on, written back into the controller's
//! file with every other byte kept and recorded on `log/param`; a bad value and a read-only
//! one refused with the parameter and the rule named, and nothing changed.
//!
//! Every wait is a poll with a deadline.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use omni_protocol::TwistCmd;
use omni_protocol::codec::decode;
use omni_tests::mcap_read::stream;
use omni_tests::{Stack, eventually, run, workspace};

const WAIT: Duration = Duration::from_secs(30);
const CLI: Duration = Duration::from_secs(20);

/// `omni param ARGS... --robot R --connect ...`: (exit code, stdout, stderr).
fn param(stack: &Stack, args: &[&str]) -> (Option<i32>, String, String) {
    let common = stack.common_args();
    let mut all = vec!["param"];
    all.extend_from_slice(args);
    all.extend(common.iter().map(String::as_str));
    run(&all, CLI)
}

/// Every twist the controller sends: (when it arrived here, its speed in m/s).
#[derive(Clone, Default)]
struct Speeds(Arc<Mutex<Vec<(Instant, f64)>>>);

impl Speeds {
    fn since(&self, t: Instant) -> Vec<f64> {
        self.0.lock().unwrap().iter().filter(|(at, _)| *at >= t).map(|(_, v)| *v).collect()
    }
}

#[test]
fn a_set_drives_from_the_next_step_is_recorded_and_written_back_and_a_bad_one_changes_nothing() {
    let dir = workspace().join("target/omni-tests").join(omni_tests::unique_robot("param"));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("controller.toml");
    let shipped = std::fs::read_to_string(workspace().join("configs/controller/default.toml"))
        .expect("the shipped controller file");
    std::fs::write(&file, &shipped).unwrap();
    let bag = dir.join("param.mcap");
    let (file_s, bag_s) = (file.display().to_string(), bag.display().to_string());

    let mut stack = Stack::new("param");
    stack.node("record", &["-o", &bag_s, "log/param"]);
    stack.node("simulator", &[]);
    stack.node("estimator", &[]);
    stack.node("controller", &["--controller", &file_s]);

    // The controller's twists, as they arrive.
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build();
    let rt = rt.unwrap();
    let speeds = Speeds::default();
    let session = rt
        .block_on(omni_runtime::session::open(&stack.client_args().zenoh))
        .expect("a test session");
    let sink = speeds.clone();
    let key = format!("omni/{}/cmd/twist/controller", stack.robot);
    let _twists = rt
        .block_on(async {
            session
                .declare_subscriber(key)
                .callback(move |s| {
                    if let Ok(t) = decode::<TwistCmd>(&s.payload().to_bytes()) {
                        let v = t.twist.vx.hypot(t.twist.vy);
                        sink.0.lock().unwrap().push((Instant::now(), v));
                    }
                })
                .await
        })
        .expect("subscribe to the controller's twists");

    // Listed, with the read-only ones marked, once every node answers.
    let deadline = Instant::now() + WAIT;
    let listed = loop {
        let (code, out, err) = param(&stack, &["list"]);
        if code == Some(0)
            && ["controller.", "estimator.", "simulator."].iter().all(|n| out.contains(n))
        {
            break out;
        }
        assert!(Instant::now() < deadline, "omni param list never listed every node: {out}\n{err}");
    };
    let line =
        |name: &str| listed.lines().find(|l| l.starts_with(&format!("{name} "))).map(str::to_owned);
    assert!(line("controller.limits.v_max_m_s").is_some_and(|l| l.contains("0.3")), "{listed}");
    assert!(line("controller.dt_s").is_some_and(|l| l.ends_with("(read-only)")), "{listed}");
    assert!(line("simulator.seed").is_some_and(|l| l.ends_with("(read-only)")), "{listed}");

    // Driving the course at the file's 0.30 m/s.
    stack.node("planner", &[]);
    eventually("the robot to drive faster than 0.2 m/s", WAIT, || {
        speeds.since(Instant::now() - Duration::from_secs(60)).iter().any(|v| *v > 0.2)
    });

    let (code, out, err) =
        param(&stack, &["set", "controller.v_max_m_s", "0.1", "--write", &file_s]);
    assert_eq!(code, Some(0), "{out}\n{err}");
    let set_at = Instant::now();
    assert!(out.contains("controller.limits.v_max_m_s = 0.1 (was 0.3)"), "{out}");
    // From the next step on (one pose period, 20 ms; a generous 200 ms for a loaded machine):
    // never above it again while the robot keeps driving.
    eventually("40 twists after the set", WAIT, || speeds.since(set_at).len() > 40);
    let after = speeds.since(set_at + Duration::from_millis(200));
    assert!(after.iter().any(|v| *v > 0.05), "the robot stopped driving: {after:?}");
    let fastest = after.iter().cloned().fold(0.0, f64::max);
    assert!(fastest <= 0.1 + 1e-9, "faster than the new limit after the set: {fastest} m/s");
    // In the file, one value changed, every other byte (the comment after it too) kept.
    let written = std::fs::read_to_string(&file).unwrap();
    assert_eq!(written, shipped.replacen("v_max_m_s = 0.30", "v_max_m_s = 0.1", 1));

    // A value the file's rules refuse: the parameter and the rule named, exit 2, nothing set.
    let (code, out, err) =
        param(&stack, &["set", "controller.limits.v_max_m_s", "-5", "--write", &file_s]);
    assert_eq!(code, Some(2), "{out}\n{err}");
    assert!(err.contains("controller.limits.v_max_m_s = -5: breaks the rule on limits"), "{err}");
    assert!(err.contains("nothing changed"), "{err}");
    let (code, out, err) = param(&stack, &["set", "controller.limits.v_max_m_s", "fast"]);
    assert_eq!(code, Some(2), "{out}\n{err}");
    assert!(err.contains("not a value of this parameter's type"), "{err}");
    let (code, out, err) = param(&stack, &["set", "simulator.seed", "7"]);
    assert_eq!(code, Some(2), "{out}\n{err}");
    assert!(err.contains("simulator.seed is read-only at runtime"), "{err}");
    let (code, out, err) = param(&stack, &["get", "controller.v_max_m_s"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(out.starts_with("controller.limits.v_max_m_s  0.1"), "{out}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), written, "a refused set wrote the file");

    // Recorded: the one change that was made, and nothing of the refused ones.
    let change_key = format!("omni/{}/log/param", stack.robot);
    eventually("the change in the recording", WAIT, || {
        stream(&bag).0.iter().any(|m| m.channel.topic == change_key)
    });
    let rec = stack.proc("record").expect("the recorder");
    rec.signal(libc::SIGTERM);
    assert!(rec.wait_exit(WAIT).is_some_and(|s| s.success()), "{}", rec.log());
    let (messages, err) = stream(&bag);
    assert!(err.is_none(), "{err:?}");
    let changes: Vec<serde_json::Value> = messages
        .iter()
        .filter(|m| m.channel.topic == change_key)
        .map(|m| serde_json::from_slice(&m.data).expect("recorded as JSON"))
        .collect();
    assert_eq!(changes.len(), 1, "{changes:?}");
    assert_eq!(changes[0]["name"], "controller.limits.v_max_m_s");
    assert_eq!(changes[0]["value"], "0.1");
    assert_eq!(changes[0]["previous"], "0.3");
    rt.block_on(async { session.close().await }).unwrap();
    for name in ["simulator", "estimator", "controller", "planner"] {
        assert!(stack.proc(name).unwrap().is_running(), "{name} died");
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// A router killed with -9 and started again: the controller's parameters answer again, a set
/// takes, and the controller is the same process throughout.
#[test]
fn parameters_answer_again_after_a_router_restart() {
    let mut stack = Stack::new("param-restart");
    stack.node("controller", &[]);
    let get = |stack: &Stack| param(stack, &["get", "controller.k_rho"]);
    let deadline = Instant::now() + WAIT;
    while get(&stack).0 != Some(0) {
        assert!(Instant::now() < deadline, "the controller never answered: {:?}", get(&stack));
    }
    stack.kill_router();
    let (code, _, err) = param(&stack, &["get", "controller.k_rho", "--wait", "0.5"]);
    assert_ne!(code, Some(0), "answered with no router: {err}");
    stack.start_router();
    let back = Instant::now();
    let deadline = back + WAIT;
    loop {
        let (code, out, err) = param(&stack, &["set", "controller.k_rho", "3"]);
        if code == Some(0) {
            assert!(out.contains("controller.gains.k_rho = 3.0 (was 4.0)"), "{out}");
            break;
        }
        assert!(Instant::now() < deadline, "no set within {WAIT:?} of the restart: {err}");
    }
    eprintln!(
        "parameters set again {:.2} s after the router came back",
        back.elapsed().as_secs_f64()
    );
    let (code, out, _) = get(&stack);
    assert_eq!(code, Some(0));
    assert!(out.starts_with("controller.gains.k_rho  3.0"), "{out}");
    assert!(stack.proc("controller").unwrap().is_running(), "the controller restarted or died");
}

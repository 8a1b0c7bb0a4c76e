//! The e-stop cannot fail open: garbage engages it, `omni estop` waits for `state/bridge` to
//! acknowledge, the latch survives a restart, an unclean exit starts latched, and every way
//! out (a panic, a failed publish, `--zero-and-exit` after a SIGKILL) leaves zeros on the wire.
//! Real processes: a router, `omni motor-bridge` on the MegaPi emulator's pty.

mod common;

use common::*;
use omni_protocol::codec::{Message, encode};
use omni_protocol::{EStop, Header, Twist2};

/// The last four motor frames on the wire are zeros.
fn zeros_last(rig: &Rig) -> bool {
    let records = rig.emu().records();
    let n = records.len();
    n >= 4 && records[n - 4..].iter().all(|r| r.duty == 0)
}

#[test]
fn any_sample_on_the_estop_key_engages_the_latch() {
    let mut rig = Rig::new("estop-garbage", &[]);
    // Garbage, a version-1 e-stop (the old schema), a string on the key.
    let mut v1 = encode(&EStop::new(Header::default(), "old"));
    v1[0] = 1;
    let samples: [(Vec<u8>, &str); 3] = [
        (vec![0xde, 0xad, 0xbe, 0xef], EStop::ENCODING),
        (v1, "application/x-omni-bincode;omni.EStop/1"),
        (b"stop!".to_vec(), "text/plain"),
    ];
    for (i, (bytes, encoding)) in samples.into_iter().enumerate() {
        rig.zenoh.drive(Some(Twist2::new(0.2, 0.0, 0.0)));
        let moving = rig.wait_moving(rig.emu().records().len());
        rig.zenoh.put_raw("cmd/estop", bytes, encoding);
        let (ok, _) = rig.emu().wait_for(TIMEOUT, |r| all_zero(&duties_after(r, moving.len())));
        assert!(ok, "sample {i} ({encoding}) did not stop the motors");
        let status = rig.zenoh.wait_status("state/bridge to show the latch", |s| s.estop.is_some());
        let reason = status.estop.unwrap();
        assert!(reason.contains("undecodable e-stop sample"), "{reason}");
        // Twists keep coming and move nothing.
        let zeroed = rig.emu().records().len();
        let (moved, _) =
            rig.emu().wait_for(std::time::Duration::from_millis(300), |r| any_nonzero(r, zeroed));
        assert!(!moved, "sample {i}: a twist moved a motor through the latch");
        rig.zenoh.drive(None);
        rig.omni(&["estop", "--release"]);
    }
    let log = rig.bridge().log();
    assert_eq!(log.matches("E-STOP engaged by a sample that does not decode").count(), 3, "{log}");
}

#[test]
fn omni_estop_succeeds_only_when_state_bridge_acknowledges() {
    let rig = Rig::new("estop-ack", &[]);
    let out = rig.omni(&["estop", "--reason", "ack test"]);
    assert!(out.contains("acknowledged by motor-bridge") && out.contains("ack test"), "{out}");
    let out = rig.omni(&["estop", "--release"]);
    assert!(out.contains("e-stop released: acknowledged by motor-bridge"), "{out}");
    assert_eq!(
        rig.zenoh.wait_status("released", |s| s.estop.is_none()).link,
        omni_protocol::LinkStatus::Open
    );
}

#[test]
fn the_latch_survives_a_restart_and_an_unclean_exit_starts_latched() {
    let mut rig = Rig::new("estop-restart", &[]);
    rig.omni(&["estop", "--reason", "hold it"]);
    // A clean stop while latched, and a restart: still latched, the twists move nothing.
    rig.bridge().signal(libc::SIGTERM);
    assert!(rig.bridge().wait_exit(TIMEOUT).is_some_and(|s| s.success()));
    rig.restart_bridge(&[], &[]);
    rig.zenoh.wait_status("latched after the restart", |s| {
        s.estop.as_deref() == Some("latched before the restart: hold it")
    });
    rig.zenoh.drive(Some(Twist2::new(0.2, 0.0, 0.0)));
    let from = rig.emu().records().len();
    let (moved, _) =
        rig.emu().wait_for(std::time::Duration::from_millis(500), |r| any_nonzero(r, from));
    assert!(!moved, "a restart cleared the latch");
    assert!(rig.bridge().log().contains("starting with the E-STOP LATCHED"));

    // Released, stopped cleanly, restarted: unlatched, it drives.
    rig.zenoh.drive(None);
    rig.omni(&["estop", "--release"]);
    rig.bridge().signal(libc::SIGTERM);
    assert!(rig.bridge().wait_exit(TIMEOUT).is_some_and(|s| s.success()));
    rig.restart_bridge(&[], &[]);
    rig.zenoh.wait_status("unlatched after a clean restart", |s| s.estop.is_none());
    rig.zenoh.drive(Some(Twist2::new(0.2, 0.0, 0.0)));
    rig.wait_moving(rig.emu().records().len());

    // kill -9 while driving: the restart is latched, and says why.
    rig.bridge().kill9();
    rig.zenoh.drive(None);
    rig.restart_bridge(&[], &[]);
    let status = rig.zenoh.wait_status("latched after kill -9", |s| s.estop.is_some());
    assert!(status.estop.unwrap().contains("without a clean stop"));
}

#[test]
fn an_injected_panic_leaves_zeros_on_the_wire_and_the_restart_latched() {
    let mut rig = Rig::with_env("estop-panic", &[], &[("OMNI_BRIDGE_FAULT", "panic-on-command")]);
    rig.zenoh.drive(Some(Twist2::new(0.2, 0.0, 0.0)));
    let status = rig.bridge().wait_exit(TIMEOUT).expect("the injected panic ends the bridge");
    assert_eq!(status.code(), Some(101), "{}", rig.bridge().log());
    assert!(rig.emu().wait_for_close(TIMEOUT));
    assert!(zeros_last(&rig), "the panic hook zeroes: {:?}", rig.emu().records());
    assert!(rig.bridge().log().contains("injected fault: panic in the command callback"));
    rig.zenoh.drive(None);
    rig.restart_bridge(&[], &[]);
    let status = rig.zenoh.wait_status("latched after the panic", |s| s.estop.is_some());
    assert!(status.estop.unwrap().contains("without a clean stop"));
}

#[test]
fn a_failed_publish_leaves_zeros_on_the_wire_and_exits_nonzero() {
    let mut rig = Rig::with_env("estop-publish", &[], &[("OMNI_BRIDGE_FAULT", "publish-fails")]);
    rig.zenoh.drive(Some(Twist2::new(0.2, 0.0, 0.0)));
    let status = rig.bridge().wait_exit(TIMEOUT).expect("the failed publish ends the bridge");
    assert_eq!(status.code(), Some(1), "{}", rig.bridge().log());
    assert!(rig.emu().wait_for_close(TIMEOUT));
    assert!(zeros_last(&rig), "zeros on the error path: {:?}", rig.emu().records());
    let log = rig.bridge().log();
    assert!(log.contains("injected fault: publishing state/wheels failed"), "{log}");
    assert!(log.contains("motors zeroed, port closed"), "{log}");
}

#[test]
fn zero_and_exit_writes_zeros_after_a_sigkill() {
    let mut rig = Rig::new("estop-zero", &[]);
    rig.zenoh.drive(Some(Twist2::new(0.2, 0.0, 0.0)));
    rig.wait_moving(4);
    // SIGKILL: nothing runs on the way out, the board keeps its last duties.
    rig.bridge().kill9();
    rig.zenoh.drive(None);
    assert!(rig.emu().wait_for_close(TIMEOUT));
    assert!(!zeros_last(&rig), "a SIGKILL leaves the last duties on the board");
    let before = rig.emu().records().len();
    let port = rig.link.to_string_lossy().into_owned();
    let (code, out, err) = omni_tests::run(
        &["motor-bridge", "--port", &port, "--zero-and-exit"],
        std::time::Duration::from_secs(30),
    );
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("motors zeroed"), "{out}");
    let (ok, records) = rig.emu().wait_for(TIMEOUT, |r| r.len() >= before + 8);
    assert!(ok && records[before..].iter().all(|r| r.duty == 0), "{records:?}");
    // No port: exit 1, naming it.
    let (code, _, err) = omni_tests::run(
        &["motor-bridge", "--port", "/nonexistent/tty", "--zero-and-exit"],
        std::time::Duration::from_secs(30),
    );
    assert_eq!(code, Some(1));
    assert!(err.contains("/nonexistent/tty"), "{err}");
}

//! The teleop core on a mock clock: keys and times in, twists and actions out.

use omni_protocol::{BridgeStatus, LinkStatus, Twist2};

use super::core::*;

fn teleop() -> Teleop {
    Teleop::new(0.2, 0.8, 1.5, 6.0)
}

/// Ticks at RATE_HZ from `from_s` to `to_s`, collecting (time, twist) of what was published.
fn ticks(t: &mut Teleop, from_s: f64, to_s: f64) -> Vec<(f64, Twist2)> {
    let dt = 1.0 / RATE_HZ;
    let mut out = Vec::new();
    let mut now = from_s;
    while now <= to_s + 1e-9 {
        if let Some(tw) = t.tick(now) {
            out.push((now, tw));
        }
        now += dt;
    }
    out
}

#[test]
fn a_held_key_publishes_at_the_rate_and_stops_within_a_quarter_second_of_the_last_repeat() {
    let mut t = teleop();
    let mut published = Vec::new();
    // A key held for 1 s, repeating every 40 ms (the last repeat at 0.96 s); ticks every 50 ms
    // at odd offsets so ticks and keys interleave.
    let mut next_key = 0.0;
    let mut now = 0.013;
    let mut last_key = 0.0;
    while now < 2.0 {
        while next_key <= now && next_key < 1.0 {
            assert_eq!(t.on_key(Key::Char('i'), next_key), None);
            last_key = next_key;
            next_key += 0.04;
        }
        if let Some(tw) = t.tick(now) {
            published.push((now, tw));
        }
        now += 1.0 / RATE_HZ;
    }
    let moving: Vec<_> = published.iter().filter(|(_, tw)| tw.vx > 0.0).collect();
    // Every tick from the first key on, for the second of repeats and the hold after it.
    assert!((20..=24).contains(&moving.len()), "20 Hz for 1 s: {published:?}");
    assert!(moving.windows(2).all(|w| (w[1].0 - w[0].0 - 1.0 / RATE_HZ).abs() < 1e-9));
    assert!(moving.iter().all(|(_, tw)| *tw == Twist2::new(0.2, 0.0, 0.0)));
    let first_zero = published.iter().find(|(_, tw)| *tw == Twist2::ZERO).unwrap().0;
    assert!(first_zero - last_key <= 0.25, "zero {first_zero} s, last key {last_key} s");
    // Then exactly STOP_ZEROS zeros and silence: a lower-priority source may take over.
    let zeros = published.iter().filter(|(_, tw)| *tw == Twist2::ZERO).count();
    assert_eq!(zeros, STOP_ZEROS as usize);
    assert_eq!(published.last().unwrap().1, Twist2::ZERO);
}

#[test]
fn a_single_key_press_never_runs_away_whatever_the_tick_phase() {
    for phase in 0..50 {
        let mut t = teleop();
        let key_at = 0.001 * f64::from(phase);
        t.on_key(Key::Char('l'), key_at);
        let out = ticks(&mut t, 0.0, 5.0);
        let last_motion = out.iter().filter(|(_, tw)| *tw != Twist2::ZERO).map(|(s, _)| *s);
        let first_zero = out.iter().find(|(_, tw)| *tw == Twist2::ZERO).unwrap().0;
        assert!(first_zero - key_at <= 0.25 + 1e-9, "phase {phase}: zero at {first_zero}");
        assert!(last_motion.fold(0.0, f64::max) < first_zero);
        assert!(out.iter().all(|(s, _)| *s < 0.5), "silent after the zeros: {out:?}");
    }
}

#[test]
fn every_direction_key_moves_the_right_way_at_the_set_speed() {
    let cases: [(Key, (f64, f64, f64)); 14] = [
        (Key::Char('i'), (1.0, 0.0, 0.0)),
        (Key::Up, (1.0, 0.0, 0.0)),
        (Key::Char(','), (-1.0, 0.0, 0.0)),
        (Key::Down, (-1.0, 0.0, 0.0)),
        (Key::Char('j'), (0.0, 1.0, 0.0)),
        (Key::Left, (0.0, 1.0, 0.0)),
        (Key::Char('l'), (0.0, -1.0, 0.0)),
        (Key::Right, (0.0, -1.0, 0.0)),
        (Key::Char('a'), (0.0, 0.0, 1.0)),
        (Key::Char('d'), (0.0, 0.0, -1.0)),
        (Key::Char('u'), (1.0, 1.0, 0.0)),
        (Key::Char('o'), (1.0, -1.0, 0.0)),
        (Key::Char('m'), (-1.0, 1.0, 0.0)),
        (Key::Char('.'), (-1.0, -1.0, 0.0)),
    ];
    for (key, (sx, sy, sw)) in cases {
        let mut t = teleop();
        t.on_key(key, 0.0);
        let tw = t.tick(0.01).unwrap();
        let sign = |v: f64| if v == 0.0 { 0.0 } else { v.signum() };
        assert_eq!((sign(tw.vx), sign(tw.vy), sign(tw.wz)), (sx, sy, sw), "{key:?}");
        // Translations at the speed (diagonals too), rotations at the turn rate.
        if sw == 0.0 {
            assert!((tw.vx.hypot(tw.vy) - 0.2).abs() < 1e-12, "{key:?}: {tw:?}");
        } else {
            assert!((tw.wz.abs() - 0.8).abs() < 1e-12, "{key:?}: {tw:?}");
        }
    }
}

#[test]
fn space_stops_at_once_and_zeros_follow() {
    let mut t = teleop();
    t.on_key(Key::Char('i'), 0.0);
    assert!(t.tick(0.05).unwrap().vx > 0.0);
    assert_eq!(t.on_key(Key::Char(' '), 0.06), Some(Action::StopNow));
    let out = ticks(&mut t, 0.1, 1.0);
    assert_eq!(out.len(), STOP_ZEROS as usize);
    assert!(out.iter().all(|(_, tw)| *tw == Twist2::ZERO));
}

#[test]
fn speeds_step_up_and_down_and_never_pass_the_robots_limits() {
    let mut t = Teleop::new(0.2, 0.8, 0.25, 0.9);
    t.on_key(Key::Char('+'), 0.0);
    assert!((t.speed_m_s - 0.22).abs() < 1e-12 && (t.turn_rad_s - 0.88).abs() < 1e-12);
    for _ in 0..20 {
        t.on_key(Key::Char('+'), 0.0);
    }
    assert_eq!((t.speed_m_s, t.turn_rad_s), (0.25, 0.9));
    t.on_key(Key::Char('-'), 0.0);
    assert!((t.speed_m_s - 0.25 / SPEED_STEP).abs() < 1e-12);
    assert_eq!(Teleop::new(5.0, 9.0, 1.5, 6.0).speed_m_s, 1.5);
}

#[test]
fn e_stops_the_motion_and_asks_for_the_estop() {
    let mut t = teleop();
    t.on_key(Key::Char('i'), 0.0);
    assert_eq!(t.on_key(Key::Char('e'), 0.01), Some(Action::EStop));
    assert_eq!(t.tick(0.02), Some(Twist2::ZERO));
    assert!(t.moving(0.02).is_none());
}

#[test]
fn release_needs_a_y_and_anything_else_cancels() {
    let mut t = teleop();
    assert_eq!(t.on_key(Key::Char('r'), 0.0), None);
    assert!(t.confirming_release());
    assert!(status_line(&t, 0.0, None).contains("y/n"));
    // A motion key while asked does not move and does not release.
    assert_eq!(t.on_key(Key::Char('i'), 0.1), None);
    assert!(!t.confirming_release() && t.moving(0.1).is_none());
    t.on_key(Key::Char('r'), 0.2);
    assert_eq!(t.on_key(Key::Char('n'), 0.3), None);
    t.on_key(Key::Char('r'), 0.4);
    assert_eq!(t.on_key(Key::Char('y'), 0.5), Some(Action::Release));
    assert!(!t.confirming_release());
}

#[test]
fn ctrl_c_and_q_quit_even_while_asked_to_confirm() {
    for key in [Key::CtrlC, Key::Char('q')] {
        let mut t = teleop();
        t.on_key(Key::Char('r'), 0.0);
        assert_eq!(t.on_key(key, 0.1), Some(Action::Quit));
    }
    let mut t = teleop();
    t.on_key(Key::Char('i'), 0.0);
    assert_eq!(t.on_key(Key::CtrlC, 0.01), Some(Action::Quit));
    assert_eq!(t.tick(0.02), Some(Twist2::ZERO), "quitting stops the motion first");
}

#[test]
fn the_decoder_reads_letters_arrows_ctrl_c_and_split_escape_sequences() {
    let mut d = KeyDecoder::default();
    assert_eq!(d.feed(b"i ,\x03"), [Key::Char('i'), Key::Char(' '), Key::Char(','), Key::CtrlC]);
    assert_eq!(d.feed(b"\x1b[A\x1b[B\x1bOC\x1b[D"), [Key::Up, Key::Down, Key::Right, Key::Left]);
    assert_eq!(d.feed(b"\x1b"), []);
    assert_eq!(d.feed(b"["), []);
    assert_eq!(d.feed(b"A"), [Key::Up]);
    // Ctrl-Up, a function key: not arrows.
    assert_eq!(d.feed(b"\x1b[1;5A\x1b[15~"), [Key::Other, Key::Other]);
    // Alt+i: the i still counts.
    assert_eq!(d.feed(b"\x1bi"), [Key::Other, Key::Char('i')]);
    assert_eq!(d.feed("é\t".as_bytes()), [Key::Other, Key::Other, Key::Other]);
}

#[test]
fn the_status_line_shows_speeds_source_estop_and_link() {
    let mut t = teleop();
    t.on_key(Key::Char('i'), 0.0);
    let status = BridgeStatus {
        estop: Some("hands on".into()),
        source: Some("teleop".into()),
        ..BridgeStatus::new("simulator", LinkStatus::Simulated)
    };
    let line = status_line(&t, 0.05, Some(&status));
    for want in ["0.20 m/s", "0.80 rad/s", "forward", "source teleop", "E-STOP LATCHED (hands on)"]
    {
        assert!(line.contains(want), "{want:?} in {line:?}");
    }
    assert!(line.contains("link simulated"), "{line}");
    assert!(line.starts_with("E-STOP"), "the latch first: {line}");
    let idle = status_line(&t, 1.0, None);
    assert!(idle.contains("stopped") && idle.contains("no state/bridge heard"), "{idle}");
    // A note comes first, for NOTE_S; a long reason is cut.
    t.note("e-stop engaged", 2.0);
    assert!(status_line(&t, 2.0 + NOTE_S - 0.1, None).starts_with("e-stop engaged | "));
    assert!(!status_line(&t, 2.0 + NOTE_S + 0.1, None).contains("e-stop engaged"));
    let long = BridgeStatus { estop: Some("x".repeat(150)), ..status };
    let cut = status_line(&t, 9.0, Some(&long));
    assert!(cut.contains(&"x".repeat(40)) && !cut.contains(&"x".repeat(41)), "{cut}");
}

//! The pure parts of `omni replay` (timing, selection, remapping) and `omni info` (summary).

use std::io::Cursor;

use omni_bag::info::{Summarizer, format_summary};
use omni_bag::replay::{Selection, items, remap_key, survey};
use omni_bag::{BagReader, McapWriter};
use omni_protocol::codec::Message as _;
use omni_protocol::{Header, RobotName, Twist2, TwistCmd};

fn reader(bytes: &[u8]) -> BagReader<Cursor<&[u8]>> {
    BagReader::new("t.mcap", Cursor::new(bytes)).unwrap()
}

fn recording() -> Vec<u8> {
    let mut w = McapWriter::new("t.mcap", Cursor::new(Vec::new())).unwrap();
    for i in 0..4u64 {
        let m =
            TwistCmd { header: Header::new(i, i), twist: Twist2::new(0.1 * i as f64, 0.0, 0.0) };
        w.write_sample(
            "omni/a/cmd/twist",
            TwistCmd::ENCODING,
            &omni_protocol::encode(&m),
            1_000_000_000 + i * 500_000_000,
        )
        .unwrap();
    }
    w.write_sample("omni/a/other", "text/plain", b"x", 1_250_000_000).unwrap();
    w.finish().unwrap().into_inner()
}

#[test]
fn plans_keep_timing_payloads_and_remap_robots() {
    let bytes = recording();
    let robot = RobotName::new("b").unwrap();
    let all = Selection { keep: &|_| true, robot: Some(&robot), include_commands: true };
    let s = survey(reader(&bytes), &all);
    assert_eq!(s.messages, 5);
    assert!((s.duration_s - 1.5).abs() < 1e-9);
    assert_eq!(s.publishers.len(), 2);
    let p: Vec<_> = items(reader(&bytes), &all, s.t0_ns, 2.0).collect();
    assert_eq!(p.len(), 5);
    let times: Vec<f64> = p.iter().map(|i| i.at_s).collect();
    assert_eq!(times, vec![0.0, 0.125, 0.25, 0.5, 0.75]);
    assert_eq!(p[0].key, "omni/b/cmd/twist");
    assert_eq!(p[1].key, "omni/b/other");
    assert_eq!(p[1].payload, b"x");
    let m = TwistCmd { header: Header::new(3, 3), twist: Twist2::new(0.1 * 3.0, 0.0, 0.0) };
    assert_eq!(p[4].payload, omni_protocol::encode(&m));
    assert_eq!(p[4].encoding, TwistCmd::ENCODING);

    let twist =
        Selection { keep: &|k| k.ends_with("/cmd/twist"), robot: None, include_commands: true };
    let s = survey(reader(&bytes), &twist);
    let fast: Vec<_> = items(reader(&bytes), &twist, s.t0_ns, 0.0).collect();
    assert_eq!(fast.len(), 4);
    assert!(fast.iter().all(|i| i.at_s == 0.0 && i.key == "omni/a/cmd/twist"));
}

#[test]
fn commands_are_skipped_and_counted_per_key_unless_included() {
    let bytes = recording();
    let robot = RobotName::new("b").unwrap();
    let plain = Selection { keep: &|_| true, robot: Some(&robot), include_commands: false };
    let s = survey(reader(&bytes), &plain);
    assert_eq!(s.messages, 1, "only omni/a/other");
    assert_eq!(
        s.commands_skipped.into_iter().collect::<Vec<_>>(),
        [("omni/a/cmd/twist".into(), 4)]
    );
    let p: Vec<_> = items(reader(&bytes), &plain, s.t0_ns, 0.0).collect();
    assert_eq!(p.iter().map(|i| i.key.as_str()).collect::<Vec<_>>(), ["omni/b/other"]);
    // A --keys filter that selects only commands still skips them (and says so).
    let twist =
        Selection { keep: &|k| k.ends_with("/cmd/twist"), robot: None, include_commands: false };
    let s = survey(reader(&bytes), &twist);
    assert_eq!((s.messages, s.commands_skipped.len()), (0, 1));
    // Keys the filter does not keep are not counted as skipped commands.
    let other =
        Selection { keep: &|k| k.ends_with("/other"), robot: None, include_commands: false };
    assert!(survey(reader(&bytes), &other).commands_skipped.is_empty());
}

#[test]
fn command_keys() {
    use omni_bag::replay::is_command;
    for k in
        ["omni/r/cmd/twist/teleop", "omni/r/cmd/estop", "omni/r/cmd/estop_release", "omni/r/cmd"]
    {
        assert!(is_command(k), "{k}");
    }
    for k in ["omni/r/state/pose", "omni/cmd/x", "cmd/twist", "omni/r/command", "demo/cmd/x"] {
        assert!(!is_command(k), "{k}");
    }
}

#[test]
fn remapping() {
    let r = RobotName::new("new").unwrap();
    assert_eq!(remap_key("omni/old/state/pose", Some(&r)), "omni/new/state/pose");
    assert_eq!(remap_key("other/key", Some(&r)), "other/key");
    assert_eq!(remap_key("omni/old/state/pose", None), "omni/old/state/pose");
}

#[test]
fn counts_durations_rates() {
    let mut w = McapWriter::new("t.mcap", Cursor::new(Vec::new())).unwrap();
    for i in 0..11u64 {
        let m = TwistCmd { header: Header::new(i, i), twist: Twist2::ZERO };
        w.write_sample(
            "omni/a/cmd/twist",
            TwistCmd::ENCODING,
            &omni_protocol::encode(&m),
            i * 100_000_000,
        )
        .unwrap();
    }
    w.write_sample("omni/a/x", "text/plain", b"x", 2_000_000_000).unwrap();
    let bytes = w.finish().unwrap().into_inner();
    let mut summarizer = Summarizer::default();
    let mut r = reader(&bytes);
    for m in r.by_ref() {
        summarizer.push(&m);
    }
    let s = summarizer.finish(r.truncated().map(str::to_owned));
    assert_eq!(s.messages, 12);
    assert!((s.duration_s() - 2.0).abs() < 1e-9);
    assert_eq!(s.channels.len(), 2);
    let twist = &s.channels[0];
    assert_eq!((twist.type_name.as_str(), twist.messages), ("omni.TwistCmd", 11));
    assert!((twist.rate_hz().unwrap() - 10.0).abs() < 1e-9);
    assert_eq!(s.channels[1].type_name, "text/plain");
    let text = format_summary("f.mcap", 123, &s);
    assert!(
        text.contains("complete") && text.contains("omni.TwistCmd") && text.contains("10.00"),
        "{text}"
    );
}

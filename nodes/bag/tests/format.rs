//! The recording format: schemas, exact JSON round trips, write then stream back, cut files.

use std::io::Cursor;

use omni_bag::json::{json_schema_for, message_from_json, sample_to_json, to_wire};
use omni_bag::{BagReader, ChannelInfo, McapWriter, RecordedMessage, SCHEMA_ENCODING, Stored};
use omni_bag::{JSON_ENCODING, RAW_ENCODING};
use omni_protocol::codec::{AnyMessage, Message as _};
use omni_protocol::{Header, Pose2, PoseEstimate, Twist2, TwistCmd, WheelState};

fn pose(seq: u64) -> PoseEstimate {
    PoseEstimate {
        header: Header::new(seq, 1_700_000_000_000_000_000 + seq * 1_000_000),
        pose: Pose2::new(0.1 * seq as f64, -1.0 / 3.0, std::f64::consts::PI / 7.0),
        twist: Twist2::new(1e-9, 0.3, -0.0),
        gaps: 0,
        last_gap_s: 0.0,
        covariance: [0.0; 6],
        through: None,
    }
}

struct Read {
    messages: Vec<RecordedMessage>,
    channels: Vec<ChannelInfo>,
    truncated: Option<String>,
}

fn read_bytes(bytes: &[u8]) -> Result<Read, omni_bag::BagError> {
    let mut r = BagReader::new("test.mcap", Cursor::new(bytes))?;
    let messages: Vec<RecordedMessage> = r.by_ref().collect();
    Ok(Read {
        messages,
        channels: r.channels().cloned().collect(),
        truncated: r.truncated().map(str::to_owned),
    })
}

#[test]
fn schemas_are_draft07_without_refs() {
    for name in omni_protocol::codec::TYPE_NAMES {
        let schema = json_schema_for(name).unwrap();
        let text = schema.to_string();
        assert!(!text.contains("$ref"), "{name}: {text}");
        assert!(!text.contains("definitions"), "{name}: {text}");
        assert_eq!(schema["$schema"], "http://json-schema.org/draft-07/schema#", "{name}");
        assert_eq!(schema["title"], name);
    }
    let pose = json_schema_for("omni.PoseEstimate").unwrap();
    assert_eq!(pose["properties"]["pose"]["properties"]["x"]["type"], "number");
    let seen = json_schema_for("omni.LandmarkDetections").unwrap();
    let detections = &seen["properties"]["detections"];
    assert_eq!(detections["maxItems"], 64, "{detections}");
    assert_eq!(detections["items"]["properties"]["range_m"]["type"], "number", "{detections}");
    let map = json_schema_for("omni.LandmarkMapState").unwrap();
    let landmarks = &map["properties"]["landmarks"];
    assert_eq!(landmarks["maxItems"], 64, "{landmarks}");
    assert_eq!(landmarks["items"]["properties"]["x_m"]["type"], "number", "{landmarks}");
    assert_eq!(map["properties"]["counts"]["properties"]["rejected"]["type"], "integer", "{map}");
    let param = json_schema_for("omni.ParamChange").unwrap();
    for field in ["node", "name", "value", "previous"] {
        assert_eq!(param["properties"][field]["type"], "string", "{param}");
    }
    assert!(json_schema_for("omni.Nope").is_none());
}

#[test]
fn json_round_trip_gives_the_exact_wire_bytes() {
    let msgs: Vec<AnyMessage> = vec![
        pose(3).into(),
        TwistCmd { header: Header::new(1, 2), twist: Twist2::new(0.1, 0.2, 0.3) }.into(),
        WheelState {
            header: Header::new(u64::MAX, 5),
            omega: [1.5, -2.25, 1e-300, 7.0],
            duty: [-255, 0, 17, 255],
            angle_rad: [1e9, -0.5, 0.0, 3.25],
        }
        .into(),
        omni_protocol::EStop::new(Header::new(0, 0), "bumper \"hit\" ✓").into(),
        omni_protocol::EStopRelease::new(Header::new(1, 0), "checked").into(),
        omni_protocol::BridgeStatus {
            header: Header::new(3, 4),
            node: "motor-bridge".into(),
            estop: Some("button".into()),
            deadman: false,
            source: Some("teleop".into()),
            link: omni_protocol::LinkStatus::Retrying,
            link_error: Some("cannot open: No such file".into()),
            firmware: None,
            updates_per_s: 49.5,
            refused: 2,
            last_refusal: None,
        }
        .into(),
        omni_protocol::LandmarkDetections {
            header: Header::new(9, 1_100_000_000),
            capture_stamp_ns: 1_000_000_000,
            detections: vec![omni_protocol::Detection {
                id: 300,
                range_m: 1.25,
                bearing_rad: -0.1,
                yaw_rad: 3.0,
                sigma_range_m: 0.035,
                sigma_bearing_rad: 0.0175,
                sigma_yaw_rad: 0.0,
            }],
        }
        .into(),
        omni_protocol::LandmarkMapState {
            header: Header::new(4, 1_200_000_000),
            slam: true,
            counts: omni_protocol::DetectionCounts {
                used: 9,
                rejected: 1,
                unknown: 2,
                too_late: 0,
            },
            landmarks: vec![omni_protocol::MapLandmark {
                id: 3,
                x_m: 1.05,
                y_m: -0.1,
                yaw_rad: 3.0,
                covariance: [1.0e-4, -2.5e-5, 3.0e-4],
                detections: 8,
            }],
        }
        .into(),
        omni_protocol::ParamChange {
            header: Header::new(5, 1_300_000_000),
            ..omni_protocol::ParamChange::new(
                "controller",
                "controller.mode",
                "\"boost ✓\"",
                "{\"a\":[1.5,null]}",
            )
        }
        .into(),
    ];
    for msg in msgs {
        let (wire, _) = to_wire(&msg);
        let json = serde_json::to_vec(&msg).unwrap();
        let back = message_from_json(msg.type_name(), &json).unwrap();
        assert_eq!(to_wire(&back).0, wire, "{}", String::from_utf8_lossy(&json));
    }
}

#[test]
fn json_round_trip_is_exact_for_any_float() {
    // Without serde_json's float_roundtrip, about one float in a few thousand comes back
    // one ulp off (found by the replay test).
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = || {
        state =
            state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        let v = f64::from_bits(state >> 2) * if state & 1 == 0 { 1.0 } else { -1.0 };
        if v.is_finite() { v } else { 0.5 }
    };
    for _ in 0..20_000 {
        let p = PoseEstimate {
            header: Header::new(1, 2),
            pose: Pose2::new(next(), next() * 1e-300, 1.0 / 3.0 + next() * 1e-12),
            twist: Twist2::new(next() % 1.0, 0.1 * 3.0, 3.2800000000000002),
            gaps: 0,
            last_gap_s: 0.0,
            covariance: [0.0; 6],
            through: None,
        };
        let json = serde_json::to_vec(&p).unwrap();
        let back: PoseEstimate = serde_json::from_slice(&json).unwrap();
        assert_eq!(
            omni_protocol::encode(&back),
            omni_protocol::encode(&p),
            "{}",
            String::from_utf8_lossy(&json)
        );
    }
}

#[test]
fn bad_json_is_a_clear_error() {
    let err = message_from_json("omni.TwistCmd", br#"{"header":{"seq":1}}"#).unwrap_err();
    assert!(err.to_string().contains("omni.TwistCmd"), "{err}");
    let err = message_from_json("omni.Nope", b"{}").unwrap_err();
    assert!(err.to_string().contains("omni.Nope"), "{err}");
}

#[test]
fn a_wire_sample_becomes_json_with_its_schema() {
    let p = pose(4);
    let s = sample_to_json(PoseEstimate::ENCODING, &omni_protocol::encode(&p)).unwrap();
    assert_eq!(s.type_name, "omni.PoseEstimate");
    let v: serde_json::Value = serde_json::from_slice(&s.json).unwrap();
    assert_eq!(v["pose"]["x"], p.pose.x);
    assert_eq!(s.schema()["title"], "omni.PoseEstimate");
    assert!(sample_to_json("text/plain", b"x").is_err());
}

fn write_some(flush_every: Option<usize>) -> Vec<u8> {
    let mut w = McapWriter::new("test.mcap", Cursor::new(Vec::new())).unwrap();
    for seq in 0..10 {
        let p = pose(seq);
        let stored = w
            .write_sample(
                "omni/r/state/pose",
                PoseEstimate::ENCODING,
                &omni_protocol::encode(&p),
                100 + seq,
            )
            .unwrap();
        assert_eq!(stored, Stored::Json);
        if flush_every.is_some_and(|n| (seq as usize + 1).is_multiple_of(n)) {
            w.flush().unwrap();
        }
    }
    let stored = w.write_sample("omni/r/extra", "text/plain", b"hello", 500).unwrap();
    assert_eq!(stored, Stored::Raw);
    // An omni encoding whose bytes do not decode is kept raw, never lost.
    let stored = w.write_sample("omni/r/state/pose", PoseEstimate::ENCODING, &[9, 9], 501).unwrap();
    assert_eq!(stored, Stored::Raw);
    assert_eq!(w.messages(), 12);
    w.finish().unwrap().into_inner()
}

#[test]
fn write_then_read_back() {
    let bytes = write_some(None);
    let rec = read_bytes(&bytes).unwrap();
    assert!(rec.truncated.is_none(), "{:?}", rec.truncated);
    assert_eq!(rec.messages.len(), 12);
    assert_eq!(rec.channels.len(), 3);
    let pose_ch = rec.channels.iter().find(|c| c.message_encoding == JSON_ENCODING).unwrap();
    assert_eq!(pose_ch.key, "omni/r/state/pose");
    assert_eq!(pose_ch.schema_name.as_deref(), Some("omni.PoseEstimate"));
    assert_eq!(pose_ch.schema_encoding.as_deref(), Some(SCHEMA_ENCODING));
    assert_eq!(pose_ch.zenoh_encoding.as_deref(), Some(PoseEstimate::ENCODING));
    for (seq, m) in rec.messages.iter().take(10).enumerate() {
        let expected = pose(seq as u64);
        assert_eq!(m.log_time_ns, 100 + seq as u64);
        assert_eq!(m.publish_time_ns, expected.header.stamp_ns);
        assert_eq!(m.sequence, seq as u32);
        let (wire, enc) = m.wire().unwrap();
        assert_eq!(wire, omni_protocol::encode(&expected));
        assert_eq!(enc, PoseEstimate::ENCODING);
    }
    let raw = &rec.messages[10];
    assert_eq!(raw.channel.message_encoding, RAW_ENCODING);
    assert_eq!(raw.wire().unwrap(), (b"hello".to_vec(), "text/plain".to_owned()));
    assert!(raw.decoded.is_err());
    let bad = &rec.messages[11];
    assert_eq!(bad.wire().unwrap().0, vec![9, 9]);
}

#[test]
fn a_complete_file_streams_in_log_time_order() {
    // Receive times out of order across chunks: the summary's indexes put them back.
    let mut w = McapWriter::new("t.mcap", Cursor::new(Vec::new())).unwrap();
    for (i, t) in [5u64, 1, 4, 2, 3].into_iter().enumerate() {
        w.write_sample("omni/r/x", "text/plain", &[i as u8], t).unwrap();
        w.flush().unwrap();
    }
    let rec = read_bytes(&w.finish().unwrap().into_inner()).unwrap();
    let times: Vec<u64> = rec.messages.iter().map(|m| m.log_time_ns).collect();
    assert_eq!(times, vec![1, 2, 3, 4, 5]);
}

/// A file whose chunks hold these receive times; message i holds the byte i. Read back as
/// (log time, byte).
fn read_chunks(chunks: &[&[u64]]) -> Vec<(u64, u8)> {
    let mut w = McapWriter::new("t.mcap", Cursor::new(Vec::new())).unwrap();
    let mut i = 0u8;
    for chunk in chunks {
        for &t in *chunk {
            w.write_sample("omni/r/x", "text/plain", &[i], t).unwrap();
            i += 1;
        }
        w.flush().unwrap();
    }
    let rec = read_bytes(&w.finish().unwrap().into_inner()).unwrap();
    assert!(rec.truncated.is_none(), "{:?}", rec.truncated);
    assert_eq!(rec.channels.len(), 1);
    assert_eq!(rec.channels[0].key, "omni/r/x");
    rec.messages.iter().map(|m| (m.log_time_ns, m.data[0])).collect()
}

#[test]
fn chunks_that_follow_each_other_stream_each_one_sorted() {
    // The chunks do not overlap (the streaming path), but receive times inside one chunk may
    // be a little out of order; equal times keep the order they were written in.
    let got = read_chunks(&[&[3, 1, 2], &[5, 4, 5], &[5, 6]]);
    assert_eq!(got, vec![(1, 1), (2, 2), (3, 0), (4, 4), (5, 3), (5, 5), (5, 6), (6, 7)]);
}

#[test]
fn chunks_that_overlap_their_neighbours_are_merged() {
    // A receive time stamped before the previous chunk's last one, across a flush.
    let got = read_chunks(&[&[1, 2, 4], &[3, 5, 6], &[6, 7]]);
    assert_eq!(got, vec![(1, 0), (2, 1), (3, 3), (4, 2), (5, 4), (6, 5), (6, 6), (7, 7)]);
}

#[test]
fn a_cut_file_reads_up_to_the_last_whole_chunk() {
    let bytes = write_some(Some(4));
    let full = read_bytes(&bytes).unwrap();
    assert_eq!(full.messages.len(), 12);
    // Cut anywhere: never an error, never a message that was not written, and a prefix of
    // the messages in order.
    let mut seen_counts = std::collections::BTreeSet::new();
    for cut in 8..bytes.len() {
        let rec = read_bytes(&bytes[..cut]).unwrap();
        assert!(rec.truncated.is_some(), "cut at {cut} of {}", bytes.len());
        assert!(rec.messages.len() <= 12);
        for (a, b) in rec.messages.iter().zip(&full.messages) {
            assert_eq!(a.data, b.data);
        }
        seen_counts.insert(rec.messages.len());
    }
    // Chunks of 4 flushed: cuts land after 0, 4 and 8 messages.
    assert!(seen_counts.contains(&4) && seen_counts.contains(&8), "{seen_counts:?}");
    let err = read_bytes(b"not mcap at all").err().unwrap();
    assert!(err.is_bad_input() && err.to_string().contains("not an MCAP file"), "{err}");
    let err = BagReader::open(std::path::Path::new("/nonexistent/z.mcap")).err().unwrap();
    assert!(err.is_bad_input() && err.to_string().contains("/nonexistent/z.mcap"), "{err}");
}

//! Round trips, every decode error, and the byte dumps of WIRE.md.

use omni_protocol::codec::{AnyMessage, DECODE_LIMIT_BYTES, check_encoding, parse_encoding};
use omni_protocol::*;
use proptest::prelude::*;

fn header() -> impl Strategy<Value = Header> {
    (any::<u64>(), any::<u64>()).prop_map(|(seq, stamp_ns)| Header { seq, stamp_ns })
}
fn finite() -> impl Strategy<Value = f64> {
    -1e9f64..1e9
}
fn pose() -> impl Strategy<Value = Pose2> {
    (finite(), finite(), finite()).prop_map(|(x, y, theta)| Pose2 { x, y, theta })
}
fn twist() -> impl Strategy<Value = Twist2> {
    (finite(), finite(), finite()).prop_map(|(vx, vy, wz)| Twist2 { vx, vy, wz })
}
fn wheel() -> impl Strategy<Value = Wheel> {
    prop::sample::select(Wheel::ALL.to_vec())
}

fn round_trip<T: Message + PartialEq + std::fmt::Debug>(msg: T) {
    let bytes = encode(&msg);
    assert_eq!(bytes[0], T::VERSION);
    assert_eq!(decode::<T>(&bytes).unwrap(), msg);
}

proptest! {
    #[test]
    fn goal_round_trips(h in header(), id in any::<u32>(), pose in pose(), xy in 1e-6f64..10.0,
                        th in 1e-6f64..3.0, last in any::<bool>()) {
        round_trip(Goal { header: h, id, pose, tolerance: Tolerance { xy_m: xy, theta_rad: th }, last });
    }

    #[test]
    fn goal_status_round_trips(h in header(), id in any::<u32>(), state in 0..3usize,
                               hold in prop::option::of(0..5usize), d in finite(), e in finite()) {
        let state = [GoalState::Active, GoalState::Reached, GoalState::Aborted][state];
        let hold = hold.map(|i| {
            [Hold::NoGoal, Hold::NoPose, Hold::StalePose, Hold::EStop, Hold::Overridden][i]
        });
        round_trip(GoalStatus { header: h, id, state, hold, distance: d, heading_error: e });
    }

    #[test]
    fn twist_round_trips(h in header(), t in twist()) {
        round_trip(TwistCmd { header: h, twist: t });
    }

    #[test]
    fn estop_round_trips(h in header(), reason in ".{0,80}") {
        round_trip(EStop::new(h, &reason));
        round_trip(EStopRelease::new(h, &reason));
    }

    #[test]
    fn bridge_status_round_trips(h in header(), estop in prop::option::of(".{0,300}"),
                                 deadman in any::<bool>(), source in prop::option::of("[a-z]{1,20}"),
                                 link in 0..4usize, err in prop::option::of(".{0,300}"),
                                 rate in 0.0f64..1000.0, refused in any::<u64>()) {
        let link = [LinkStatus::Open, LinkStatus::Retrying, LinkStatus::Closed, LinkStatus::Simulated][link];
        let status = BridgeStatus {
            header: h,
            node: "motor-bridge".into(),
            estop,
            deadman,
            source,
            link,
            link_error: err.clone(),
            firmware: Some("09.01.016".into()),
            updates_per_s: rate,
            refused,
            last_refusal: err,
        }.bounded();
        round_trip(status);
    }

    #[test]
    fn wheel_duty_round_trips(h in header(), wheel in wheel(), duty in -255i16..=255) {
        round_trip(WheelDutyCmd { header: h, wheel, duty });
    }

    #[test]
    fn wheel_state_round_trips(h in header(), omega in prop::array::uniform4(finite()),
                               duty in prop::array::uniform4(-255i16..=255),
                               angle_rad in prop::array::uniform4(finite())) {
        round_trip(WheelState { header: h, omega, duty, angle_rad });
    }

    #[test]
    fn pose_estimate_round_trips(h in header(), p in pose(), t in twist(), gaps in any::<u64>(),
                                 last_gap_s in 0.0f64..1e6,
                                 covariance in prop::array::uniform6(finite()),
                                 through in prop::option::of((any::<u64>(),
                                     prop::array::uniform4(finite()),
                                     prop::array::uniform4(finite())))) {
        let through = through.map(|(seq, omega, angle_rad)| WheelMark { seq, omega, angle_rad });
        round_trip(PoseEstimate { header: h, pose: p, twist: t, gaps, last_gap_s, covariance, through });
    }

    #[test]
    fn landmark_detections_round_trip(h in header(), capture_stamp_ns in any::<u64>(),
                                      detections in prop::collection::vec(detection(), 0..=64)) {
        round_trip(LandmarkDetections { header: h, capture_stamp_ns, detections });
    }

    #[test]
    fn landmark_map_state_round_trip(h in header(), slam in any::<bool>(),
                                     counts in any::<[u64; 4]>(),
                                     landmarks in prop::collection::vec(map_landmark(), 0..=64)) {
        let [used, rejected, unknown, too_late] = counts;
        let counts = DetectionCounts { used, rejected, unknown, too_late };
        round_trip(LandmarkMapState { header: h, slam, counts, landmarks });
    }

    #[test]
    fn param_change_round_trips(h in header(), node in ".{0,80}", name in ".{0,200}",
                                value in ".{0,600}", previous in ".{0,600}") {
        round_trip(ParamChange { header: h, ..ParamChange::new(&node, &name, &value, &previous) });
    }
}

fn map_landmark() -> impl Strategy<Value = MapLandmark> {
    (any::<u32>(), finite(), finite(), finite(), 0.0f64..10.0, finite(), 0.0f64..10.0, any::<u32>())
        .prop_map(|(id, x_m, y_m, yaw_rad, xx, xy, yy, detections)| MapLandmark {
            id,
            x_m,
            y_m,
            yaw_rad,
            covariance: [xx, xy, yy],
            detections,
        })
}

fn detection() -> impl Strategy<Value = Detection> {
    (any::<u32>(), 1e-9f64..1e3, finite(), finite(), 0.0f64..10.0, 0.0f64..10.0, 0.0f64..10.0)
        .prop_map(|(id, range_m, bearing_rad, yaw_rad, sr, sb, sy)| Detection {
            id,
            range_m,
            bearing_rad,
            yaw_rad,
            sigma_range_m: sr,
            sigma_bearing_rad: sb,
            sigma_yaw_rad: sy,
        })
}

fn twist_cmd() -> TwistCmd {
    TwistCmd { header: Header::new(7, 1_000_000_000), twist: Twist2::new(0.25, -0.1, 0.5) }
}

fn pose_estimate() -> PoseEstimate {
    PoseEstimate {
        header: Header::new(5, 42),
        pose: Pose2::new(0.5, -0.25, 1.0),
        twist: Twist2::new(0.125, 0.0, -0.5),
        gaps: 3,
        last_gap_s: 2.5,
        covariance: [0.25, -0.125, 0.0, 0.5, 0.0, 0.0625],
        through: Some(WheelMark {
            seq: 9,
            omega: [1.0, -1.0, 0.0, 2.0],
            angle_rad: [0.5, 0.0, 0.0, 0.0],
        }),
    }
}

fn wheel_state() -> WheelState {
    WheelState {
        header: Header::new(300, 42),
        omega: [7.0562, -7.0562, 0.0, 28.2248],
        duty: [50, -50, 0, 200],
        angle_rad: [1.5, -1.5, 0.0, 6.0],
    }
}

fn landmark_detections() -> LandmarkDetections {
    LandmarkDetections {
        header: Header::new(12, 1_100_000_000),
        capture_stamp_ns: 1_000_000_000,
        detections: vec![
            Detection {
                id: 7,
                range_m: 1.25,
                bearing_rad: 0.125,
                yaw_rad: 3.0,
                sigma_range_m: 0.035,
                sigma_bearing_rad: 1f64.to_radians(),
                sigma_yaw_rad: 2f64.to_radians(),
            },
            Detection {
                id: 300,
                range_m: 2.0,
                bearing_rad: -0.5,
                yaw_rad: -2.5,
                sigma_range_m: 0.0,
                sigma_bearing_rad: 0.0,
                sigma_yaw_rad: 0.0,
            },
        ],
    }
}

fn landmark_map_state() -> LandmarkMapState {
    LandmarkMapState {
        header: Header::new(3, 2_000_000_000),
        slam: true,
        counts: DetectionCounts { used: 120, rejected: 2, unknown: 1, too_late: 0 },
        landmarks: vec![
            MapLandmark {
                id: 7,
                x_m: 1.5,
                y_m: -0.25,
                yaw_rad: std::f64::consts::PI,
                covariance: [0.0004, -0.0001, 0.0009],
                detections: 100,
            },
            MapLandmark {
                id: 300,
                x_m: 0.0,
                y_m: 2.0,
                yaw_rad: -1.5,
                covariance: [0.0; 3],
                detections: 20,
            },
        ],
    }
}

#[test]
fn every_decode_error_kind() {
    let ok = encode(&twist_cmd());
    assert_eq!(decode::<TwistCmd>(&[]), Err(DecodeError::Empty { ty: "omni.TwistCmd" }));

    let mut v9 = ok.clone();
    v9[0] = 9;
    let err = decode::<TwistCmd>(&v9).unwrap_err();
    assert_eq!(err, DecodeError::UnknownVersion { ty: "omni.TwistCmd", got: 9, expected: 1 });
    assert!(err.to_string().contains("version 9") && err.to_string().contains("version 1"));

    assert!(matches!(decode::<TwistCmd>(&ok[..ok.len() - 1]), Err(DecodeError::Truncated { .. })));

    let mut long = ok.clone();
    long.extend_from_slice(&[0, 0]);
    assert_eq!(
        decode::<TwistCmd>(&long),
        Err(DecodeError::TrailingBytes { ty: "omni.TwistCmd", extra: 2 })
    );

    // An EStop whose reason claims 2^32 bytes: refused before any allocation.
    let mut huge = vec![EStop::VERSION, 0, 0];
    huge.extend_from_slice(&[0xfc, 0xff, 0xff, 0xff, 0xff]);
    assert_eq!(decode::<EStop>(&huge), Err(DecodeError::OverLimit { ty: "omni.EStop" }));

    // GoalState tag 7 does not exist.
    let mut status = encode(&GoalStatus {
        header: Header::default(),
        id: 0,
        state: GoalState::Active,
        hold: None,
        distance: 0.0,
        heading_error: 0.0,
    });
    status[4] = 7;
    assert!(matches!(decode::<GoalStatus>(&status), Err(DecodeError::Malformed { .. })));

    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut t = twist_cmd();
        t.twist.wz = bad;
        let err = decode::<TwistCmd>(&encode(&t)).unwrap_err();
        assert!(matches!(err, DecodeError::Invalid { .. }), "{err}");
        assert!(err.to_string().contains("TwistCmd.twist.wz"), "{err}");
    }
    let mut g = Goal {
        header: Header::default(),
        id: 1,
        pose: Pose2::new(f64::NAN, 0.0, 0.0),
        tolerance: Tolerance { xy_m: 0.01, theta_rad: 0.01 },
        last: false,
    };
    assert!(matches!(decode::<Goal>(&encode(&g)), Err(DecodeError::Invalid { .. })));
    g.pose.x = 0.0;
    g.tolerance.xy_m = 0.0;
    assert!(matches!(decode::<Goal>(&encode(&g)), Err(DecodeError::Invalid { .. })));
    let mut p = PoseEstimate {
        header: Header::default(),
        pose: Pose2::default(),
        twist: Twist2::ZERO,
        gaps: 0,
        last_gap_s: 0.0,
        covariance: [0.0; 6],
        through: Some(WheelMark { seq: 1, omega: [0.0; 4], angle_rad: [0.0, f64::NAN, 0.0, 0.0] }),
    };
    assert!(matches!(decode::<PoseEstimate>(&encode(&p)), Err(DecodeError::Invalid { .. })));
    p.through = None;
    p.pose.theta = f64::INFINITY;
    assert!(matches!(decode::<PoseEstimate>(&encode(&p)), Err(DecodeError::Invalid { .. })));
}

#[test]
fn encodings_name_type_and_version() {
    assert_eq!(TwistCmd::ENCODING, "application/x-omni-bincode;omni.TwistCmd/1");
    assert_eq!(parse_encoding(TwistCmd::ENCODING), Some(("omni.TwistCmd", 1)));
    assert_eq!(parse_encoding("text/plain"), None);
    let err = check_encoding::<TwistCmd>(PoseEstimate::ENCODING).unwrap_err().to_string();
    assert!(err.contains("omni.TwistCmd/1") && err.contains("omni.PoseEstimate/3"), "{err}");
    assert!(check_encoding::<TwistCmd>(TwistCmd::ENCODING).is_ok());
}

#[test]
fn any_message_decodes_by_encoding() {
    let bytes = encode(&twist_cmd());
    let any = AnyMessage::decode(TwistCmd::ENCODING, &bytes).unwrap();
    assert_eq!(any, AnyMessage::TwistCmd(twist_cmd()));
    assert_eq!(any.type_name(), "omni.TwistCmd");
    assert!(AnyMessage::decode("application/x-omni-bincode;omni.Nope/1", &bytes).is_err());
    assert!(AnyMessage::decode(PoseEstimate::ENCODING, &bytes).is_err());
}

#[test]
fn each_type_has_its_own_topic() {
    let topics = [
        Goal::TOPIC,
        GoalStatus::TOPIC,
        TwistCmd::TOPIC,
        EStop::TOPIC,
        EStopRelease::TOPIC,
        WheelDutyCmd::TOPIC,
        WheelState::TOPIC,
        BridgeStatus::TOPIC,
        PoseEstimate::TOPIC,
        LandmarkDetections::TOPIC,
        LandmarkMapState::TOPIC,
        ParamChange::TOPIC,
    ];
    assert_eq!(TwistCmd::TOPIC.as_str(), "cmd/twist");
    assert_eq!(LandmarkDetections::TOPIC.as_str(), "sense/landmarks");
    assert_eq!(LandmarkMapState::TOPIC.as_str(), "state/map");
    assert_eq!(ParamChange::TOPIC.as_str(), "log/param");
    assert_eq!(topics.len(), omni_protocol::codec::TYPE_NAMES.len());
    let mut unique = topics.to_vec();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), topics.len());
}

/// The hex dump under `<!-- dump:NAME -->` in WIRE.md, as bytes.
fn wire_dump(name: &str) -> Vec<u8> {
    let doc = include_str!("../WIRE.md");
    let marker = format!("<!-- dump:{name} -->");
    let start = doc.find(&marker).unwrap_or_else(|| panic!("WIRE.md has no {marker}"));
    let block = &doc[start..];
    let open = block.find("```text").expect("dump fence") + "```text".len();
    let close = open + block[open..].find("```").expect("closing fence");
    block[open..close]
        .lines()
        .filter_map(|line| line.split('|').next())
        .flat_map(|hex| hex.split_whitespace().map(str::to_owned).collect::<Vec<_>>())
        .map(|b| u8::from_str_radix(&b, 16).unwrap_or_else(|_| panic!("bad hex byte {b:?}")))
        .collect()
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect::<Vec<_>>().join(" ")
}

#[test]
fn wire_md_twist_cmd_dump_is_exact() {
    let bytes = encode(&twist_cmd());
    assert_eq!(hex(&wire_dump("TwistCmd")), hex(&bytes));
}

#[test]
fn wire_md_wheel_state_dump_is_exact() {
    let bytes = encode(&wheel_state());
    assert_eq!(hex(&wire_dump("WheelState")), hex(&bytes));
}

#[test]
fn wire_md_pose_estimate_dump_is_exact() {
    let bytes = encode(&pose_estimate());
    assert_eq!(hex(&wire_dump("PoseEstimate")), hex(&bytes));
}

#[test]
fn wire_md_landmark_detections_dump_is_exact() {
    let bytes = encode(&landmark_detections());
    assert_eq!(hex(&wire_dump("LandmarkDetections")), hex(&bytes));
    assert_eq!(
        LandmarkDetections::ENCODING,
        "application/x-omni-bincode;omni.LandmarkDetections/1"
    );
    let any = AnyMessage::decode(LandmarkDetections::ENCODING, &bytes).unwrap();
    assert_eq!(any, AnyMessage::LandmarkDetections(landmark_detections()));
}

#[test]
fn bad_detections_are_refused_naming_the_field() {
    let refused = |f: &dyn Fn(&mut Detection), field: &str| {
        let mut m = landmark_detections();
        f(&mut m.detections[1]);
        let err = decode::<LandmarkDetections>(&encode(&m)).unwrap_err();
        assert!(matches!(err, DecodeError::Invalid { .. }), "{err}");
        assert!(err.to_string().contains(field), "{field}: {err}");
    };
    refused(&|d| d.range_m = 0.0, "detections.range_m");
    refused(&|d| d.range_m = -1.0, "detections.range_m");
    refused(&|d| d.range_m = f64::INFINITY, "detections.range_m");
    refused(&|d| d.bearing_rad = f64::NAN, "detections.bearing_rad");
    refused(&|d| d.yaw_rad = f64::NEG_INFINITY, "detections.yaw_rad");
    refused(&|d| d.sigma_range_m = -0.01, "detections.sigma_range_m");
    refused(&|d| d.sigma_bearing_rad = f64::NAN, "detections.sigma_bearing_rad");
    refused(&|d| d.sigma_yaw_rad = f64::INFINITY, "detections.sigma_yaw_rad");
}

#[test]
fn at_most_64_detections() {
    let one = landmark_detections().detections[0];
    let mut m = landmark_detections();
    m.detections = vec![one; MAX_DETECTIONS];
    let bytes = encode(&m);
    assert!(bytes.len() <= DECODE_LIMIT_BYTES, "{} bytes", bytes.len());
    assert_eq!(decode::<LandmarkDetections>(&bytes).unwrap(), m);
    // 64 detections with the largest ids: still within the decode limit.
    m.detections.iter_mut().for_each(|d| d.id = u32::MAX);
    m.header = Header::new(u64::MAX, u64::MAX);
    m.capture_stamp_ns = u64::MAX;
    assert_eq!(decode::<LandmarkDetections>(&encode(&m)).unwrap(), m);

    // One more: the check refuses it by name, and so does the decoder at the length prefix.
    m.detections.push(one);
    let err = omni_protocol::Message::validate(&m).unwrap_err().to_string();
    assert!(err.contains("detections (count, at most 64) = 65"), "{err}");
    let err = decode::<LandmarkDetections>(&encode(&m)).unwrap_err();
    assert!(matches!(err, DecodeError::Malformed { .. }), "{err}");
    assert!(err.to_string().contains("at most 64 detections"), "{err}");
    // A length prefix claiming 2^60 detections, with nothing behind it: refused at once.
    let mut huge = encode(&landmark_detections());
    huge.truncate(1 + 1 + 5 + 5);
    huge.push(0xfd);
    huge.extend_from_slice(&(1u64 << 60).to_le_bytes());
    let err = decode::<LandmarkDetections>(&huge).unwrap_err();
    assert!(err.to_string().contains("at most 64 detections"), "{err}");
}

#[test]
fn wire_md_landmark_map_state_dump_is_exact() {
    let bytes = encode(&landmark_map_state());
    assert_eq!(hex(&wire_dump("LandmarkMapState")), hex(&bytes));
    assert_eq!(LandmarkMapState::ENCODING, "application/x-omni-bincode;omni.LandmarkMapState/1");
    let any = AnyMessage::decode(LandmarkMapState::ENCODING, &bytes).unwrap();
    assert_eq!(any, AnyMessage::LandmarkMapState(landmark_map_state()));
}

fn param_change() -> ParamChange {
    ParamChange {
        header: Header::new(4, 1_000_000_000),
        ..ParamChange::new("controller", "controller.gains.k_rho", "1.5", "4.0")
    }
}

#[test]
fn wire_md_param_change_dump_is_exact() {
    let bytes = encode(&param_change());
    assert_eq!(hex(&wire_dump("ParamChange")), hex(&bytes));
    assert_eq!(ParamChange::ENCODING, "application/x-omni-bincode;omni.ParamChange/1");
    let any = AnyMessage::decode(ParamChange::ENCODING, &bytes).unwrap();
    assert_eq!(any, AnyMessage::ParamChange(param_change()));
}

#[test]
fn over_long_param_changes_are_refused_naming_the_field() {
    let mut m = param_change();
    m.previous = "9".repeat(PARAM_VALUE_MAX_BYTES + 1);
    let err = decode::<ParamChange>(&encode(&m)).unwrap_err();
    assert!(matches!(err, DecodeError::Invalid { .. }), "{err}");
    assert!(err.to_string().contains("ParamChange.previous (length) = 513"), "{err}");
    // A name claiming 2^32 bytes: refused at the length prefix, before any allocation.
    let mut huge = vec![ParamChange::VERSION, 0, 0, 0];
    huge.extend_from_slice(&[0xfc, 0xff, 0xff, 0xff, 0xff]);
    assert_eq!(
        decode::<ParamChange>(&huge),
        Err(DecodeError::OverLimit { ty: "omni.ParamChange" })
    );
}

#[test]
fn bad_map_landmarks_are_refused_naming_the_field() {
    let refused = |f: &dyn Fn(&mut MapLandmark), field: &str| {
        let mut m = landmark_map_state();
        f(&mut m.landmarks[1]);
        let err = decode::<LandmarkMapState>(&encode(&m)).unwrap_err();
        assert!(matches!(err, DecodeError::Invalid { .. }), "{err}");
        assert!(err.to_string().contains(field), "{field}: {err}");
    };
    refused(&|l| l.x_m = f64::NAN, "landmarks.x_m");
    refused(&|l| l.y_m = f64::INFINITY, "landmarks.y_m");
    refused(&|l| l.yaw_rad = f64::NEG_INFINITY, "landmarks.yaw_rad");
    refused(&|l| l.covariance[1] = f64::NAN, "landmarks.covariance");
    refused(&|l| l.covariance[0] = -1e-6, "landmarks.covariance xx");
    refused(&|l| l.covariance[2] = -1.0, "landmarks.covariance yy");
    // A negative cross term is a covariance like any other.
    let mut m = landmark_map_state();
    m.landmarks[1].covariance = [0.01, -0.005, 0.01];
    assert_eq!(decode::<LandmarkMapState>(&encode(&m)).unwrap(), m);
}

#[test]
fn at_most_64_landmarks() {
    let one = landmark_map_state().landmarks[0];
    let mut m = landmark_map_state();
    m.landmarks = vec![one; MAX_LANDMARKS];
    // The largest a map can be: every varint at its widest.
    m.landmarks.iter_mut().for_each(|l| {
        l.id = u32::MAX;
        l.detections = u32::MAX;
    });
    m.header = Header::new(u64::MAX, u64::MAX);
    m.counts = DetectionCounts { used: u64::MAX, rejected: u64::MAX, unknown: 0, too_late: 0 };
    let bytes = encode(&m);
    assert!(bytes.len() <= DECODE_LIMIT_BYTES, "{} bytes", bytes.len());
    assert_eq!(decode::<LandmarkMapState>(&bytes).unwrap(), m);

    // One more: the check refuses it by name, and so does the decoder at the length prefix.
    m.landmarks.push(one);
    let err = omni_protocol::Message::validate(&m).unwrap_err().to_string();
    assert!(err.contains("landmarks (count, at most 64) = 65"), "{err}");
    let err = decode::<LandmarkMapState>(&encode(&m)).unwrap_err();
    assert!(matches!(err, DecodeError::Malformed { .. }), "{err}");
    assert!(err.to_string().contains("at most 64 landmarks"), "{err}");
    // A length prefix claiming 2^60 landmarks, with nothing behind it: refused at once.
    let mut huge = encode(&landmark_map_state());
    // version, seq, stamp (fc + 4), slam, the four counts (one byte each): the length next.
    huge.truncate(1 + 1 + 5 + 1 + 4);
    huge.push(0xfd);
    huge.extend_from_slice(&(1u64 << 60).to_le_bytes());
    let err = decode::<LandmarkMapState>(&huge).unwrap_err();
    assert!(err.to_string().contains("at most 64 landmarks"), "{err}");
}

#[test]
fn older_pose_estimates_name_both_versions() {
    // What version-2 and version-1 estimators sent: no covariance and no `through` (the six
    // f64 and the `None` tag are the last 49 bytes), and no gap fields either.
    let p = PoseEstimate { through: None, ..pose_estimate() };
    for (version, cut) in [(2u8, 48 + 1), (1, 48 + 1 + 9)] {
        let mut old = encode(&p);
        old.truncate(old.len() - cut);
        old[0] = version;
        let err = decode::<PoseEstimate>(&old).unwrap_err();
        assert_eq!(
            err,
            DecodeError::UnknownVersion { ty: "omni.PoseEstimate", got: version, expected: 3 }
        );
        let text = err.to_string();
        assert!(
            text.contains(&format!("version {version}")) && text.contains("version 3"),
            "{err}"
        );
    }
    assert_eq!(PoseEstimate::ENCODING, "application/x-omni-bincode;omni.PoseEstimate/3");
    let mut p = pose_estimate();
    p.last_gap_s = f64::NAN;
    let err = decode::<PoseEstimate>(&encode(&p)).unwrap_err();
    assert!(err.to_string().contains("last_gap_s"), "{err}");
    let mut p = pose_estimate();
    p.covariance[4] = f64::NAN;
    let err = decode::<PoseEstimate>(&encode(&p)).unwrap_err();
    assert!(err.to_string().contains("covariance"), "{err}");
    let mut p = pose_estimate();
    p.through.as_mut().unwrap().omega[2] = f64::INFINITY;
    let err = decode::<PoseEstimate>(&encode(&p)).unwrap_err();
    assert!(err.to_string().contains("through.omega"), "{err}");
}

#[test]
fn the_largest_bridge_status_fits_the_decode_limit() {
    let long = "é".repeat(400);
    let status = BridgeStatus {
        header: Header::new(u64::MAX, u64::MAX),
        node: long.clone(),
        estop: Some(long.clone()),
        deadman: true,
        source: Some(long.clone()),
        link: LinkStatus::Retrying,
        link_error: Some(long.clone()),
        firmware: Some(long.clone()),
        updates_per_s: 1.0,
        refused: u64::MAX,
        last_refusal: Some(long),
    }
    .bounded();
    let bytes = encode(&status);
    assert!(bytes.len() <= DECODE_LIMIT_BYTES, "{} bytes", bytes.len());
    assert_eq!(decode::<BridgeStatus>(&bytes).unwrap(), status);
}

#[test]
fn the_largest_param_change_fits_the_decode_limit() {
    let long = "é".repeat(400);
    let change = ParamChange {
        header: Header::new(u64::MAX, u64::MAX),
        ..ParamChange::new(&long, &long, &long, &long)
    };
    let bytes = encode(&change);
    assert!(bytes.len() <= DECODE_LIMIT_BYTES, "{} bytes", bytes.len());
    assert_eq!(decode::<ParamChange>(&bytes).unwrap(), change);
}

#[test]
fn decode_limit_is_small() {
    const { assert!(DECODE_LIMIT_BYTES <= 4096) };
}

#[test]
fn wire_md_image_dump_is_exact() {
    let frame = omni_protocol::ImageFrame {
        header: omni_protocol::Header::new(3, 2000),
        capture_stamp_ns: 1500,
        width_px: 4,
        height_px: 2,
        format: omni_protocol::PixelFormat::Gray8,
        pixels: vec![0x00, 0x40, 0x80, 0xff, 0x10, 0x20, 0x30, 0x40],
    };
    assert_eq!(hex(&wire_dump("Image")), hex(&frame.encode()));
    assert_eq!(omni_protocol::ImageFrame::decode(&wire_dump("Image")), Ok(frame));
}

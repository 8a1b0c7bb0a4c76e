//! What the live tools (`topics`, `echo`, `hz`, `record`) share: naming keys on the command
//! line, taking raw samples off Zenoh, and printing them.

use std::fmt::Write as _;

use omni_protocol::codec::AnyMessage;
use omni_protocol::{RobotName, RobotScope};
use zenoh::key_expr::KeyExpr;

use crate::BadInput;

/// The key expression a command-line argument names under `scope`, checked against Zenoh's
/// syntax: the rules (short names, topics, absolute keys) are [`omni_protocol::keys::key_arg`],
/// shared by `echo`, `hz`, `record` and `replay --keys`.
pub fn key_expr(arg: &str, scope: RobotScope<'_>) -> Result<KeyExpr<'static>, BadInput> {
    let expr = omni_protocol::keys::key_arg(arg, scope).map_err(|e| BadInput(e.to_string()))?;
    KeyExpr::try_from(expr.clone()).map_err(|e| {
        BadInput(format!("{:?} -> {expr:?} is not a valid Zenoh key expression: {e}", arg.trim()))
    })
}

/// `--window S` of `omni topics` and `omni hz`: seconds, in (0, 3600].
pub fn check_window(window_s: f64) -> Result<(), BadInput> {
    if window_s.is_finite() && window_s > 0.0 && window_s <= 3600.0 {
        Ok(())
    } else {
        Err(BadInput(format!("--window {window_s}: must be between 0 and 3600 seconds")))
    }
}

/// The key expression a command-line argument names for `robot` (see [`key_expr`]).
pub fn resolve_key(arg: &str, robot: &RobotName) -> Result<String, BadInput> {
    Ok(key_expr(arg, RobotScope::One(robot))?.to_string())
}

/// One sample as the tools see it.
#[derive(Debug, Clone)]
pub struct RawSample {
    pub key: String,
    /// The Zenoh encoding as a string (`application/x-omni-bincode;omni.TwistCmd/1`).
    pub encoding: String,
    pub payload: Vec<u8>,
    /// Wall-clock receive time, ns since the Unix epoch.
    pub received_ns: u64,
}

impl RawSample {
    /// Copies what the tools need out of a Zenoh sample, stamping the receive time now.
    pub fn from_zenoh(sample: &zenoh::sample::Sample) -> RawSample {
        RawSample {
            received_ns: omni_runtime::clock::wall_ns(),
            key: sample.key_expr().as_str().to_owned(),
            encoding: sample.encoding().to_string(),
            payload: sample.payload().to_bytes().into_owned(),
        }
    }

    /// The same from the runtime's raw subscription.
    pub fn from_runtime(sample: &omni_runtime::RawSample<'_>) -> RawSample {
        RawSample::from_zenoh(sample.zenoh())
    }

    pub fn decode(&self) -> Result<AnyMessage, String> {
        AnyMessage::decode(&self.encoding, &self.payload).map_err(|e| e.to_string())
    }
}

/// Lowercase hex, at most `max_bytes` of it (then `...`).
pub fn hex(bytes: &[u8], max_bytes: usize) -> String {
    let mut s = String::with_capacity(bytes.len().min(max_bytes) * 2 + 3);
    for b in bytes.iter().take(max_bytes) {
        let _ = write!(s, "{b:02x}");
    }
    if bytes.len() > max_bytes {
        s.push_str("...");
    }
    s
}

/// `omni.PoseEstimate` -> `PoseEstimate`.
pub fn short_type(type_name: &str) -> &str {
    type_name.strip_prefix("omni.").unwrap_or(type_name)
}

/// One line for a person: the fields of the message in the order of the Rust type, angles
/// also in degrees.
pub fn human(msg: &AnyMessage) -> String {
    fn deg(rad: f64) -> String {
        format!("{rad:.4} ({:.1}°)", rad.to_degrees())
    }
    fn pose(p: &omni_protocol::Pose2) -> String {
        format!("x={:.4} y={:.4} theta={}", p.x, p.y, deg(p.theta))
    }
    fn twist(t: &omni_protocol::Twist2) -> String {
        format!("vx={:.4} vy={:.4} wz={:.4}", t.vx, t.vy, t.wz)
    }
    fn per_wheel<T: std::fmt::Display>(v: &[T; 4], f: impl Fn(&T) -> String) -> String {
        let parts: Vec<String> =
            omni_protocol::Wheel::ALL.iter().zip(v).map(|(w, x)| format!("{w} {}", f(x))).collect();
        format!("[{}]", parts.join(", "))
    }
    let seq = msg.header().seq;
    let body = match msg {
        AnyMessage::PoseEstimate(m) => format!("{} | {}", pose(&m.pose), twist(&m.twist)),
        AnyMessage::TwistCmd(m) => twist(&m.twist),
        AnyMessage::WheelState(m) => format!(
            "omega={} duty={} angle_rad={}",
            per_wheel(&m.omega, |w| format!("{w:.3}")),
            per_wheel(&m.duty, |d| d.to_string()),
            per_wheel(&m.angle_rad, |a| format!("{a:.3}"))
        ),
        AnyMessage::Goal(m) => format!(
            "id={} {} tolerance.xy_m={:.4} tolerance.theta_rad={:.4} last={}",
            m.id,
            pose(&m.pose),
            m.tolerance.xy_m,
            m.tolerance.theta_rad,
            m.last
        ),
        AnyMessage::GoalStatus(m) => format!(
            "id={} state={:?} hold={} distance={:.4} heading_error={}",
            m.id,
            m.state,
            m.hold.map_or_else(|| "none".to_owned(), |h| format!("{h:?}")),
            m.distance,
            deg(m.heading_error)
        ),
        AnyMessage::EStop(m) => format!("engage reason={:?}", m.reason),
        AnyMessage::EStopRelease(m) => format!("release reason={:?}", m.reason),
        AnyMessage::BridgeStatus(m) => format!(
            "node={} estop={} deadman={} source={} link={:?}{} firmware={} updates_per_s={:.1} \
             refused={}{}",
            m.node,
            m.estop.as_deref().map_or_else(|| "released".to_owned(), |r| format!("LATCHED({r:?})")),
            m.deadman,
            m.source.as_deref().unwrap_or("none"),
            m.link,
            m.link_error.as_deref().map_or_else(String::new, |e| format!(" link_error={e:?}")),
            m.firmware.as_deref().unwrap_or("unknown"),
            m.updates_per_s,
            m.refused,
            m.last_refusal.as_deref().map_or_else(String::new, |r| format!(" last_refusal={r:?}")),
        ),
        AnyMessage::WheelDutyCmd(m) => format!("wheel={} duty={}", m.wheel, m.duty),
        AnyMessage::LandmarkDetections(m) => {
            let seen: Vec<String> = m
                .detections
                .iter()
                .map(|d| {
                    format!("id {} range={:.3} bearing={}", d.id, d.range_m, deg(d.bearing_rad))
                })
                .collect();
            format!("capture_stamp_ns={} [{}]", m.capture_stamp_ns, seen.join(", "))
        }
        AnyMessage::LandmarkMapState(m) => {
            let marks: Vec<String> = m
                .landmarks
                .iter()
                .map(|l| {
                    // The larger of the two standard deviations along x and y: how well placed.
                    let sd = l.covariance[0].max(l.covariance[2]).sqrt();
                    format!(
                        "id {} x={:.3} y={:.3} yaw={} sd={sd:.3} seen={}",
                        l.id,
                        l.x_m,
                        l.y_m,
                        deg(l.yaw_rad),
                        l.detections
                    )
                })
                .collect();
            let c = m.counts;
            format!(
                "{} used={} rejected={} unknown={} too_late={} [{}]",
                if m.slam { "slam" } else { "known map" },
                c.used,
                c.rejected,
                c.unknown,
                c.too_late,
                marks.join(", ")
            )
        }
        // `controller.gains.k_rho = 1.5 (was 4.0)`: the values are JSON text, shown as they
        // are (a string with its quotes).
        AnyMessage::ParamChange(m) => {
            format!(
                "{} = {} (was {})",
                one_line(&m.name),
                one_line(&m.value),
                one_line(&m.previous)
            )
        }
    };
    format!("seq={seq} {body}")
}

/// `text` with its control characters escaped (`\n`, `\u{1b}`), so it cannot break the line.
fn one_line(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// One JSON line: `key`, `received_ns`, `type`, then the fields of the Rust type in order.
pub fn json_line(key: &str, received_ns: u64, msg: &AnyMessage) -> String {
    // Every omni type is a struct with fields, so its JSON is `{...}` with at least one field.
    let body = serde_json::to_string(msg).unwrap_or_else(|_| "{}".into());
    let fields = body.strip_prefix('{').unwrap_or("}");
    let sep = if fields == "}" { "" } else { "," };
    format!(
        "{{\"key\":{},\"received_ns\":{received_ns},\"type\":{}{sep}{fields}",
        serde_json::Value::from(key),
        serde_json::Value::from(msg.type_name()),
    )
}

/// One JSON line for a sample that did not decode: its bytes in hex and why.
pub fn json_undecodable(sample: &RawSample, reason: &str) -> String {
    serde_json::json!({
        "key": sample.key,
        "received_ns": sample.received_ns,
        "encoding": sample.encoding,
        "error": reason,
        "len": sample.payload.len(),
        "hex": hex(&sample.payload, usize::MAX),
    })
    .to_string()
}

/// Tells apart the publishers of one key by their header sequence numbers (each publisher
/// counts from 0 on its own), and counts the numbers skipped: lost samples.
///
/// A sample continues the stream whose last number is the largest one below its own; a
/// number no stream is below starts a new stream (a second publisher, or one restarted).
#[derive(Debug, Clone, Default)]
pub struct SeqStreams {
    last: Vec<u64>,
    lost: u64,
}

impl SeqStreams {
    pub fn push(&mut self, seq: u64) {
        match self.last.iter_mut().filter(|l| **l < seq).max_by_key(|l| **l) {
            Some(last) => {
                self.lost += seq - *last - 1;
                *last = seq;
            }
            None => self.last.push(seq),
        }
    }

    /// How many publishers this looks like.
    pub fn publishers(&self) -> usize {
        self.last.len()
    }

    /// Sequence numbers skipped within the streams.
    pub fn lost(&self) -> u64 {
        self.lost
    }
}

/// Opens a raw Zenoh session for a tool (no liveliness token: tools are not nodes).
pub async fn open_session(args: &omni_runtime::ZenohArgs) -> anyhow::Result<zenoh::Session> {
    omni_runtime::session::open(args).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_from_the_command_line() {
        let r = RobotName::new("rb5").unwrap();
        assert_eq!(resolve_key("pose", &r).unwrap(), "omni/rb5/state/pose");
        assert_eq!(resolve_key("state/wheels", &r).unwrap(), "omni/rb5/state/wheels");
        assert_eq!(resolve_key("**", &r).unwrap(), "omni/rb5/**");
        assert_eq!(resolve_key("omni/*/cmd/twist", &r).unwrap(), "omni/*/cmd/twist");
        assert_eq!(resolve_key("/demo/x", &r).unwrap(), "demo/x");
        let err = resolve_key("poze", &r).unwrap_err().0;
        assert!(err.contains("poze") && err.contains("pose"), "{err}");
        assert!(resolve_key("omni/a//b", &r).is_err());
    }

    #[test]
    fn seq_streams_count_publishers_and_gaps() {
        let mut s = SeqStreams::default();
        for seq in [0, 1, 2, 4, 5] {
            s.push(seq);
        }
        assert_eq!((s.publishers(), s.lost()), (1, 1));
        // A second publisher starting at 0 interleaved with the first at 6..
        for (a, b) in [(6, 0), (7, 1), (8, 2)] {
            s.push(a);
            s.push(b);
        }
        assert_eq!((s.publishers(), s.lost()), (2, 1));
    }

    #[test]
    fn json_lines_keep_the_fields_of_the_type() {
        use omni_protocol::{Header, Twist2, TwistCmd};
        let msg: AnyMessage =
            TwistCmd { header: Header::new(7, 9), twist: Twist2::new(0.5, -0.25, 1.0) }.into();
        let line = json_line("omni/r/cmd/twist", 42, &msg);
        assert_eq!(
            line,
            r#"{"key":"omni/r/cmd/twist","received_ns":42,"type":"omni.TwistCmd","header":{"seq":7,"stamp_ns":9},"twist":{"vx":0.5,"vy":-0.25,"wz":1.0}}"#
        );
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        assert_eq!(v["twist"]["vy"], -0.25);
        assert_eq!(human(&msg), "seq=7 vx=0.5000 vy=-0.2500 wz=1.0000");
        assert_eq!(hex(&[0, 255, 16], 2), "00ff...");
    }

    #[test]
    fn detections_read_as_ids_ranges_and_bearings() {
        use omni_protocol::{Detection, Header, LandmarkDetections};
        let d = Detection {
            id: 4,
            range_m: 1.25,
            bearing_rad: -0.5,
            yaw_rad: 3.0,
            sigma_range_m: 0.0,
            sigma_bearing_rad: 0.0,
            sigma_yaw_rad: 0.0,
        };
        let msg: AnyMessage = LandmarkDetections {
            header: Header::new(3, 9),
            capture_stamp_ns: 7,
            detections: vec![d, Detection { id: 5, ..d }],
        }
        .into();
        assert_eq!(
            human(&msg),
            "seq=3 capture_stamp_ns=7 [id 4 range=1.250 bearing=-0.5000 (-28.6°), \
             id 5 range=1.250 bearing=-0.5000 (-28.6°)]"
        );
    }

    #[test]
    fn a_map_reads_as_counts_then_landmarks() {
        use omni_protocol::{DetectionCounts, Header, LandmarkMapState, MapLandmark};
        let msg: AnyMessage = LandmarkMapState {
            header: Header::new(2, 9),
            slam: true,
            counts: DetectionCounts { used: 40, rejected: 2, unknown: 1, too_late: 0 },
            landmarks: vec![MapLandmark {
                id: 4,
                x_m: 1.5,
                y_m: -0.25,
                yaw_rad: std::f64::consts::PI,
                covariance: [0.0004, 0.0, 0.0001],
                detections: 38,
            }],
        }
        .into();
        assert_eq!(
            human(&msg),
            "seq=2 slam used=40 rejected=2 unknown=1 too_late=0 \
             [id 4 x=1.500 y=-0.250 yaw=3.1416 (180.0°) sd=0.020 seen=38]"
        );
    }

    #[test]
    fn a_param_change_reads_as_name_value_and_what_it_was() {
        use omni_protocol::{Header, ParamChange};
        let change = ParamChange::new("controller", "controller.gains.k_rho", "1.5", "4.0");
        let msg: AnyMessage = ParamChange { header: Header::new(4, 9), ..change }.into();
        assert_eq!(human(&msg), "seq=4 controller.gains.k_rho = 1.5 (was 4.0)");
        let msg: AnyMessage =
            ParamChange::new("motor-bridge", "bridge.mode", "\"boost\"\n", "\"normal\"").into();
        assert_eq!(human(&msg), r#"seq=0 bridge.mode = "boost"\n (was "normal")"#);
    }
}

//! `omni view`'s core: samples of the robot's keys in, what the Foxglove server should do out
//! (advertise a key's channel, log its JSON, drop a key gone silent, and the derived channels
//! the 3D panel understands without configuration). No I/O, no clock: the time comes in.

use std::collections::BTreeMap;

use foxglove::messages::{
    ArrowPrimitive, Color, CubePrimitive, CylinderPrimitive, FrameTransform, LinePrimitive, Point3,
    Pose, PoseInFrame, Quaternion, SceneEntity, SceneUpdate, Timestamp, Vector3,
};
use omni_bag::json::JsonSample;
use omni_mecanum::Geometry;
use omni_protocol::codec::AnyMessage;
use omni_protocol::{Pose2, Twist2};

/// The world frame every derived channel is in.
pub const WORLD: &str = "world";
/// The robot as the estimator has it.
pub const BASE_LINK: &str = "base_link";
/// The robot as the simulator has it (`sim/truth`).
pub const TRUTH_LINK: &str = "truth_link";

/// A trajectory point is kept when the robot has moved this far from the last one kept.
const TRAJECTORY_STEP_M: f64 = 0.01;
/// ... or turned this far.
const TRAJECTORY_STEP_RAD: f64 = 0.05;
/// Points kept per trajectory at most (the oldest half is thinned when full).
const TRAJECTORY_MAX: usize = 20_000;

/// What the server is to do.
#[derive(Debug, Clone, PartialEq)]
pub enum Out {
    /// A key seen for the first time (or again after going silent): its channel.
    Advertise { key: String, type_name: &'static str },
    /// A key's sample, as the recorder stores it (the same JSON and schema).
    Log { key: String, json: Vec<u8>, stamp_ns: u64 },
    /// A key silent for the forget time: its channel goes.
    Unadvertise { key: String },
    /// `world -> base_link` (or `-> truth_link`).
    Transform(FrameTransform),
    /// The robot, its trajectories, the waypoints, the goal and the landmarks.
    Scene(SceneUpdate),
    /// The current goal.
    Goal(PoseInFrame),
}

/// One trajectory, thinned as it grows.
#[derive(Debug, Clone, Default)]
struct Track {
    points: Vec<Pose2>,
}

impl Track {
    fn push(&mut self, p: Pose2) -> bool {
        let far = self.points.last().is_none_or(|l| {
            (l.x - p.x).hypot(l.y - p.y) >= TRAJECTORY_STEP_M
                || omni_mecanum::wrap_angle(l.theta - p.theta).abs() >= TRAJECTORY_STEP_RAD
        });
        if far {
            if self.points.len() >= TRAJECTORY_MAX {
                // Every other point of the older half: the shape stays, the memory is bounded.
                let half = self.points.len() / 2;
                let older: Vec<Pose2> = self.points[..half].iter().step_by(2).copied().collect();
                self.points.splice(..half, older);
            }
            self.points.push(p);
        }
        far
    }
}

#[derive(Debug, Clone)]
struct KeySeen {
    last_s: f64,
}

/// A landmark to draw: where it is and which way it faces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tag {
    pub id: u32,
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
}

/// The live view of one robot.
#[derive(Debug, Clone)]
pub struct ViewCore {
    geometry: Geometry,
    forget_after_s: f64,
    scene_every_s: f64,
    keys: BTreeMap<String, KeySeen>,
    estimate: Track,
    truth: Track,
    /// Goals by id, in the order first seen; the course's waypoints when given.
    waypoints: BTreeMap<u32, Pose2>,
    course: Vec<Pose2>,
    goal: Option<(u32, Pose2)>,
    tags: Vec<Tag>,
    scene_changed: bool,
    last_scene_s: Option<f64>,
    /// Only keys under this prefix (`omni/<robot>/`) feed the scene; every key is a channel.
    follow: String,
}

impl ViewCore {
    /// A key silent for `forget_after_s` is unadvertised; the scene is sent at most every
    /// `scene_every_s` (and only when it changed).
    pub fn new(geometry: Geometry, forget_after_s: f64, scene_every_s: f64) -> Self {
        Self {
            geometry,
            forget_after_s,
            scene_every_s,
            keys: BTreeMap::new(),
            estimate: Track::default(),
            truth: Track::default(),
            waypoints: BTreeMap::new(),
            course: Vec::new(),
            goal: None,
            tags: Vec::new(),
            scene_changed: true,
            last_scene_s: None,
            follow: String::new(),
        }
    }

    /// With every robot's keys as channels (`omni view --all`), the 3D scene still
    /// follows one robot: the keys under `prefix` (`omni/<robot>/`).
    pub fn following(mut self, prefix: &str) -> Self {
        self.follow = prefix.to_owned();
        self
    }

    /// The course's waypoints (`--course`), drawn from the start.
    pub fn with_course(mut self, waypoints: Vec<Pose2>) -> Self {
        self.course = waypoints;
        self
    }

    /// The map's landmarks (`--map`), until the estimator's `state/map` says otherwise.
    pub fn with_tags(mut self, tags: Vec<Tag>) -> Self {
        self.tags = tags;
        self
    }

    /// Keys with a channel now.
    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.keys.keys().map(String::as_str)
    }

    /// A sample of `key` at `now_s` (receive time), stamped `stamp_ns` (receive wall clock).
    pub fn on_sample(
        &mut self,
        key: &str,
        sample: &JsonSample,
        now_s: f64,
        stamp_ns: u64,
    ) -> Vec<Out> {
        let mut out = Vec::new();
        match self.keys.get_mut(key) {
            Some(seen) => seen.last_s = now_s,
            None => {
                self.keys.insert(key.to_owned(), KeySeen { last_s: now_s });
                out.push(Out::Advertise { key: key.to_owned(), type_name: sample.type_name });
            }
        }
        out.push(Out::Log { key: key.to_owned(), json: sample.json.clone(), stamp_ns });
        if !key.starts_with(&self.follow) {
            return out;
        }
        match &sample.message {
            AnyMessage::PoseEstimate(p) if key.ends_with("/state/pose") => {
                out.push(Out::Transform(transform(BASE_LINK, p.pose, stamp_ns)));
                self.scene_changed |= self.estimate.push(p.pose);
            }
            AnyMessage::PoseEstimate(p) if key.ends_with("/sim/truth") => {
                out.push(Out::Transform(transform(TRUTH_LINK, p.pose, stamp_ns)));
                self.scene_changed |= self.truth.push(p.pose);
            }
            AnyMessage::Goal(g) => {
                if self.goal.map(|(id, _)| id) != Some(g.id) {
                    self.scene_changed = true;
                }
                self.goal = Some((g.id, g.pose));
                self.waypoints.insert(g.id, g.pose);
                out.push(Out::Goal(PoseInFrame {
                    timestamp: Some(timestamp(stamp_ns)),
                    frame_id: WORLD.into(),
                    pose: Some(pose3(g.pose, 0.0)),
                }));
            }
            AnyMessage::LandmarkMapState(m) => {
                let tags: Vec<Tag> = m
                    .landmarks
                    .iter()
                    .map(|l| Tag { id: l.id, x_m: l.x_m, y_m: l.y_m, yaw_rad: l.yaw_rad })
                    .collect();
                if tags != self.tags {
                    self.tags = tags;
                    self.scene_changed = true;
                }
            }
            _ => {}
        }
        out.extend(self.scene_if_due(now_s, stamp_ns));
        out
    }

    /// The passing of time at `now_s`: silent keys are forgotten, a changed scene is sent.
    pub fn tick(&mut self, now_s: f64, stamp_ns: u64) -> Vec<Out> {
        let silent: Vec<String> = self
            .keys
            .iter()
            .filter(|(_, seen)| now_s - seen.last_s >= self.forget_after_s)
            .map(|(k, _)| k.clone())
            .collect();
        let mut out: Vec<Out> = silent
            .into_iter()
            .map(|key| {
                self.keys.remove(&key);
                Out::Unadvertise { key }
            })
            .collect();
        out.extend(self.scene_if_due(now_s, stamp_ns));
        out
    }

    fn scene_if_due(&mut self, now_s: f64, stamp_ns: u64) -> Option<Out> {
        let due = self.last_scene_s.is_none_or(|t| now_s - t >= self.scene_every_s);
        if !(due && self.scene_changed) {
            return None;
        }
        self.last_scene_s = Some(now_s);
        self.scene_changed = false;
        Some(Out::Scene(self.scene(stamp_ns)))
    }

    /// The whole scene, every entity replaced.
    pub fn scene(&self, stamp_ns: u64) -> SceneUpdate {
        let entity = |id: &str, frame: &str| SceneEntity {
            timestamp: Some(timestamp(stamp_ns)),
            frame_id: frame.into(),
            id: id.into(),
            frame_locked: true,
            ..Default::default()
        };
        let mut robot = entity("robot", BASE_LINK);
        let r = self.geometry.wheel_radius_m;
        // lx and ly are not apart in the seed's model; the RB5's wheelbase is a little longer
        // than its track.
        let (lx, ly) = (self.geometry.lx_plus_ly_m * 0.52, self.geometry.lx_plus_ly_m * 0.48);
        robot.cubes.push(CubePrimitive {
            pose: Some(pose3(Pose2::new(0.0, 0.0, 0.0), r + 0.02)),
            size: Some(Vector3 { x: 2.0 * lx + r, y: 2.0 * ly - 0.03, z: 0.04 }),
            color: Some(rgba(0.2, 0.45, 0.85, 0.9)),
        });
        // Which way is forward.
        robot.arrows.push(arrow(
            Pose2::new(0.0, 0.0, 0.0),
            r + 0.05,
            0.12,
            rgba(1.0, 1.0, 1.0, 1.0),
        ));
        for (x, y) in [(lx, ly), (lx, -ly), (-lx, ly), (-lx, -ly)] {
            // A cylinder's axis is its z: turned onto the wheel's axle (y).
            let s = std::f64::consts::FRAC_1_SQRT_2;
            robot.cylinders.push(CylinderPrimitive {
                pose: Some(Pose {
                    position: Some(Vector3 { x, y, z: r }),
                    orientation: Some(Quaternion { x: s, y: 0.0, z: 0.0, w: s }),
                }),
                size: Some(Vector3 { x: 2.0 * r, y: 2.0 * r, z: 0.025 }),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: Some(rgba(0.15, 0.15, 0.15, 1.0)),
            });
        }
        let mut entities = vec![robot];
        for (id, track, color) in [
            ("trajectory", &self.estimate, rgba(0.1, 0.8, 0.3, 1.0)),
            ("truth_trajectory", &self.truth, rgba(0.6, 0.6, 0.6, 1.0)),
        ] {
            let mut e = entity(id, WORLD);
            e.lines.push(LinePrimitive {
                r#type: foxglove::messages::line_primitive::Type::LineStrip as i32,
                pose: Some(pose3(Pose2::new(0.0, 0.0, 0.0), 0.0)),
                thickness: 0.01,
                scale_invariant: false,
                points: track.points.iter().map(|p| Point3 { x: p.x, y: p.y, z: 0.005 }).collect(),
                color: Some(color),
                ..Default::default()
            });
            entities.push(e);
        }
        let mut waypoints = entity("waypoints", WORLD);
        let goals: Vec<Pose2> = if self.course.is_empty() {
            self.waypoints.values().copied().collect()
        } else {
            self.course.clone()
        };
        for p in goals {
            waypoints.arrows.push(arrow(p, 0.01, 0.15, rgba(0.9, 0.9, 0.2, 0.8)));
        }
        entities.push(waypoints);
        let mut goal = entity("goal", WORLD);
        if let Some((_, p)) = self.goal {
            goal.arrows.push(arrow(p, 0.02, 0.3, rgba(1.0, 0.4, 0.0, 1.0)));
        }
        entities.push(goal);
        let mut tags = entity("landmarks", WORLD);
        for t in &self.tags {
            tags.cubes.push(CubePrimitive {
                pose: Some(pose3(Pose2::new(t.x_m, t.y_m, t.yaw_rad), 0.15)),
                size: Some(Vector3 { x: 0.01, y: 0.16, z: 0.16 }),
                color: Some(rgba(0.9, 0.9, 0.9, 1.0)),
            });
        }
        entities.push(tags);
        SceneUpdate { deletions: Vec::new(), entities }
    }
}

/// A twist a Foxglove client published, as JSON: `geometry_msgs/Twist`'s shape (what the
/// Teleop panel sends: `linear.x` forward, `linear.y` left, `angular.z` counter-clockwise), or
/// omni's own `{vx, vy, wz}`. Anything else is refused, saying why.
pub fn client_twist(json: &[u8]) -> Result<Twist2, String> {
    let v: serde_json::Value =
        serde_json::from_slice(json).map_err(|e| format!("not JSON: {e}"))?;
    let num = |v: &serde_json::Value, path: &str| -> Result<f64, String> {
        match v.pointer(path) {
            None | Some(serde_json::Value::Null) => Ok(0.0),
            Some(x) => x
                .as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| format!("{path}: {x} is not a finite number")),
        }
    };
    let twist = if v.get("linear").is_some() || v.get("angular").is_some() {
        Twist2 { vx: num(&v, "/linear/x")?, vy: num(&v, "/linear/y")?, wz: num(&v, "/angular/z")? }
    } else if v.get("vx").is_some() || v.get("vy").is_some() || v.get("wz").is_some() {
        Twist2 { vx: num(&v, "/vx")?, vy: num(&v, "/vy")?, wz: num(&v, "/wz")? }
    } else {
        return Err(format!(
            "{v}: not a twist (geometry_msgs/Twist's linear and angular, or vx, vy, wz)"
        ));
    };
    Ok(twist)
}

/// The reason a client gave (`{"reason": "..."}`), for the logs and `state/bridge`; anything
/// else is still a stop.
pub fn client_reason(payload: &[u8]) -> String {
    let given = serde_json::from_slice::<serde_json::Value>(payload).ok().and_then(|v| {
        v["reason"].as_str().map(|r| r.chars().filter(|c| !c.is_control()).take(80).collect())
    });
    format!("omni view: {}", given.unwrap_or_else(|| "a Foxglove client".to_owned()))
}

fn timestamp(stamp_ns: u64) -> Timestamp {
    Timestamp::new((stamp_ns / 1_000_000_000) as u32, (stamp_ns % 1_000_000_000) as u32)
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// A planar pose at height `z_m`.
fn pose3(p: Pose2, z_m: f64) -> Pose {
    let (s, c) = (p.theta / 2.0).sin_cos();
    Pose {
        position: Some(Vector3 { x: p.x, y: p.y, z: z_m }),
        orientation: Some(Quaternion { x: 0.0, y: 0.0, z: s, w: c }),
    }
}

fn arrow(p: Pose2, z_m: f64, length_m: f64, color: Color) -> ArrowPrimitive {
    ArrowPrimitive {
        pose: Some(pose3(p, z_m)),
        shaft_length: length_m * 0.7,
        shaft_diameter: length_m * 0.1,
        head_length: length_m * 0.3,
        head_diameter: length_m * 0.25,
        color: Some(color),
    }
}

fn transform(child: &str, p: Pose2, stamp_ns: u64) -> FrameTransform {
    let pose = pose3(p, 0.0);
    FrameTransform {
        timestamp: Some(timestamp(stamp_ns)),
        parent_frame_id: WORLD.into(),
        child_frame_id: child.into(),
        translation: pose.position,
        rotation: pose.orientation,
    }
}

/// What a client's channel is to the view.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClientKind {
    /// A topic ending in `estop`: any message engages the e-stop.
    EStop,
    /// A topic ending in `estop_release`: releases it (the dashboard asks first).
    Release,
    /// By schema (`geometry_msgs/Twist`, `geometry_msgs/msg/Twist`) or by topic (`cmd_vel`,
    /// `.../teleop`): the `teleop` source.
    Twist,
    Other,
}

/// The kind of the client channel `topic` of schema `schema_name`.
pub fn client_kind(topic: &str, schema_name: &str) -> ClientKind {
    if topic.ends_with("estop") {
        ClientKind::EStop
    } else if topic.ends_with("estop_release") {
        ClientKind::Release
    } else if schema_name.ends_with("Twist")
        || topic.ends_with("cmd_vel")
        || topic.ends_with("teleop")
    {
        ClientKind::Twist
    } else {
        ClientKind::Other
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use omni_protocol::codec::Message as _;
    use omni_protocol::{Goal, Header, PoseEstimate, Tolerance};

    fn pose_sample(x: f64) -> JsonSample {
        let msg = PoseEstimate::new(Pose2::new(x, 0.0, 0.0), Twist2::default());
        let wire = omni_protocol::encode(&msg);
        omni_bag::json::sample_to_json(PoseEstimate::ENCODING, &wire).unwrap()
    }

    #[test]
    fn a_key_is_advertised_once_logged_always_and_forgotten_when_silent() {
        let mut view = ViewCore::new(Geometry::SEED, 10.0, 0.2);
        let key = "omni/r/state/pose";
        let first = view.on_sample(key, &pose_sample(0.0), 0.0, 1);
        assert_eq!(first[0], Out::Advertise { key: key.into(), type_name: "omni.PoseEstimate" });
        assert!(matches!(&first[1], Out::Log { key: k, .. } if k == key));
        assert!(matches!(&first[2], Out::Transform(t) if t.child_frame_id == BASE_LINK));
        assert!(first.iter().any(|o| matches!(o, Out::Scene(_))), "the first scene at once");
        let again = view.on_sample(key, &pose_sample(0.1), 0.1, 2);
        assert!(!again.iter().any(|o| matches!(o, Out::Advertise { .. })));
        assert!(!again.iter().any(|o| matches!(o, Out::Scene(_))), "not within 0.2 s");
        assert!(view.tick(5.0, 3).iter().all(|o| matches!(o, Out::Scene(_))));
        assert_eq!(view.tick(10.1, 4), vec![Out::Unadvertise { key: key.into() }]);
        assert_eq!(view.keys().count(), 0);
        let back = view.on_sample(key, &pose_sample(0.2), 11.0, 5);
        assert!(matches!(&back[0], Out::Advertise { .. }), "advertised again when it comes back");
    }

    #[test]
    fn other_robots_are_channels_but_the_scene_follows_one() {
        let mut view = ViewCore::new(Geometry::SEED, 10.0, 0.2).following("omni/robot1/");
        let other = view.on_sample("omni/robot2/state/pose", &pose_sample(1.0), 0.0, 1);
        assert!(matches!(&other[0], Out::Advertise { key, .. } if key == "omni/robot2/state/pose"));
        assert_eq!(other.len(), 2, "advertised and logged, no transform: {other:?}");
        let own = view.on_sample("omni/robot1/state/pose", &pose_sample(0.5), 0.1, 2);
        assert!(
            own.iter().any(|o| matches!(o, Out::Transform(t) if t.child_frame_id == BASE_LINK))
        );
    }

    #[test]
    fn the_scene_has_the_robot_its_trajectory_the_goal_and_the_landmarks() {
        let tags = vec![Tag { id: 2, x_m: 2.0, y_m: 0.0, yaw_rad: std::f64::consts::PI }];
        let mut view = ViewCore::new(Geometry::SEED, 10.0, 0.0).with_tags(tags);
        for i in 0..5 {
            view.on_sample("omni/r/state/pose", &pose_sample(f64::from(i) * 0.1), 0.0, 1);
        }
        let goal = Goal {
            header: Header::default(),
            id: 1,
            pose: Pose2::new(1.0, 0.0, 0.0),
            tolerance: Tolerance { xy_m: 0.05, theta_rad: 0.1 },
            last: false,
        };
        let wire = omni_protocol::encode(&goal);
        let sample = omni_bag::json::sample_to_json(Goal::ENCODING, &wire).unwrap();
        let out = view.on_sample("omni/r/plan/goal", &sample, 1.0, 2);
        assert!(out.iter().any(|o| matches!(o, Out::Goal(p) if p.frame_id == WORLD)));
        let scene = view.scene(3);
        let e = |id: &str| scene.entities.iter().find(|e| e.id == id).unwrap();
        assert_eq!(e("robot").cylinders.len(), 4, "four wheels");
        assert_eq!(e("trajectory").lines[0].points.len(), 5);
        assert_eq!(e("goal").arrows.len(), 1);
        assert_eq!(e("waypoints").arrows.len(), 1);
        assert_eq!(e("landmarks").cubes.len(), 1);
    }

    #[test]
    fn a_clients_channels_are_sorted_by_topic_and_schema() {
        assert_eq!(client_kind("/cmd_vel", ""), ClientKind::Twist);
        assert_eq!(client_kind("/x", "geometry_msgs/msg/Twist"), ClientKind::Twist);
        assert_eq!(client_kind("/omni/teleop", "json"), ClientKind::Twist);
        assert_eq!(client_kind("/omni/estop", ""), ClientKind::EStop);
        assert_eq!(client_kind("/omni/estop_release", ""), ClientKind::Release);
        // An e-stop topic stops, whatever its schema says.
        assert_eq!(client_kind("/estop", "geometry_msgs/Twist"), ClientKind::EStop);
        assert_eq!(client_kind("/chatter", "std_msgs/String"), ClientKind::Other);
    }

    #[test]
    fn client_twists_in_either_shape_and_what_is_refused() {
        let t =
            client_twist(br#"{"linear":{"x":0.2,"y":-0.1,"z":0},"angular":{"x":0,"y":0,"z":0.5}}"#);
        assert_eq!(t.unwrap(), Twist2 { vx: 0.2, vy: -0.1, wz: 0.5 });
        assert_eq!(client_twist(br#"{"vx":0.1}"#).unwrap(), Twist2 { vx: 0.1, vy: 0.0, wz: 0.0 });
        assert!(client_twist(b"nope").unwrap_err().starts_with("not JSON"));
        let e = client_twist(br#"{"linear":{"x":"fast"}}"#).unwrap_err();
        assert!(e.contains("/linear/x") && e.contains("not a finite number"), "{e}");
        assert!(client_twist(br#"{"speed":1}"#).unwrap_err().contains("not a twist"));
    }
}

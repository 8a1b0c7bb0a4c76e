//! `omni view`: the live robot in Foxglove over WebSocket (`foxglove.sdk.v1`), through the
//! `foxglove` crate's server. Every key of `omni/<robot>/**` that carries an omni type is a
//! channel with the JSON and JSON Schema `omni record` writes (`omni_bag`'s conversion, one
//! implementation), advertised when the key is first seen and unadvertised when it has been
//! silent for `--forget-after`. Derived channels in Foxglove's own schemas make the 3D panel
//! work with no configuration ([`core`]): `/omni/tf` (`world -> base_link` from `state/pose`,
//! `-> truth_link` from `sim/truth`), `/omni/scene` (the robot, its trajectory, the waypoints,
//! the goal, the landmarks) and `/omni/goal`.
//!
//! A client may publish (Foxglove's Teleop panel): a twist (`geometry_msgs/Twist`'s JSON) enters
//! the command path as the `teleop` source, so the bridge's arbitration and its deadman apply
//! as to `omni teleop`; a message on a topic ending in `estop` engages the e-stop, one ending
//! in `estop_release` releases it (the dashboard asks first). A twist that cannot be
//! understood is a zero. The dashboard ([`http`]) is a page served beside the WebSocket. `omni view` is a Zenoh client like every tool (its user,
//! on the secured router: `operator` to steer, anyone to watch and stop).

pub mod core;
pub mod http;
pub mod params;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context as _, Result};
use foxglove::messages::{FrameTransform, PoseInFrame, SceneUpdate};
use foxglove::websocket::{Capability, Client, ClientChannel, ServerListener};
use foxglove::{Channel, ChannelBuilder, PartialMetadata, RawChannel, Schema, WebSocketServer};
use omni_protocol::{
    EStop, EStopRelease, Header, ParamChange, SourceName, Topic, Twist2, TwistCmd,
};
use omni_runtime::clock::wall_ns;
use omni_runtime::{CommonArgs, Node, RateLimit};
use tokio::sync::mpsc;
use tracing::{info, warn};

use self::core::{ClientKind, Out, Tag, ViewCore, client_kind, client_reason, client_twist};
use crate::{BadInput, configs};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The address the WebSocket server listens on (0.0.0.0: every interface).
    #[arg(long, default_value = "127.0.0.1")]
    pub bind: String,
    /// Its port (Foxglove's default; 0: any free one, printed).
    #[arg(long, default_value_t = 8765)]
    pub port: u16,
    /// The dashboard's port: a page in the browser, served on --bind (0: any free one,
    /// printed).
    #[arg(long, default_value_t = 8080)]
    pub http_port: u16,
    /// The landmark map, drawn until the estimator's `state/map` comes.
    #[arg(long, value_name = "FILE")]
    pub map: Option<PathBuf>,
    /// The course, its waypoints drawn from the start (otherwise the goals as they come).
    #[arg(long, value_name = "FILE")]
    pub course: Option<PathBuf>,
    /// The robot's geometry, for its footprint [default: the built-in configs/robot.toml].
    #[arg(long, value_name = "FILE")]
    pub robot_config: Option<PathBuf>,
    /// A key silent this long, seconds, is unadvertised (it comes back with its next sample).
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub forget_after: f64,
    /// Every robot's keys as channels (`omni demo --robots N`), not only --robot's; the 3D
    /// scene, teleop, the e-stop and the parameters stay --robot's.
    #[arg(long)]
    pub all: bool,
    #[command(flatten)]
    pub common: CommonArgs,
}

/// The command source a client's twists are.
const TELEOP: &str = "teleop";
/// How often silent keys are looked for and the scene is sent (when it changed).
const TICK: Duration = Duration::from_millis(200);
/// Samples waiting for the view's loop at most; more are dropped (counted).
const BACKLOG: usize = 1024;

/// What a Foxglove client did.
#[derive(Debug)]
enum ClientEvent {
    Twist {
        topic: String,
        twist: Result<Twist2, String>,
    },
    EStop {
        topic: String,
        reason: String,
    },
    /// Deliberate: the dashboard asks for a confirmation first; the bridge acknowledges.
    Release {
        topic: String,
        reason: String,
    },
    /// A client channel gone, or its client: its twists stop now, not at the deadman.
    Gone {
        topic: String,
    },
    Unknown {
        topic: String,
        schema: String,
    },
}

struct Listener {
    events: mpsc::UnboundedSender<ClientEvent>,
}

fn kind(channel: &ClientChannel) -> ClientKind {
    client_kind(&channel.topic, &channel.schema_name)
}

impl ServerListener for Listener {
    fn on_message_data(&self, _client: Client, channel: &ClientChannel, payload: &[u8]) {
        let topic = channel.topic.clone();
        let event = match kind(channel) {
            ClientKind::EStop => ClientEvent::EStop { topic, reason: client_reason(payload) },
            ClientKind::Release => ClientEvent::Release { topic, reason: client_reason(payload) },
            ClientKind::Twist => ClientEvent::Twist { topic, twist: client_twist(payload) },
            ClientKind::Other => {
                ClientEvent::Unknown { topic, schema: channel.schema_name.clone() }
            }
        };
        let _ = self.events.send(event);
    }

    fn on_client_unadvertise(&self, _client: Client, channel: &ClientChannel) {
        if kind(channel) == ClientKind::Twist {
            let _ = self.events.send(ClientEvent::Gone { topic: channel.topic.clone() });
        }
    }
}

pub fn run(args: Args) -> Result<()> {
    omni_runtime::logging::init();
    if !(args.forget_after.is_finite() && args.forget_after > 0.0) {
        return Err(BadInput(format!(
            "--forget-after {}: must be a positive number of seconds",
            args.forget_after
        ))
        .into());
    }
    let robot = configs::robot(args.robot_config.as_deref())?;
    let follow = format!("{}/{}/", omni_protocol::keys::PREFIX, args.common.robot);
    let mut view =
        ViewCore::new(robot.geometry, args.forget_after, TICK.as_secs_f64()).following(&follow);
    if let Some(path) = &args.map {
        let map: omni_landmarks::LandmarkMap = omni_mecanum::config::load(path)?;
        let tags =
            map.landmarks().map(|l| Tag { id: l.id, x_m: l.x_m, y_m: l.y_m, yaw_rad: l.yaw_rad });
        view = view.with_tags(tags.collect());
    }
    if let Some(path) = &args.course {
        let course: omni_planner::Course = omni_mecanum::config::load(path)?;
        let scaled = |p: omni_protocol::Pose2| {
            omni_protocol::Pose2::new(p.x * course.scale, p.y * course.scale, p.theta)
        };
        view = view.with_course(course.waypoints.iter().map(|w| scaled(w.pose)).collect());
    }
    omni_runtime::block_on(async move {
        let node = Node::start("view", &args.common).await?;
        let result = shell(&node, &args, view).await;
        node.close("done").await;
        result
    })?
}

async fn shell(node: &Node, args: &Args, mut view: ViewCore) -> Result<()> {
    let (events_tx, mut events) = mpsc::unbounded_channel();
    let server = WebSocketServer::new()
        .name(format!("omni view: {}", node.robot()))
        .bind(args.bind.clone(), args.port)
        .capabilities([Capability::ClientPublish])
        .supported_encodings(["json"])
        .listener(Arc::new(Listener { events: events_tx }))
        .parameter_handler(Arc::new(params::Parameters {
            session: node.session().clone(),
            robot: node.robot().to_string(),
            runtime: tokio::runtime::Handle::current(),
        }))
        .start()
        .await
        .map_err(|e| BadInput(format!("--bind {} --port {}: {e}", args.bind, args.port)))?;
    let port = server.port();
    let pages =
        tokio::net::TcpListener::bind((args.bind.as_str(), args.http_port)).await.map_err(|e| {
            BadInput(format!("--bind {} --http-port {}: {e}", args.bind, args.http_port))
        })?;
    let http_port = pages.local_addr()?.port();
    let _pages = tokio::spawn(http::serve(pages, http::page(port)));
    // The lines a user (and a test) looks for.
    println!("omni view: Foxglove WebSocket on ws://{}:{port} (robot {})", args.bind, node.robot());
    println!("omni view: dashboard on http://{}:{http_port}/", args.bind);
    let twists = node.source_publisher::<TwistCmd>(&SourceName::new(TELEOP)?).await?;
    let estop = node.publisher::<EStop>().await?;
    let release = node.publisher::<EStopRelease>().await?;
    let transforms = Channel::<FrameTransform>::new("/omni/tf");
    let scenes = Channel::<SceneUpdate>::new("/omni/scene");
    let goals = Channel::<PoseInFrame>::new("/omni/goal");

    let (samples_tx, mut samples) = mpsc::channel::<(String, String, Vec<u8>, Instant)>(BACKLOG);
    let dropped = Arc::new(AtomicU64::new(0));
    let key = if args.all {
        format!("{}/**", omni_protocol::keys::PREFIX)
    } else {
        node.robot().all_keys()
    };
    let _subscription = {
        let dropped = dropped.clone();
        node.subscribe_raw(&key, move |sample| {
            // No omni message is this big (camera frames are): not copied, and said once by
            // the loop, which finds the empty payload undecodable.
            let payload = sample.payload();
            let payload = if payload.len() > omni_protocol::codec::DECODE_LIMIT_BYTES {
                Vec::new()
            } else {
                payload.into_owned()
            };
            let entry =
                (sample.key().to_owned(), sample.encoding().to_string(), payload, sample.received);
            if samples_tx.try_send(entry).is_err() {
                dropped.fetch_add(1, Ordering::Relaxed);
            }
        })
        .await?
    };
    info!("watching {key}");
    let change_key = node.robot().key(Topic::LogParam).to_string();
    let started = Instant::now();
    let mut channels: BTreeMap<String, Arc<RawChannel>> = BTreeMap::new();
    let mut tick = tokio::time::interval(TICK);
    let refused = RateLimit::new(Duration::from_secs(2));
    let mut not_omni: BTreeMap<String, String> = BTreeMap::new();
    let shutdown = omni_runtime::shutdown_signal();
    tokio::pin!(shutdown);
    let outcome: Result<()> = loop {
        let outs = tokio::select! {
            _ = &mut shutdown => break Ok(()),
            Some((key, encoding, payload, received)) = samples.recv() => {
                let now_s = received.saturating_duration_since(started).as_secs_f64();
                // A parameter changed (by anyone): every client's Parameters panel follows.
                if key == change_key
                    && let Some(p) = omni_protocol::decode::<ParamChange>(&payload)
                        .ok()
                        .as_ref()
                        .and_then(params::change_to_parameter)
                {
                    server.publish_parameter_values(vec![p]);
                }
                match omni_bag::json::sample_to_json(&encoding, &payload) {
                    Ok(sample) => view.on_sample(&key, &sample, now_s, wall_ns()),
                    Err(e) => {
                        // Camera frames and foreign samples: no JSON channel, said once a key.
                        if not_omni.insert(key.clone(), e.to_string()).is_none() {
                            info!("{key}: not shown ({encoding}: {e})");
                        }
                        Vec::new()
                    }
                }
            }
            _ = tick.tick() => {
                view.tick(started.elapsed().as_secs_f64(), wall_ns())
            }
            Some(event) = events.recv() => {
                on_client(event, &twists, &estop, &release, &refused).await?;
                Vec::new()
            }
        };
        for out in outs {
            apply(out, &mut channels, &transforms, &scenes, &goals)?;
        }
    };
    let lost = dropped.load(Ordering::Relaxed);
    if lost > 0 {
        warn!(lost, "samples dropped: the view's loop fell behind");
    }
    server.stop().detach_all();
    outcome
}

/// Does what the core said.
fn apply(
    out: Out,
    channels: &mut BTreeMap<String, Arc<RawChannel>>,
    transforms: &Channel<FrameTransform>,
    scenes: &Channel<SceneUpdate>,
    goals: &Channel<PoseInFrame>,
) -> Result<()> {
    match out {
        Out::Advertise { key, type_name } => {
            let schema =
                omni_bag::json::json_schema_for(type_name).unwrap_or(serde_json::Value::Null);
            let channel = ChannelBuilder::new(&key)
                .message_encoding(omni_bag::JSON_ENCODING)
                .schema(Schema::new(
                    type_name,
                    omni_bag::SCHEMA_ENCODING,
                    schema.to_string().into_bytes(),
                ))
                .build_raw()
                .with_context(|| format!("the channel of {key}"))?;
            info!("{key}: advertised ({type_name})");
            channels.insert(key, channel);
        }
        Out::Log { key, json, stamp_ns } => {
            if let Some(channel) = channels.get(&key) {
                channel.log_with_meta(&json, PartialMetadata { log_time: Some(stamp_ns) });
            }
        }
        Out::Unadvertise { key } => {
            if let Some(channel) = channels.remove(&key) {
                info!("{key}: silent, unadvertised");
                channel.close();
            }
        }
        Out::Transform(t) => transforms.log(&t),
        Out::Scene(s) => scenes.log(&s),
        Out::Goal(g) => goals.log(&g),
    }
    Ok(())
}

async fn on_client(
    event: ClientEvent,
    twists: &omni_runtime::Publisher<TwistCmd>,
    estop: &omni_runtime::Publisher<EStop>,
    release: &omni_runtime::Publisher<EStopRelease>,
    refused: &RateLimit,
) -> Result<()> {
    let put = |twist: Twist2| twists.put(TwistCmd { header: Header::default(), twist });
    match event {
        ClientEvent::Twist { twist: Ok(twist), .. } => {
            put(twist).await?;
        }
        ClientEvent::Twist { topic, twist: Err(e) } => {
            // Input that cannot be understood stops the wheels.
            put(Twist2::default()).await?;
            if let Some(suppressed) = refused.check() {
                warn!(suppressed, "{topic}: a client's twist refused, zero sent: {e}");
            }
        }
        ClientEvent::Gone { topic } => {
            info!("{topic}: the client's twists stopped: zero sent");
            put(Twist2::default()).await?;
        }
        ClientEvent::EStop { topic, reason } => {
            warn!("{topic}: e-stop engaged by a client: {reason}");
            estop.put(EStop::new(Header::default(), &reason)).await?;
        }
        ClientEvent::Release { topic, reason } => {
            warn!(
                "{topic}: e-stop release asked by a client (the bridge acknowledges it): {reason}"
            );
            release.put(EStopRelease::new(Header::default(), &reason)).await?;
        }
        ClientEvent::Unknown { topic, schema } => {
            if let Some(suppressed) = refused.check() {
                warn!(
                    suppressed,
                    "{topic} ({schema}): not a twist or an e-stop: ignored (twists: \
                     geometry_msgs/Twist, or a topic ending in cmd_vel or teleop; e-stop: a \
                     topic ending in estop)"
                );
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped layout names only channels `omni view` serves, and fields they have.
    #[test]
    fn the_foxglove_layout_names_what_the_view_serves() {
        let layout: serde_json::Value =
            serde_json::from_str(include_str!("../../../../../configs/foxglove/omni.json"))
                .expect("configs/foxglove/omni.json is JSON");
        let panels = layout["configById"].as_object().unwrap();
        let mut paths: Vec<String> = Vec::new();
        for (id, config) in panels {
            if let Some(p) = config["topicPath"].as_str() {
                paths.push(p.to_owned());
            }
            for p in config["paths"].as_array().into_iter().flatten() {
                paths.push(p["value"].as_str().unwrap().to_owned());
            }
            if id.starts_with("Teleop!") {
                let topic = config["topic"].as_str().unwrap();
                let kind = client_kind(topic, "geometry_msgs/Twist");
                assert_eq!(kind, ClientKind::Twist, "{id}: the view takes its twists");
                assert!(config["publishRate"].as_f64().unwrap() >= 5.0, "{id}: above the deadman");
            }
            for topic in config["topics"].as_object().into_iter().flat_map(|t| t.keys()) {
                assert!(
                    ["/omni/scene", "/omni/goal", "/omni/tf"].contains(&topic.as_str()),
                    "{id}"
                );
            }
        }
        assert!(paths.len() >= 10, "{paths:?}");
        for path in paths {
            // `"omni/robot/<topic>".field[i]`: a key of the default robot, a field of its type.
            let rest = path.strip_prefix("\"omni/robot/").expect(&path);
            let (topic, field) = rest.split_once('"').expect(&path);
            use omni_protocol::Topic;
            let type_name = match Topic::parse(topic).expect(&path) {
                Topic::StateWheels => "omni.WheelState",
                Topic::StateBridge => "omni.BridgeStatus",
                Topic::PlanStatus => "omni.GoalStatus",
                Topic::StatePose | Topic::SimTruth => "omni.PoseEstimate",
                other => panic!("{path}: add {other}'s type here"),
            };
            let schema = omni_bag::json::json_schema_for(type_name).unwrap();
            if let Some(field) = field.strip_prefix('.') {
                let name = field.split(['[', '.']).next().unwrap();
                assert!(
                    schema["properties"][name].is_object(),
                    "{path}: {type_name} has no {name}"
                );
            }
        }
    }
}

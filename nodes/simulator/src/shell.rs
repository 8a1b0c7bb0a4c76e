//! The simulator's Zenoh shell: the plant on wall time at a fixed rate, obeying `cmd/**`
//! through the motor bridge's own intake (same decoding, sources, deadman, e-stop), publishing
//! `state/wheels` (what the bridge would, through an advanced publisher whose cache lets the
//! estimator recover what an outage lost), `state/bridge` and `sim/truth`. Like the bridge, it
//! keeps the newest `state/pose` and `state/map` ([`omni_runtime::Keeper`]) for an estimator
//! that restarts.
//!
//! Like the bridge, it slows to an idle rate while the wheels are stopped and no command is
//! being obeyed (a parked robot should cost next to nothing), and is back at full rate on the
//! first command.
//!
//! With a camera (a landmark map, `--map`), each tick also lets the camera look from the true
//! pose and publishes the frames whose latency has passed on `sense/landmarks`: the capture
//! stamp is the simulator's stamp clock at the tick the image was taken, the header's at the
//! publish. Parked, it still wakes for each image and each delivery.
//!
//! With the rendered camera (`--camera rendered`) it publishes the camera's frames on
//! `sense/image` instead, drawn from the true pose at each capture ([`Renderer`]); a tag
//! detector (`omni tags`) turns them into `sense/landmarks`.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Result;
use omni_mecanum::StatusPacer;
use omni_mecanum::params::ParamTable;
use omni_protocol::{
    BridgeStatus, Header, IMAGE_ENCODING, LandmarkDetections, LandmarkMapState, Pose2,
    PoseEstimate, Topic, WheelState,
};
use omni_runtime::{Node, RateLimit, RawPublisher};
use omni_tags::mailbox::Newest;

use crate::{FrameClock, PlantConfig, Renderer, SimulatorCore};

/// Refused commands are logged at most this often.
const WARN_EVERY: Duration = Duration::from_secs(2);

pub async fn run(
    node: &Node,
    core: SimulatorCore,
    rate_hz: f64,
    idle_rate_hz: f64,
    rendered: Option<(Renderer, FrameClock)>,
) -> Result<()> {
    let clock = *node.clock();
    // The rendered camera draws on a thread of its own (a frame takes milliseconds), handed
    // the newest capture: a slow frame delays no tick of the plant and never queues.
    let (mut frame_clock, captures, _painter) = match rendered {
        Some((renderer, frame_clock)) => {
            let key = node.robot().key(Topic::SenseImage).to_string();
            let frames = node.raw_publisher(&key, IMAGE_ENCODING.into()).await?;
            let captures: Arc<Newest<(Pose2, u64)>> = Arc::default();
            let painter = Painter::start(renderer, frames, captures.clone(), clock)?;
            (Some(frame_clock), Some(captures), Some(painter))
        }
        None => (None, None, None),
    };
    let detections = match core.camera() {
        Some(_) => Some(node.publisher::<LandmarkDetections>().await?),
        None => None,
    };
    let table = ParamTable::new(node.name(), *core.plant_config(), PlantConfig::read_only());
    let mut tunables = omni_runtime::params::serve(node, table).await?;
    let core = Arc::new(Mutex::new(core));
    let woken = Arc::new(tokio::sync::Notify::new());
    let prefix = format!("omni/{}/", node.robot());
    let _commands = {
        let (core, woken) = (core.clone(), woken.clone());
        let floods = RateLimit::new(WARN_EVERY);
        node.subscribe_raw(&format!("{prefix}cmd/**"), move |sample| {
            let topic = sample.key().strip_prefix(&prefix).unwrap_or_default();
            let encoding = sample.encoding().to_string();
            let now_s = clock.at_s(sample.received);
            let heard = lock(&core).on_sample(topic, &encoding, &sample.payload(), now_s);
            omni_runtime::log_limited(heard.log_line(), heard.floods(), &floods);
            woken.notify_one();
        })
        .await?
    };
    let wheels = node.advanced_publisher::<WheelState>().await?;
    let _last_pose = node.keeper::<PoseEstimate>().await?;
    let _last_map = node.keeper::<LandmarkMapState>().await?;
    let statuses = node.publisher::<BridgeStatus>().await?;
    let truth = node.publisher_on::<PoseEstimate>(Topic::SimTruth).await?;
    let mut status_pacer = StatusPacer::new(StatusPacer::PERIOD_S);
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let idle_period = Duration::from_secs_f64(1.0 / idle_rate_hz.min(rate_hz));
    let mut next = tokio::time::Instant::now();
    let mut last_s = clock.now_s();
    let mut idle = false;
    let shutdown = omni_runtime::shutdown_signal();
    tokio::pin!(shutdown);
    loop {
        let mut woke_early = false;
        tokio::select! {
            _ = &mut shutdown => return Ok(()),
            () = tokio::time::sleep_until(next) => {}
            // A command while parked: back to full rate at once if it moves the wheels.
            () = woken.notified(), if idle => woke_early = true,
            Some(config) = tunables.changed() => {
                lock(&core).set_plant_config(config);
                continue;
            }
        }
        let now_s = clock.now_s();
        // The wheel state and the truth are stamped with this instant, the one the plant is
        // advanced to, not with when they are sent: a stall before the send (a loaded machine,
        // a contended lock) must not shorten the stamp interval the angles are integrated
        // over. Under load that made an estimator take a step of 0.2 s of motion for an
        // impossible burst and re-baseline, losing it.
        let stamp_ns = clock.stamp_ns();
        let mut frames = Vec::new();
        let (step, status, parked, next_image_s) = {
            let mut core = lock(&core);
            if woke_early
                && core.gate().stopped_at(now_s)
                && !status_pacer.would_change(&core.status())
            {
                // A zero twist while parked changes nothing: keep the idle pace.
                continue;
            }
            // The real elapsed time, so the plant keeps pace with the wall clock; a stall (a
            // suspended process) is not replayed as one huge step.
            let elapsed_s = (now_s - last_s).clamp(0.0, 5.0 * idle_period.as_secs_f64());
            last_s = now_s;
            let step = core.advance(now_s, elapsed_s);
            let status = core.status();
            let status = status_pacer.due(&status, now_s).then_some(status);
            // Parked: every wheel told zero (no command, the deadman, an e-stop, or zero
            // twists) and the plant at rest (a lagging motor may still be spinning down).
            let parked =
                step.wheels.duty == [0; 4] && core.plant().omega().iter().all(|w| w.abs() < 1e-9);
            while let Some(frame) = core.look(now_s) {
                frames.push(frame);
            }
            let next_image_s = core.camera().and_then(|c| c.next_event_s());
            (step, status, parked, next_image_s)
        };
        if let (Some(frame_clock), Some(captures)) = (frame_clock.as_mut(), &captures)
            && frame_clock.tick(now_s)
        {
            captures.put((step.truth.pose, stamp_ns));
        }
        let next_image_s = match frame_clock.and_then(|c| c.next_s()) {
            Some(render_s) => Some(next_image_s.map_or(render_s, |s| s.min(render_s))),
            None => next_image_s,
        };
        wheels.put_stamped(step.wheels, stamp_ns).await?;
        truth.put_stamped(step.truth, stamp_ns).await?;
        if let Some(status) = status {
            statuses.put(status).await?;
        }
        if let Some(publisher) = &detections {
            for frame in frames {
                // The capture was at an earlier tick (or this one): back from this tick's stamp.
                let ago_ns = ((now_s - frame.capture_s).max(0.0) * 1e9).round() as u64;
                let msg = LandmarkDetections {
                    header: Header::default(),
                    capture_stamp_ns: stamp_ns.saturating_sub(ago_ns),
                    detections: frame.detections,
                };
                publisher.put(msg).await?;
            }
        }
        idle = parked;
        let mut wait = if idle {
            idle_period.min(Duration::from_secs_f64(StatusPacer::PERIOD_S))
        } else {
            period
        };
        if let Some(at_s) = next_image_s {
            wait = wait.min(Duration::from_secs_f64((at_s - clock.now_s()).max(0.0)));
        }
        next = tokio::time::Instant::now() + wait;
    }
}

/// The rendered camera's thread: renders each capture handed to it and publishes the frame.
struct Painter {
    captures: Arc<Newest<(Pose2, u64)>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Painter {
    fn start(
        mut renderer: Renderer,
        frames: RawPublisher,
        captures: Arc<Newest<(Pose2, u64)>>,
        clock: omni_runtime::Clock,
    ) -> Result<Self> {
        let taken = captures.clone();
        let thread = std::thread::Builder::new().name("render".into()).spawn(move || {
            let failed = RateLimit::new(WARN_EVERY);
            while !taken.is_closed() {
                let Some((truth, capture_stamp_ns)) = taken.take(Duration::from_millis(200)) else {
                    continue;
                };
                let (frame, _) = renderer.frame(truth, capture_stamp_ns, || clock.stamp_ns());
                if let Err(e) = frames.put_now(frame.encode())
                    && let Some(suppressed) = failed.check()
                {
                    tracing::warn!(suppressed, "a rendered frame was not sent: {e}");
                }
            }
        })?;
        Ok(Self { captures, thread: Some(thread) })
    }
}

impl Drop for Painter {
    fn drop(&mut self) {
        self.captures.close();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A panic elsewhere cannot leave the plant half-stepped: every step is one call.
fn lock(core: &Mutex<SimulatorCore>) -> std::sync::MutexGuard<'_, SimulatorCore> {
    core.lock().unwrap_or_else(|p| p.into_inner())
}

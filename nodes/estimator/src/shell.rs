//! The estimator's Zenoh shell: where to start (the last published pose, or where `--reset`
//! says), then every `state/wheels` sample in order (an advanced subscription: what a router
//! restart or a cut link lost comes back from the publisher's cache; what cannot is a gap,
//! logged) and a `state/pose` for each (an advanced publisher, stamped with the wheel state's
//! stamp, so a restarted estimator knows where to pick up). With a map or SLAM, each frame of
//! `sense/landmarks` is fused at its capture time and a corrected pose published at once, and
//! the map with what the detections came to goes out on `state/map` when it changes
//! ([`MapPacer`]). A restarted estimator resumes the map beside the pose (the newest
//! `state/map` the bridge or the simulator keeps): SLAM its landmarks, either its counts.
//!
//! A detection's `capture_stamp_ns` must be on the clock of the wheel states' stamps: on the
//! robot both are its wall clock (the bridge and the detector run there), in simulation both
//! are the simulator's.

use std::time::Duration;

use anyhow::Result;
use omni_mecanum::params::ParamTable;
use omni_protocol::codec::Message as _;
use omni_protocol::{LandmarkDetections, LandmarkMapState, Pose2, PoseEstimate, WheelState};
use omni_runtime::{Delivery, History, Node, Received, Recovery};
use tracing::{info, warn};

use crate::{Estimator, FilterConfig, MapPacer, MapResumed, Measurement};

/// Where the estimator starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Start {
    /// From the newest `state/pose` a cache holds (asked for at most this long), else from
    /// `fallback`.
    Resume { deadline: Duration, fallback: Pose2 },
    /// At this pose, on purpose (`--reset`), whatever was published before.
    Reset(Pose2),
}

impl Start {
    /// How long a restarted estimator waits for the last pose: caches answer in milliseconds
    /// on one host, tens over Wi-Fi.
    pub const RESUME_DEADLINE: Duration = Duration::from_secs(1);
}

fn seconds(stamp_ns: u64) -> f64 {
    stamp_ns as f64 * 1e-9
}

fn show(p: Pose2) -> String {
    format!("({:.4}, {:.4}, {:.2} deg)", p.x, p.y, p.theta.to_degrees())
}

/// Picks the start, then integrates until a stop signal.
pub async fn run(node: &Node, estimator: &mut Estimator, start: Start) -> Result<()> {
    // Subscribed before anything else: a fresh or reset estimator integrates every wheel state
    // from its liveliness token on (whoever waits for it may publish at once), none before.
    let live = node.advanced_subscriber::<WheelState>(History::None).await?;
    let mut wheels = match start {
        Start::Reset(pose) => {
            info!("--reset: starting at {} on purpose", show(pose));
            estimator.reset(pose);
            live
        }
        Start::Resume { deadline, fallback } => {
            // The map beside the pose, asked for at the same time: a cache answers both.
            let wants_map = estimator.uses_landmarks();
            let (last, map) = tokio::join!(node.last_cached::<PoseEstimate>(deadline), async {
                if wants_map {
                    node.last_cached::<LandmarkMapState>(deadline).await
                } else {
                    Ok(None)
                }
            });
            match last? {
                Some(last) => {
                    let (p, stamp_ns) = (last.msg.pose, last.msg.header.stamp_ns);
                    let through = last.msg.through.map_or_else(
                        || "no wheel state: the first one after it is the baseline".to_owned(),
                        |m| format!("through wheel state {}", m.seq),
                    );
                    info!(
                        gaps = last.msg.gaps,
                        "resuming from {} published at {:.3} s (the wheel states' clock), {through}",
                        show(p),
                        seconds(stamp_ns)
                    );
                    // The wheel states since that pose are in the publisher's cache: a
                    // subscription with history replaces the live-only one.
                    let depth = Recovery::of(WheelState::TOPIC).map_or(1, |r| r.cache_samples());
                    let wheels = node.advanced_subscriber(History::Last(depth)).await?;
                    drop(live);
                    estimator.resume(&last.msg, seconds(stamp_ns));
                    resume_map(estimator, map?);
                    wheels
                }
                None => {
                    info!("no pose published before: starting at {}", show(fallback));
                    if map.ok().flatten().is_some() {
                        info!("a map is kept, but no pose: the map is not resumed without it");
                    }
                    estimator.reset(fallback);
                    live
                }
            }
        }
    };
    let poses = node.advanced_publisher::<PoseEstimate>().await?;
    let table = ParamTable::new(node.name(), estimator.filter_config(), FilterConfig::read_only());
    let mut tunables = omni_runtime::params::serve(node, table).await?;
    let mut detections = node.subscriber::<LandmarkDetections>().await?;
    let maps = match estimator.uses_landmarks() {
        true => Some(node.publisher::<LandmarkMapState>().await?),
        false => None,
    };
    let clock = *node.clock();
    let mut pacer = MapPacer::default();
    // The map as it starts (the known map, or what was resumed): once, at once.
    if let Some(maps) = &maps
        && pacer.on_change(clock.now_s(), estimator.mapped_len(), estimator.landmark_counts())
        && let Some(map) = estimator.map_state()
    {
        maps.put(map).await?;
    }
    let mut measurements: Vec<Measurement> = Vec::with_capacity(omni_protocol::MAX_DETECTIONS);
    // The stamp of the newest wheel state integrated: a corrected pose is stamped with it too.
    let mut last_stamp_ns: Option<u64> = None;
    let mut told_ignored = false;
    let shutdown = omni_runtime::shutdown_signal();
    tokio::pin!(shutdown);
    let (mut rebaselines, mut gaps) = (estimator.rebaselines(), estimator.gaps().count());
    loop {
        // A change of the map held back by the pacer goes out when it is due.
        let held = pacer.due_s().map(|t| Duration::from_secs_f64((t - clock.now_s()).max(0.0)));
        let delivery = tokio::select! {
            _ = &mut shutdown => return Ok(()),
            () = tokio::time::sleep(held.unwrap_or_default()), if held.is_some() => {
                if let Some(maps) = &maps
                    && pacer.on_timer(clock.now_s())
                    && let Some(map) = estimator.map_state()
                {
                    maps.put(map).await?;
                }
                continue;
            }
            d = wheels.recv() => match d { Some(d) => d, None => return Ok(()) },
            Some(filter) = tunables.changed() => {
                estimator.set_ekf(filter.ekf);
                continue;
            }
            frame = detections.recv() => {
                let Some(frame) = frame else { return Ok(()) };
                if !estimator.uses_landmarks() {
                    if !told_ignored {
                        warn!("detections on sense/landmarks, but no --map or --slam: ignored");
                        told_ignored = true;
                    }
                    continue;
                }
                let (Some(stamp_ns), false) = (last_stamp_ns, frame.msg.detections.is_empty())
                else {
                    continue;
                };
                measurements.clear();
                measurements.extend(frame.msg.detections.iter().map(Measurement::from));
                let pose = estimator.on_landmarks(seconds(frame.msg.capture_stamp_ns), &measurements);
                poses.put_stamped(pose, stamp_ns).await?;
                let (len, counts) = (estimator.mapped_len(), estimator.landmark_counts());
                if let Some(maps) = &maps
                    && pacer.on_change(clock.now_s(), len, counts)
                    && let Some(map) = estimator.map_state()
                {
                    maps.put(map).await?;
                }
                continue;
            }
        };
        let sample = match delivery {
            Delivery::Sample(s) => s,
            Delivery::Missed(m) => {
                warn!(
                    source = %m.source,
                    count = m.count,
                    "wheel states lost for good (no longer in the publisher's cache)"
                );
                estimator.on_missed(m.count);
                continue;
            }
        };
        // Intervals come from the sender's own stamps: one clock, so they are exact, and the
        // difference between two machines' clocks never enters.
        let stamp_ns = sample.msg.header.stamp_ns;
        if estimator.in_pose(seconds(stamp_ns)) {
            // History up to the pose resumed from: already in it.
            continue;
        }
        let pose = estimator.on_wheels(&sample.msg, seconds(stamp_ns));
        let gap = estimator.gaps().count() != gaps;
        let rebaselined = estimator.rebaselines() != rebaselines;
        (gaps, rebaselines) = (estimator.gaps().count(), estimator.rebaselines());
        let last_gap_s = estimator.gaps().last_s();
        let why = estimator.last_rebaseline().map(|r| r.to_string()).unwrap_or_default();
        if gap && rebaselined {
            warn!(
                gaps,
                last_gap_s,
                why,
                "a gap in the wheel states with no wheel state at its start: re-baselined, the motion in it lost"
            );
        } else if gap {
            warn!(
                gaps,
                last_gap_s,
                "a gap in the wheel states that recovery could not fill: bridged by the \
                 cumulative wheel angles (the path in it approximated)"
            );
        } else if rebaselined {
            warn!(
                rebaselines,
                why,
                "wheel state interval out of range: re-baselined (sender restarted or samples lost)"
            );
        }
        last_stamp_ns = Some(stamp_ns);
        poses.put_stamped(pose, stamp_ns).await?;
    }
}

/// Takes back the map a previous estimator published (kept by the bridge or the simulator),
/// and says what of it.
fn resume_map(estimator: &mut Estimator, map: Option<Received<LandmarkMapState>>) {
    let Some(map) = map else {
        if estimator.uses_landmarks() {
            info!("no map published before: the detection counts start at zero");
        }
        return;
    };
    let c = map.msg.counts;
    let counts = format!(
        "used {}, rejected {}, unknown {}, too late {}",
        c.used, c.rejected, c.unknown, c.too_late
    );
    match estimator.resume_map(&map.msg) {
        MapResumed::Landmarks { entered, of } => {
            let ids: Vec<String> = map.msg.landmarks.iter().map(|l| l.id.to_string()).collect();
            info!(
                "resumed the SLAM map: {entered} of its {of} landmarks (ids {}), the detection \
                 counts carried on ({counts})",
                ids.join(", ")
            );
            if entered < of {
                warn!("{} landmarks of the map kept could not be resumed", of - entered);
            }
        }
        MapResumed::Counts => info!("resumed the detection counts ({counts})"),
        MapResumed::Mismatch { slam } => {
            let kept = if slam { "a SLAM map" } else { "a known map (--map)" };
            warn!("the map kept is {kept}, not what this estimator runs: not resumed");
        }
    }
}

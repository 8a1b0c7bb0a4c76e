//! `omni tags`: the AprilTag detector node. Frames from one source (the `sense/image` key by
//! default, a directory or glob of image files with `--images`, a V4L2 camera with `--device`:
//! [`super::camera`]), seen on a thread of their own (`omni_tags::TagSight`: detect, refine,
//! solve), published on `sense/landmarks` with each frame's capture time. The newest frame wins: one that arrives while the detector is
//! busy replaces the one waiting and is counted as dropped. A status line every few seconds
//! says what came of the frames.

use omni_tags::latency::{FrameStamps, Stages};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context as _, Result, bail};
use omni_protocol::{Header, LandmarkDetections, PixelFormat, Topic};
use omni_runtime::clock::wall_ns;
use omni_runtime::{CommonArgs, Node, RateLimit};
use omni_tags::draw::Picture;
use omni_tags::mailbox::Newest;
use omni_tags::sight::{Frame, frame_from, frame_of};
use omni_tags::{DetectorOptions, GrayImage, PinholeCamera, TagFamily, TagSight};
use tracing::{info, warn};

use super::camera;
use crate::{BadInput, configs};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The landmark map (configs/maps/*.toml): each tag's size, and which ids are landmarks
    /// (others are reported once and not used).
    #[arg(long, value_name = "FILE")]
    pub map: PathBuf,
    /// The robot: its camera's intrinsics, `[camera.intrinsics]` (absent: an ideal 640 x 480
    /// pinhole spanning `fov_deg`) [default: the built-in configs/robot.toml].
    #[arg(long, value_name = "FILE")]
    pub robot_config: Option<PathBuf>,
    /// Frames from image files instead of `sense/image`: a directory (its .png and .pgm files
    /// in name order) or a glob (`run1/frame-*.png`), played at --rate-hz; the node exits after
    /// the last one. Capture times are when each file is read.
    #[arg(long, value_name = "DIR|GLOB", conflicts_with = "device")]
    pub images: Option<String>,
    /// Frames per second from --images, or asked of --device (the driver takes the nearest
    /// rate it has; the node logs it).
    #[arg(long, default_value_t = 10.0)]
    pub rate_hz: f64,
    /// A V4L2 camera (/dev/video0), read at the size of robot.toml's intrinsics. Needs an omni
    /// built with the `v4l2` feature (scripts/build-robot.sh's is); otherwise feed its frames
    /// on `sense/image` (docs/DEPLOY.md, "The camera").
    #[arg(long, value_name = "DEVICE")]
    pub device: Option<PathBuf>,
    /// The pixel format asked of --device: gray8 (V4L2's GREY) or yuyv [default: gray8 when the
    /// camera offers it, else yuyv].
    #[arg(long, value_parser = parse_pixel_format, requires = "device")]
    pub pixel_format: Option<PixelFormat>,
    /// The tag family: tag36h11, tag25h9, tag16h5 or tagStandard41h12.
    #[arg(long, default_value = "tag36h11")]
    pub family: TagFamily,
    /// Quads are searched in the image decimated by this; the corners are refined at full
    /// resolution afterwards.
    #[arg(long, default_value_t = 2.0)]
    pub decimate: f32,
    /// Worker threads inside the detector.
    #[arg(long, default_value_t = 1)]
    pub threads: u8,
    /// Write every frame looked at to this directory as a PNG with the tags found outlined
    /// and numbered (green: in the map; red: not), named by its capture stamp: to see what
    /// the detector saw. On the detector's thread: tens of milliseconds a frame in a release
    /// build (more frames are then dropped, and counted).
    #[arg(long, value_name = "DIR")]
    pub draw: Option<PathBuf>,
    #[command(flatten)]
    pub common: CommonArgs,
}

/// How often the status line comes.
const STATUS_EVERY: Duration = Duration::from_secs(5);
/// Refused frames are warned of at most this often.
const WARN_EVERY: Duration = Duration::from_secs(2);

/// What came of the frames, for the status line.
#[derive(Debug, Default)]
struct Counts {
    received: AtomicU64,
    refused: AtomicU64,
    seen: AtomicU64,
    published: AtomicU64,
}

/// A frame as it reached the node.
struct Arrived {
    frame: Frame,
    /// Wall clock, when its sample or file was taken in.
    received_ns: u64,
}

/// A frame looked at: what the detector found, and the stamps of its way here (wall clock).
struct Looked {
    capture_ns: u64,
    sent_ns: u64,
    received_ns: u64,
    started_ns: u64,
    sighting: omni_tags::Sighting,
    took: Duration,
}

/// Where the frames come from.
enum Source {
    /// `sense/image`.
    Key,
    /// Image files, played at a rate.
    Images { files: Vec<PathBuf>, rate_hz: f64 },
    /// A V4L2 camera, opened.
    Device(Box<camera::Opened>, camera::Settings),
}

fn parse_pixel_format(s: &str) -> Result<PixelFormat, String> {
    match s {
        "gray8" | "grey" | "GREY" => Ok(PixelFormat::Gray8),
        "yuyv" | "YUYV" => Ok(PixelFormat::Yuyv),
        _ => Err(format!("{s}: not a pixel format (gray8 or yuyv)")),
    }
}

pub fn run(args: Args) -> Result<()> {
    omni_runtime::logging::init();
    let robot = configs::robot(args.robot_config.as_deref())?;
    let camera = robot.camera.as_ref().map(|c| c.pinhole()).ok_or_else(|| {
        BadInput("robot.toml has no [camera]: the detector needs its intrinsics".into())
    })?;
    let map: omni_landmarks::LandmarkMap = omni_mecanum::config::load(&args.map)?;
    let options = DetectorOptions {
        family: omni_tags::detect::TagFamilyName(args.family),
        decimate: args.decimate,
        threads: args.threads,
        ..DetectorOptions::default()
    };
    options.validate().map_err(|e| BadInput(format!("detector options: {e}")))?;
    if (args.images.is_some() || args.device.is_some())
        && !(args.rate_hz.is_finite() && (0.1..=200.0).contains(&args.rate_hz))
    {
        bail!(BadInput(format!("--rate-hz {}: must be 0.1 to 200", args.rate_hz)));
    }
    let source = match (&args.images, &args.device) {
        (Some(pattern), _) => {
            let files = image_files(pattern)?;
            info!("{} image files from {pattern} at {} Hz", files.len(), args.rate_hz);
            Source::Images { files, rate_hz: args.rate_hz }
        }
        (None, Some(path)) => {
            let settings = camera::Settings {
                path: path.clone(),
                width_px: camera.width_px,
                height_px: camera.height_px,
                rate_hz: args.rate_hz,
                format: args.pixel_format,
            };
            // Opened before joining Zenoh: a camera that cannot be used is a clear error now.
            Source::Device(Box::new(camera::open(&settings)?), settings)
        }
        (None, None) => Source::Key,
    };
    info!(
        "{} tags of {}, {}, {} x {} px camera (fx {:.1} px), decimate {}",
        map.len(),
        args.map.display(),
        args.family,
        camera.width_px,
        camera.height_px,
        camera.fx_px,
        args.decimate
    );
    if let Some(dir) = &args.draw {
        std::fs::create_dir_all(dir)
            .map_err(|e| BadInput(format!("--draw {}: {e}", dir.display())))?;
    }
    let draw = args.draw.clone();
    omni_runtime::block_on(async move {
        let node = Node::start("detector", &args.common).await?;
        let result = shell(&node, options, camera, map, source, draw).await;
        node.close("done").await;
        result
    })?
}

async fn shell(
    node: &Node,
    options: DetectorOptions,
    camera: PinholeCamera,
    map: omni_landmarks::LandmarkMap,
    source: Source,
    draw: Option<PathBuf>,
) -> Result<()> {
    let frames: Arc<Newest<Arrived>> = Arc::default();
    let counts: Arc<Counts> = Arc::default();
    let (looked_tx, mut looked) = tokio::sync::mpsc::channel::<Looked>(4);
    // The detector's thread: the C detector is used from the thread that made it.
    let (ready_tx, ready) = std::sync::mpsc::channel();
    let detector = {
        let frames = frames.clone();
        std::thread::Builder::new().name("detect".into()).spawn(move || {
            let mut sight = match TagSight::new(options, camera, map) {
                Ok(sight) => {
                    let _ = ready_tx.send(Ok(()));
                    sight
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            while !frames.is_closed() {
                let Some(Arrived { frame, received_ns }) = frames.take(Duration::from_millis(200))
                else {
                    continue;
                };
                let (started_ns, start) = (wall_ns(), Instant::now());
                let sighting = sight.look(&frame.image);
                if let Some(dir) = &draw {
                    let path = dir.join(format!("frame-{:020}.png", frame.capture_stamp_ns));
                    let picture = Picture::annotate(&frame.image, &sighting.outlines);
                    if let Err(e) = picture.write_png(&path) {
                        warn!("--draw: {e}");
                    }
                }
                let looked = Looked {
                    capture_ns: frame.capture_stamp_ns,
                    sent_ns: frame.sent_stamp_ns,
                    received_ns,
                    started_ns,
                    sighting,
                    took: start.elapsed(),
                };
                if looked_tx.blocking_send(looked).is_err() {
                    return;
                }
            }
        })?
    };
    ready.recv().context("the detector's thread")?.context("the tag detector")?;
    let refused = Arc::new(RateLimit::new(WARN_EVERY));
    // What every source does with a frame, or with what could not be made one.
    let take = {
        let (frames, counts) = (frames.clone(), counts.clone());
        move |frame: Result<Frame, String>| {
            counts.received.fetch_add(1, Ordering::Relaxed);
            match frame {
                Ok(frame) => {
                    frames.put(Arrived { frame, received_ns: wall_ns() });
                }
                Err(e) => {
                    let n = counts.refused.fetch_add(1, Ordering::Relaxed) + 1;
                    if let Some(suppressed) = refused.check() {
                        warn!(refused = n, suppressed, "frame refused: {e}");
                    }
                }
            }
        }
    };
    let mut _subscription = None;
    let mut player = None;
    match source {
        Source::Key => {
            let key = node.robot().key(Topic::SenseImage).to_string();
            info!("looking at frames on {key}");
            let subscription = node
                .subscribe_raw(&key, move |sample| {
                    let frame =
                        frame_of(&sample.encoding().to_string(), &sample.payload(), &camera);
                    take(frame.map_err(|e| e.to_string()));
                })
                .await?;
            _subscription = Some(subscription);
        }
        Source::Images { files, rate_hz } => {
            let clock = *node.clock();
            player = Some(tokio::spawn(async move {
                let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz));
                for path in files {
                    tick.tick().await;
                    let capture_stamp_ns = clock.stamp_ns();
                    let frame =
                        GrayImage::read(&path).map_err(|e| e.to_string()).and_then(|image| {
                            frame_from(image, capture_stamp_ns, &camera)
                                .map_err(|e| format!("{}: {e}", path.display()))
                        });
                    take(frame.map_err(|e| format!("{e}: skipped")));
                }
            }));
        }
        Source::Device(opened, settings) => {
            let (clock, frames) = (*node.clock(), frames.clone());
            // Its own thread: a frame is waited for in the driver. It ends within the frame
            // timeout of the mailbox closing, or with the process.
            std::thread::Builder::new().name("camera".into()).spawn(move || {
                let running = || !frames.is_closed();
                camera::stream(*opened, &settings, &camera, clock, running, take);
            })?;
        }
    }
    let publisher = node.publisher::<LandmarkDetections>().await?;
    let mut reported = Reported::default();
    let mut status = tokio::time::interval(STATUS_EVERY);
    status.tick().await;
    let shutdown = omni_runtime::shutdown_signal();
    tokio::pin!(shutdown);
    // Playing files: done after the last one. From the key or a camera: never.
    let played = async {
        match player {
            Some(handle) => handle.await,
            None => std::future::pending().await,
        }
    };
    tokio::pin!(played);
    let outcome: Result<()> = loop {
        tokio::select! {
            _ = &mut shutdown => break Ok(()),
            done = &mut played => {
                if let Err(e) = done {
                    break Err(anyhow::anyhow!("the image player failed: {e}"));
                }
                // The last file's frame may still be waiting or being looked at.
                while counts.seen.load(Ordering::Relaxed) + frames.dropped()
                    + counts.refused.load(Ordering::Relaxed)
                    < counts.received.load(Ordering::Relaxed)
                {
                    match tokio::time::timeout(Duration::from_secs(5), looked.recv()).await {
                        Ok(Some(l)) => publish(&publisher, l, &counts, &mut reported).await?,
                        _ => break,
                    }
                }
                info!("the last image file is done");
                break Ok(());
            }
            l = looked.recv() => match l {
                Some(l) => publish(&publisher, l, &counts, &mut reported).await?,
                None => break Err(anyhow::anyhow!("the detector's thread stopped")),
            },
            _ = status.tick() => {
                info!(
                    frames = counts.received.load(Ordering::Relaxed),
                    seen = counts.seen.load(Ordering::Relaxed),
                    dropped = frames.dropped(),
                    refused = counts.refused.load(Ordering::Relaxed),
                    published = counts.published.load(Ordering::Relaxed),
                    slowest_detect_ms = reported.slowest.as_secs_f64() * 1e3,
                    "status; capture to publish {}",
                    reported.period.summary()
                );
                reported.slowest = Duration::ZERO;
                reported.period = Stages::default();
            }
        }
    };
    // The detector's thread ends at its next frame or wait: nothing takes its results now.
    drop(looked);
    frames.close();
    let _ = detector.join();
    info!(
        frames = counts.received.load(Ordering::Relaxed),
        seen = counts.seen.load(Ordering::Relaxed),
        dropped = frames.dropped(),
        refused = counts.refused.load(Ordering::Relaxed),
        "stopping; capture to publish over the run: {}",
        reported.run.summary()
    );
    outcome
}

/// What the status lines report of the frames published.
#[derive(Debug, Default)]
struct Reported {
    unknown_told: BTreeSet<u32>,
    slowest: Duration,
    period: Stages,
    run: Stages,
}

async fn publish(
    publisher: &omni_runtime::Publisher<LandmarkDetections>,
    mut looked: Looked,
    counts: &Counts,
    reported: &mut Reported,
) -> Result<()> {
    let Reported { unknown_told, slowest, .. } = reported;
    counts.seen.fetch_add(1, Ordering::Relaxed);
    *slowest = (*slowest).max(looked.took);
    for id in &looked.sighting.unknown {
        if unknown_told.insert(*id) {
            warn!(id, "tag {id} is not in the map: not used (said once)");
        }
    }
    for (id, e) in &looked.sighting.unsolved {
        warn!(id, "tag {id}: no pose: {e}");
    }
    let msg = LandmarkDetections {
        header: Header::default(),
        capture_stamp_ns: looked.capture_ns,
        detections: std::mem::take(&mut looked.sighting.detections),
    };
    publisher.put(msg).await?;
    counts.published.fetch_add(1, Ordering::Relaxed);
    let published_ns = wall_ns();
    let stamps = FrameStamps {
        capture_ns: looked.capture_ns,
        sent_ns: looked.sent_ns,
        received_ns: looked.received_ns,
        started_ns: looked.started_ns,
        took_s: looked.took.as_secs_f64(),
    };
    reported.period.add(&stamps, published_ns);
    reported.run.add(&stamps, published_ns);
    Ok(())
}

/// The files `pattern` names: a directory's .png and .pgm files, or the files a glob with `*`
/// (and `?`) in its last part matches; in name order.
fn image_files(pattern: &str) -> Result<Vec<PathBuf>> {
    let path = Path::new(pattern);
    let (dir, glob) = if path.is_dir() {
        (path.to_path_buf(), None)
    } else {
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        (dir.to_path_buf(), Some(name.to_owned()))
    };
    let entries = std::fs::read_dir(&dir)
        .map_err(|e| BadInput(format!("--images {pattern}: {}: {e}", dir.display())))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
            match &glob {
                Some(g) => wildcard(g, name),
                None => {
                    let ext = p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
                    matches!(ext.as_deref(), Some("png" | "pgm"))
                }
            }
        })
        .collect();
    files.sort();
    if files.is_empty() {
        bail!(BadInput(format!("--images {pattern}: no image files there")));
    }
    Ok(files)
}

/// `*` any run of characters, `?` any one; the rest literal.
fn wildcard(pattern: &str, name: &str) -> bool {
    let (p, n): (Vec<char>, Vec<char>) = (pattern.chars().collect(), name.chars().collect());
    // Classic two-pointer match with backtracking to the last star.
    let (mut i, mut j, mut star, mut mark) = (0, 0, None, 0);
    while j < n.len() {
        if i < p.len() && (p[i] == '?' || p[i] == n[j]) {
            (i, j) = (i + 1, j + 1);
        } else if i < p.len() && p[i] == '*' {
            (star, mark, i) = (Some(i), j, i + 1);
        } else if let Some(s) = star {
            (i, mark) = (s + 1, mark + 1);
            j = mark;
        } else {
            return false;
        }
    }
    p[i..].iter().all(|&c| c == '*')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wildcards_match_as_a_shell_does() {
        assert!(wildcard("frame-*.png", "frame-0001.png"));
        assert!(wildcard("*.pgm", "a.pgm"));
        assert!(wildcard("f?.png", "f1.png"));
        assert!(!wildcard("f?.png", "f12.png"));
        assert!(!wildcard("frame-*.png", "frame-0001.pgm"));
        assert!(wildcard("*", "anything"));
        assert!(wildcard("a*b*c", "axxbyyc"));
        assert!(!wildcard("a*b*c", "axxbyy"));
    }

    #[test]
    fn no_images_is_a_clear_error() {
        let dir = std::env::temp_dir().join(format!("omni-tags-none-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let e = image_files(dir.to_str().unwrap()).unwrap_err().to_string();
        assert!(e.contains("no image files there"), "{e}");
        let e = image_files("/nonexistent/dir/*.png").unwrap_err().to_string();
        assert!(e.contains("/nonexistent/dir"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}

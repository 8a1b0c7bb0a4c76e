//! `omni tags --device`: frames from a V4L2 camera (a USB webcam, or any driver that streams
//! by memory-mapped buffers), through the `v4l` crate. Grey or YUYV at the size the
//! intrinsics were calibrated at (robot.toml `[camera.intrinsics]`): a driver that cannot give
//! that size is refused rather than its frames solved with the wrong intrinsics. Each frame is
//! stamped with the driver's capture time. A camera that stops (unplugged, a USB reset) is
//! reopened every second until it comes back.
//!
//! Built with the `v4l2` feature of `omni` (its bindings need libclang at build time); without
//! it `--device` says so and names the way to feed frames instead.

use std::path::PathBuf;

use omni_protocol::PixelFormat;
use omni_tags::sight::Frame;

/// What `omni tags` asks of the camera.
#[derive(Debug, Clone)]
pub struct Settings {
    pub path: PathBuf,
    pub width_px: u32,
    pub height_px: u32,
    /// The frame rate asked for; the driver picks the nearest it has (logged).
    pub rate_hz: f64,
    /// Grey or YUYV; `None`: grey when the camera offers it, else YUYV.
    pub format: Option<PixelFormat>,
}

/// A driver's capture time is older than the dequeue by the exposure's end and the transfer;
/// one older than this is a driver's clock we do not understand, and the dequeue time is used.
const MAX_AGE_NS: u64 = 1_000_000_000;

/// The capture stamp on the node's clock of a frame the driver stamped `driver_ns` on
/// CLOCK_MONOTONIC (`None`: the driver gave no monotonic stamp), dequeued at `monotonic_ns`,
/// when the node's clock read `now_stamp_ns`: the frame's age carried over to the node's clock.
pub fn capture_stamp_ns(now_stamp_ns: u64, monotonic_ns: u64, driver_ns: Option<u64>) -> u64 {
    let age_ns = driver_ns
        .and_then(|t| monotonic_ns.checked_sub(t))
        .filter(|&age| age <= MAX_AGE_NS)
        .unwrap_or(0);
    now_stamp_ns.saturating_sub(age_ns)
}

/// Frames the driver dropped between sequence numbers `last` and `now` (they count up by one a
/// frame and wrap; a repeat or a step back, as after a restart, is none).
pub fn frames_skipped(last: u32, now: u32) -> u32 {
    let step = now.wrapping_sub(last);
    if step == 0 || step > u32::MAX / 2 { 0 } else { step - 1 }
}

#[cfg(feature = "v4l2")]
pub use device::{Opened, open, stream};

#[cfg(not(feature = "v4l2"))]
pub use absent::{Opened, open, stream};

#[cfg(not(feature = "v4l2"))]
mod absent {
    use super::*;

    /// Never made: this build has no V4L2.
    pub enum Opened {}

    pub fn open(settings: &Settings) -> anyhow::Result<Opened> {
        Err(crate::BadInput(format!(
            "--device {}: this build of omni has no V4L2 support; build it with \
             `--features omni/v4l2` (needs libclang: Debian's libclang-dev; \
             scripts/build-robot.sh turns it on), or publish the camera's frames on \
             sense/image (docs/DEPLOY.md, \"The camera\")",
            settings.path.display()
        ))
        .into())
    }

    pub fn stream(
        opened: Opened,
        _: &Settings,
        _: &omni_tags::PinholeCamera,
        _: omni_runtime::clock::Clock,
        _: impl Fn() -> bool,
        _: impl FnMut(Result<Frame, String>),
    ) {
        match opened {}
    }
}

#[cfg(feature = "v4l2")]
mod device {
    use std::io;
    use std::time::Duration;

    use anyhow::{Context as _, Result};
    use omni_runtime::RateLimit;
    use omni_runtime::clock::Clock;
    use omni_tags::sight::frame_from;
    use omni_tags::{GrayImage, PinholeCamera};
    use tracing::{info, warn};
    use v4l::buffer::{Flags, Type};
    use v4l::capability::Flags as Caps;
    use v4l::io::mmap::Stream;
    use v4l::io::traits::CaptureStream;
    use v4l::video::Capture;
    use v4l::video::capture::Parameters;
    use v4l::{Device, Format, FourCC};

    use super::*;
    use crate::BadInput;

    /// How long a stream may go without a frame before the camera is reopened.
    const FRAME_TIMEOUT: Duration = Duration::from_secs(2);
    /// How long to wait before reopening a camera that failed.
    const REOPEN_AFTER: Duration = Duration::from_secs(1);

    /// A camera set to the format and size asked for.
    pub struct Opened {
        device: Device,
        format: PixelFormat,
        bytes_per_line: usize,
    }

    fn fourcc(format: PixelFormat) -> FourCC {
        match format {
            PixelFormat::Gray8 => FourCC::new(b"GREY"),
            PixelFormat::Yuyv => FourCC::new(b"YUYV"),
        }
    }

    /// Opens the camera and sets its format, size and rate; a camera that cannot give what the
    /// intrinsics need is refused, naming what it offers.
    pub fn open(s: &Settings) -> Result<Opened> {
        let path = s.path.display();
        let bad = |what: String| anyhow::Error::new(BadInput(format!("--device {path}: {what}")));
        let device = Device::with_path(&s.path).map_err(|e| bad(format!("cannot open it: {e}")))?;
        let caps = device.query_caps().map_err(|e| bad(format!("not a V4L2 device ({e})")))?;
        let name = format!("{} ({}, {})", caps.card, caps.driver, caps.bus);
        if !caps.capabilities.contains(Caps::VIDEO_CAPTURE | Caps::STREAMING) {
            return Err(bad(format!(
                "{name} cannot stream video capture (its capabilities: {})",
                caps.capabilities
            )));
        }
        let offered: Vec<FourCC> = device
            .enum_formats()
            .map_err(|e| bad(format!("{name}: cannot list its formats: {e}")))?
            .into_iter()
            .map(|d| d.fourcc)
            .collect();
        let listed = || offered.iter().map(|f| f.to_string()).collect::<Vec<_>>().join(", ");
        let format = match s.format {
            Some(f) if offered.contains(&fourcc(f)) => f,
            Some(f) => {
                return Err(bad(format!("{name} offers {} but not {}", listed(), fourcc(f))));
            }
            None => [PixelFormat::Gray8, PixelFormat::Yuyv]
                .into_iter()
                .find(|&f| offered.contains(&fourcc(f)))
                .ok_or_else(|| {
                    bad(format!("{name} offers {}; omni tags reads GREY or YUYV", listed()))
                })?,
        };
        let asked = Format::new(s.width_px, s.height_px, fourcc(format));
        let got = device.set_format(&asked).map_err(|e| {
            bad(format!(
                "{name}: cannot set {} x {} px {}: {e}",
                s.width_px, s.height_px, asked.fourcc
            ))
        })?;
        if (got.width, got.height) != (s.width_px, s.height_px) || got.fourcc != asked.fourcc {
            let sizes = device
                .enum_framesizes(asked.fourcc)
                .map(|sizes| {
                    let sizes: Vec<String> = sizes.iter().map(|f| f.size.to_string()).collect();
                    sizes.join(", ")
                })
                .unwrap_or_else(|e| format!("cannot list them: {e}"));
            return Err(bad(format!(
                "{name} gives {} x {} px {} when asked for {} x {} px {}; robot.toml's \
                 [camera.intrinsics] are for {} x {} px: calibrate at a size it offers ({sizes})",
                got.width,
                got.height,
                got.fourcc,
                s.width_px,
                s.height_px,
                asked.fourcc,
                s.width_px,
                s.height_px
            )));
        }
        let fps = s.rate_hz.round().clamp(1.0, 1000.0) as u32;
        let interval = match device.set_params(&Parameters::with_fps(fps)) {
            Ok(p) => p.interval.to_string(),
            // Some drivers have one rate and no way to set it: their frames are still frames.
            Err(e) => {
                warn!("{name}: cannot set {fps} frames/s ({e}); taking its rate");
                "its own".into()
            }
        };
        info!(
            "{path}: {name}, {} x {} px {} ({} bytes a row), frame interval {interval} s",
            got.width, got.height, got.fourcc, got.stride
        );
        Ok(Opened { device, format, bytes_per_line: got.stride as usize })
    }

    /// Streams frames to `sink` until `running` says stop, reopening the camera when it fails.
    pub fn stream(
        mut opened: Opened,
        s: &Settings,
        camera: &PinholeCamera,
        clock: Clock,
        running: impl Fn() -> bool,
        mut sink: impl FnMut(Result<Frame, String>),
    ) {
        let lost = RateLimit::new(Duration::from_secs(5));
        loop {
            let e = match frames(&opened, s, camera, clock, &running, &mut sink, &lost) {
                Ok(()) => return,
                Err(e) => e,
            };
            warn!("--device {}: {e:#}; reopening it", s.path.display());
            opened = loop {
                std::thread::sleep(REOPEN_AFTER);
                if !running() {
                    return;
                }
                match open(s) {
                    Ok(o) => break o,
                    Err(e) => warn!("{e:#}; trying again in {} s", REOPEN_AFTER.as_secs()),
                }
            };
        }
    }

    fn frames(
        opened: &Opened,
        s: &Settings,
        camera: &PinholeCamera,
        clock: Clock,
        running: &impl Fn() -> bool,
        sink: &mut impl FnMut(Result<Frame, String>),
        lost: &RateLimit,
    ) -> Result<()> {
        let mut stream = Stream::with_buffers(&opened.device, Type::VideoCapture, 4)
            .context("cannot map its buffers")?;
        stream.set_timeout(FRAME_TIMEOUT);
        let mut last_sequence: Option<u32> = None;
        while running() {
            let (buffer, meta) = match stream.next() {
                Ok(next) => next,
                Err(e) if e.kind() == io::ErrorKind::TimedOut => {
                    anyhow::bail!("no frame for {} s", FRAME_TIMEOUT.as_secs())
                }
                Err(e) => return Err(e).context("the stream failed"),
            };
            let monotonic = Flags::TIMESTAMP_MONOTONIC;
            let driver_ns = (meta.flags & Flags::TIMESTAMP_MASK == monotonic).then(|| {
                let (sec, usec) = (meta.timestamp.sec.max(0), meta.timestamp.usec.max(0));
                sec as u64 * 1_000_000_000 + usec as u64 * 1_000
            });
            let stamp_ns = capture_stamp_ns(clock.stamp_ns(), monotonic_ns(), driver_ns);
            if let Some(skipped) = last_sequence.map(|l| frames_skipped(l, meta.sequence))
                && skipped > 0
                && let Some(suppressed) = lost.check()
            {
                warn!(skipped, suppressed, "the camera skipped frames (its sequence jumped)");
            }
            last_sequence = Some(meta.sequence);
            if meta.flags.contains(Flags::ERROR) {
                sink(Err(format!("frame {}: the driver marked it corrupt", meta.sequence)));
                continue;
            }
            let used = match meta.bytesused as usize {
                0 => buffer.len(),
                n => n.min(buffer.len()),
            };
            let frame = GrayImage::from_rows(
                opened.format,
                s.width_px,
                s.height_px,
                opened.bytes_per_line,
                &buffer[..used],
            )
            .map_err(|e| e.to_string())
            .and_then(|image| frame_from(image, stamp_ns, camera).map_err(|e| e.to_string()));
            sink(frame.map_err(|e| format!("frame {}: {e}", meta.sequence)));
        }
        Ok(())
    }

    /// CLOCK_MONOTONIC, the clock V4L2 stamps buffers on.
    fn monotonic_ns() -> u64 {
        let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: `ts` is a valid timespec to write; CLOCK_MONOTONIC always exists on Linux.
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        ts.tv_sec.max(0) as u64 * 1_000_000_000 + ts.tv_nsec.max(0) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skipped_frames_are_counted_from_the_sequence() {
        assert_eq!(frames_skipped(7, 8), 0);
        assert_eq!(frames_skipped(7, 10), 2);
        assert_eq!(frames_skipped(u32::MAX, 1), 1, "across the wrap");
        assert_eq!(frames_skipped(7, 7), 0, "a repeat");
        assert_eq!(frames_skipped(7, 3), 0, "a step back (the stream restarted)");
    }

    #[test]
    fn a_frames_age_on_the_driver_clock_carries_over_to_the_nodes() {
        // Exposed 30 ms before the dequeue.
        assert_eq!(capture_stamp_ns(5_000_000_000, 900_000_000, Some(870_000_000)), 4_970_000_000);
        // No monotonic stamp, a stamp from the future, or one absurdly old: the dequeue time.
        assert_eq!(capture_stamp_ns(5_000_000_000, 900_000_000, None), 5_000_000_000);
        assert_eq!(capture_stamp_ns(5_000_000_000, 900_000_000, Some(901_000_000)), 5_000_000_000);
        assert_eq!(capture_stamp_ns(5_000_000_000, 9_000_000_000, Some(1)), 5_000_000_000);
    }
}

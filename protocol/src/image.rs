//! `sense/image`: camera frames, for a tag detector (`omni tags`) or anyone who subscribes.
//!
//! Not bincode: a frame is hundreds of kilobytes, over the 4 KiB decode limit that protects
//! every other message, and any camera process (a GStreamer pipeline, a Python script on
//! stock Zenoh) should be able to write one with a fixed-layout header and the pixels behind
//! it. The layout is `WIRE.md`'s ("sense/image"): 40 bytes of header, little-endian, then the
//! rows of pixels, packed.

use thiserror::Error;

use crate::common::Header;

/// The first four bytes of every frame.
pub const IMAGE_MAGIC: [u8; 4] = *b"OIMG";
/// The layout's version, the fifth byte.
pub const IMAGE_VERSION: u8 = 1;
/// The Zenoh encoding of a frame.
pub const IMAGE_ENCODING: &str = "application/x-omni-image;omni.Image/1";
/// Bytes before the pixels.
pub const IMAGE_HEADER_BYTES: usize = 40;
/// The widest and tallest frame accepted, pixels.
pub const MAX_IMAGE_SIDE_PX: u32 = 4096;
/// The most pixel bytes a frame may carry (1920 x 1080 YUYV is 4.1 MB): the size limit a
/// receiver checks before it allocates anything.
pub const MAX_IMAGE_BYTES: usize = 8 << 20;

/// How the pixels are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelFormat {
    /// One byte per pixel, grey (luma).
    Gray8 = 0,
    /// YUV 4:2:2 as V4L2's YUYV: Y0 U Y1 V, two bytes per pixel, the width even.
    Yuyv = 1,
}

impl PixelFormat {
    pub const fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Gray8 => 1,
            PixelFormat::Yuyv => 2,
        }
    }

    pub const fn name(self) -> &'static str {
        match self {
            PixelFormat::Gray8 => "gray8",
            PixelFormat::Yuyv => "yuyv",
        }
    }
}

/// One camera frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImageFrame {
    /// `seq` per publisher; `stamp_ns` when it was published.
    pub header: Header,
    /// When the frame was exposed, nanoseconds on the publisher's clock (as the header's):
    /// detections in it belong to the pose at this instant.
    pub capture_stamp_ns: u64,
    pub width_px: u32,
    pub height_px: u32,
    pub format: PixelFormat,
    /// `height_px` rows of `width_px * bytes_per_pixel` bytes.
    pub pixels: Vec<u8>,
}

/// Why a frame was refused. Each says what was wrong with which field.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ImageError {
    #[error("omni.Image: {len} bytes is shorter than the {IMAGE_HEADER_BYTES}-byte header")]
    Truncated { len: usize },
    #[error("omni.Image: magic {got:?}, expected \"OIMG\"")]
    Magic { got: [u8; 4] },
    #[error("omni.Image: unknown version {got} (this build speaks version {IMAGE_VERSION})")]
    Version { got: u8 },
    #[error("omni.Image: unknown pixel format {got} (0: gray8, 1: yuyv)")]
    Format { got: u8 },
    #[error("omni.Image: reserved bytes 6-7 must be 0, got {got:#06x}")]
    Reserved { got: u16 },
    #[error(
        "omni.Image: {width} x {height} px is not a frame size (1 to {MAX_IMAGE_SIDE_PX} px a side)"
    )]
    Size { width: u32, height: u32 },
    #[error("omni.Image: a yuyv frame's width must be even, got {width}")]
    OddWidth { width: u32 },
    #[error(
        "omni.Image: {width} x {height} px {format} needs {expected} bytes of pixels, over the {MAX_IMAGE_BYTES}-byte limit"
    )]
    OverLimit { width: u32, height: u32, format: &'static str, expected: usize },
    #[error(
        "omni.Image: {width} x {height} px {format} needs {expected} bytes of pixels, got {got}"
    )]
    Length { width: u32, height: u32, format: &'static str, expected: usize, got: usize },
    #[error("expected encoding {IMAGE_ENCODING:?}, got {got:?}")]
    WrongType { got: String },
}

impl ImageFrame {
    /// The bytes of the pixels `width_px` x `height_px` in `format` take, if a frame may be
    /// that large.
    pub fn pixel_bytes(
        width_px: u32,
        height_px: u32,
        format: PixelFormat,
    ) -> Result<usize, ImageError> {
        let side = 1..=MAX_IMAGE_SIDE_PX;
        if !(side.contains(&width_px) && side.contains(&height_px)) {
            return Err(ImageError::Size { width: width_px, height: height_px });
        }
        if format == PixelFormat::Yuyv && !width_px.is_multiple_of(2) {
            return Err(ImageError::OddWidth { width: width_px });
        }
        let expected = width_px as usize * height_px as usize * format.bytes_per_pixel();
        if expected > MAX_IMAGE_BYTES {
            return Err(ImageError::OverLimit {
                width: width_px,
                height: height_px,
                format: format.name(),
                expected,
            });
        }
        Ok(expected)
    }

    /// The frame as a payload: the header, then the pixels.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(IMAGE_HEADER_BYTES + self.pixels.len());
        out.extend_from_slice(&IMAGE_MAGIC);
        out.push(IMAGE_VERSION);
        out.push(self.format as u8);
        out.extend_from_slice(&[0, 0]);
        out.extend_from_slice(&self.header.seq.to_le_bytes());
        out.extend_from_slice(&self.header.stamp_ns.to_le_bytes());
        out.extend_from_slice(&self.capture_stamp_ns.to_le_bytes());
        out.extend_from_slice(&self.width_px.to_le_bytes());
        out.extend_from_slice(&self.height_px.to_le_bytes());
        out.extend_from_slice(&self.pixels);
        out
    }

    /// A payload as a frame, every field checked before the pixels are copied.
    pub fn decode(bytes: &[u8]) -> Result<ImageFrame, ImageError> {
        let Some((head, pixels)) = bytes.split_first_chunk::<IMAGE_HEADER_BYTES>() else {
            return Err(ImageError::Truncated { len: bytes.len() });
        };
        let u32_at =
            |i: usize| u32::from_le_bytes([head[i], head[i + 1], head[i + 2], head[i + 3]]);
        let u64_at = |i: usize| u64::from(u32_at(i)) | u64::from(u32_at(i + 4)) << 32;
        let magic = [head[0], head[1], head[2], head[3]];
        if magic != IMAGE_MAGIC {
            return Err(ImageError::Magic { got: magic });
        }
        if head[4] != IMAGE_VERSION {
            return Err(ImageError::Version { got: head[4] });
        }
        let format = match head[5] {
            0 => PixelFormat::Gray8,
            1 => PixelFormat::Yuyv,
            got => return Err(ImageError::Format { got }),
        };
        let reserved = u16::from_le_bytes([head[6], head[7]]);
        if reserved != 0 {
            return Err(ImageError::Reserved { got: reserved });
        }
        let (width_px, height_px) = (u32_at(32), u32_at(36));
        let expected = Self::pixel_bytes(width_px, height_px, format)?;
        if pixels.len() != expected {
            return Err(ImageError::Length {
                width: width_px,
                height: height_px,
                format: format.name(),
                expected,
                got: pixels.len(),
            });
        }
        Ok(ImageFrame {
            header: Header::new(u64_at(8), u64_at(16)),
            capture_stamp_ns: u64_at(24),
            width_px,
            height_px,
            format,
            pixels: pixels.to_vec(),
        })
    }

    /// Checks that a sample's encoding is a frame's.
    pub fn check_encoding(encoding: &str) -> Result<(), ImageError> {
        if encoding == IMAGE_ENCODING {
            Ok(())
        } else {
            Err(ImageError::WrongType { got: encoding.to_owned() })
        }
    }

    /// The grey level of every pixel, row by row (YUYV's Y bytes; gray8 as it is).
    pub fn luma(&self) -> Vec<u8> {
        match self.format {
            PixelFormat::Gray8 => self.pixels.clone(),
            PixelFormat::Yuyv => self.pixels.iter().step_by(2).copied().collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(format: PixelFormat) -> ImageFrame {
        let (w, h) = (4, 3);
        ImageFrame {
            header: Header::new(7, 1_000),
            capture_stamp_ns: 900,
            width_px: w,
            height_px: h,
            format,
            pixels: (0..(w * h) as usize * format.bytes_per_pixel()).map(|i| i as u8).collect(),
        }
    }

    #[test]
    fn a_frame_round_trips_and_its_header_is_the_documented_bytes() {
        let f = frame(PixelFormat::Gray8);
        let bytes = f.encode();
        assert_eq!(bytes.len(), IMAGE_HEADER_BYTES + 12);
        assert_eq!(&bytes[..8], b"OIMG\x01\x00\x00\x00");
        assert_eq!(&bytes[8..16], &7u64.to_le_bytes());
        assert_eq!(&bytes[24..32], &900u64.to_le_bytes());
        assert_eq!(&bytes[32..40], &[4, 0, 0, 0, 3, 0, 0, 0]);
        assert_eq!(ImageFrame::decode(&bytes), Ok(f));
        let y = frame(PixelFormat::Yuyv);
        let back = ImageFrame::decode(&y.encode()).unwrap();
        assert_eq!(back.luma(), (0..24).step_by(2).map(|i| i as u8).collect::<Vec<_>>());
    }

    #[test]
    fn bad_frames_say_what_is_wrong() {
        let good = frame(PixelFormat::Gray8).encode();
        assert_eq!(ImageFrame::decode(&[]), Err(ImageError::Truncated { len: 0 }));
        assert_eq!(ImageFrame::decode(&good[..39]), Err(ImageError::Truncated { len: 39 }));
        let with = |i: usize, v: &[u8]| {
            let mut b = good.clone();
            b[i..i + v.len()].copy_from_slice(v);
            ImageFrame::decode(&b)
        };
        assert!(matches!(with(0, b"JPEG"), Err(ImageError::Magic { .. })));
        assert_eq!(with(4, &[2]), Err(ImageError::Version { got: 2 }));
        assert_eq!(with(5, &[9]), Err(ImageError::Format { got: 9 }));
        assert_eq!(with(6, &[1]), Err(ImageError::Reserved { got: 1 }));
        assert_eq!(with(32, &[0, 0, 0, 0]), Err(ImageError::Size { width: 0, height: 3 }));
        let e = with(32, &u32::MAX.to_le_bytes()).unwrap_err();
        assert!(e.to_string().contains("4294967295 x 3 px is not a frame size"), "{e}");
        // Large but within the sides: refused by the byte limit before any allocation.
        let e = with(32, &[0, 16, 0, 0, 0, 16, 0, 0]).unwrap_err();
        assert!(matches!(e, ImageError::OverLimit { expected: 16_777_216, .. }), "{e}");
        assert_eq!(
            ImageFrame::decode(&good[..good.len() - 1]).unwrap_err().to_string(),
            "omni.Image: 4 x 3 px gray8 needs 12 bytes of pixels, got 11"
        );
        let odd = ImageFrame { width_px: 3, ..frame(PixelFormat::Yuyv) };
        assert_eq!(ImageFrame::decode(&odd.encode()), Err(ImageError::OddWidth { width: 3 }));
        assert!(ImageFrame::check_encoding("application/x-omni-bincode;omni.TwistCmd/1").is_err());
        assert!(ImageFrame::check_encoding(IMAGE_ENCODING).is_ok());
    }
}

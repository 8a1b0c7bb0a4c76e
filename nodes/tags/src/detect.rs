//! The AprilTag 3 reference detector (the C library, through the `apriltag` crate): grey
//! pixels in, each tag's id and corners out. The pose is ours ([`crate::pose`]), so lens
//! distortion is undone on the corners and the planar map's constraint applies.

use serde::{Deserialize, Serialize};

use crate::family::TagFamily;
use crate::image::GrayImage;

/// How the detector looks (`omni tags` flags; apriltag_ros's parameters of the same names).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorOptions {
    pub family: TagFamilyName,
    /// Quads are found in an image decimated by this (2: three times faster than 1 and, with
    /// the corners refined at full resolution afterwards, as accurate; BENCHMARKS.md).
    pub decimate: f32,
    /// A Gaussian blur before the quad search, pixels (0: none).
    pub blur_sigma_px: f32,
    /// Worker threads inside the detector (1: it stays on its own core).
    pub threads: u8,
    /// Bit errors a detection may have corrected; more are refused (1).
    pub max_hamming: u32,
}

/// [`TagFamily`] as configuration writes it (its AprilTag name).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct TagFamilyName(pub TagFamily);

impl TryFrom<String> for TagFamilyName {
    type Error = crate::family::UnknownFamily;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse().map(TagFamilyName)
    }
}

impl From<TagFamilyName> for String {
    fn from(f: TagFamilyName) -> String {
        f.0.name().into()
    }
}

impl Default for DetectorOptions {
    fn default() -> Self {
        Self {
            family: TagFamilyName::default(),
            decimate: 2.0,
            blur_sigma_px: 0.0,
            threads: 1,
            max_hamming: 1,
        }
    }
}

impl DetectorOptions {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.decimate.is_finite() && (1.0..=8.0).contains(&self.decimate)) {
            return Err(format!("decimate must be 1 to 8, got {}", self.decimate));
        }
        if !(self.blur_sigma_px.is_finite() && (0.0..=5.0).contains(&self.blur_sigma_px)) {
            return Err(format!("blur_sigma_px must be 0 to 5, got {}", self.blur_sigma_px));
        }
        if !(1..=8).contains(&self.threads) {
            return Err(format!("threads must be 1 to 8, got {}", self.threads));
        }
        if self.max_hamming > 3 {
            return Err(format!("max_hamming must be 0 to 3, got {}", self.max_hamming));
        }
        Ok(())
    }
}

/// One tag found in an image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagCorners {
    pub id: u32,
    /// Bits the decoder corrected.
    pub hamming: u32,
    /// AprilTag's confidence in the decode (higher is better; false positives are low).
    pub decision_margin: f32,
    /// The black square's corners, pixels, counter-clockwise in the image from the bottom left
    /// of the tag as printed.
    pub corners_px: [[f64; 2]; 4],
}

/// The detector could not be made.
#[derive(Debug, thiserror::Error)]
#[error("the AprilTag detector: {0}")]
pub struct DetectorError(String);

/// An AprilTag detector for one family. Not `Send` (the C detector is used from one thread):
/// make it on the thread that detects.
pub struct TagDetector {
    detector: apriltag::Detector,
    options: DetectorOptions,
    /// The C image, kept between frames of the same size.
    buffer: Option<apriltag::Image>,
}

impl TagDetector {
    pub fn new(options: DetectorOptions) -> Result<Self, DetectorError> {
        options.validate().map_err(DetectorError)?;
        let family = match options.family.0 {
            TagFamily::Tag36h11 => apriltag::Family::tag_36h11(),
            TagFamily::Tag25h9 => apriltag::Family::tag_25h9(),
            TagFamily::Tag16h5 => apriltag::Family::tag_16h5(),
            TagFamily::TagStandard41h12 => apriltag::Family::tag_standard_41h12(),
        };
        let mut detector = apriltag::Detector::builder()
            .add_family_bits(family, options.max_hamming as usize)
            .build()
            .map_err(|e| DetectorError(e.to_string()))?;
        detector.set_decimation(options.decimate);
        detector.set_sigma(options.blur_sigma_px);
        detector.set_thread_number(options.threads);
        detector.set_refine_edges(true);
        Ok(Self { detector, options, buffer: None })
    }

    pub fn options(&self) -> &DetectorOptions {
        &self.options
    }

    /// The tags in `image`, in the detector's order.
    pub fn detect(&mut self, image: &GrayImage) -> Vec<TagCorners> {
        let (w, h) = (image.width() as usize, image.height() as usize);
        let fits = self.buffer.as_ref().is_some_and(|b| b.width() == w && b.height() == h);
        if !fits {
            match apriltag::Image::zeros_with_alignment(w, h, 96) {
                Ok(b) => self.buffer = Some(b),
                Err(_) => return Vec::new(),
            }
        }
        let Some(buffer) = self.buffer.as_mut() else { return Vec::new() };
        let stride = buffer.stride();
        let dst = buffer.as_slice_mut();
        for (row, src) in image.pixels().chunks_exact(w).enumerate() {
            dst[row * stride..row * stride + w].copy_from_slice(src);
        }
        self.detector
            .detect(buffer)
            .iter()
            .filter(|d| d.hamming() as u32 <= self.options.max_hamming)
            .map(|d| TagCorners {
                id: d.id() as u32,
                hamming: d.hamming() as u32,
                decision_margin: d.decision_margin(),
                corners_px: d.corners(),
            })
            .collect()
    }
}

//! What the robot's sensors perceive: tag detections from a camera (`sense/landmarks`).

use serde::{Deserialize, Serialize};

use crate::bounded::Bounded;
use crate::codec::InvalidValue;
use crate::common::{Header, finite};

/// The most detections one [`LandmarkDetections`] may carry (a frame full of tags): it bounds
/// the message's size under the decode limit, and a decoder refuses a longer list before
/// reading it.
pub const MAX_DETECTIONS: usize = 64;

/// One landmark (tag) seen in one image, in the camera frame: x along the optical axis, y to
/// the left (the meanings of `omni_landmarks::Observation`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Detection {
    /// The tag's id (the landmark map's `id`).
    pub id: u32,
    /// From the camera to the tag's centre, metres, > 0.
    pub range_m: f64,
    /// The direction of the tag's centre, counter-clockwise from the optical axis, radians.
    pub bearing_rad: f64,
    /// The direction the tag faces, relative to the optical axis, radians (pi: head-on).
    pub yaw_rad: f64,
    /// One standard deviation of `range_m`, metres; 0: the detector gives none.
    pub sigma_range_m: f64,
    /// One standard deviation of `bearing_rad`, radians; 0: none given.
    pub sigma_bearing_rad: f64,
    /// One standard deviation of `yaw_rad`, radians; 0: none given.
    pub sigma_yaw_rad: f64,
}

/// `sense/landmarks`: the tags a camera detected in one image. Published once per image
/// processed, an empty list included (the camera looked and saw none).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct LandmarkDetections {
    /// `stamp_ns`: when the detections were published.
    pub header: Header,
    /// When the image was taken, nanoseconds on the sensor's clock (the publisher's, as the
    /// header's stamp): a detection published late belongs to the pose at this instant.
    pub capture_stamp_ns: u64,
    /// At most [`MAX_DETECTIONS`].
    #[serde(deserialize_with = "crate::bounded::at_most")]
    #[cfg_attr(feature = "schema", schemars(length(max = 64)))]
    pub detections: Vec<Detection>,
}

impl Bounded for Detection {
    const MAX: usize = MAX_DETECTIONS;
    const PLURAL: &'static str = "detections";
}

impl LandmarkDetections {
    pub(crate) fn check(&self) -> Result<(), InvalidValue> {
        const W: &str = "LandmarkDetections";
        if self.detections.len() > MAX_DETECTIONS {
            return Err(InvalidValue {
                what: W,
                field: "detections (count, at most 64)",
                value: self.detections.len() as f64,
            });
        }
        for d in &self.detections {
            finite(W, "detections.range_m", d.range_m)?;
            if d.range_m <= 0.0 {
                return Err(InvalidValue {
                    what: W,
                    field: "detections.range_m (must be > 0)",
                    value: d.range_m,
                });
            }
            finite(W, "detections.bearing_rad", d.bearing_rad)?;
            finite(W, "detections.yaw_rad", d.yaw_rad)?;
            for (field, sigma) in [
                ("detections.sigma_range_m (finite, >= 0)", d.sigma_range_m),
                ("detections.sigma_bearing_rad (finite, >= 0)", d.sigma_bearing_rad),
                ("detections.sigma_yaw_rad (finite, >= 0)", d.sigma_yaw_rad),
            ] {
                if !(sigma.is_finite() && sigma >= 0.0) {
                    return Err(InvalidValue { what: W, field, value: sigma });
                }
            }
        }
        Ok(())
    }
}

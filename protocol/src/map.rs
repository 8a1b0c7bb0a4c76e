//! The estimator's landmark map (`state/map`): the landmarks EKF-SLAM has mapped (or the known
//! map it localizes against), their uncertainty, and what the detections it received came to.

use serde::{Deserialize, Serialize};

use crate::bounded::Bounded;
use crate::codec::InvalidValue;
use crate::common::{Header, finite};

/// The most landmarks one [`LandmarkMapState`] may carry: it bounds the message's size under
/// the decode limit (3,641 bytes claimed at 64), and a decoder refuses a longer list before
/// reading it.
pub const MAX_LANDMARKS: usize = 64;

/// What the detections an estimator received came to, since it started (a resumed estimator
/// carries its predecessor's counts on).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct DetectionCounts {
    /// Fused into the estimate.
    pub used: u64,
    /// Outside the Mahalanobis gate (an outlier, a wrong id that is in the map, a wrong pose).
    pub rejected: u64,
    /// Of an id not in the map (with SLAM: seen, not yet confirmed).
    pub unknown: u64,
    /// Captured before anything the estimator can still replay.
    pub too_late: u64,
}

/// One landmark of the map, in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct MapLandmark {
    /// The tag's id (`sense/landmarks`' `id`).
    pub id: u32,
    /// Its centre, metres.
    pub x_m: f64,
    pub y_m: f64,
    /// The direction the tag faces (its outward normal), counter-clockwise from the world's x
    /// axis, radians.
    pub yaw_rad: f64,
    /// The covariance of (x_m, y_m), upper triangle: xx, xy, yy, m^2 (xx, yy >= 0). Zeros for
    /// a known map.
    pub covariance: [f64; 3],
    /// Detections of it fused (with SLAM, the one that placed it included).
    pub detections: u32,
}

/// `state/map`: the estimator's landmarks, published when they change (at most twice a
/// second, and at once when one is added) and kept beside the wheels for an estimator that
/// restarts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct LandmarkMapState {
    pub header: Header,
    /// True: EKF-SLAM's map (`--slam`), estimated, with its covariances; false: the known map
    /// the estimator localizes against (`--map`), covariances zero.
    pub slam: bool,
    pub counts: DetectionCounts,
    /// In the order first seen (SLAM) or the map file's; at most [`MAX_LANDMARKS`].
    #[serde(deserialize_with = "crate::bounded::at_most")]
    #[cfg_attr(feature = "schema", schemars(length(max = 64)))]
    pub landmarks: Vec<MapLandmark>,
}

impl Bounded for MapLandmark {
    const MAX: usize = MAX_LANDMARKS;
    const PLURAL: &'static str = "landmarks";
}

impl LandmarkMapState {
    pub(crate) fn check(&self) -> Result<(), InvalidValue> {
        const W: &str = "LandmarkMapState";
        if self.landmarks.len() > MAX_LANDMARKS {
            return Err(InvalidValue {
                what: W,
                field: "landmarks (count, at most 64)",
                value: self.landmarks.len() as f64,
            });
        }
        for l in &self.landmarks {
            finite(W, "landmarks.x_m", l.x_m)?;
            finite(W, "landmarks.y_m", l.y_m)?;
            finite(W, "landmarks.yaw_rad", l.yaw_rad)?;
            for c in l.covariance {
                finite(W, "landmarks.covariance", c)?;
            }
            for (field, var) in [
                ("landmarks.covariance xx (must be >= 0)", l.covariance[0]),
                ("landmarks.covariance yy (must be >= 0)", l.covariance[2]),
            ] {
                if var < 0.0 {
                    return Err(InvalidValue { what: W, field, value: var });
                }
            }
        }
        Ok(())
    }
}

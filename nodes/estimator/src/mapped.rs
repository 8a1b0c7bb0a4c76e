//! The estimator's map as others see it (`state/map`) and as a restarted estimator takes it
//! back: [`MappedLandmark`] (a landmark with its uncertainty and detections),
//! [`Estimator::map_state`] and [`Estimator::resume_map`], and [`MapPacer`], which says when a
//! shell publishes it (on change, at most twice a second, at once when a landmark is added).

use omni_landmarks::Landmark;
use omni_protocol::{Header, LandmarkMapState, MAX_LANDMARKS, MapLandmark};

use crate::filter::Filter;
use crate::{Estimator, LandmarkCounts};

/// One landmark of the map with what the filter knows of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MappedLandmark {
    pub landmark: Landmark,
    /// The covariance of (x, y), m^2 (zeros for a known map).
    pub cov_xy: [[f64; 2]; 2],
    /// Detections of it fused (SLAM: the one that placed it included).
    pub detections: u32,
}

impl MappedLandmark {
    /// Whether a filter can hold it: every number finite, the variances >= 0, the
    /// correlation within -1..1 (a rounding's worth beyond allowed).
    pub fn is_sound(&self) -> bool {
        let l = &self.landmark;
        let [[xx, xy], [yx, yy]] = self.cov_xy;
        [l.x_m, l.y_m, l.yaw_rad, xx, xy, yx, yy].iter().all(|v| v.is_finite())
            && xx >= 0.0
            && yy >= 0.0
            && xy == yx
            && xy * xy <= xx * yy * (1.0 + 1e-9)
    }

    /// As `state/map` carries it.
    pub fn to_wire(&self) -> MapLandmark {
        let l = &self.landmark;
        let [[xx, xy], [_, yy]] = self.cov_xy;
        MapLandmark {
            id: l.id,
            x_m: l.x_m,
            y_m: l.y_m,
            yaw_rad: l.yaw_rad,
            covariance: [xx, xy, yy],
            detections: self.detections,
        }
    }

    /// From `state/map`, the tag's edge `size_m` (the message does not carry it).
    pub fn from_wire(m: &MapLandmark, size_m: f64) -> Self {
        let [xx, xy, yy] = m.covariance;
        Self {
            landmark: Landmark { id: m.id, x_m: m.x_m, y_m: m.y_m, yaw_rad: m.yaw_rad, size_m },
            cov_xy: [[xx, xy], [xy, yy]],
            detections: m.detections,
        }
    }
}

/// What [`Estimator::resume_map`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapResumed {
    /// SLAM: `entered` of the map's `of` landmarks are in the state again (see
    /// [`crate::Slam::resume_with`] for those that cannot be), the counts carried on.
    Landmarks { entered: usize, of: usize },
    /// Localization: the counts carried on (the landmarks are the map file's).
    Counts,
    /// Nothing: the map is SLAM's (`slam`) and this estimator localizes against a known one,
    /// or the other way round, or it uses no landmarks at all.
    Mismatch { slam: bool },
}

impl Estimator {
    /// The map as `state/map` carries it (its first [`MAX_LANDMARKS`] landmarks), header
    /// unset; `None` without landmarks (dead reckoning).
    pub fn map_state(&self) -> Option<LandmarkMapState> {
        let state =
            |slam, counts, mapped: &mut dyn Iterator<Item = MappedLandmark>| LandmarkMapState {
                header: Header::default(),
                slam,
                counts,
                landmarks: mapped.take(MAX_LANDMARKS).map(|l| l.to_wire()).collect(),
            };
        match &self.filter {
            Filter::Slam(s) => Some(state(true, s.counts(), &mut s.mapped())),
            Filter::Localize(f) if f.has_landmarks() => {
                Some(state(false, f.counts(), &mut f.mapped()))
            }
            Filter::Localize(_) => None,
        }
    }

    /// How many landmarks the map has (SLAM: mapped so far).
    pub fn mapped_len(&self) -> usize {
        match &self.filter {
            Filter::Slam(s) => s.landmarks().count(),
            Filter::Localize(f) => f.mapped().count(),
        }
    }

    /// Takes back what a previous estimator published on `state/map`, after
    /// [`Estimator::resume`] put the robot where it left it: with SLAM, its landmarks (only
    /// from SLAM's map: [`crate::Slam::resume_with`]); either way its detection counts.
    pub fn resume_map(&mut self, map: &LandmarkMapState) -> MapResumed {
        let before: Vec<(u32, u32)> = map.landmarks.iter().map(|l| (l.id, l.detections)).collect();
        match &mut self.filter {
            Filter::Slam(s) if map.slam => {
                let size_m = s.slam_config().size_m;
                let landmarks: Vec<MappedLandmark> =
                    map.landmarks.iter().map(|l| MappedLandmark::from_wire(l, size_m)).collect();
                let entered = s.resume_with(&landmarks, map.counts);
                MapResumed::Landmarks { entered, of: landmarks.len() }
            }
            Filter::Localize(f) if !map.slam && f.has_landmarks() => {
                f.restore_counts(map.counts, &before);
                MapResumed::Counts
            }
            _ => MapResumed::Mismatch { slam: map.slam },
        }
    }
}

/// When a shell publishes `state/map`: the first time, at once when the number of landmarks
/// changed (one was added), otherwise when the counts changed (every detection changes them:
/// fused, it moved the map; rejected, it is news) and [`MapPacer::period_s`] has passed since
/// the last publication. A change held back is due at [`MapPacer::due_s`], so the newest
/// state always goes out, even when no detection follows.
#[derive(Debug, Clone, PartialEq)]
pub struct MapPacer {
    period_s: f64,
    sent_s: Option<f64>,
    sent: Option<(usize, LandmarkCounts)>,
    newest: Option<(usize, LandmarkCounts)>,
}

impl MapPacer {
    /// At most twice a second: the map moves by millimetres between two detections, and a
    /// viewer or a keeper needs no more.
    pub const PERIOD_S: f64 = 0.5;

    pub fn new(period_s: f64) -> Self {
        Self { period_s, sent_s: None, sent: None, newest: None }
    }

    /// The longest it holds a change back, seconds.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// The map has `len` landmarks and the counts are `counts` at `now_s`: whether to publish
    /// now (it then counts as sent).
    pub fn on_change(&mut self, now_s: f64, len: usize, counts: LandmarkCounts) -> bool {
        self.newest = Some((len, counts));
        let added = self.sent.is_none_or(|(n, _)| n != len);
        let due = self.due_s().is_some_and(|t| now_s >= t);
        if added || due {
            self.sent = self.newest;
            self.sent_s = Some(now_s);
            return true;
        }
        false
    }

    /// At `now_s`, with nothing new: whether the change held back is due now (then it counts
    /// as sent).
    pub fn on_timer(&mut self, now_s: f64) -> bool {
        match self.newest {
            Some((len, counts)) => self.on_change(now_s, len, counts),
            None => false,
        }
    }

    /// When the change held back is due; `None` when nothing is held back.
    pub fn due_s(&self) -> Option<f64> {
        if self.newest == self.sent {
            return None;
        }
        Some(self.sent_s.map_or(f64::NEG_INFINITY, |t| t + self.period_s))
    }
}

impl Default for MapPacer {
    fn default() -> Self {
        Self::new(Self::PERIOD_S)
    }
}

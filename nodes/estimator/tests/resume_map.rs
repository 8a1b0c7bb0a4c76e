//! The map as `state/map` carries it and as a restarted estimator takes it back: SLAM resumes
//! its landmarks (positions, covariances, detections, the counts) and carries on mapping;
//! localization carries its counts on; the pacer that says when a shell publishes.

use std::f64::consts::{FRAC_PI_2, PI};

use omni_estimator::{
    EkfConfig, Estimator, LandmarkCounts, MapPacer, MapResumed, MappedLandmark, Slam, SlamConfig,
};
use omni_landmarks::{Landmark, LandmarkMap};
use omni_mecanum::integrate_body_twist;
use omni_protocol::{LandmarkMapState, Pose2, PoseEstimate, Twist2, decode, encode};

mod common;

use common::{G, MOUNT, Wheels, tag, view};

/// Tags around a 1 m square; tag 5 (behind the start, facing the square) comes into view
/// only on the turn into the square's last side.
fn arena() -> Vec<Landmark> {
    vec![
        tag(1, 0.5, -0.7, FRAC_PI_2),
        tag(2, 1.7, 0.5, PI),
        tag(3, 0.5, 1.7, -FRAC_PI_2),
        tag(4, -0.7, 0.5, 0.0),
        tag(5, -0.3, -0.6, FRAC_PI_2),
    ]
}

/// An estimator's drive: its wheel states (odometry `scale` long in every direction), the
/// camera every 0.1 s from the truth.
struct Drive {
    w: Wheels,
    truth: Pose2,
    t: f64,
    k: usize,
    tags: Vec<Landmark>,
}

impl Drive {
    fn new(e: &mut Estimator, tags: Vec<Landmark>) -> Drive {
        let mut w = Wheels::default();
        e.on_wheels(&w.sample(Twist2::ZERO, 0.0), 0.0);
        Drive { w, truth: Pose2::default(), t: 0.0, k: 0, tags }
    }

    /// Drives `body` for `len_s`, odometry saying `scale` times what the wheels did.
    fn leg(&mut self, e: &mut Estimator, len_s: f64, body: Twist2, scale: f64) {
        let odo = Twist2::new(body.vx * scale, body.vy * scale, body.wz * scale);
        for _ in 0..(len_s / 0.02).round() as usize {
            self.truth = integrate_body_twist(self.truth, body, 0.02);
            self.t += 0.02;
            self.w.hold(odo, self.t - 0.02);
            e.on_wheels(&self.w.sample(odo, self.t), self.t);
            self.k += 1;
            if self.k.is_multiple_of(5) {
                e.on_landmarks(self.t, &view(self.truth, &self.tags));
            }
        }
    }

    /// One side of the square (1 m ahead).
    fn ahead(&mut self, e: &mut Estimator, scale: f64) {
        self.leg(e, 5.0, Twist2::new(0.2, 0.0, 0.0), scale);
    }

    /// A quarter turn to the left.
    fn turn(&mut self, e: &mut Estimator, scale: f64) {
        self.leg(e, FRAC_PI_2 / 0.5, Twist2::new(0.0, 0.0, 0.5), scale);
    }

    /// One side of the square and the turn after it.
    fn side(&mut self, e: &mut Estimator, scale: f64) {
        self.ahead(e, scale);
        self.turn(e, scale);
    }
}

fn slam_estimator() -> Estimator {
    Estimator::new(G, Pose2::default()).with_slam(SlamConfig::default(), MOUNT)
}

/// What a shell sends and a restarted shell gets back: through the codec.
fn over_the_wire(map: &LandmarkMapState) -> LandmarkMapState {
    decode::<LandmarkMapState>(&encode(map)).expect("the map decodes")
}

#[test]
fn a_restarted_slam_estimator_resumes_its_map_and_carries_on_mapping() {
    let mut first = slam_estimator();
    let mut drive = Drive::new(&mut first, arena());
    drive.side(&mut first, 1.03);
    drive.side(&mut first, 1.03);
    drive.ahead(&mut first, 1.03);
    let map = over_the_wire(&first.map_state().expect("SLAM has a map"));
    let pose: PoseEstimate = first.estimate();
    assert!(map.slam);
    let ids: Vec<u32> = map.landmarks.iter().map(|l| l.id).collect();
    assert_eq!(ids, [2, 3, 4], "tags 1 and 5 come into view on the last side");
    assert_eq!(map.counts, first.landmark_counts());
    let seen: u32 = map.landmarks.iter().map(|l| l.detections).sum();
    assert_eq!(u64::from(seen), map.counts.used, "every detection used is some landmark's");
    for l in &map.landmarks {
        let [xx, xy, yy] = l.covariance;
        assert!(xx > 0.0 && yy > 0.0 && xy * xy < xx * yy, "{l:?}");
    }

    // The estimator dies; a new one resumes from the pose and the map kept for it.
    let mut second = slam_estimator();
    second.resume(&pose, drive.t);
    assert_eq!(second.resume_map(&map), MapResumed::Landmarks { entered: 3, of: 3 });
    let resumed = second.map_state().unwrap();
    assert_eq!(resumed.landmarks, map.landmarks, "the same landmarks, to the bit");
    assert_eq!(resumed.counts, map.counts);
    assert_eq!(second.estimate().pose, pose.pose);

    // It carries on: the last side, tags 5 and 1 mapped on the way, the old ones refined.
    let before = second.landmark_counts().used;
    drive.turn(&mut second, 1.03);
    drive.side(&mut second, 1.03);
    let after = second.map_state().unwrap();
    let ids: Vec<u32> = after.landmarks.iter().map(|l| l.id).collect();
    assert_eq!(ids, [2, 3, 4, 5, 1], "the resumed ones first, then in the order first seen");
    assert!(second.landmark_counts().used > before + 20, "{:?}", second.landmark_counts());
    let truth = arena();
    for l in &after.landmarks {
        let t = truth.iter().find(|t| t.id == l.id).unwrap();
        let err = (l.x_m - t.x_m).hypot(l.y_m - t.y_m);
        assert!(err < 0.03, "tag {} mapped {err} m off", l.id);
    }
    let end = second.estimate().pose;
    let err = (end.x - drive.truth.x).hypot(end.y - drive.truth.y);
    assert!(err < 0.02, "the resumed estimator ends {err} m off the truth");
    // A landmark seen again is refined by what it had plus what came since.
    for old in &map.landmarks {
        let new = after.landmarks.iter().find(|l| l.id == old.id).unwrap();
        assert!(new.detections >= old.detections, "{old:?} -> {new:?}");
    }
}

#[test]
fn without_the_map_a_restarted_slam_estimator_starts_an_empty_one() {
    let mut first = slam_estimator();
    let mut drive = Drive::new(&mut first, arena());
    drive.side(&mut first, 1.0);
    let pose = first.estimate();
    let mut second = slam_estimator();
    second.resume(&pose, drive.t);
    assert_eq!(second.map_state().unwrap().landmarks, []);
    assert_eq!(second.landmark_counts(), LandmarkCounts::default());
}

fn mapped(id: u32, cov_xy: [[f64; 2]; 2]) -> MappedLandmark {
    MappedLandmark { landmark: tag(id, 1.0, id as f64, 0.0), cov_xy, detections: 3 }
}

#[test]
fn resume_with_takes_only_what_a_filter_can_hold() {
    let ok = [[1e-4, 0.0], [0.0, 1e-4]];
    let slam_cfg = SlamConfig { max_landmarks: 3, ..SlamConfig::default() };
    let mut slam = Slam::new(EkfConfig::default(), slam_cfg, MOUNT, Pose2::default());
    let counts = LandmarkCounts { used: 9, rejected: 2, unknown: 1, too_late: 4 };
    let offered = [
        mapped(1, ok),
        mapped(1, ok),                           // mapped already
        mapped(2, [[-1e-4, 0.0], [0.0, 1e-4]]),  // a negative variance
        mapped(3, [[1e-4, 2e-4], [2e-4, 1e-4]]), // a correlation of 2
        mapped(4, [[f64::NAN, 0.0], [0.0, 1e-4]]),
        mapped(5, [[1e-4, 5e-5], [5e-5, 1e-4]]),
        mapped(6, [[0.0; 2]; 2]), // a known landmark: certain, and a filter can hold that
        mapped(7, ok),            // no room: max_landmarks is 3
    ];
    assert_eq!(slam.resume_with(&offered, counts), 3);
    let ids: Vec<u32> = slam.landmarks().map(|l| l.id).collect();
    assert_eq!(ids, [1, 5, 6]);
    assert_eq!(slam.counts(), counts);
    assert_eq!(slam.landmark_cov(5), Some([[1e-4, 5e-5], [5e-5, 1e-4]]));
    assert_eq!(slam.mapped().map(|m| m.detections).collect::<Vec<_>>(), [3, 3, 3]);
    // The robot is uncorrelated with what it resumed: its own block as it was.
    let r = slam.robot();
    let fresh = Slam::new(EkfConfig::default(), slam_cfg, MOUNT, Pose2::default()).robot();
    assert_eq!(r.cov, fresh.cov);
}

#[test]
fn a_known_map_is_published_certain_and_only_its_counts_resume() {
    let map = LandmarkMap::new(&arena());
    let known = || Estimator::new(G, Pose2::default()).with_landmarks(&map, MOUNT);
    let mut first = known();
    let mut drive = Drive::new(&mut first, arena());
    drive.side(&mut first, 1.02);
    let state = over_the_wire(&first.map_state().unwrap());
    assert!(!state.slam);
    assert_eq!(state.landmarks.len(), 5, "the whole map, seen or not");
    assert!(state.landmarks.iter().all(|l| l.covariance == [0.0; 3]));
    let used: u32 = state.landmarks.iter().map(|l| l.detections).sum();
    assert!(used > 0 && u64::from(used) == state.counts.used, "{state:?}");

    let mut second = known();
    second.resume(&first.estimate(), drive.t);
    assert_eq!(second.resume_map(&state), MapResumed::Counts);
    assert_eq!(second.map_state().unwrap(), state);
    // A SLAM map is not a known one, nor the other way round.
    let mut slam = slam_estimator();
    assert_eq!(slam.resume_map(&state), MapResumed::Mismatch { slam: false });
    let slam_map = LandmarkMapState { slam: true, ..state.clone() };
    assert_eq!(second.resume_map(&slam_map), MapResumed::Mismatch { slam: true });
    // Dead reckoning has no map.
    let mut dr = Estimator::new(G, Pose2::default());
    assert_eq!(dr.map_state(), None);
    assert_eq!(dr.resume_map(&state), MapResumed::Mismatch { slam: false });
}

#[test]
fn the_pacer_sends_additions_at_once_and_other_changes_at_most_twice_a_second() {
    let mut p = MapPacer::default();
    let c = |used| LandmarkCounts { used, ..LandmarkCounts::default() };
    assert_eq!(p.due_s(), None);
    assert!(p.on_change(10.0, 0, c(0)), "the first one at once");
    assert!(!p.on_change(10.1, 0, c(0)), "nothing changed");
    assert_eq!(p.due_s(), None);
    assert!(p.on_change(10.2, 1, c(1)), "a landmark added: at once");
    assert!(!p.on_change(10.3, 1, c(2)), "held back");
    assert!(!p.on_change(10.4, 1, c(3)), "held back");
    assert_eq!(p.due_s(), Some(10.2 + MapPacer::PERIOD_S));
    assert!(!p.on_timer(10.6));
    assert!(p.on_timer(10.7), "the newest, when due");
    assert_eq!(p.due_s(), None);
    assert!(!p.on_timer(11.5), "nothing held back");
    assert!(p.on_change(11.5, 1, c(4)), "a period after the last: at once");
    assert!(p.on_change(11.6, 2, c(5)), "added");
    assert!(!p.on_change(11.7, 2, LandmarkCounts { rejected: 1, ..c(5) }), "a rejection");
    assert!(p.on_change(12.1, 2, LandmarkCounts { rejected: 2, ..c(5) }));
}

//! EKF-SLAM's joint state: the robot (x, y, theta) and each landmark mapped (x, y, the yaw it
//! faces), their joint covariance, and the laws on it: predict (the robot's block as in
//! localization, its cross-covariance carried through the same Jacobian), a landmark added
//! from its first detection (the inverse model, its Jacobians propagating the robot's and the
//! detection's uncertainty), a detection fused (gated, the Joseph form expanded for the sparse
//! H: `O(n^2)`). Allocated for `max_landmarks` at construction.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use omni_landmarks::{
    CameraMount, Landmark, LandmarkMap, landmark_from, landmark_from_jacobians, observe,
    observe_jacobians,
};
use omni_mecanum::wrap_angle;
use omni_protocol::Pose2;

use crate::config::EkfConfig;
use crate::ekf::{self, Belief, Measurement, Motion};
use crate::fusion::LandmarkCounts;
use crate::mapped::MappedLandmark;
use crate::slam::SlamConfig;

/// The joint state (robot and landmarks) and its covariance, with the operations on it.
#[derive(Debug, Clone)]
pub struct Joint {
    cfg: EkfConfig,
    slam: SlamConfig,
    mount: CameraMount,
    /// Robot then landmarks; the first `3 + 3 * ids.len()` entries are live.
    x: DVector<f64>,
    p: DMatrix<f64>,
    ids: Vec<u32>,
    /// Detections fused into each of `ids` (the one that placed it included).
    seen: Vec<u32>,
    /// Ids seen but not yet in the map, with their sightings.
    candidates: Vec<(u32, u32)>,
    /// P H^T and the gain of the detection being fused (scratch, allocated once).
    pht: DMatrix<f64>,
    gain: DMatrix<f64>,
    counts: LandmarkCounts,
}

impl Joint {
    pub fn new(cfg: EkfConfig, slam: SlamConfig, mount: CameraMount, initial: Pose2) -> Self {
        let n = 3 + 3 * slam.max_landmarks;
        // The map's frame is the start pose: the robot is exactly there in it. A start
        // uncertainty would let the first detections move the robot instead of placing the
        // landmarks, and turn the whole map with it (measured on the arena square driven twice,
        // 10 seeds: the worst map's mean error 5.6 cm with the 1 cm / 1 deg of
        // `initial_sigma_*`, 4.7 cm without).
        let start = Belief::new(initial, 0.0, 0.0);
        let mut s = Self {
            cfg,
            slam,
            mount,
            x: DVector::zeros(n),
            p: DMatrix::zeros(n, n),
            ids: Vec::with_capacity(slam.max_landmarks),
            seen: Vec::with_capacity(slam.max_landmarks),
            candidates: Vec::with_capacity(2 * slam.max_landmarks),
            pht: DMatrix::zeros(n, 3),
            gain: DMatrix::zeros(n, 3),
            counts: LandmarkCounts::default(),
        };
        s.set_robot(&start);
        s
    }

    /// Becomes a copy of `other` (the same capacity: nothing allocates).
    pub fn copy_from(&mut self, other: &Joint) {
        let n = other.live();
        self.x.rows_mut(0, n).copy_from(&other.x.rows(0, n));
        self.p.view_mut((0, 0), (n, n)).copy_from(&other.p.view((0, 0), (n, n)));
        self.ids.clone_from(&other.ids);
        self.seen.clone_from(&other.seen);
        self.candidates.clone_from(&other.candidates);
        self.counts = other.counts;
    }

    pub fn config(&self) -> &EkfConfig {
        &self.cfg
    }

    /// Other numbers from now on; the state kept.
    pub fn set_config(&mut self, cfg: EkfConfig) {
        self.cfg = cfg;
    }

    /// Starts again at `pose` (uncertain by `cov`, else the configured initial), no map.
    pub fn restart(&mut self, pose: Pose2, cov: Option<Matrix3<f64>>) {
        let mut b =
            Belief::new(pose, self.cfg.initial_sigma_xy_m, self.cfg.initial_sigma_theta_rad);
        if let Some(cov) = cov {
            b.cov = cov;
        }
        self.ids.clear();
        self.seen.clear();
        self.candidates.clear();
        self.set_robot(&b);
    }

    /// Puts `l` into the map as a landmark of its own: its position covariance as given, its
    /// yaw's variance `yaw_var` (rad^2), no correlation with the robot or the other landmarks
    /// (what a restarted filter knows of a map it resumes: dropping the correlations can only
    /// make the robot less certain of where it is relative to a landmark, never more).
    /// `false` (nothing changed) when the id is mapped already or the state is full.
    pub fn insert(&mut self, l: &MappedLandmark, yaw_var: f64) -> bool {
        if self.ids.contains(&l.landmark.id) || self.ids.len() >= self.slam.max_landmarks {
            return false;
        }
        let j = self.live();
        let (x, y, yaw) = (l.landmark.x_m, l.landmark.y_m, wrap_angle(l.landmark.yaw_rad));
        (self.x[j], self.x[j + 1], self.x[j + 2]) = (x, y, yaw);
        self.p.view_mut((0, j), (j, 3)).fill(0.0);
        self.p.view_mut((j, 0), (3, j)).fill(0.0);
        let [[xx, xy], [_, yy]] = l.cov_xy;
        let block = Matrix3::new(xx, xy, 0.0, xy, yy, 0.0, 0.0, 0.0, yaw_var);
        self.p.fixed_view_mut::<3, 3>(j, j).copy_from(&block);
        self.ids.push(l.landmark.id);
        self.seen.push(l.detections);
        true
    }

    /// Carries on the counts of a filter that ran before.
    pub fn restore_counts(&mut self, counts: LandmarkCounts) {
        self.counts = counts;
    }

    /// The robot's variances grow by `var` (x, y each; theta): motion lost.
    pub fn inflate(&mut self, var: [f64; 3]) {
        for (i, v) in var.into_iter().enumerate() {
            self.p[(i, i)] += v;
        }
    }

    fn live(&self) -> usize {
        3 + 3 * self.ids.len()
    }

    fn set_robot(&mut self, b: &Belief) {
        (self.x[0], self.x[1], self.x[2]) = (b.mean.x, b.mean.y, b.mean.theta);
        self.p.fixed_view_mut::<3, 3>(0, 0).copy_from(&b.cov);
    }

    /// The robot's pose and its own covariance block.
    pub fn robot(&self) -> Belief {
        Belief {
            mean: Pose2::new(self.x[0], self.x[1], self.x[2]),
            cov: self.p.fixed_view::<3, 3>(0, 0).into_owned(),
        }
    }

    pub fn counts(&self) -> LandmarkCounts {
        self.counts
    }

    /// The landmarks mapped so far, in the order first seen.
    pub fn landmarks(&self) -> impl Iterator<Item = Landmark> + '_ {
        self.ids.iter().enumerate().map(|(i, &id)| {
            let j = 3 + 3 * i;
            Landmark {
                id,
                x_m: self.x[j],
                y_m: self.x[j + 1],
                yaw_rad: self.x[j + 2],
                size_m: self.slam.size_m,
            }
        })
    }

    /// A landmark's position covariance (x, y), m^2.
    pub fn landmark_cov(&self, id: u32) -> Option<[[f64; 2]; 2]> {
        let j = 3 + 3 * self.ids.iter().position(|&i| i == id)?;
        Some(self.cov_xy(j))
    }

    fn cov_xy(&self, j: usize) -> [[f64; 2]; 2] {
        let p = &self.p;
        [[p[(j, j)], p[(j, j + 1)]], [p[(j + 1, j)], p[(j + 1, j + 1)]]]
    }

    /// The landmarks mapped so far with their position covariance and detections, in the
    /// order first seen.
    pub fn mapped(&self) -> impl Iterator<Item = MappedLandmark> + '_ {
        self.landmarks().zip(&self.seen).enumerate().map(|(i, (landmark, &detections))| {
            MappedLandmark { landmark, cov_xy: self.cov_xy(3 + 3 * i), detections }
        })
    }

    /// The map built (what `--slam` writes and `--map` loads).
    pub fn map(&self) -> LandmarkMap {
        LandmarkMap::new(&self.landmarks().collect::<Vec<_>>())
    }

    /// The wheels moved `motion`: the robot's block as in localization, its cross-covariance
    /// with the landmarks carried through the same Jacobian.
    pub fn predict(&mut self, motion: Motion) {
        let before = self.robot();
        let after = ekf::predict(&before, &motion, motion.twist_s, &self.cfg);
        let (dx, dy) = (after.mean.x - before.mean.x, after.mean.y - before.mean.y);
        let f = Matrix3::new(1.0, 0.0, -dy, 0.0, 1.0, dx, 0.0, 0.0, 1.0);
        self.set_robot(&after);
        for j in (3..self.live()).step_by(3) {
            let cross = f * self.p.fixed_view::<3, 3>(0, j);
            self.p.fixed_view_mut::<3, 3>(0, j).copy_from(&cross);
            self.p.fixed_view_mut::<3, 3>(j, 0).copy_from(&cross.transpose());
        }
    }

    /// Detections made at the current state.
    pub fn on_measurements(&mut self, ms: &[Measurement]) {
        for m in ms {
            match self.ids.iter().position(|&id| id == m.id) {
                Some(i) => self.fuse(3 + 3 * i, m),
                None => self.sighted(m),
            }
        }
    }

    fn sighted(&mut self, m: &Measurement) {
        let room = self.candidates.len() < self.candidates.capacity();
        let seen = match self.candidates.iter_mut().find(|(id, _)| *id == m.id) {
            Some((_, n)) => {
                *n += 1;
                *n
            }
            None if room => {
                self.candidates.push((m.id, 1));
                1
            }
            None => 0,
        };
        if seen >= self.slam.confirm_after.max(1) && self.ids.len() < self.slam.max_landmarks {
            self.candidates.retain(|(id, _)| *id != m.id);
            self.add(m);
        } else {
            self.counts.unknown += 1;
        }
    }

    /// A new landmark at index `3 + 3 * n`, from detection `m`.
    fn add(&mut self, m: &Measurement) {
        let robot = self.robot();
        let (x, y, yaw) = landmark_from(robot.mean, self.mount, &m.obs);
        let (g_r, g_z) = landmark_from_jacobians(robot.mean, self.mount, &m.obs);
        let sigma = self.cfg.sigma(m.obs.range_m, m.sigma);
        let r = Matrix3::from_diagonal(&Vector3::from(sigma.map(|s| s * s)));
        let j = self.live();
        (self.x[j], self.x[j + 1], self.x[j + 2]) = (x, y, yaw);
        let p_ll = g_r * robot.cov * g_r.transpose() + g_z * r * g_z.transpose();
        for k in (0..j).step_by(3) {
            let cross = g_r * self.p.fixed_view::<3, 3>(0, k);
            self.p.fixed_view_mut::<3, 3>(j, k).copy_from(&cross);
            self.p.fixed_view_mut::<3, 3>(k, j).copy_from(&cross.transpose());
        }
        self.p.fixed_view_mut::<3, 3>(j, j).copy_from(&((p_ll + p_ll.transpose()) * 0.5));
        self.ids.push(m.id);
        self.seen.push(1);
        self.counts.used += 1;
    }

    /// Fuses `m` of the landmark whose state starts at `j`.
    fn fuse(&mut self, j: usize, m: &Measurement) {
        let robot = Pose2::new(self.x[0], self.x[1], self.x[2]);
        let landmark = Landmark {
            id: m.id,
            x_m: self.x[j],
            y_m: self.x[j + 1],
            yaw_rad: self.x[j + 2],
            size_m: 0.0,
        };
        let predicted = observe(robot, self.mount, &landmark);
        if predicted.range_m <= 1e-6 || !predicted.range_m.is_finite() {
            self.counts.rejected += 1;
            return;
        }
        let (h_r, h_xy) = observe_jacobians(robot, self.mount, &landmark);
        let mut h_l = Matrix3::zeros();
        h_l.fixed_view_mut::<3, 2>(0, 0).copy_from(&h_xy);
        h_l[(2, 2)] = 1.0;
        let d = if self.cfg.use_yaw { 3 } else { 2 };
        let sigma = self.cfg.sigma(m.obs.range_m, m.sigma);
        let nu = Vector3::new(
            m.obs.range_m - predicted.range_m,
            wrap_angle(m.obs.bearing_rad - predicted.bearing_rad),
            wrap_angle(m.obs.yaw_rad - predicted.yaw_rad),
        );
        let n = self.live();
        // P H^T: only the robot's and this landmark's columns of H are nonzero.
        for i in 0..n {
            let pr = self.p.fixed_view::<1, 3>(i, 0);
            let pl = self.p.fixed_view::<1, 3>(i, j);
            let row = pr * h_r.transpose() + pl * h_l.transpose();
            self.pht.fixed_view_mut::<1, 3>(i, 0).copy_from(&row);
        }
        let hpht =
            h_r * self.pht.fixed_view::<3, 3>(0, 0) + h_l * self.pht.fixed_view::<3, 3>(j, 0);
        let mut s = hpht + Matrix3::from_diagonal(&Vector3::from(sigma.map(|s| s * s)));
        let mut nu_d = nu;
        if d == 2 {
            // Range and bearing only: the yaw row drops out (unit variance, zero innovation,
            // zero gain below).
            s.fixed_view_mut::<1, 3>(2, 0).fill(0.0);
            s.fixed_view_mut::<3, 1>(0, 2).fill(0.0);
            s[(2, 2)] = 1.0;
            nu_d[2] = 0.0;
        }
        let Some(chol) = s.cholesky() else {
            self.counts.rejected += 1;
            return;
        };
        let s_inv = chol.inverse();
        let d2 = (nu_d.transpose() * s_inv * nu_d)[(0, 0)];
        if d2.is_nan() || d2 > self.cfg.gate() {
            self.counts.rejected += 1;
            return;
        }
        let mut s_inv = s_inv;
        if d == 2 {
            s_inv.fixed_view_mut::<1, 3>(2, 0).fill(0.0);
            s_inv.fixed_view_mut::<3, 1>(0, 2).fill(0.0);
        }
        for i in 0..n {
            let k = self.pht.fixed_view::<1, 3>(i, 0) * s_inv;
            self.gain.fixed_view_mut::<1, 3>(i, 0).copy_from(&k);
            self.x[i] += (k * nu_d)[(0, 0)];
        }
        // Joseph form, expanded for a sparse H: (I-KH)P(I-KH)^T + KRK^T
        // = P - K (PH^T)^T - (PH^T) K^T + K S K^T, with S = HPH^T + R as used.
        let s_used =
            if d == 2 { s - Matrix3::from_diagonal(&Vector3::new(0.0, 0.0, 1.0)) } else { s };
        for a in 0..n {
            let ka = self.gain.fixed_view::<1, 3>(a, 0).into_owned();
            let pa = self.pht.fixed_view::<1, 3>(a, 0).into_owned();
            let ks = ka * s_used;
            for b in a..n {
                let kb = self.gain.fixed_view::<1, 3>(b, 0);
                let pb = self.pht.fixed_view::<1, 3>(b, 0);
                let delta = -(ka.dot(&pb)) - pa.dot(&kb) + ks.dot(&kb);
                let v = self.p[(a, b)] + delta;
                self.p[(a, b)] = v;
                self.p[(b, a)] = v;
            }
        }
        self.x[2] = wrap_angle(self.x[2]);
        for k in (3..n).step_by(3) {
            self.x[k + 2] = wrap_angle(self.x[k + 2]);
        }
        if let Some(seen) = self.seen.get_mut((j - 3) / 3) {
            *seen = seen.saturating_add(1);
        }
        self.counts.used += 1;
    }
}

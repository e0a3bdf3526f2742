//! Building the policy's observation from the `robot_state` and `point_cloud` streams: recent
//! samples kept in preallocated rings, K frames 0.1 s apart picked by stamp, each cloud
//! farthest-point downsampled to M points, proprio from the robot state nearest each frame.
//!
//! Frame rule (the trainer builds its windows the same way from episode observations): frame
//! K−1 is the newest cloud at or before the requested observation stamp; frame k is the stored
//! cloud nearest `stamp(K−1) − (K−1−k)·0.1 s`, so at the start of an episode the first cloud
//! repeats. An episode's observations are its own: [`ObservationHistory::begin_episode`]
//! forgets what came before it (the scene of the previous episode, the arm where that one left
//! it), as the simulated clock starts each rollout with an empty history.

use policy::downsample::farthest_point_sample;
use policy::runner::Observation;
use shm_types::Action;
use shm_types::camera_to_inference::PointCloud;
use shm_types::dims::{ACTION_PERIOD_NS, K_OBS, POINT_CAPACITY, PROPRIO_DIM};
use shm_types::pose::Pose;
use shm_types::rt_to_inference::RobotState;

/// Robot states kept (2 s at 125 Hz).
pub const STATE_CAPACITY: usize = 256;
/// Point clouds kept.
pub const CLOUD_CAPACITY: usize = 8;
/// Largest gap between a frame's cloud and the robot state used as its proprio, ns.
pub const MAX_STATE_SKEW_NS: u64 = 50_000_000;

/// Why no observation could be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ObservationError {
    /// No point cloud at or before the requested stamp.
    #[error("no point cloud received at or before the requested observation stamp")]
    NoCloud,
    /// A new episode began and no point cloud of it has arrived yet (the request is answered
    /// once the camera's next frame is in: rt-loop asks again).
    #[error("no point cloud of this episode yet (waiting for the camera's next frame)")]
    NoCloudThisEpisode,
    /// A cloud has no points.
    #[error("point cloud has no points")]
    EmptyCloud,
    /// No robot state close enough to a frame's stamp.
    #[error("no robot state within 50 ms of the point cloud")]
    NoState,
}

/// Proprio vector of a robot state: `Action::to_policy` of the measured TCP pose and gripper.
pub fn proprio_of(state: &RobotState) -> [f32; PROPRIO_DIM] {
    Action::new(Pose::from_rtde(&state.tcp_pose), state.gripper).to_policy()
}

/// The recent robot states and point clouds.
pub struct ObservationHistory {
    states: Vec<(u64, [f32; PROPRIO_DIM])>,
    state_next: usize,
    clouds: Vec<Box<PointCloud>>,
    cloud_next: usize,
    cloud_count: usize,
    dist: Vec<f32>,
    picked: [usize; K_OBS],
    rejected_states: u64,
    rejected_points: u64,
    /// Observations stamped before this belong to an earlier episode, ns.
    episode_start_ns: u64,
}

impl Default for ObservationHistory {
    fn default() -> Self {
        Self::new()
    }
}

impl ObservationHistory {
    /// Empty rings, all memory allocated here.
    pub fn new() -> Self {
        Self {
            states: vec![(0, [0.0; PROPRIO_DIM]); STATE_CAPACITY],
            state_next: 0,
            clouds: (0..CLOUD_CAPACITY)
                .map(|_| Box::new(PointCloud::default()))
                .collect(),
            cloud_next: 0,
            cloud_count: 0,
            dist: vec![0.0; POINT_CAPACITY],
            picked: [0; K_OBS],
            rejected_states: 0,
            rejected_points: 0,
            episode_start_ns: 0,
        }
    }

    /// A new episode begins at `start_ns`: the clouds and robot states stamped before it are
    /// forgotten, so no frame of the new episode's observations shows the one before (until
    /// its first cloud arrives, [`Self::build`] answers [`ObservationError::NoCloudThisEpisode`]).
    /// Allocates nothing.
    pub fn begin_episode(&mut self, start_ns: u64) {
        self.episode_start_ns = start_ns;
        let keep = self
            .stored_clouds()
            .take_while(|(_, c)| c.header.stamp_ns >= start_ns)
            .count();
        self.cloud_count = keep;
        for s in &mut self.states {
            if s.0 < start_ns {
                // Stamp 0 is never within MAX_STATE_SKEW_NS of a cloud of the new episode.
                s.0 = 0;
            }
        }
    }

    /// Stores a robot state (stamp from its header). A state whose pose or gripper is not
    /// finite is not stored (the previous ones serve) and is counted in
    /// [`Self::rejected_states`].
    pub fn push_state(&mut self, s: &RobotState) {
        if s.header.stamp_ns < self.episode_start_ns {
            return;
        }
        let p = proprio_of(s);
        if !p.iter().all(|v| v.is_finite()) {
            self.rejected_states += 1;
            return;
        }
        self.states[self.state_next % STATE_CAPACITY] = (s.header.stamp_ns, p);
        self.state_next += 1;
    }

    /// Robot states refused for a value that is not finite.
    pub fn rejected_states(&self) -> u64 {
        self.rejected_states
    }

    /// Points dropped from stored clouds for a coordinate that is not finite.
    pub fn rejected_points(&self) -> u64 {
        self.rejected_points
    }

    /// Stores a point cloud (copied into the ring).
    ///
    /// Points with a coordinate that is not finite (a depth camera's invalid pixels, a bad
    /// sender) are dropped here, counted in [`Self::rejected_points`]: one of them would make
    /// every distance in the downsampling NaN, and the chunk with it.
    pub fn push_cloud(&mut self, c: &PointCloud) {
        if c.header.stamp_ns < self.episode_start_ns {
            // Rendered before the episode began (it was in flight): not this episode's.
            return;
        }
        let stored = &mut *self.clouds[self.cloud_next];
        *stored = *c;
        let n = (stored.count as usize).min(POINT_CAPACITY);
        let mut kept = 0;
        for i in 0..n {
            let p = stored.points[i];
            if p.iter().all(|v| v.is_finite()) {
                stored.points[kept] = p;
                kept += 1;
            }
        }
        self.rejected_points += (n - kept) as u64;
        stored.count = kept as u32;
        self.cloud_next = (self.cloud_next + 1) % CLOUD_CAPACITY;
        self.cloud_count = (self.cloud_count + 1).min(CLOUD_CAPACITY);
    }

    fn stored_clouds(&self) -> impl Iterator<Item = (usize, &PointCloud)> {
        (0..self.cloud_count).map(|i| {
            let idx = (self.cloud_next + CLOUD_CAPACITY - 1 - i) % CLOUD_CAPACITY;
            (idx, &*self.clouds[idx])
        })
    }

    fn nearest_state(&self, stamp: u64) -> Option<[f32; PROPRIO_DIM]> {
        let n = self.state_next.min(STATE_CAPACITY);
        (0..n)
            .map(|i| &self.states[i])
            .min_by_key(|(s, _)| s.abs_diff(stamp))
            .filter(|(s, _)| s.abs_diff(stamp) <= MAX_STATE_SKEW_NS)
            .map(|(_, p)| *p)
    }

    /// Builds the observation for a request whose newest observation must be at or before
    /// `stamp_ns` (`u64::MAX` for the newest available). `out.points` must hold K·M points.
    /// Allocates nothing.
    pub fn build(&mut self, stamp_ns: u64, out: &mut Observation) -> Result<(), ObservationError> {
        let newest = self
            .stored_clouds()
            .filter(|(_, c)| c.header.stamp_ns <= stamp_ns)
            .max_by_key(|(_, c)| c.header.stamp_ns)
            .map(|(i, c)| (i, c.header.stamp_ns))
            .ok_or(if self.episode_start_ns > 0 && self.cloud_count == 0 {
                ObservationError::NoCloudThisEpisode
            } else {
                ObservationError::NoCloud
            })?;
        let m = out.points.len() / K_OBS;
        for k in 0..K_OBS {
            let back = (K_OBS - 1 - k) as u64 * ACTION_PERIOD_NS;
            let target = newest.1.saturating_sub(back);
            let (idx, stamp) = if back == 0 {
                newest
            } else {
                self.stored_clouds()
                    .filter(|(_, c)| c.header.stamp_ns <= newest.1)
                    .min_by_key(|(_, c)| c.header.stamp_ns.abs_diff(target))
                    .map(|(i, c)| (i, c.header.stamp_ns))
                    .unwrap_or(newest)
            };
            let cloud = &*self.clouds[idx];
            if cloud.valid().is_empty() {
                return Err(ObservationError::EmptyCloud);
            }
            out.proprio[k] = self.nearest_state(stamp).ok_or(ObservationError::NoState)?;
            out.stamps_ns[k] = stamp;
            self.picked[k] = idx;
            farthest_point_sample(
                cloud.valid(),
                &mut out.points[k * m..(k + 1) * m],
                &mut self.dist,
            );
        }
        Ok(())
    }

    /// The full clouds used by the last [`ObservationHistory::build`], oldest first.
    pub fn last_frames(&self) -> [&PointCloud; K_OBS] {
        std::array::from_fn(|k| &*self.clouds[self.picked[k]])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(stamp_ns: u64, x: f64) -> RobotState {
        let mut s = RobotState::default();
        s.header.stamp_ns = stamp_ns;
        s.tcp_pose = [x, -0.6, 0.3, 0.0, std::f64::consts::PI, 0.0];
        s.gripper = 1.0;
        s
    }

    fn cloud(stamp_ns: u64, n: usize) -> PointCloud {
        let mut c = PointCloud::default();
        c.header.stamp_ns = stamp_ns;
        c.count = n as u32;
        for (i, p) in c.points.iter_mut().take(n).enumerate() {
            *p = [i as f32 * 0.01, -0.6, 0.0];
        }
        c
    }

    #[test]
    fn a_non_finite_point_is_dropped_and_the_observation_stays_finite() {
        let mut h = ObservationHistory::new();
        for k in 0..3u64 {
            let t = k * ACTION_PERIOD_NS;
            h.push_state(&state(t, 0.0));
            let mut c = cloud(t, 50);
            c.points[7] = [f32::NAN, 0.0, 0.0];
            c.points[20] = [0.0, f32::INFINITY, 0.0];
            h.push_cloud(&c);
        }
        assert_eq!(h.rejected_points(), 6);
        let mut out = Observation::zeros(16);
        h.build(u64::MAX, &mut out).unwrap();
        assert!(out.points.iter().flatten().all(|v| v.is_finite()));
        assert_eq!(h.last_frames()[0].count, 48);
    }

    #[test]
    fn a_non_finite_robot_state_is_not_stored() {
        let mut h = ObservationHistory::new();
        h.push_state(&state(0, 0.1));
        h.push_state(&state(1_000_000, f64::NAN));
        assert_eq!(h.rejected_states(), 1);
        h.push_cloud(&cloud(1_000_000, 10));
        let mut out = Observation::zeros(4);
        h.build(u64::MAX, &mut out).unwrap();
        assert!(out.proprio.iter().flatten().all(|v| v.is_finite()));
    }

    #[test]
    fn a_new_episode_sees_none_of_the_one_before() {
        let mut h = ObservationHistory::new();
        // The previous episode: the arm at x = 0.3, clouds every 66 ms up to 2.0 s.
        for k in 0..30u64 {
            let t = k * 66_000_000;
            h.push_state(&state(t, 0.3));
            h.push_cloud(&cloud(t, 10));
        }
        let start = 2_250_000_000;
        h.begin_episode(start);
        let mut out = Observation::zeros(4);
        // Before the episode's first cloud: no observation, with the reason.
        assert_eq!(
            h.build(u64::MAX, &mut out),
            Err(ObservationError::NoCloudThisEpisode)
        );
        // A state and a cloud still in flight from before the start are not taken.
        h.push_state(&state(start - 1, 0.3));
        h.push_cloud(&cloud(start - 1, 10));
        assert_eq!(
            h.build(u64::MAX, &mut out),
            Err(ObservationError::NoCloudThisEpisode)
        );
        // The new episode's first frame: the arm at x = 0.0; it repeats as the older frame.
        h.push_state(&state(start + 10_000_000, 0.0));
        h.push_cloud(&cloud(start + 20_000_000, 10));
        h.build(u64::MAX, &mut out).unwrap();
        assert_eq!(out.stamps_ns, [start + 20_000_000; K_OBS]);
        for p in &out.proprio {
            assert!(
                p[0].abs() < 1e-6,
                "proprio from the previous episode: {p:?}"
            );
        }
    }

    #[test]
    fn clouds_stamped_after_the_start_are_kept() {
        let mut h = ObservationHistory::new();
        for k in 0..4u64 {
            let t = 1_000_000_000 + k * 50_000_000;
            h.push_state(&state(t, 0.1));
            h.push_cloud(&cloud(t, 10));
        }
        // The start falls between the second and third cloud: those two stay.
        h.begin_episode(1_060_000_000);
        let mut out = Observation::zeros(4);
        h.build(u64::MAX, &mut out).unwrap();
        assert_eq!(out.stamps_ns, [1_100_000_000, 1_150_000_000]);
    }
}

//! A fixed depth camera (like the paper's external time-of-flight camera): one ray per pixel
//! cast against the scene's solids, the table cropped, range noise along the ray, random
//! dropout, and a fixed maximum point count.
//!
//! Camera frame as in OpenCV: x right, y down, z along the optical axis.

use super::contact::Body;
use super::shape::Shape;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use shm_types::camera_to_inference::PointCloud;
use shm_types::dims::POINT_CAPACITY;
use shm_types::pose::Pose;

/// Camera settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraConfig {
    /// Pose of the camera frame in the base frame.
    pub pose: Pose,
    /// Image width, pixels (one ray each).
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Horizontal field of view, rad.
    pub hfov: f64,
    /// Vertical field of view, rad.
    pub vfov: f64,
    /// Standard deviation of the range noise along each ray, m.
    pub range_noise: f64,
    /// Probability that a pixel returns nothing.
    pub dropout: f64,
    /// Largest number of points published (at most the payload capacity, 4096).
    pub max_points: usize,
    /// Points at or below this height are table and are cropped, m.
    pub table_crop: f64,
    /// Largest range, m.
    pub max_range: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            pose: look_at(
                &Vector3::new(0.11, -1.25, 0.62),
                &Vector3::new(0.11, -0.70, 0.02),
            ),
            width: 160,
            height: 120,
            // Orbbec Femto Mega narrow field of view: 75° × 65°.
            hfov: 75f64.to_radians(),
            vfov: 65f64.to_radians(),
            range_noise: 0.0015,
            dropout: 0.02,
            max_points: 2048,
            table_crop: 0.004,
            max_range: 3.0,
        }
    }
}

/// Camera pose at `eye` looking at `target` with the image's x axis horizontal.
pub fn look_at(eye: &Vector3<f64>, target: &Vector3<f64>) -> Pose {
    let z = (target - eye).normalize();
    let mut x = z.cross(&Vector3::z());
    if x.norm() < 1e-9 {
        x = Vector3::x();
    }
    let x = x.normalize();
    let y = z.cross(&x);
    let m = Matrix3::from_columns(&[x, y, z]);
    Pose::new(
        *eye,
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)),
    )
}

/// The depth camera with its preallocated buffers.
#[derive(Clone, Debug)]
pub struct DepthCamera {
    config: CameraConfig,
    /// World ray direction per pixel, row-major.
    rays: Vec<Vector3<f64>>,
    scratch: Vec<[f32; 3]>,
    rng: StdRng,
    fx: f64,
    fy: f64,
}

/// A solid the camera sees, with its image-space bounding rectangle.
#[derive(Clone, Copy, Debug)]
struct Visible {
    shape: Shape,
    pose: Pose,
    rect: [usize; 4],
}

impl DepthCamera {
    /// A camera; its noise and dropout draw from `seed`.
    pub fn new(mut config: CameraConfig, seed: u64) -> Self {
        config.max_points = config.max_points.min(POINT_CAPACITY);
        let fx = config.width as f64 / 2.0 / (config.hfov / 2.0).tan();
        let fy = config.height as f64 / 2.0 / (config.vfov / 2.0).tan();
        let (cx, cy) = (config.width as f64 / 2.0, config.height as f64 / 2.0);
        let mut rays = Vec::with_capacity(config.width * config.height);
        for v in 0..config.height {
            for u in 0..config.width {
                let d = Vector3::new((u as f64 + 0.5 - cx) / fx, (v as f64 + 0.5 - cy) / fy, 1.0);
                rays.push(config.pose.rotation * d.normalize());
            }
        }
        Self {
            scratch: Vec::with_capacity(config.width * config.height),
            rays,
            rng: StdRng::seed_from_u64(seed),
            config,
            fx,
            fy,
        }
    }

    /// The settings.
    pub fn config(&self) -> &CameraConfig {
        &self.config
    }

    fn rect(&self, b: &Body) -> [usize; 4] {
        let full = [0, self.config.width, 0, self.config.height];
        let r = b.shape.bounding_radius();
        let c = b.pose.position + b.pose.rotation * Vector3::new(0.0, 0.0, b.shape.height() / 2.0);
        let (mut u0, mut u1, mut v0, mut v1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for k in 0..8 {
            let corner = c + Vector3::new(
                if k & 1 == 0 { -r } else { r },
                if k & 2 == 0 { -r } else { r },
                if k & 4 == 0 { -r } else { r },
            );
            let p = self
                .config
                .pose
                .rotation
                .inverse_transform_vector(&(corner - self.config.pose.position));
            if p.z <= 1e-3 {
                return full;
            }
            let u = p.x / p.z * self.fx + self.config.width as f64 / 2.0;
            let v = p.y / p.z * self.fy + self.config.height as f64 / 2.0;
            u0 = u0.min(u);
            u1 = u1.max(u);
            v0 = v0.min(v);
            v1 = v1.max(v);
        }
        let clampu = |x: f64| x.clamp(0.0, self.config.width as f64) as usize;
        let clampv = |x: f64| x.clamp(0.0, self.config.height as f64) as usize;
        [
            clampu(u0.floor()),
            clampu(u1.ceil() + 1.0),
            clampv(v0.floor()),
            clampv(v1.ceil() + 1.0),
        ]
    }

    /// Capture the solids into `out` (stamp and sequence set by the caller's header), returning
    /// the number of points. Allocation-free after construction for up to 16 solids.
    pub fn capture(&mut self, bodies: &[Body], out: &mut PointCloud) -> usize {
        let mut visible = [Visible {
            shape: Shape::Cylinder {
                radius: 0.0,
                height: 0.0,
            },
            pose: Pose::identity(),
            rect: [0; 4],
        }; 16];
        let n = bodies.len().min(16);
        for (slot, b) in visible.iter_mut().zip(bodies.iter()) {
            *slot = Visible {
                shape: b.shape,
                pose: b.pose,
                rect: self.rect(b),
            };
        }
        let visible = &visible[..n];
        self.scratch.clear();
        let o = self.config.pose.position;
        let (w, cfg) = (self.config.width, self.config);
        for (i, d) in self.rays.iter().enumerate() {
            let (u, v) = (i % w, i / w);
            let mut best = cfg.max_range;
            for s in visible {
                if u >= s.rect[0]
                    && u < s.rect[1]
                    && v >= s.rect[2]
                    && v < s.rect[3]
                    && let Some(t) = s.shape.raycast(&s.pose, &o, d)
                    && t < best
                {
                    best = t;
                }
            }
            if best >= cfg.max_range {
                continue; // nothing but the table (cropped) or nothing at all
            }
            if d.z < 0.0 && -o.z / d.z < best {
                continue; // the table is in front
            }
            if self.rng.random::<f64>() < cfg.dropout {
                continue;
            }
            let noise: f64 = self.rng.sample(StandardNormal);
            let p = o + d * (best + noise * cfg.range_noise);
            if p.z <= cfg.table_crop {
                continue;
            }
            self.scratch.push([p.x as f32, p.y as f32, p.z as f32]);
        }
        // Fixed maximum count: a uniform random subset (partial Fisher–Yates), order kept random.
        let n = self.scratch.len().min(cfg.max_points);
        for k in 0..n {
            let j = self.rng.random_range(k..self.scratch.len());
            self.scratch.swap(k, j);
        }
        out.points[..n].copy_from_slice(&self.scratch[..n]);
        out.count = n as u32;
        n
    }
}

//! The depth camera against the analytic geometry: points on visible surfaces within the
//! noise, occluded faces absent, the table cropped, the point count bounded.

use nalgebra::Vector3;
use shm_types::camera_to_inference::PointCloud;
use shm_types::pose::Pose;
use tabletop::camera::{CameraConfig, DepthCamera};
use tabletop::shape::{Shape, to_local};
use tabletop::task::{Placement, TaskGeometry, TaskKind};
use tabletop::{Body, Scene};

fn bodies(scene: &Scene) -> Vec<Body> {
    let mut b = vec![*scene.object()];
    b.extend(scene.fixtures().copied());
    b.extend(
        scene
            .gripper_solids()
            .map(|(shape, pose)| Body { shape, pose }),
    );
    b
}

fn capture(cfg: CameraConfig, bodies: &[Body]) -> Vec<[f32; 3]> {
    let mut cam = DepthCamera::new(cfg, 7);
    let mut cloud = Box::<PointCloud>::default();
    let n = cam.capture(bodies, &mut cloud);
    assert_eq!(n, cloud.count as usize);
    cloud.valid().to_vec()
}

fn distance_to_scene(p: &Vector3<f64>, bodies: &[Body]) -> f64 {
    bodies
        .iter()
        .map(|b| b.shape.surface_distance(&b.pose, p))
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn points_lie_on_surfaces_within_the_noise() {
    for kind in TaskKind::ALL {
        let scene = Scene::new(TaskGeometry::paper(kind), Placement::at(0.03, -0.66));
        let b = bodies(&scene);
        let cfg = CameraConfig {
            max_points: 4096,
            ..CameraConfig::default()
        };
        let sigma = cfg.range_noise;
        let pts = capture(cfg, &b);
        assert!(
            pts.len() > 200,
            "{}: only {} points",
            kind.name(),
            pts.len()
        );
        let mut worst = 0.0f64;
        for p in &pts {
            let v = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            worst = worst.max(distance_to_scene(&v, &b));
            assert!(v.z > cfg.table_crop, "table point {v:?}");
        }
        assert!(
            worst < 6.0 * sigma,
            "{}: a point {worst} m off every surface",
            kind.name()
        );
        // Noise-free, the points are on the surfaces up to rounding.
        let exact = capture(
            CameraConfig {
                range_noise: 0.0,
                dropout: 0.0,
                max_points: 4096,
                ..cfg
            },
            &b,
        );
        for p in &exact {
            let v = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            assert!(distance_to_scene(&v, &b) < 1e-5);
        }
    }
}

#[test]
fn occluded_faces_are_absent_and_visible_ones_present() {
    // A lone cube in front of the camera (which looks along +y from y = −1.25).
    let h = 0.057;
    let cube = Body {
        shape: Shape::Box {
            half_x: h / 2.0,
            half_y: h / 2.0,
            height: h,
        },
        pose: Pose::new(
            Vector3::new(0.1, -0.7, 0.0),
            nalgebra::UnitQuaternion::identity(),
        ),
    };
    let cfg = CameraConfig {
        range_noise: 0.0,
        dropout: 0.0,
        max_points: 4096,
        ..CameraConfig::default()
    };
    let pts = capture(cfg, &[cube]);
    let face = |pred: &dyn Fn(&Vector3<f64>) -> bool| {
        pts.iter()
            .map(|p| {
                to_local(
                    &cube.pose,
                    &Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64),
                )
            })
            .filter(|l| pred(l))
            .count()
    };
    let inner = |a: f64| a.abs() < h / 2.0 - 0.002;
    let front =
        face(&|l| (l.y + h / 2.0).abs() < 1e-5 && inner(l.x) && l.z > 0.002 && l.z < h - 0.002);
    let top = face(&|l| (l.z - h).abs() < 1e-5 && inner(l.x) && inner(l.y));
    let back = face(&|l| (l.y - h / 2.0).abs() < 1e-4 && inner(l.x));
    let bottom = face(&|l| l.z.abs() < 1e-4 && inner(l.x) && inner(l.y));
    assert!(front > 20 && top > 20, "front {front}, top {top}");
    assert_eq!(back, 0, "points on the far face");
    assert_eq!(bottom, 0, "points on the bottom face");
    // A second cube right behind the first is partly hidden: no point of it lies in the
    // shadow of the first.
    let mut hidden = cube;
    hidden.pose.position.y += 0.07;
    let both = capture(cfg, &[cube, hidden]);
    let eye = cfg.pose.position;
    for p in &both {
        let v = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        if hidden.shape.surface_distance(&hidden.pose, &v) < 1e-5 {
            let d = (v - eye).normalize();
            let t = cube.shape.raycast(&cube.pose, &eye, &d);
            assert!(
                t.is_none_or(|t| t >= (v - eye).norm() - 1e-6),
                "occluded point {v:?} seen"
            );
        }
    }
}

#[test]
fn the_point_count_is_bounded_and_dropout_thins() {
    let scene = Scene::new(
        TaskGeometry::paper(TaskKind::PickPlace),
        Placement::at(0.0, -0.7),
    );
    let b = bodies(&scene);
    let full = CameraConfig {
        dropout: 0.0,
        max_points: 4096,
        ..CameraConfig::default()
    };
    let all = capture(full, &b).len();
    assert_eq!(
        capture(
            CameraConfig {
                max_points: 100,
                ..full
            },
            &b
        )
        .len(),
        100
    );
    let thinned = capture(
        CameraConfig {
            dropout: 0.5,
            ..full
        },
        &b,
    )
    .len();
    assert!(
        thinned < all * 6 / 10 && thinned > all * 4 / 10,
        "{thinned} of {all}"
    );
    // More than the payload capacity is clamped to it.
    let cam = DepthCamera::new(
        CameraConfig {
            max_points: 100_000,
            ..full
        },
        1,
    );
    assert_eq!(cam.config().max_points, shm_types::dims::POINT_CAPACITY);
}

#[test]
fn live_scene_publishes_on_a_fixed_grid_and_rejects_bad_states() {
    use shm_types::header::Header;
    use shm_types::rt_to_inference::RobotState;
    use tabletop::live::LiveScene;
    let g = TaskGeometry::paper(TaskKind::PickPlace);
    let mut live = LiveScene::new(
        g,
        Placement::at(0.0, -0.7),
        CameraConfig::default(),
        15.0,
        1,
    );
    let mut state = RobotState {
        header: Header::new(1, 0),
        gripper: 1.0,
        ..Default::default()
    };
    state.tcp_pose = [0.0, -0.62, 0.32, std::f64::consts::PI, 0.0, 0.0];
    let mut stamps = Vec::new();
    for k in 0..125u64 {
        let now = k * 8_000_000;
        live.on_robot_state(&state, now);
        if let Some(c) = live.poll(now) {
            assert!(c.count > 0);
            stamps.push(c.header.stamp_ns);
        }
    }
    // One second at 15 Hz: 15 clouds, 66.7 ms apart (to the 8 ms input grid).
    assert_eq!(stamps.len(), 15);
    assert!(
        stamps
            .windows(2)
            .all(|w| (w[1] - w[0]).abs_diff(66_666_666) <= 8_000_000)
    );
    let mut bad = state;
    bad.tcp_pose[0] = f64::NAN;
    live.on_robot_state(&bad, 2_000_000_000);
    bad = state;
    bad.header.layout_version = 99;
    live.on_robot_state(&bad, 2_000_000_000);
    assert_eq!(live.rejected, 2);
    assert_eq!(live.scene().tcp().position.z, 0.32);
}

//! The paced chunk clock: a policy asking for more speed than the envelope allows keeps its
//! path when paced, and cuts its corner when its rows are read on the wall clock.

use crate::common::PerfectRobot;
use nalgebra::{UnitQuaternion, Vector3};
use rt_loop::control_core::{Command, ControlCore, CoreConfig, CycleInput};
use shm_types::dims::{ACTION_PERIOD_NS, CONTROL_PERIOD_NS, H_PRED};
use shm_types::header::Header;
use shm_types::inference_to_rt::{ActionChunk, WireAction};
use shm_types::rt_to_inference::ChunkRequest;
use shm_types::{Action, Pose};

const T0: u64 = 1_000_000_000;
/// Each leg of the L, m.
const LEG: f64 = 0.15;
/// The policy's speed along the L: twice the envelope's 0.25 m/s.
const POLICY_SPEED: f64 = 0.5;
/// Inference latency, ns.
const LATENCY_NS: u64 = 60_000_000;

fn corner() -> Vector3<f64> {
    Vector3::new(0.45 + LEG, -0.15, 0.35)
}

/// The point at arc length `s` along the L: +x for one leg, then +y for the other.
fn along(s: f64) -> Vector3<f64> {
    let s = s.clamp(0.0, 2.0 * LEG);
    if s <= LEG {
        Vector3::new(0.45 + s, -0.15, 0.35)
    } else {
        corner() + Vector3::new(0.0, s - LEG, 0.0)
    }
}

/// Arc length of the L's point nearest `p`, and the distance to it.
fn project(p: &Vector3<f64>) -> (f64, f64) {
    let s1 = (p.x - 0.45).clamp(0.0, LEG);
    let s2 = LEG + (p.y + 0.15).clamp(0.0, LEG);
    let d1 = (p - along(s1)).norm();
    let d2 = (p - along(s2)).norm();
    if d1 <= d2 { (s1, d1) } else { (s2, d2) }
}

fn action_at(s: f64) -> Action {
    let rotation = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    Action::new(Pose::new(along(s), rotation), 0.0)
}

/// A policy that plans from where the robot is along the L at `POLICY_SPEED`: row 0 where the
/// robot was measured at the request, row `first` where it would be at the requested start
/// had it kept the policy's speed.
fn plan(req: &ChunkRequest, measured: &Vector3<f64>, first: usize) -> ActionChunk {
    let mut c = ActionChunk {
        header: Header::new(req.request_seq, req.header.stamp_ns),
        request_seq: req.request_seq,
        start_stamp_ns: req.start_stamp_ns,
        observation_stamp_ns: req.observation_stamp_ns,
        first_index: first as u32,
        ..ActionChunk::default()
    };
    let (s0, _) = project(measured);
    let row_s = POLICY_SPEED * ACTION_PERIOD_NS as f64 * 1e-9;
    for k in 0..H_PRED {
        let s = s0 + row_s * k as f64;
        c.actions[k] = WireAction::from_action(&action_at(s));
    }
    c
}

/// What one run shows.
struct Outcome {
    /// Largest distance of a command from the L, m.
    off_path_m: f64,
    /// Largest distance of a command from the corrected target, m (the core's own figure).
    behind_target_m: f64,
    /// Where the last command is, m along the L.
    end_s: f64,
    /// Cycles the chunk clock ran slow.
    paced_cycles: u64,
    /// Chunks requested, and accepted.
    requests: u64,
    accepted: u64,
    /// Every request's start stamp lay ahead of the wall clock at the request.
    stamps_ahead: bool,
}

fn run(pace_fraction: f64, seconds: f64) -> Outcome {
    let mut config = CoreConfig::default();
    config.schedule.pace_fraction = pace_fraction;
    config.validate().unwrap();
    let mut robot = PerfectRobot::at(&action_at(0.0), T0);
    let mut core = ControlCore::new(config, &robot.feedback, T0, 1);
    let mut now = T0;
    let mut pending: Option<(u64, ActionChunk)> = None;
    let mut out = Outcome {
        off_path_m: 0.0,
        behind_target_m: 0.0,
        end_s: 0.0,
        paced_cycles: 0,
        requests: 0,
        accepted: 0,
        stamps_ahead: true,
    };
    let cycles = (seconds * 1e9 / CONTROL_PERIOD_NS as f64) as usize;
    for _ in 0..cycles {
        now += CONTROL_PERIOD_NS;
        let chunk = match pending {
            Some((due, c)) if now >= due => {
                pending = None;
                Some(c)
            }
            _ => None,
        };
        let o = core.step(&CycleInput {
            now_ns: now,
            robot: &robot.feedback,
            nudge: None,
            chunk: chunk.as_ref(),
        });
        out.accepted += u64::from(o.chunk_accepted);
        if let Some(r) = &o.request {
            out.requests += 1;
            out.stamps_ahead &= r.start_stamp_ns >= r.header.stamp_ns;
            let first = ((r.start_stamp_ns - r.observation_stamp_ns) / ACTION_PERIOD_NS) as usize;
            let measured = robot.feedback.tcp_pose.position;
            pending = Some((now + LATENCY_NS, plan(r, &measured, first.min(4))));
        }
        robot.apply(&o.command, now);
        if let Command::Servo { pose, .. } = o.command {
            let (s, d) = project(&pose.position);
            out.off_path_m = out.off_path_m.max(d);
            out.end_s = s;
        }
    }
    out.behind_target_m = core.stats().max_deviation_m;
    out.paced_cycles = core.schedule().paced;
    out
}

#[test]
fn a_paced_target_keeps_the_policys_path_at_the_robots_speed() {
    let paced = run(0.8, 3.0);
    let unpaced = run(0.0, 3.0);
    // Unpaced, the target runs at twice the envelope's speed: the command trails it by
    // centimetres and, at the corner, heads straight for it across the inside of the L.
    assert!(
        unpaced.behind_target_m > 0.02,
        "{}",
        unpaced.behind_target_m
    );
    assert!(unpaced.off_path_m > 0.005, "{}", unpaced.off_path_m);
    assert_eq!(unpaced.paced_cycles, 0);
    // Paced at 0.8 × 0.25 m/s, slowing for the turn, the command stays within millimetres of
    // the L and of its target, and still gets to the end of the path (0.30 m at 0.2 m/s:
    // 1.5 s and the latency). At the corner it overshoots by 4–6 mm: the target turns at
    // 35 mm/s, and the generator closes the error across its motion within the 10 % of
    // speed left to it.
    assert!(paced.off_path_m < 0.008, "{}", paced.off_path_m);
    assert!(paced.behind_target_m < 0.015, "{}", paced.behind_target_m);
    assert!(paced.paced_cycles > 100, "{}", paced.paced_cycles);
    assert!(paced.end_s > 2.0 * LEG - 0.002, "{}", paced.end_s);
    for o in [&paced, &unpaced] {
        // Every chunk answered in time was taken: the stamps stay on the wall clock.
        assert!(
            o.requests >= 2 && o.accepted + 1 >= o.requests,
            "{} {}",
            o.requests,
            o.accepted
        );
        assert!(o.stamps_ahead);
    }
}

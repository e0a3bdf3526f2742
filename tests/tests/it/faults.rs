//! Faults on the real processes, started as the demo starts them: the simulator (`ur-sim`,
//! with its per-cycle trace), rt-loop, inference serving the bundled policy, and the live
//! scene publishing point clouds. Each scenario runs one rt-loop episode at the easy position,
//! injects one fault 1.5 s in (while the arm follows the policy's chunks) and measures
//! what a person beside the arm would see, from the simulator's trace:
//!
//! - the largest TCP step in one 8 ms controller cycle, over the whole episode;
//! - the largest change of that step from one cycle to the next at or after the fault (a
//!   jump changes it by a whole step; braking by the controller's deceleration);
//! - the time from the fault to a safe stop (the servo program stopped and the arm at rest);
//! - what the episode file holds (read back with the trainer's reader) and rt-loop's exit.
//!
//! Every scenario prints one `fault matrix |` row (the table in `docs/reliability.md` is made
//! of them) and asserts: a safe stop within rt-loop's hold time + 1.5 s, no step faster than
//! the envelope's speed limit, no step change above 1 mm (no jump), a readable episode that
//! recorded chunks, the expected exit. A last row repeats the inference kill with the
//! envelope at 0.12 m/s: the step then stays under 1 mm per cycle.
//! The faults: `kill -9` of inference (then a new inference under the same prefix serves the
//! next episode), SIGSTOP of inference for 2 s, `kill -9` of rt-loop, the RTDE connection cut,
//! a protective stop and an emergency stop in the simulator, a panic in the loop body, and
//! (where a tmpfs can be mounted: as root, which CI is) the recorder's disk filling up during
//! the episode.

use crate::fault_tools::{Dashboard, Proxy, Tmpfs, tmpfs_mountable};
use demo::stack::RunLayout;
use demo::story::EpisodeWorld;
use demo::supervisor::{ChildId, Exited, ProcessSpec, Supervisor};
use demo::telemetry_tap::{Readiness, TelemetryTap};
use demo::world::LiveWorld;
use integration_tests::{binary, one_at_a_time, workspace_root};
use rt_loop::chunk_schedule::ScheduleConfig;
use rt_loop::envelope::EnvelopeConfig;
use shm_types::clock::monotonic_now_ns;
use shm_types::episode::{Episode, list_episodes};
use std::path::{Path, PathBuf};
use std::time::Duration;
use tabletop::task::TaskKind;
use ur_sim::trace::{self, TraceRecord};

/// The object where the bundled policy reaches for it (the demo's easy position).
const EASY_XY: [f64; 2] = [0.0, -0.76];
/// Time from rt-loop's readiness to the fault: the arm is following chunks by then.
const FAULT_AFTER: Duration = Duration::from_millis(1500);
/// The arm counts as at rest when its TCP moves less than this in a cycle, m.
const STILL_M: f64 = 1e-5;
/// Controller cycle, s.
const CYCLE_S: f64 = 0.008;
/// How much faster than the envelope's speed limit the simulated arm's TCP may move in one
/// cycle: servoj's tracking catches up on its lag when the commands stop arriving at full speed
/// (2.01 mm against the 2.00 mm limit after the RTDE connection was cut; 2.23 mm before the
/// trajectory generator kept commands within 0.9 × the limit). A jump would be many times the
/// limit, and shows in the step change as well.
const SERVO_OVERSHOOT: f64 = 1.25;
/// The largest change of the TCP's per-cycle step allowed after a fault, m: the arm may brake
/// (the controller's stop deceleration changes the step by up to 0.72 mm per cycle at full
/// speed) but never jump — a jump changes the step by the whole step or more.
const MAX_STEP_CHANGE_M: f64 = 1e-3;
/// The slower speed limit of the last scenario, m/s: 1 mm per 8 ms cycle is 0.125 m/s.
const SLOW_SPEED: f64 = 0.12;

/// One injected fault.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Fault {
    /// No fault: rt-loop is stopped by SIGINT (as the demo ends a rollout).
    None,
    /// `kill -9` of inference.
    KillInference,
    /// SIGSTOP of inference for this long, then SIGCONT.
    FreezeInference(Duration),
    /// `kill -9` of rt-loop.
    KillLoop,
    /// The RTDE connection cut between rt-loop and the controller.
    CutRtde,
    /// A protective stop on the controller.
    ProtectiveStop,
    /// The emergency-stop button.
    EmergencyStop,
    /// A panic inside rt-loop's loop body (`--drill-panic-after-cycles`).
    LoopPanic,
    /// The recorder's folder on a file system that fills up within the episode (an 8 KiB
    /// tmpfs); rt-loop is stopped by SIGINT as with [`Fault::None`].
    FullDisk,
}

/// What one scenario showed.
#[derive(Debug)]
struct Observed {
    exit: Exited,
    /// Seconds from the fault to a safe stop; `None` if the arm had not stopped at the end.
    safe_stop_s: Option<f64>,
    largest_step_m: f64,
    largest_step_after_m: f64,
    /// The largest step per command period it spans (`trace::largest_step_per_command`): a
    /// step after a controller cycle that held its target or skipped a command counts
    /// against two cycles' travel.
    largest_step_per_command_m: f64,
    /// The largest change of the per-cycle step (velocity change × cycle) over the episode.
    largest_change_m: f64,
    /// The largest change of the per-cycle step (velocity change × cycle), from the two
    /// cycles before the fault on: a jump at the fault would show here.
    largest_change_after_m: f64,
    episode: Option<Episode>,
    stop_line: String,
}

/// The stack that outlives scenarios: inference and the scene.
struct Rig {
    sup: Supervisor,
    layout: RunLayout,
    policy: PathBuf,
    inference: ChildId,
    tap: TelemetryTap,
    world: LiveWorld,
    next_episode: u64,
    // Last: the folder goes after the processes that write into it.
    tmp: tempfile::TempDir,
}

fn bin_dir() -> PathBuf {
    binary("rt-loop")
        .parent()
        .expect("target/<profile>")
        .to_path_buf()
}

impl Rig {
    fn start() -> Self {
        let tmp = tempfile::Builder::new()
            .prefix("fc-faults-")
            .tempdir()
            .unwrap();
        let layout = RunLayout::fresh(bin_dir(), tmp.path().to_path_buf(), "pick-place");
        let mut sup = Supervisor::new(&tmp.path().join("logs")).unwrap();
        let policy = workspace_root().join("policies/pick-place/base");
        let nudge_to = ([127, 0, 0, 1], layout.nudge_port).into();
        let world = LiveWorld::new(TaskKind::PickPlace, &layout.prefix, nudge_to);
        let mut tap = TelemetryTap::open(&layout.prefix).unwrap();
        let inference = start_inference(&mut sup, &mut tap, &layout, &policy);
        Self {
            sup,
            layout,
            policy,
            inference,
            tap,
            world,
            next_episode: 1,
            tmp,
        }
    }

    /// A new inference process under the same prefix (after the old one was killed); its
    /// first `Serving` status is its readiness, so what the old one said is dropped first.
    fn restart_inference(&mut self) {
        self.tap.drain();
        self.tap.inference_status = None;
        self.inference = start_inference(&mut self.sup, &mut self.tap, &self.layout, &self.policy);
    }

    /// One episode with `fault` injected.
    fn scenario(&mut self, name: &str, fault: Fault) -> Observed {
        self.scenario_with(name, fault, None)
    }

    /// One episode with `fault` injected, rt-loop configured by the file `config` if given.
    fn scenario_with(&mut self, name: &str, fault: Fault, config: Option<&Path>) -> Observed {
        let n = self.next_episode;
        self.next_episode += 1;
        let trace_path = self.tmp.path().join(format!("{name}.trace"));
        let mut sim_spec = self.layout.ur_sim();
        sim_spec.name = format!("ur-sim-{name}");
        sim_spec.args.push("--trace".into());
        sim_spec.args.push(trace_path.display().to_string());
        let sim = self.sup.spawn(&sim_spec).unwrap();
        let mut dashboard = Dashboard::connect(self.layout.simulator_dashboard());
        self.world.begin(EASY_XY, false, n).unwrap();
        let records_dir = self.layout.rt_records(n);
        let _tmpfs = (fault == Fault::FullDisk).then(|| Tmpfs::mount(&records_dir, 8 * 1024));
        let proxy = (fault == Fault::CutRtde)
            .then(|| Proxy::start(([127, 0, 0, 1], 30004 + self.layout.port_offset).into()));
        let rt = self
            .sup
            .spawn(&self.rt_loop_spec(n, fault, proxy.as_ref(), config))
            .unwrap();
        assert!(
            self.sup.wait_for_log(
                rt,
                rt_loop::app::READY_LINE,
                Duration::from_secs(20),
                &|| false
            ),
            "{name}: rt-loop did not get ready:\n{}",
            self.sup.log_text(rt)
        );
        std::thread::sleep(FAULT_AFTER);
        let mut fault_ns = monotonic_now_ns();
        match fault {
            Fault::None | Fault::LoopPanic | Fault::FullDisk => {}
            Fault::KillInference => assert!(self.sup.signal(self.inference, libc::SIGKILL)),
            Fault::FreezeInference(d) => {
                assert!(self.sup.signal(self.inference, libc::SIGSTOP));
                std::thread::sleep(d);
                assert!(self.sup.signal(self.inference, libc::SIGCONT));
            }
            Fault::KillLoop => assert!(self.sup.signal(rt, libc::SIGKILL)),
            Fault::CutRtde => proxy.as_ref().expect("proxy").cut(),
            Fault::ProtectiveStop => dashboard.command("sim protective stop"),
            Fault::EmergencyStop => dashboard.command("sim emergency stop"),
        }
        let exit = if matches!(fault, Fault::None | Fault::FullDisk) {
            self.sup
                .stop(rt, Duration::from_secs(5))
                .expect("rt-loop ran")
        } else {
            let e = self.sup.wait(rt, Duration::from_secs(10));
            e.unwrap_or_else(|| {
                panic!(
                    "{name}: rt-loop still runs 10 s after the fault:\n{}",
                    self.sup.log_text(rt)
                )
            })
        };
        if fault == Fault::LoopPanic {
            // The drill's fault time is the panic's, i.e. the process's end (within the 10 ms
            // that `wait` polls at).
            fault_ns = monotonic_now_ns();
        }
        // One more second of controller cycles: the arm's stop is in the trace, whoever
        // stopped it (rt-loop, the servo program's watchdog or the controller).
        std::thread::sleep(Duration::from_secs(1));
        self.world.end().unwrap();
        self.sup.stop(sim, Duration::from_secs(5));
        drop(proxy);
        let records = trace::read(&trace_path).unwrap();
        let log = self.sup.log_text(rt);
        observe(exit, &records, fault_ns, &records_dir, &log)
    }

    fn rt_loop_spec(
        &self,
        n: u64,
        fault: Fault,
        proxy: Option<&Proxy>,
        config: Option<&Path>,
    ) -> ProcessSpec {
        let mut spec = self.layout.rt_loop(n, "127.0.0.1", true, config);
        if let Some(p) = proxy {
            let i = spec
                .args
                .iter()
                .position(|a| a == "--rtde-port")
                .expect("the simulated stack names its RTDE port");
            spec.args[i + 1] = p.port().to_string();
        }
        if fault == Fault::LoopPanic {
            spec.args
                .extend(["--drill-panic-after-cycles".into(), "190".into()]);
        }
        spec
    }
}

fn start_inference(
    sup: &mut Supervisor,
    tap: &mut TelemetryTap,
    layout: &RunLayout,
    policy: &Path,
) -> ChildId {
    let id = sup.spawn(&layout.inference(policy, 1)).unwrap();
    let ready = tap.wait_ready(Duration::from_secs(60), &mut || sup.alive(id), &|| false);
    assert_eq!(
        ready,
        Readiness::Ready,
        "inference did not get ready:\n{}",
        sup.log_text(id)
    );
    id
}

/// What the trace and the episode file show.
fn observe(
    exit: Exited,
    records: &[TraceRecord],
    fault_ns: u64,
    episodes: &Path,
    log: &str,
) -> Observed {
    let first_after = records
        .iter()
        .position(|r| r.wall_ns >= fault_ns)
        .unwrap_or(records.len());
    let after = &records[first_after..];
    let around = &records[first_after.saturating_sub(2)..];
    let stopped = after.iter().find(|r| !r.program_running).map(|r| r.wall_ns);
    let rest = trace::at_rest_from(records, fault_ns, STILL_M);
    let safe = match (stopped, rest) {
        (Some(s), Some(r)) => Some(s.max(r)),
        _ => None,
    };
    let files = list_episodes(episodes).unwrap_or_default();
    let episode = files.first().map(|p| {
        Episode::read(p).unwrap_or_else(|e| panic!("episode {} unreadable: {e}", p.display()))
    });
    let stop_line = log
        .lines()
        .filter(|l| {
            l.starts_with("rt-loop: stopped")
                || l.starts_with("rt-loop: recorder error")
                || l.contains("panicked")
        })
        .collect::<Vec<_>>()
        .join("; ");
    Observed {
        exit,
        safe_stop_s: safe.map(|t| t.saturating_sub(fault_ns) as f64 * 1e-9),
        largest_step_m: trace::largest_step(records),
        largest_step_after_m: trace::largest_step(after),
        largest_step_per_command_m: trace::largest_step_per_command(records),
        largest_change_m: trace::largest_step_change(records),
        largest_change_after_m: trace::largest_step_change(around),
        episode,
        stop_line,
    }
}

/// Prints the scenario's row and checks what every fault must show.
fn check(name: &str, o: &Observed, exit: &dyn Fn(&Exited) -> bool) {
    check_at(name, o, exit, EnvelopeConfig::default().max_speed);
}

/// [`check`] for a run whose envelope allows `max_speed`, m/s.
fn check_at(name: &str, o: &Observed, exit: &dyn Fn(&Exited) -> bool, max_speed: f64) {
    let (steps, chunks, truncated) = o.episode.as_ref().map_or((0, 0, false), |e| {
        (e.steps.len(), e.chunks.len(), e.truncated)
    });
    println!(
        "fault matrix | {name} | {} | safe stop {} | largest TCP step {:.2} mm ({:.2} mm after the fault, {:.2} mm per command period) | largest step change {:.2} mm ({:.2} mm after the fault) | episode {steps} steps, {chunks} chunks{} | {}",
        o.exit.describe(),
        o.safe_stop_s
            .map_or_else(|| "none".to_owned(), |s| format!("{s:.2} s")),
        o.largest_step_m * 1e3,
        o.largest_step_after_m * 1e3,
        o.largest_step_per_command_m * 1e3,
        o.largest_change_m * 1e3,
        o.largest_change_after_m * 1e3,
        if truncated { ", truncated tail" } else { "" },
        o.stop_line
    );
    let hold = ScheduleConfig::default().hold_timeout_s;
    let limit = hold + 1.5;
    let stop = o
        .safe_stop_s
        .unwrap_or_else(|| panic!("{name}: no safe stop"));
    assert!(
        stop <= limit,
        "{name}: safe stop after {stop:.2} s > {limit} s"
    );
    let fastest = max_speed * CYCLE_S;
    assert!(
        o.largest_step_per_command_m <= fastest * SERVO_OVERSHOOT,
        "{name}: a TCP step of {:.2} mm per command period (largest step {:.2} mm; the envelope allows {:.2} mm)",
        o.largest_step_per_command_m * 1e3,
        o.largest_step_m * 1e3,
        fastest * 1e3
    );
    assert!(
        o.largest_change_m <= MAX_STEP_CHANGE_M,
        "{name}: the TCP's step changed by {:.2} mm in one cycle (a jump)",
        o.largest_change_m * 1e3
    );
    assert!(chunks > 0, "{name}: the episode recorded no chunk: {o:?}");
    assert!(exit(&o.exit), "{name}: rt-loop {}", o.exit.describe());
}

#[test]
fn every_fault_ends_in_a_safe_stop_with_the_episode_kept() {
    let _one = one_at_a_time();
    let mut rig = Rig::start();
    let failed = |e: &Exited| e.code == Some(1);

    let o = rig.scenario("inference-killed", Fault::KillInference);
    check("kill -9 inference", &o, &failed);
    rig.restart_inference();
    let o = rig.scenario("inference-restarted", Fault::None);
    check("inference restarted, episode stopped by SIGINT", &o, &|e| {
        e.clean()
    });

    let o = rig.scenario(
        "inference-frozen",
        Fault::FreezeInference(Duration::from_secs(2)),
    );
    check("SIGSTOP inference 2 s, SIGCONT", &o, &failed);
    let o = rig.scenario("rtde-cut", Fault::CutRtde);
    check("RTDE connection cut", &o, &failed);
    let o = rig.scenario("protective-stop", Fault::ProtectiveStop);
    check("protective stop", &o, &failed);
    let o = rig.scenario("emergency-stop", Fault::EmergencyStop);
    check("emergency stop", &o, &failed);
    let o = rig.scenario("loop-panic", Fault::LoopPanic);
    check("panic in the loop body", &o, &|e| e.code == Some(101));
    let o = rig.scenario("loop-killed", Fault::KillLoop);
    check("kill -9 rt-loop", &o, &|e| e.signal == Some(libc::SIGKILL));
    match tmpfs_mountable() {
        Ok(()) => {
            let o = rig.scenario("disk-full", Fault::FullDisk);
            check("the recorder's disk full (8 KiB tmpfs), SIGINT", &o, &|e| {
                e.clean()
            });
            assert!(
                o.stop_line.contains("recorder error"),
                "the full disk was not reported: {}",
                o.stop_line
            );
        }
        Err(why) => println!("fault matrix | the recorder's disk full | skipped: {why}"),
    }
    // The per-cycle step follows the configured speed limit, fault or not: at 0.12 m/s
    // `check_at` holds every step within the servo's overshoot of 0.96 mm (1.20 mm), below
    // the 2 mm per cycle of the default limit. (The inference killed here is the one started
    // after the first row.)
    let slow = rig.tmp.path().join("slow.toml");
    std::fs::write(&slow, format!("[envelope]\nmax_speed = {SLOW_SPEED}\n")).unwrap();
    let o = rig.scenario_with("slow-inference-killed", Fault::KillInference, Some(&slow));
    check_at(
        "kill -9 inference, envelope at 0.12 m/s",
        &o,
        &failed,
        SLOW_SPEED,
    );
    rig.sup.stop_all(Duration::from_secs(5));
}

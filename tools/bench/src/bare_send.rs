//! The floor under the loop's command out: a bare `send(2)` of an RTDE input package's size
//! (68 bytes) over a loopback TCP connection whose reader blocks in `read`, once per control
//! period after sleeping to an absolute deadline, at the loop's priority and CPU with its
//! load on the other core. What it takes is the kernel's part of rt-loop's send (on loopback
//! that includes the receiver's TCP path and the wake-up of its reader), without the RTDE
//! client's encoding and bookkeeping.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};

use crate::jitter::{CpuLoad, LatencySummary};
use crate::loop_run::{LoopBenchConfig, apply_rt};
use shm_types::clock::monotonic_now_ns;
use shm_types::dims::CONTROL_PERIOD_NS;

/// Bytes of one send: an RTDE data package of the servo program's inputs.
pub const SEND_BYTES: usize = 68;

/// Runs the bare sender for `cfg.duration` in a thread of its own (at `cfg`'s priority and
/// CPU, memory locked), its reader in another, and returns how long each send took.
pub fn run(cfg: &LoopBenchConfig) -> anyhow::Result<LatencySummary> {
    let listener = TcpListener::bind("127.0.0.1:0")?;
    let addr = listener.local_addr()?;
    let reader = std::thread::Builder::new()
        .name("bare-reader".into())
        .spawn(move || -> std::io::Result<u64> {
            let (mut s, _) = listener.accept()?;
            s.set_nodelay(true)?;
            let mut buf = [0u8; 4096];
            let mut total = 0u64;
            loop {
                match s.read(&mut buf)? {
                    0 => return Ok(total),
                    n => total += n as u64,
                }
            }
        })?;
    let cfg = cfg.clone();
    let sender = std::thread::Builder::new()
        .name("bare-send".into())
        .spawn(move || send_for(&cfg, addr))?;
    let mut samples = sender
        .join()
        .map_err(|_| anyhow::anyhow!("the bare sender panicked"))??;
    let received = reader
        .join()
        .map_err(|_| anyhow::anyhow!("the bare reader panicked"))??;
    anyhow::ensure!(
        received == (samples.len() * SEND_BYTES) as u64,
        "the reader got {received} bytes of {} sends",
        samples.len()
    );
    Ok(LatencySummary::from_ns(&mut samples, CONTROL_PERIOD_NS))
}

/// Connects, takes the loop's real-time set-up and sends once a period; each send's time, ns.
fn send_for(cfg: &LoopBenchConfig, addr: std::net::SocketAddr) -> anyhow::Result<Vec<u32>> {
    let mut stream = TcpStream::connect(addr)?;
    stream.set_nodelay(true)?;
    let cycles = (cfg.duration.as_nanos() / u128::from(CONTROL_PERIOD_NS)) as usize;
    let mut samples = Vec::with_capacity(cycles);
    let payload = [0x5au8; SEND_BYTES];
    let _load =
        (cfg.load_threads > 0).then(|| CpuLoad::start(cfg.load_threads, Some(cfg.load_cpu)));
    apply_rt(cfg);
    let mut deadline = monotonic_now_ns() + CONTROL_PERIOD_NS;
    for _ in 0..cycles {
        rt_loop::rt_setup::sleep_until(deadline);
        let t0 = monotonic_now_ns();
        stream.write_all(&payload)?;
        samples.push((monotonic_now_ns() - t0).min(u64::from(u32::MAX)) as u32);
        deadline += CONTROL_PERIOD_NS;
    }
    Ok(samples)
}

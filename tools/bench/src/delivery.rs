//! Chunk delivery between processes' threads: iceoryx2's shared memory against a Unix socket
//! pair, the same [`ActionChunk`] payload each way.

use shm_types::inference_to_rt::ActionChunk;
use std::io::{Read, Write};
use std::time::Instant;

/// One-way delivery times of an [`ActionChunk`] over iceoryx2 (the stack's bus): half of
/// each of `n` round trips to an echo thread, after 100 unmeasured ones, ns. Both ends poll.
pub fn iceoryx2_one_way_ns(n: usize) -> anyhow::Result<Vec<u32>> {
    use shm_types::bus::{self, Signals, Topic};
    const PING: Topic<ActionChunk> = Topic::new("ping");
    const PONG: Topic<ActionChunk> = Topic::new("pong");
    let prefix = format!("fc-bench-{}", std::process::id());
    let p2 = prefix.clone();
    let ready = std::sync::Arc::new(std::sync::Barrier::new(2));
    let r2 = ready.clone();
    let echo = std::thread::Builder::new()
        .name("iceoryx2-echo".into())
        .spawn(move || -> anyhow::Result<()> {
            let node = bus::node(Signals::Handled)?;
            let ping = PING.subscriber(&node, &p2)?;
            let pong = PONG.publisher(&node, &p2)?;
            r2.wait();
            let mut left = n + 100;
            while left > 0 {
                if let Some(s) = ping.receive().map_err(|e| anyhow::anyhow!("{e:?}"))? {
                    pong.send_copy(*s).map_err(|e| anyhow::anyhow!("{e:?}"))?;
                    left -= 1;
                }
            }
            Ok(())
        })?;
    let node = bus::node(Signals::Handled)?;
    let ping = PING.publisher(&node, &prefix)?;
    let pong = PONG.subscriber(&node, &prefix)?;
    ready.wait();
    let chunk = ActionChunk::default();
    let mut out = Vec::with_capacity(n);
    for i in 0..n + 100 {
        let t = Instant::now();
        ping.send_copy(chunk)
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        loop {
            if pong
                .receive()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?
                .is_some()
            {
                break;
            }
        }
        if i >= 100 {
            out.push((t.elapsed().as_nanos() / 2) as u32);
        }
    }
    echo.join()
        .map_err(|_| anyhow::anyhow!("echo thread panicked"))??;
    Ok(out)
}

/// The same over a Unix socket pair: the echo thread blocks in `read`, so each figure
/// includes a thread wake-up, ns.
pub fn unix_one_way_ns(n: usize) -> anyhow::Result<Vec<u32>> {
    let (mut a, mut b) = std::os::unix::net::UnixStream::pair()?;
    let size = std::mem::size_of::<ActionChunk>();
    let echo = std::thread::Builder::new().name("unix-echo".into()).spawn(
        move || -> std::io::Result<()> {
            let mut buf = vec![0u8; size];
            for _ in 0..n + 100 {
                b.read_exact(&mut buf)?;
                b.write_all(&buf)?;
            }
            Ok(())
        },
    )?;
    let mut buf = vec![0u8; size];
    let mut out = Vec::with_capacity(n);
    for i in 0..n + 100 {
        let t = Instant::now();
        a.write_all(&buf)?;
        a.read_exact(&mut buf)?;
        if i >= 100 {
            out.push((t.elapsed().as_nanos() / 2) as u32);
        }
    }
    echo.join()
        .map_err(|_| anyhow::anyhow!("echo thread panicked"))??;
    Ok(out)
}

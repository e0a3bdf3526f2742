//! Announcing a new adapter package to inference over iceoryx2 from a short-lived process
//! (`trainer correct --announce`, `trainer announce`): an [`AdapterCommand`] on the `adapter`
//! publish-subscribe service, then a notification on the event service of the same name (so
//! a waiting inference process wakes at once), through [`shm_types::bus::AdapterAnnouncer`].
//!
//! [`AdapterCommand`]: shm_types::trainer_to_inference::AdapterCommand

use shm_types::bus::AdapterAnnouncer;

/// Publishes a load command for the package at `path` (absolute paths are best: inference may
/// run in another directory) under the service prefix `prefix`.
pub fn announce_adapter(
    prefix: &str,
    path: &std::path::Path,
    version: u32,
    sha256_hex: &str,
) -> anyhow::Result<()> {
    let a = AdapterAnnouncer::open(prefix)?;
    let delivered = a.load(path, version, sha256_hex)?;
    if delivered == 0 {
        eprintln!(
            "trainer: no inference process listens on {}; the package stays at {}",
            a.service(),
            path.display()
        );
    }
    linger(delivered);
    Ok(())
}

/// Tells inference under `prefix` to drop its adapter and serve the base policy again.
pub fn announce_unload(prefix: &str) -> anyhow::Result<()> {
    let a = AdapterAnnouncer::open(prefix)?;
    let delivered = a.unload()?;
    if delivered == 0 {
        eprintln!("trainer: no inference process listens on {}", a.service());
    }
    linger(delivered);
    Ok(())
}

/// The sample lives in this publisher's shared memory: it must outlive the subscriber's
/// receive, which the notification has just woken.
fn linger(delivered: usize) {
    if delivered > 0 {
        std::thread::sleep(ANNOUNCE_LINGER);
    }
}

/// How long the announcing publisher stays after the notification.
pub const ANNOUNCE_LINGER: std::time::Duration = std::time::Duration::from_millis(1500);

//! Announcing a new adapter package to inference over iceoryx2: an [`AdapterCommand`] on the
//! `adapter` publish-subscribe service, then a notification on the event service of the same
//! name (so a waiting inference process wakes at once).

use iceoryx2::prelude::*;
use shm_types::header::Header;
use shm_types::services::{ADAPTER, scoped};
use shm_types::trainer_to_inference::{AdapterAction, AdapterCommand};

/// Publishes a load command for the package at `path` (absolute paths are best: inference may
/// run in another directory) under the service prefix `prefix`.
pub fn announce_adapter(
    prefix: &str,
    path: &std::path::Path,
    version: u32,
    sha256_hex: &str,
) -> anyhow::Result<()> {
    let path_str = path
        .to_str()
        .ok_or_else(|| anyhow::anyhow!("{}: adapter path is not UTF-8", path.display()))?;
    let mut sha = [0u8; 32];
    let bytes = hex::decode(sha256_hex)?;
    anyhow::ensure!(
        bytes.len() == 32,
        "sha256 must be 32 bytes, got {}",
        bytes.len()
    );
    sha.copy_from_slice(&bytes);
    let mut cmd = AdapterCommand::load(path_str, version, sha).ok_or_else(|| {
        anyhow::anyhow!(
            "{path_str}: path longer than the {} bytes an announcement carries",
            shm_types::dims::PATH_CAPACITY
        )
    })?;
    cmd.header = Header::new(u64::from(version), shm_types::clock::monotonic_now_ns());
    if send_command(prefix, cmd)? == 0 {
        eprintln!(
            "trainer: no inference process listens on {}; the package stays at {path_str}",
            scoped(prefix, ADAPTER)
        );
    }
    Ok(())
}

/// Tells inference under `prefix` to drop its adapter and serve the base policy again.
pub fn announce_unload(prefix: &str) -> anyhow::Result<()> {
    let mut cmd = AdapterCommand::simple(AdapterAction::Unload);
    cmd.header = Header::new(0, shm_types::clock::monotonic_now_ns());
    if send_command(prefix, cmd)? == 0 {
        eprintln!(
            "trainer: no inference process listens on {}",
            scoped(prefix, ADAPTER)
        );
    }
    Ok(())
}

/// Publishes `cmd` and notifies; the number of subscribers it reached.
fn send_command(prefix: &str, cmd: AdapterCommand) -> anyhow::Result<usize> {
    let full = scoped(prefix, ADAPTER);
    let name: ServiceName = full
        .as_str()
        .try_into()
        .map_err(|e| anyhow::anyhow!("service name {full:?}: {e:?}"))?;
    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("iceoryx2 node: {e:?}"))?;
    let service = node
        .service_builder(&name)
        .publish_subscribe::<AdapterCommand>()
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("service {full}: {e:?}"))?;
    let publisher = service
        .publisher_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("{full} publisher: {e:?}"))?;
    let delivered = publisher
        .send_copy(cmd)
        .map_err(|e| anyhow::anyhow!("{full}: sending the announcement: {e:?}"))?;
    let event = node
        .service_builder(&name)
        .event()
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("event {full}: {e:?}"))?;
    let notifier = event
        .notifier_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("{full} notifier: {e:?}"))?;
    notifier
        .notify()
        .map_err(|e| anyhow::anyhow!("{full}: notify: {e:?}"))?;
    if delivered > 0 {
        // The sample lives in this publisher's shared memory: it must outlive the
        // subscriber's receive, which the notification has just woken.
        std::thread::sleep(ANNOUNCE_LINGER);
    }
    Ok(delivered)
}

/// How long the announcing publisher stays after the notification.
pub const ANNOUNCE_LINGER: std::time::Duration = std::time::Duration::from_millis(1500);

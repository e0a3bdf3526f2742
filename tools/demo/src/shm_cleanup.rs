//! Removing this run's iceoryx2 services once every process of the run has ended.
//!
//! Each demo run uses a unique service prefix, so the services under it belong to this run
//! alone. After the children have exited (cleanly or killed), stale node records are cleaned
//! up and any service still listed under the prefix is removed.

use iceoryx2::prelude::*;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as StaticPattern;

/// A service prefix unique to this run: `fcdemo-<pid>-<unix seconds>`.
pub fn unique_prefix() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    format!("fcdemo-{}-{secs}", std::process::id())
}

/// What the clean-up did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes whose resources were removed.
    pub dead_nodes: u64,
    /// Services under the prefix that were still there and were removed.
    pub removed: Vec<String>,
    /// Services under the prefix that could not be removed.
    pub failed: Vec<String>,
}

fn pattern_of(p: &StaticPattern) -> Option<MessagingPattern> {
    match p {
        StaticPattern::PublishSubscribe(_) => Some(MessagingPattern::PublishSubscribe),
        StaticPattern::Event(_) => Some(MessagingPattern::Event),
        StaticPattern::RequestResponse(_) => Some(MessagingPattern::RequestResponse),
        StaticPattern::Blackboard(_) => Some(MessagingPattern::Blackboard),
        _ => None,
    }
}

/// Services (name, pattern) currently listed under `prefix/` (pattern `None` when this
/// build does not know it).
pub fn services_under(prefix: &str) -> anyhow::Result<Vec<(String, Option<MessagingPattern>)>> {
    let mut v = Vec::new();
    let want = format!("{prefix}/");
    ipc::Service::list(Config::global_config(), |s| {
        let name = s.static_details.name().as_str().to_owned();
        if name.starts_with(&want) {
            v.push((name, pattern_of(s.static_details.messaging_pattern())));
        }
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow::anyhow!("listing iceoryx2 services: {e:?}"))?;
    Ok(v)
}

/// Cleans up after the run. Call only when no process of the run is alive any more (the
/// removal is forced for whatever is still registered under `prefix`).
pub fn remove_services(prefix: &str) -> anyhow::Result<CleanupReport> {
    anyhow::ensure!(
        !prefix.is_empty(),
        "refusing to clean up without a run prefix"
    );
    let node = shm_types::bus::node(shm_types::bus::Signals::Ignored)?;
    let state = node.blocking_cleanup_dead_nodes(std::time::Duration::from_secs(1));
    let mut report = CleanupReport {
        dead_nodes: state.cleanups,
        ..CleanupReport::default()
    };
    for (name, pattern) in services_under(prefix)? {
        let (Ok(service_name), Some(pattern)) = (ServiceName::new(&name), pattern) else {
            report.failed.push(name);
            continue;
        };
        // SAFETY: the prefix is unique to this run and every process of the run has ended
        // (the caller's contract), so no process uses the service any more.
        let removed = unsafe { node.force_remove_service(&service_name, pattern) };
        match removed {
            Ok(_) => report.removed.push(name),
            Err(_) => report.failed.push(name),
        }
    }
    Ok(report)
}

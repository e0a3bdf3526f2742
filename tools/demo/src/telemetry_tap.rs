//! The demo's subscription to rt-loop's `telemetry` service (for the status line and the
//! report).

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shm_types::rt_to_tools::Telemetry;
use shm_types::services;

/// A telemetry subscriber under the run's service prefix.
pub struct TelemetryTap {
    _node: Node<ipc::Service>,
    subscriber: Subscriber<ipc::Service, Telemetry, ()>,
    /// Samples rejected (another layout version).
    pub rejected: u64,
}

impl TelemetryTap {
    /// Subscribes (creating the service if rt-loop has not yet).
    pub fn open(prefix: &str) -> anyhow::Result<Self> {
        let full = services::scoped(prefix, services::TELEMETRY);
        let name: ServiceName = full
            .as_str()
            .try_into()
            .map_err(|e| anyhow::anyhow!("service name {full}: {e:?}"))?;
        let node = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| anyhow::anyhow!("iceoryx2 node: {e:?}"))?;
        let subscriber = node
            .service_builder(&name)
            .publish_subscribe::<Telemetry>()
            .open_or_create()
            .map_err(|e| anyhow::anyhow!("{full}: {e:?}"))?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("{full} subscriber: {e:?}"))?;
        Ok(Self {
            _node: node,
            subscriber,
            rejected: 0,
        })
    }

    /// Every sample received since the last call, oldest first.
    pub fn drain(&mut self) -> Vec<Telemetry> {
        let mut v = Vec::new();
        while let Ok(Some(s)) = self.subscriber.receive() {
            if s.header.is_current() {
                v.push(*s);
            } else {
                self.rejected += 1;
            }
        }
        v
    }
}

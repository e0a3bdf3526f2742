//! iceoryx2 service names (design brief §8). Every name is `flowcorrect/<name>`; the typed
//! registry that opens them (name + payload type) is [`crate::bus`] (feature `bus`).

/// rt-loop → inference, tools: robot state every control cycle.
pub const ROBOT_STATE: &str = "flowcorrect/robot_state";
/// camera or simulator → inference: point clouds.
pub const POINT_CLOUD: &str = "flowcorrect/point_cloud";
/// rt-loop → inference: request for the next action chunk.
pub const CHUNK_REQUEST: &str = "flowcorrect/chunk_request";
/// inference → rt-loop: action chunks.
pub const ACTION_CHUNK: &str = "flowcorrect/action_chunk";
/// trainer → inference: adapter announcements (publish-subscribe plus an event).
pub const ADAPTER: &str = "flowcorrect/adapter";
/// rt-loop → tools: cycle statistics and correction activity.
pub const TELEMETRY: &str = "flowcorrect/telemetry";
/// inference → tools: readiness and serving statistics.
pub const INFERENCE_STATUS: &str = "flowcorrect/inference_status";

/// Full service name with an optional namespace prefix, so that several stacks (or several
/// tests) can share one machine: `prefix/flowcorrect/<name>` when a prefix is given.
pub fn scoped(prefix: &str, name: &str) -> String {
    if prefix.is_empty() {
        name.to_owned()
    } else {
        format!("{prefix}/{name}")
    }
}

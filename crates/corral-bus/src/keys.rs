//! Every key expression of the protocol, in one place. `docs/protocol.md` documents the same
//! list; the QoS of each key is chosen in [`crate::Qos`].

/// Prefix of every corral key; the version moves with [`corral_wire::PROTOCOL_VERSION`].
pub const ROOT: &str = "corral/v1";

/// Query: operator → coordinator, `Join` → `JoinReply`, on the operator's own join key: the
/// router's access control lets an operator's certificate ask only its own, so a token is only
/// good with its operator's certificate (the coordinator checks the key names the `Join`'s
/// operator).
pub fn coordinator_join(operator_id: &str) -> String {
    format!("{ROOT}/coordinator/join/{operator_id}")
}
/// Key expression of every operator's join key (the coordinator's queryable).
pub const COORDINATOR_JOINS: &str = "corral/v1/coordinator/join/*";
/// Query: worker → coordinator, `WorkerHello` → `Ack`, on the worker's own key (with access
/// control only the worker's certificate may use it, which binds the key it registers to it).
pub fn coordinator_worker(worker_id: &str) -> String {
    format!("{ROOT}/coordinator/worker/{worker_id}")
}
/// Key expression of every worker's hello key (the coordinator's queryable).
pub const COORDINATOR_WORKERS: &str = "corral/v1/coordinator/worker/*";
/// Query: worker → coordinator, `EpisodeReport` → `Ack`.
pub const COORDINATOR_EPISODE: &str = "corral/v1/coordinator/episode";
/// Query: any client → coordinator, `StatusRequest` → `Status`: every operator's row (for
/// administrators; over TLS the router lets only the `admin` and infrastructure identities ask).
pub const COORDINATOR_STATUS: &str = "corral/v1/coordinator/status";

/// Query: operator → coordinator, `StatusRequest` → `Status` with that operator's row only.
pub fn coordinator_status_of(operator_id: &str) -> String {
    format!("{ROOT}/coordinator/status/{operator_id}")
}
/// Key expression of every operator's status key (the coordinator's queryable).
pub const COORDINATOR_STATUSES: &str = "corral/v1/coordinator/status/*";
/// Query: archiver → coordinator: the archiver announces the key it signs commits with.
pub const COORDINATOR_ARCHIVER: &str = "corral/v1/coordinator/archiver";
/// Query: worker → archiver, `EpisodeRecord` → `CommitReply`.
pub const ARCHIVER_COMMIT: &str = "corral/v1/archiver/commit";

/// Liveliness token of the coordinator.
pub const ALIVE_COORDINATOR: &str = "corral/v1/alive/coordinator";
/// Liveliness token of the archiver.
pub const ALIVE_ARCHIVER: &str = "corral/v1/alive/archiver";
/// Liveliness key expression matching every worker token.
pub const ALIVE_WORKERS: &str = "corral/v1/alive/worker/*";
/// Liveliness key expression matching every operator token.
pub const ALIVE_OPERATORS: &str = "corral/v1/alive/operator/*";

/// Query: coordinator → worker, `OpenSession` / `CloseSession`.
pub fn worker_control(worker_id: &str) -> String {
    format!("{ROOT}/worker/{worker_id}/control")
}

/// Liveliness token of one worker.
pub fn alive_worker(worker_id: &str) -> String {
    format!("{ROOT}/alive/worker/{worker_id}")
}

/// Liveliness token of one operator.
pub fn alive_operator(operator_id: &str) -> String {
    format!("{ROOT}/alive/operator/{operator_id}")
}

// A session's keys carry its operator's id before the session id, so a router's access control
// can confine each operator to `corral/v1/session/<operator>/**` (see `security`).

/// Put: operator → worker, `Action` (latest wins).
pub fn session_action(operator_id: &str, session_id: &str) -> String {
    format!("{ROOT}/session/{operator_id}/{session_id}/action")
}

/// Put: worker → operator, `Observation` (latest wins).
pub fn session_obs(operator_id: &str, session_id: &str) -> String {
    format!("{ROOT}/session/{operator_id}/{session_id}/obs")
}

/// Query: operator → worker, `SessionControl` → `Ack` / `Refused`.
pub fn session_control(operator_id: &str, session_id: &str) -> String {
    format!("{ROOT}/session/{operator_id}/{session_id}/control")
}

/// Put: worker → operator and coordinator, `SessionEvent` (never dropped).
pub fn session_event(operator_id: &str, session_id: &str) -> String {
    format!("{ROOT}/session/{operator_id}/{session_id}/event")
}

/// Key expression matching the events of every session (the coordinator's view).
pub const ALL_SESSION_EVENTS: &str = "corral/v1/session/*/*/event";

/// The last chunk of a key, e.g. the worker id of `corral/v1/alive/worker/w1`.
pub fn last_chunk(key: &str) -> &str {
    key.rsplit('/').next().unwrap_or(key)
}

/// Whether `id` can be used inside a key expression (non-empty; no `/`, `*`, `$`, `?`, `#`).
pub fn is_valid_id(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= 128
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_under_the_root_and_ids_are_checked() {
        assert_eq!(
            session_action("alice", "s1"),
            "corral/v1/session/alice/s1/action"
        );
        assert_eq!(session_event("bob", "s2"), "corral/v1/session/bob/s2/event");
        assert_eq!(last_chunk(&alive_worker("w-3")), "w-3");
        assert!(is_valid_id("alice_01.b"));
        assert!(!is_valid_id("a/b"));
        assert!(!is_valid_id("a*"));
        assert!(!is_valid_id(""));
    }
}

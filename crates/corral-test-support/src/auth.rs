//! Sealed messages and signed grants for tests that talk to roles directly: what a real
//! coordinator or operator client would send, so that a test can send exactly that, or that
//! with one thing changed.

use corral_wire::Message;
use corral_wire::auth::{self, EmbeddedKeys, SessionGrant, SigningKey, hash};
use corral_wire::coordinator_to_worker::{OpenSession, SessionLimits};
use corral_wire::provenance::{WorkerKey, WorkerKeyList};
use corral_wire::teleop_to_coordinator::Assignment;
use corral_wire::teleop_to_worker::{Action, ActionPayload, ControlCommand, SessionControl};

/// An `OpenSession` for `assignment` (its capability freshly made) with a grant signed by
/// `signer`, valid for a minute, naming the archiver of `keys`.
pub fn open_session(
    keys: &EmbeddedKeys,
    signer: &SigningKey,
    mut assignment: Assignment,
    seed_base: u64,
    limits: SessionLimits,
) -> OpenSession {
    assignment.capability = auth::random_key().unwrap();
    let event_key = auth::random_key().unwrap();
    let now = corral_wire::unix_now_ns();
    let grant = SessionGrant {
        operator_id: assignment.operator_id.clone(),
        proficiency: "better".into(),
        session_id: assignment.session_id.clone(),
        worker_id: assignment.worker_id.clone(),
        task_id: assignment.task_id.clone(),
        embodiment: assignment.embodiment.clone(),
        seed_base,
        max_episodes: assignment.max_episodes,
        lockstep: assignment.lockstep,
        control_rate_hz: assignment.control_rate_hz,
        limits,
        env_options_hash: hash(b""),
        capability_hash: hash(&assignment.capability),
        event_key_hash: hash(&event_key),
        archiver_key: keys.archiver.public(),
        worker_key: keys.worker(&assignment.worker_id).public(),
        issued_at_ns: now,
        expires_at_ns: now + 60_000_000_000,
    };
    let worker_keys = signer
        .sign_statement(worker_keys(keys, &assignment.worker_id))
        .unwrap();
    OpenSession {
        assignment,
        proficiency: "better".into(),
        seed_base,
        limits,
        env_options: String::new(),
        grant: signer.sign_grant(grant).unwrap(),
        event_key,
        worker_keys,
        coordinator_rotations: Vec::new(),
    }
}

/// The coordinator's list of `worker_id`'s keys in a stack of `keys`: its one key, trusted
/// from the epoch on.
pub fn worker_keys(keys: &EmbeddedKeys, worker_id: &str) -> WorkerKeyList {
    WorkerKeyList {
        issued_at_ns: corral_wire::unix_now_ns(),
        keys: vec![WorkerKey {
            worker_id: worker_id.to_owned(),
            key: keys.worker(worker_id).public(),
            valid_from_ns: 0,
            valid_until_ns: None,
            bound_by: "first-use".into(),
        }],
    }
}

/// A control request of `a`'s operator, sealed with `a`'s capability.
pub fn control(a: &Assignment, seq: u64, command: ControlCommand) -> Vec<u8> {
    control_with(a, &a.capability, seq, command)
}

/// A control request for `a`'s session sealed with `key` (another session's capability: a
/// forgery).
pub fn control_with(
    a: &Assignment,
    key: &auth::Key32,
    seq: u64,
    command: ControlCommand,
) -> Vec<u8> {
    let mut m = Message::SessionControl(SessionControl {
        session_id: a.session_id.clone(),
        operator_id: a.operator_id.clone(),
        command,
        seq,
        mac: [0; 32],
    });
    auth::seal(&mut m, key).unwrap()
}

/// An action for `a`'s session, sealed with `key`.
pub fn action_with(
    a: &Assignment,
    key: &auth::Key32,
    episode_id: &str,
    seq: u64,
    payload: ActionPayload,
) -> Vec<u8> {
    let mut m = Message::Action(Action {
        session_id: a.session_id.clone(),
        episode_id: episode_id.into(),
        operator_id: a.operator_id.clone(),
        seq,
        sent_at_ns: corral_wire::unix_now_ns(),
        payload,
        mac: [0; 32],
    });
    auth::seal(&mut m, key).unwrap()
}

/// An action of `a`'s operator, sealed with `a`'s capability.
pub fn action(a: &Assignment, episode_id: &str, seq: u64, payload: ActionPayload) -> Vec<u8> {
    action_with(a, &a.capability, episode_id, seq, payload)
}

/// The receipt the archiver would sign for an episode with these tags.
pub fn receipt(
    key: &SigningKey,
    meta: &corral_wire::record::EpisodeMeta,
    content_hash: auth::Key32,
    quarantined: bool,
) -> auth::SignedReceipt {
    key.sign_receipt(auth::CommitReceipt::of(
        meta,
        content_hash,
        quarantined,
        corral_wire::unix_now_ns(),
    ))
    .unwrap()
}

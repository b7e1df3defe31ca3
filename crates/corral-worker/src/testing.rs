//! What the worker's unit tests share: a session's provenance and spooled frames.

use std::sync::Arc;

use corral_wire::Message;
use corral_wire::auth::{SessionGrant, SigningKey};
use corral_wire::provenance::WorkerKeyList;
use corral_wire::worker_to_archiver::{EpisodeRecord, SignedEpisode};

use crate::uploader::SessionProvenance;

/// The key the tests' worker signs with.
pub(crate) fn worker_key() -> SigningKey {
    SigningKey::from_seed([5; 32])
}

/// A session `s1` of alice on `w1` (self-signed: the spool and uploader never check grants).
pub(crate) fn provenance() -> Arc<SessionProvenance> {
    let key = worker_key();
    Arc::new(SessionProvenance {
        grant: key
            .sign_grant(SessionGrant {
                operator_id: "alice".into(),
                proficiency: String::new(),
                session_id: "s1".into(),
                worker_id: "w1".into(),
                task_id: "pendulum-swingup".into(),
                embodiment: "pendulum".into(),
                seed_base: 0,
                max_episodes: 1000,
                lockstep: true,
                control_rate_hz: 20.0,
                limits: corral_wire::coordinator_to_worker::SessionLimits::NONE,
                env_options_hash: [0; 32],
                capability_hash: [0; 32],
                event_key_hash: [0; 32],
                archiver_key: [0; 32],
                worker_key: key.public(),
                issued_at_ns: 0,
                expires_at_ns: 0,
            })
            .unwrap(),
        worker_keys: key
            .sign_statement(WorkerKeyList {
                issued_at_ns: 0,
                keys: vec![],
            })
            .unwrap(),
        coordinator_rotations: vec![],
    })
}

/// `record` framed as the worker spools it.
pub(crate) fn spooled_frame(record: EpisodeRecord) -> Vec<u8> {
    let p = provenance();
    let signed = SignedEpisode::sign(
        record,
        0,
        p.grant.clone(),
        &worker_key(),
        p.worker_keys.clone(),
        vec![],
        0,
    )
    .unwrap();
    corral_wire::encode(&Message::SignedEpisode(Box::new(signed))).unwrap()
}

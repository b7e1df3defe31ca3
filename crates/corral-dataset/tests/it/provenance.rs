//! The provenance tags of `docs/dataset-format.md` §11: the document's worked example is exact
//! and verifies, and `verify_dataset` passes a dataset of signed episodes and names what fails
//! in each tampered copy (merge and filter keep the tags; augmented copies chain back to their
//! parents).

use std::path::Path;

use corral_dataset::provenance::{
    Anchors, DerivationRecord, Provenance, VerifyReport, verify_dataset,
};
use corral_dataset::{CommitTags, DatasetWriter, WriterOptions, content_hash};
use corral_wire::auth::{CommitReceipt, SessionGrant, SignedGrant, SigningKey, hash, parse_key};
use corral_wire::coordinator_to_worker::SessionLimits;
use corral_wire::provenance::{
    Derivation, EpisodeStatement, KeyRotation, KeysFile, Signed, TrustedKey, WorkerKey,
    WorkerKeyList,
};
use corral_wire::record::EpisodeOutcome;
use corral_wire::worker_to_archiver::EpisodeRecord;

use crate::fixtures;

const DATASET_FORMAT_MD: &str = include_str!("../../../../docs/dataset-format.md");

fn key(seed: u8) -> SigningKey {
    SigningKey::from_seed([seed; 32])
}

/// The grant of protocol §7 (session `s1`).
fn doc_grant() -> SignedGrant {
    let capability: [u8; 32] = std::array::from_fn(|i| i as u8);
    let event_key: [u8; 32] = std::array::from_fn(|i| 0x20 + i as u8);
    key(1)
        .sign_grant(SessionGrant {
            operator_id: "alice".into(),
            proficiency: "better".into(),
            session_id: "s1".into(),
            worker_id: "w1".into(),
            task_id: "pendulum-swingup".into(),
            embodiment: "pendulum".into(),
            seed_base: 1000,
            max_episodes: 10,
            lockstep: false,
            control_rate_hz: 50.0,
            limits: SessionLimits {
                ends_at_ns: 1_700_001_800_000_000_000,
                grace_s: 30.0,
                warn_at_ns: 1_700_001_740_000_000_000,
            },
            env_options_hash: hash(b""),
            capability_hash: hash(&capability),
            event_key_hash: hash(&event_key),
            archiver_key: key(2).public(),
            worker_key: key(3).public(),
            issued_at_ns: 1_700_000_000_000_000_000,
            expires_at_ns: 1_700_000_060_000_000_000,
        })
        .unwrap()
}

/// The provenance of protocol §7's vectors, as dataset-format.md §11.4 shows it.
fn doc_example() -> Provenance {
    Provenance {
        statement: key(3)
            .sign_statement(EpisodeStatement {
                episode_id: "s1-e000".into(),
                episode_index: 0,
                worker_id: "w1".into(),
                content_hash: [0x5a; 32],
                grant: doc_grant(),
                signed_at_ns: 1_700_000_100_000_000_000,
            })
            .unwrap(),
        worker_keys: key(1)
            .sign_statement(WorkerKeyList {
                issued_at_ns: 1_700_000_000_000_000_000,
                keys: vec![WorkerKey {
                    worker_id: "w1".into(),
                    key: key(3).public(),
                    valid_from_ns: 1_690_000_000_000_000_000,
                    valid_until_ns: None,
                    bound_by: "first-use".into(),
                }],
            })
            .unwrap(),
        rotations: vec![],
        receipt: key(2)
            .sign_receipt(CommitReceipt {
                episode_id: "s1-e000".into(),
                session_id: "s1".into(),
                operator_id: "alice".into(),
                task_id: "pendulum-swingup".into(),
                embodiment: "pendulum".into(),
                outcome: EpisodeOutcome::Success,
                success: true,
                length: 120,
                content_hash: [0x5a; 32],
                quarantined: false,
                at_ns: 1_700_000_100_500_000_000,
            })
            .unwrap(),
    }
}

/// The body of the document's ```` ```json provenance-example ```` block.
fn doc_block() -> &'static str {
    let start = DATASET_FORMAT_MD
        .find("```json provenance-example\n")
        .unwrap();
    let body = &DATASET_FORMAT_MD[start + "```json provenance-example\n".len()..];
    &body[..body.find("\n```").unwrap()]
}

#[test]
fn the_documents_worked_example_is_exact_and_verifies() {
    let example = doc_example();
    let pretty = |p: &Provenance| {
        let value: serde_json::Value = serde_json::from_str(&p.to_tag()).unwrap();
        serde_json::to_string_pretty(&value).unwrap()
    };
    assert_eq!(
        doc_block(),
        pretty(&example),
        "dataset-format.md §11.4 differs; the tag is:\n{}",
        pretty(&example)
    );
    let parsed = Provenance::from_tag(doc_block()).unwrap();
    assert_eq!(parsed, example);
    let s = &parsed.statement;
    assert!(s.verify_by(&key(3).public()).is_ok());
    assert!(s.value.grant.verify(&key(1).public()).is_ok());
    assert!(parsed.worker_keys.verify_by(&key(1).public()).is_ok());
    assert!(parsed.receipt.verify(&key(2).public()).is_ok());
}

/// A signed dataset: `n` pendulum episodes of session `s1`, each with the provenance the
/// archiver stores, signed by coordinator `c`, worker `w` and archiver `a`.
struct Signer {
    coordinator: SigningKey,
    worker: SigningKey,
    archiver: SigningKey,
    grant_issued_at: u64,
}

impl Signer {
    fn new(seed: u8) -> Signer {
        Signer {
            coordinator: key(seed),
            worker: key(seed + 1),
            archiver: key(seed + 2),
            grant_issued_at: 1_760_000_000_000_000_000,
        }
    }

    fn grant(&self, session: &str, operator: &str) -> SignedGrant {
        let e = fixtures::full_episode(&format!("{session}-e000"), 1);
        self.coordinator
            .sign_grant(SessionGrant {
                operator_id: operator.into(),
                proficiency: e.meta.proficiency.clone(),
                session_id: session.into(),
                worker_id: e.meta.worker_id.clone(),
                task_id: e.meta.task_id.clone(),
                embodiment: e.meta.embodiment.clone(),
                seed_base: e.meta.seed,
                max_episodes: 10,
                lockstep: e.meta.lockstep,
                control_rate_hz: e.meta.control_rate_hz,
                limits: SessionLimits::NONE,
                env_options_hash: hash(b""),
                capability_hash: [0; 32],
                event_key_hash: [0; 32],
                archiver_key: self.archiver.public(),
                worker_key: self.worker.public(),
                issued_at_ns: self.grant_issued_at,
                expires_at_ns: self.grant_issued_at + 60_000_000_000,
            })
            .unwrap()
    }

    /// Episode `index` of `session`, its tags as the grant says.
    fn episode(&self, session: &str, index: u32, operator: &str) -> EpisodeRecord {
        let mut e = fixtures::full_episode(&format!("{session}-e{index:03}"), 6);
        e.meta.operator_id = operator.into();
        e.meta.session_id = session.into();
        // The fixture's seed is already the session's seed base plus the index.
        assert_eq!(
            e.meta.seed,
            fixtures::seed_of(&format!("{session}-e000")) + u64::from(index)
        );
        e
    }

    fn provenance(&self, record: &EpisodeRecord, grant: SignedGrant, index: u32) -> Provenance {
        let hash = parse_key(&content_hash(record)).unwrap();
        Provenance {
            statement: self
                .worker
                .sign_statement(EpisodeStatement {
                    episode_id: record.meta.episode_id.clone(),
                    episode_index: index,
                    worker_id: record.meta.worker_id.clone(),
                    content_hash: hash,
                    grant,
                    signed_at_ns: 0,
                })
                .unwrap(),
            worker_keys: self
                .coordinator
                .sign_statement(WorkerKeyList {
                    issued_at_ns: 0,
                    keys: vec![WorkerKey {
                        worker_id: record.meta.worker_id.clone(),
                        key: self.worker.public(),
                        valid_from_ns: 0,
                        valid_until_ns: None,
                        bound_by: "first-use".into(),
                    }],
                })
                .unwrap(),
            rotations: vec![],
            receipt: self
                .archiver
                .sign_receipt(CommitReceipt::of(&record.meta, hash, false, 0))
                .unwrap(),
        }
    }

    /// Writes `records` with the provenance `tag` makes of each.
    fn write(&self, dir: &Path, records: &[(EpisodeRecord, Option<String>)]) -> std::path::PathBuf {
        let mut w = DatasetWriter::create_or_open(dir, WriterOptions::default()).unwrap();
        for (record, provenance) in records {
            let tags = CommitTags {
                provenance: provenance.clone(),
                ..CommitTags::default()
            };
            w.commit_with(record, &tags).unwrap();
        }
        w.finish().unwrap();
        dir.to_owned()
    }

    fn signed(&self, session: &str, index: u32, operator: &str) -> (EpisodeRecord, Option<String>) {
        let record = self.episode(session, index, operator);
        let tag = self
            .provenance(&record, self.grant(session, operator), index)
            .to_tag();
        (record, Some(tag))
    }

    fn anchors(&self) -> Anchors {
        Anchors {
            coordinators: vec![TrustedKey::always(self.coordinator.public())],
            sites: vec![],
        }
    }
}

fn problems(report: &VerifyReport) -> Vec<String> {
    report
        .failed()
        .flat_map(|e| {
            e.problems
                .iter()
                .map(move |p| format!("{}: {p}", e.episode_id))
        })
        .collect()
}

#[test]
fn a_signed_dataset_verifies_and_every_tampered_copy_is_flagged() {
    let tmp = tempfile::tempdir().unwrap();
    let site = Signer::new(1);
    let good = site.write(
        &tmp.path().join("good"),
        &[site.signed("s1", 0, "alice"), site.signed("s1", 1, "alice")],
    );
    let report = verify_dataset(&good, &site.anchors()).unwrap();
    assert!(problems(&report).is_empty(), "{:?}", problems(&report));
    assert_eq!(report.episodes.len(), 2);

    let flagged = |name: &str, records: &[(EpisodeRecord, Option<String>)], anchors: &Anchors| {
        let dir = site.write(&tmp.path().join(name), records);
        problems(&verify_dataset(&dir, anchors).unwrap())
    };
    let has = |found: &[String], check: &str| found.iter().any(|p| p.contains(check));

    // Re-tagged as bob, hash recomputed (the writer computes it): the statement's hash and the
    // grant's operator both disagree.
    let (mut bob, tag) = site.signed("s1", 0, "alice");
    bob.meta.operator_id = "bob".into();
    let found = flagged("retagged", &[(bob, tag)], &site.anchors());
    assert!(has(&found, "content_hash"), "{found:?}");
    assert!(has(&found, "tag operator_id"), "{found:?}");
    // Re-signed by an unknown worker key (statement and all, hash right).
    let record = site.episode("s1", 0, "alice");
    let stranger = Signer {
        worker: key(40),
        ..Signer::new(1)
    };
    let tag = stranger
        .provenance(&record, site.grant("s1", "alice"), 0)
        .to_tag();
    let found = flagged("stranger", &[(record, Some(tag))], &site.anchors());
    assert!(has(&found, "worker_key"), "{found:?}");
    // A grant from another coordinator key: consistent in itself, not anchored.
    let other = Signer::new(20);
    let found = flagged(
        "foreign",
        &[other.signed("s1", 0, "alice")],
        &site.anchors(),
    );
    assert!(has(&found, "grant_signer"), "{found:?}");
    // A grant whose task differs from the episode's.
    let mut record = site.episode("s1", 0, "alice");
    record.meta.task_id = "cartpole-balance".into();
    for s in &mut record.steps {
        s.task_id = "cartpole-balance".into();
    }
    let tag = site
        .provenance(&record, site.grant("s1", "alice"), 0)
        .to_tag();
    let found = flagged("task", &[(record, Some(tag))], &site.anchors());
    assert!(has(&found, "tag task_id"), "{found:?}");
    // A truncated signature.
    let record = site.episode("s1", 0, "alice");
    let mut p = site.provenance(&record, site.grant("s1", "alice"), 0);
    p.statement.signature.truncate(60);
    let found = flagged("truncated", &[(record, Some(p.to_tag()))], &site.anchors());
    assert!(has(&found, "statement_signature"), "{found:?}");
    // No provenance at all.
    let found = flagged(
        "unsigned",
        &[(site.episode("s1", 0, "alice"), None)],
        &site.anchors(),
    );
    assert!(has(&found, "unsigned"), "{found:?}");
}

/// Two sites' datasets merged verify with both coordinator keys (and only with both); a filter
/// keeps the tags; an augmented copy chains back to its parent, and a wrong parent hash fails.
#[test]
fn merged_filtered_and_augmented_data_stays_verifiable() {
    let tmp = tempfile::tempdir().unwrap();
    let a = Signer::new(1);
    let b = Signer::new(20);
    let site_a = a.write(&tmp.path().join("a"), &[a.signed("sa", 0, "alice")]);
    let site_b = b.write(&tmp.path().join("b"), &[b.signed("sb", 0, "bob")]);
    let merged = tmp.path().join("merged");
    corral_dataset::merge::merge(
        &[site_a.clone(), site_b],
        &merged,
        WriterOptions::default(),
        &mut |_| {},
    )
    .unwrap();
    let both = Anchors {
        coordinators: vec![
            TrustedKey::always(a.coordinator.public()),
            TrustedKey::always(b.coordinator.public()),
        ],
        sites: vec![],
    };
    let report = verify_dataset(&merged, &both).unwrap();
    assert!(problems(&report).is_empty(), "{:?}", problems(&report));
    assert_eq!(report.coordinator_keys.len(), 2);
    let report = verify_dataset(&merged, &a.anchors()).unwrap();
    assert_eq!(report.failed().count(), 1, "{:?}", problems(&report));

    // Augmented copies, signed by a site key, with the parent's provenance.
    let site_key = key(60);
    let augmented = tmp.path().join("augmented");
    let request = corral_dataset::augment::AugmentRequest {
        transforms: vec![corral_dataset::Transform::parse("obs-noise:0.01").unwrap()],
        copies: 2,
        seed: 5,
        keep_originals: true,
        signer: Some(site_key.clone()),
    };
    corral_dataset::augment::augment_dataset_with(
        &site_a,
        &augmented,
        &request,
        WriterOptions::default(),
        &mut |_| {},
    )
    .unwrap();
    let anchors = Anchors {
        sites: vec![TrustedKey::always(site_key.public())],
        ..a.anchors()
    };
    let report = verify_dataset(&augmented, &anchors).unwrap();
    assert!(problems(&report).is_empty(), "{:?}", problems(&report));
    assert_eq!(report.episodes.len(), 3);
    // A derivation claiming a parent hash the parent's statement does not have.
    let reader = corral_dataset::DatasetReader::open(&augmented).unwrap();
    let copy_id = reader
        .episodes()
        .iter()
        .find(|m| m.episode_id.contains('~'))
        .unwrap()
        .episode_id
        .clone();
    let copy = reader.read_episode(&copy_id).unwrap();
    let parent_tag =
        Signer::provenance(&a, &a.episode("sa", 0, "alice"), a.grant("sa", "alice"), 0).to_tag();
    let forged = DerivationRecord {
        record: site_key
            .sign_statement(Derivation {
                episode_id: copy_id.clone(),
                content_hash: parse_key(&content_hash(&copy)).unwrap(),
                parent_episode_id: "sa-e000".into(),
                parent_content_hash: [7; 32],
                transform: "obs-noise:0.01".into(),
                seed: 5,
                tool: "test".into(),
                at_ns: 0,
            })
            .unwrap(),
        parent_provenance: Some(parent_tag),
    };
    let dir = tmp.path().join("forged");
    let mut w = DatasetWriter::create_or_open(&dir, WriterOptions::default()).unwrap();
    w.commit_with(
        &copy,
        &CommitTags {
            derivation: Some(forged.to_tag()),
            ..CommitTags::default()
        },
    )
    .unwrap();
    w.finish().unwrap();
    let found = problems(&verify_dataset(&dir, &anchors).unwrap());
    assert!(
        found.iter().any(|p| p.contains("parent content_hash")),
        "{found:?}"
    );
}

/// A rotated coordinator key: the keys file's windows let old grants verify, and a grant the
/// retired key signed after its window fails.
#[test]
fn a_rotated_key_verifies_old_grants_and_refuses_new_ones() {
    let tmp = tempfile::tempdir().unwrap();
    let old = Signer::new(1);
    let rotated_at = old.grant_issued_at + 1_000;
    let successor = key(70);
    let rotation: Signed<KeyRotation> = old
        .coordinator
        .sign_statement(KeyRotation {
            old: old.coordinator.public(),
            new: successor.public(),
            at_ns: rotated_at,
        })
        .unwrap();
    let keys = KeysFile {
        role: "coordinator".into(),
        keys: vec![
            TrustedKey {
                key: old.coordinator.public(),
                valid_from_ns: 0,
                valid_until_ns: Some(rotated_at),
            },
            TrustedKey {
                key: successor.public(),
                valid_from_ns: rotated_at,
                valid_until_ns: None,
            },
        ],
        rotations: vec![corral_wire::auth::hex(
            &corral_wire::encode_value(&rotation).unwrap(),
        )],
    };
    let anchors = Anchors {
        coordinators: keys.keys.clone(),
        sites: vec![],
    };
    // Before the rotation: verifies.
    let before = old.write(&tmp.path().join("before"), &[old.signed("s1", 0, "alice")]);
    assert!(problems(&verify_dataset(&before, &anchors).unwrap()).is_empty());
    // The retired key signing a grant after its window: refused.
    let late = Signer {
        grant_issued_at: rotated_at + 5,
        ..Signer::new(1)
    };
    let after = late.write(&tmp.path().join("after"), &[late.signed("s1", 0, "alice")]);
    let found = problems(&verify_dataset(&after, &anchors).unwrap());
    assert!(
        found.iter().any(|p| p.contains("grant_window")),
        "{found:?}"
    );
    // The successor signing after the rotation, with only the old key anchored and the
    // rotation in the episode: verifies through the chain.
    let new = Signer {
        coordinator: successor.clone(),
        grant_issued_at: rotated_at + 5,
        ..Signer::new(1)
    };
    let record = new.episode("s2", 0, "alice");
    let mut p = new.provenance(&record, new.grant("s2", "alice"), 0);
    p.rotations = vec![rotation];
    let dir = new.write(&tmp.path().join("chained"), &[(record, Some(p.to_tag()))]);
    let only_old = Anchors {
        coordinators: vec![TrustedKey::always(old.coordinator.public())],
        sites: vec![],
    };
    let found = problems(&verify_dataset(&dir, &only_old).unwrap());
    assert!(found.is_empty(), "{found:?}");
}

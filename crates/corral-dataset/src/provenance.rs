//! Provenance an episode carries in its metadata record, and the offline check of it
//! (`corral dataset verify`).
//!
//! A collected episode's `provenance` tag holds, as hex of their wire encodings
//! (`docs/dataset-format.md` §11): the worker's signed statement (which holds the coordinator's
//! signed grant), the coordinator-signed list of the worker's keys, the coordinator's key
//! rotations the worker was shown, and the archiver's signed receipt. A derived episode
//! (augmented, generated) carries a `derivation` tag instead: the tool's signed
//! [`Derivation`] and its parent's `provenance` tag, verbatim.
//!
//! [`verify_dataset`] follows the chain of `corral_wire::provenance` for every episode and
//! names each check that fails.

use std::collections::BTreeMap;
use std::path::Path;

use corral_wire::auth::{Key32, SignedReceipt, hex, parse_key};
use corral_wire::provenance::{
    Derivation, EpisodeStatement, KeyRotation, Signed, TrustedKey, WorkerKeyList, check_tags,
    episode_index, rotation_windows,
};
use corral_wire::record::EpisodeMeta;
use corral_wire::worker_to_archiver::EpisodeRecord;
use serde::{Deserialize, Serialize};

use crate::DatasetError;
use crate::hash::content_hash;
use crate::reader::DatasetReader;
use crate::writer::Validation;

/// Metadata key of a collected episode's provenance.
pub const PROVENANCE_TAG: &str = "provenance";
/// Metadata key of a derived episode's derivation record.
pub const DERIVATION_TAG: &str = "derivation";
/// Version of the two tags' JSON.
pub const PROVENANCE_FORMAT: u32 = 1;

/// What a collected episode's `provenance` tag holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Provenance {
    /// The worker's statement, with the coordinator's grant inside.
    pub statement: Signed<EpisodeStatement>,
    /// The coordinator-signed list of the worker's keys, as of the session's start.
    pub worker_keys: Signed<WorkerKeyList>,
    /// Coordinator key rotations, oldest first, that lead from older coordinator keys to the
    /// grant's signer (empty when the key never rotated).
    pub rotations: Vec<Signed<KeyRotation>>,
    /// The archiver's receipt.
    pub receipt: SignedReceipt,
}

#[derive(Serialize, Deserialize)]
struct ProvenanceJson {
    format: u32,
    statement: String,
    worker_keys: String,
    #[serde(default)]
    rotations: Vec<String>,
    receipt: String,
}

fn to_hex<T: Serialize>(value: &T) -> String {
    // Encoding a value with only bounded fields cannot fail; an empty string would fail to
    // decode and be reported by `verify`.
    corral_wire::encode_value(value)
        .map(|b| hex(&b))
        .unwrap_or_default()
}

fn from_hex<T: serde::de::DeserializeOwned>(what: &str, text: &str) -> Result<T, String> {
    let bytes = corral_wire::auth::parse_hex(text)
        .ok_or_else(|| format!("{what}: not an even number of hex digits"))?;
    corral_wire::decode_value(&bytes).map_err(|e| format!("{what}: {e}"))
}

impl Provenance {
    /// The tag's JSON.
    pub fn to_tag(&self) -> String {
        let json = ProvenanceJson {
            format: PROVENANCE_FORMAT,
            statement: to_hex(&self.statement),
            worker_keys: to_hex(&self.worker_keys),
            rotations: self.rotations.iter().map(to_hex).collect(),
            receipt: to_hex(&self.receipt),
        };
        serde_json::to_string(&json).unwrap_or_default()
    }

    /// Parses the tag; the error names what does not parse.
    pub fn from_tag(tag: &str) -> Result<Provenance, String> {
        let json: ProvenanceJson =
            serde_json::from_str(tag).map_err(|e| format!("provenance tag: {e}"))?;
        if json.format != PROVENANCE_FORMAT {
            return Err(format!(
                "provenance tag: format {} (this build reads {PROVENANCE_FORMAT})",
                json.format
            ));
        }
        Ok(Provenance {
            statement: from_hex("statement", &json.statement)?,
            worker_keys: from_hex("worker_keys", &json.worker_keys)?,
            rotations: json
                .rotations
                .iter()
                .map(|r| from_hex("rotation", r))
                .collect::<Result<_, _>>()?,
            receipt: from_hex("receipt", &json.receipt)?,
        })
    }
}

/// What a derived episode's `derivation` tag holds.
#[derive(Debug, Clone, PartialEq)]
pub struct DerivationRecord {
    /// The tool's signed record.
    pub record: Signed<Derivation>,
    /// The parent's `provenance` tag, verbatim; `None` for a parent that had none.
    pub parent_provenance: Option<String>,
}

#[derive(Serialize, Deserialize)]
struct DerivationJson {
    format: u32,
    record: String,
    #[serde(default)]
    parent_provenance: Option<String>,
}

impl DerivationRecord {
    /// The tag's JSON.
    pub fn to_tag(&self) -> String {
        serde_json::to_string(&DerivationJson {
            format: PROVENANCE_FORMAT,
            record: to_hex(&self.record),
            parent_provenance: self.parent_provenance.clone(),
        })
        .unwrap_or_default()
    }

    /// Parses the tag.
    pub fn from_tag(tag: &str) -> Result<DerivationRecord, String> {
        let json: DerivationJson =
            serde_json::from_str(tag).map_err(|e| format!("derivation tag: {e}"))?;
        if json.format != PROVENANCE_FORMAT {
            return Err(format!(
                "derivation tag: format {} (this build reads {PROVENANCE_FORMAT})",
                json.format
            ));
        }
        Ok(DerivationRecord {
            record: from_hex("derivation record", &json.record)?,
            parent_provenance: json.parent_provenance,
        })
    }
}

/// The keys `verify` anchors trust in. Empty lists: nothing is pinned, signatures are checked
/// for consistency only and the report says the result is not anchored.
#[derive(Debug, Clone, Default)]
pub struct Anchors {
    /// Coordinator keys: grants must be signed by one of them (or by a key one of them rotated
    /// to), inside its window.
    pub coordinators: Vec<TrustedKey>,
    /// Site keys: derivation records must be signed by one of them.
    pub sites: Vec<TrustedKey>,
}

/// How one episode came to be, as far as verify could establish.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Origin {
    /// Recorded by a worker under a coordinator's grant.
    Collected,
    /// Made by a tool from a collected parent.
    Derived,
    /// Neither tag: nothing to check.
    Unsigned,
}

/// The verdict on one episode.
#[derive(Debug, Clone, Serialize)]
pub struct EpisodeCheck {
    /// Episode id.
    pub episode_id: String,
    /// How it came to be.
    pub origin: Origin,
    /// The operator its grant names (the parent's, for a derived episode).
    pub operator_id: Option<String>,
    /// The coordinator key that signed its grant, hex.
    pub coordinator_key: Option<String>,
    /// Every check that failed, `check: detail` each. Empty: verified.
    pub problems: Vec<String>,
}

impl EpisodeCheck {
    /// Whether every check passed.
    pub fn verified(&self) -> bool {
        self.problems.is_empty()
    }
}

/// What [`verify_dataset`] found.
#[derive(Debug, Clone, Serialize)]
pub struct VerifyReport {
    /// Episodes checked.
    pub episodes: Vec<EpisodeCheck>,
    /// Coordinator keys that signed grants, hex, with the number of episodes each.
    pub coordinator_keys: BTreeMap<String, usize>,
    /// Site keys that signed derivations, hex, with the number of episodes each.
    pub site_keys: BTreeMap<String, usize>,
    /// Whether coordinator keys were given: grants were checked against them.
    pub coordinators_anchored: bool,
    /// Whether site keys were given.
    pub sites_anchored: bool,
}

impl VerifyReport {
    /// Episodes with a failed check.
    pub fn failed(&self) -> impl Iterator<Item = &EpisodeCheck> {
        self.episodes.iter().filter(|e| !e.verified())
    }
}

/// Checks a collected episode's chain. `meta` and `hash` are the episode's as stored; for a
/// parent of a derived episode (`meta` `None`) the tags cannot be compared and `hash` is the
/// derivation's parent hash.
fn check_collected(
    provenance: &Provenance,
    meta: Option<&EpisodeMeta>,
    hash: &Key32,
    validation: Option<&Validation>,
    anchors: &Anchors,
    problems: &mut Vec<String>,
) {
    let statement = &provenance.statement;
    let s = &statement.value;
    let signed_grant = &s.grant;
    let grant = &signed_grant.grant;
    // 1. The grant: signature, and a trusted coordinator key inside its window.
    if let Err(e) = signed_grant.verify_self_signed() {
        problems.push(format!("grant_signature: {e}"));
    }
    if !anchors.coordinators.is_empty() {
        let windows = rotation_windows(&anchors.coordinators, &provenance.rotations);
        let mine: Vec<&TrustedKey> = windows
            .iter()
            .filter(|w| w.key == signed_grant.signer)
            .collect();
        if mine.is_empty() {
            problems.push(format!(
                "grant_signer: coordinator key {} is not among the trusted keys",
                hex(&signed_grant.signer)
            ));
        } else if !mine.iter().any(|w| w.covers(grant.issued_at_ns)) {
            problems.push(format!(
                "grant_window: coordinator key {} was not valid when the grant was issued ({} ns)",
                hex(&signed_grant.signer),
                grant.issued_at_ns
            ));
        }
    }
    // 2. The worker's statement: signed by the key the grant names, listed by the same
    // coordinator for this worker at the grant's time.
    if let Err(e) = statement.verify() {
        problems.push(format!("statement_signature: {e}"));
    }
    if statement.signer != grant.worker_key {
        problems.push(format!(
            "worker_key: the statement is signed by {}, the grant names {}",
            hex(&statement.signer),
            hex(&grant.worker_key)
        ));
    }
    if s.worker_id != grant.worker_id {
        problems.push(format!(
            "worker_id: the statement is by `{}`, the grant for `{}`",
            s.worker_id, grant.worker_id
        ));
    }
    let list = &provenance.worker_keys;
    if let Err(e) = list.verify_by(&signed_grant.signer) {
        problems.push(format!("worker_keys_signature: {e}"));
    } else if list
        .value
        .find(&s.worker_id, &statement.signer, grant.issued_at_ns)
        .is_none()
    {
        problems.push(format!(
            "worker_keys: key {} of `{}` is not in the coordinator's list for the grant's time",
            hex(&statement.signer),
            s.worker_id
        ));
    }
    // 3. Content and tags.
    if &s.content_hash != hash {
        problems.push(format!(
            "content_hash: the episode's is {}, the statement's {}",
            hex(hash),
            hex(&s.content_hash)
        ));
    }
    match episode_index(&grant.session_id, &s.episode_id) {
        Some(index) if index == s.episode_index => {}
        _ => problems.push(format!(
            "episode_index: `{}` is not episode {} of session `{}`",
            s.episode_id, s.episode_index, grant.session_id
        )),
    }
    if let Some(meta) = meta {
        for mismatch in check_tags(meta, grant, s.episode_index) {
            problems.push(format!("tag {mismatch}"));
        }
    }
    // 4. The archiver's receipt, under the archiver key the grant names.
    let receipt = &provenance.receipt;
    if let Err(e) = receipt.verify(&grant.archiver_key) {
        problems.push(format!("receipt_signature: {e}"));
    }
    let r = &receipt.receipt;
    if &r.content_hash != hash {
        problems.push(format!(
            "receipt_content_hash: the receipt states {}",
            hex(&r.content_hash)
        ));
    }
    if r.episode_id != s.episode_id || r.operator_id != grant.operator_id {
        problems.push(format!(
            "receipt_tags: the receipt is for `{}` by `{}`",
            r.episode_id, r.operator_id
        ));
    }
    if let Some(validation) = validation
        && r.quarantined != validation.is_quarantined()
    {
        problems.push(format!(
            "receipt_validation: the receipt says quarantined = {}, the episode's tag `{}`",
            r.quarantined,
            validation.tag()
        ));
    }
}

/// The episode as its worker recorded it, for an episode a merge renamed: the `source` tag's
/// id put back into the record. `None` when the episode was not renamed by a merge.
fn before_merge_rename(record: &EpisodeRecord, source: Option<&str>) -> Option<EpisodeRecord> {
    let source: serde_json::Value = serde_json::from_str(source?).ok()?;
    let old = source.get("episode_id")?.as_str()?;
    if old == record.meta.episode_id || source.get("augmentation").is_some() {
        return None;
    }
    let mut original = record.clone();
    original.meta.episode_id = old.to_owned();
    for step in &mut original.steps {
        step.episode_id = old.to_owned();
    }
    Some(original)
}

/// Re-checks every episode of the dataset at `path` offline. `Err` only when the dataset
/// cannot be read; everything about the episodes is in the report.
pub fn verify_dataset(path: &Path, anchors: &Anchors) -> Result<VerifyReport, DatasetError> {
    let reader = DatasetReader::open(path)?;
    let mut report = VerifyReport {
        episodes: Vec::new(),
        coordinator_keys: BTreeMap::new(),
        site_keys: BTreeMap::new(),
        coordinators_anchored: !anchors.coordinators.is_empty(),
        sites_anchored: !anchors.sites.is_empty(),
    };
    for entry in reader.entries() {
        let id = entry.meta.episode_id.clone();
        let raw = reader.raw_tags(&id);
        let provenance_tag = raw.and_then(|t| t.get(PROVENANCE_TAG));
        let derivation_tag = raw.and_then(|t| t.get(DERIVATION_TAG));
        let mut check = EpisodeCheck {
            episode_id: id.clone(),
            origin: Origin::Unsigned,
            operator_id: None,
            coordinator_key: None,
            problems: Vec::new(),
        };
        // Reading rebuilds the steps and checks them against the stored content hash.
        let record = match reader.read_episode(&id) {
            Ok(r) => Some(r),
            Err(e) => {
                check.problems.push(format!("content: {e}"));
                None
            }
        };
        match (provenance_tag, derivation_tag) {
            (None, None) => check
                .problems
                .push("unsigned: the episode has no provenance and no derivation tag".into()),
            (Some(_), Some(_)) => check
                .problems
                .push("tags: both a provenance and a derivation tag".into()),
            (Some(tag), None) => {
                check.origin = Origin::Collected;
                match Provenance::from_tag(tag) {
                    Err(e) => check.problems.push(format!("provenance: {e}")),
                    Ok(p) => {
                        let grant = &p.statement.value.grant;
                        check.operator_id = Some(grant.grant.operator_id.clone());
                        let signer = hex(&grant.signer);
                        *report.coordinator_keys.entry(signer.clone()).or_default() += 1;
                        check.coordinator_key = Some(signer);
                        if let Some(record) = &record {
                            // A merge may have renamed it: then the worker's episode is the
                            // record under its old id, and the tags are compared on that.
                            let original = before_merge_rename(record, entry.source);
                            let recorded = original.as_ref().unwrap_or(record);
                            // Reading checked the steps against the stored hash; only a renamed
                            // record needs hashing again.
                            let hash = match &original {
                                Some(o) => content_hash(o),
                                None => entry.content_hash.to_owned(),
                            };
                            let hash = parse_key(&hash).unwrap_or([0; 32]);
                            check_collected(
                                &p,
                                Some(&recorded.meta),
                                &hash,
                                Some(&entry.validation),
                                anchors,
                                &mut check.problems,
                            );
                        }
                    }
                }
            }
            (None, Some(tag)) => {
                check.origin = Origin::Derived;
                match DerivationRecord::from_tag(tag) {
                    Err(e) => check.problems.push(format!("derivation: {e}")),
                    Ok(d) => check_derived(&d, record.as_ref(), anchors, &mut check, &mut report),
                }
            }
        }
        report.episodes.push(check);
    }
    Ok(report)
}

fn check_derived(
    d: &DerivationRecord,
    record: Option<&EpisodeRecord>,
    anchors: &Anchors,
    check: &mut EpisodeCheck,
    report: &mut VerifyReport,
) {
    let problems = &mut check.problems;
    let v = &d.record.value;
    if let Err(e) = d.record.verify() {
        problems.push(format!("derivation_signature: {e}"));
    }
    *report.site_keys.entry(hex(&d.record.signer)).or_default() += 1;
    if !anchors.sites.is_empty()
        && !anchors
            .sites
            .iter()
            .any(|k| k.key == d.record.signer && k.covers(v.at_ns))
    {
        problems.push(format!(
            "site_key: derivation signed by {}, not a trusted site key",
            hex(&d.record.signer)
        ));
    }
    if let Some(record) = record {
        let hash = parse_key(&content_hash(record)).unwrap_or([0; 32]);
        if hash != v.content_hash {
            problems.push(format!(
                "derivation_content_hash: the episode's is {}, the record's {}",
                hex(&hash),
                hex(&v.content_hash)
            ));
        }
        if record.meta.episode_id != v.episode_id {
            problems.push(format!(
                "derivation_episode_id: the record is for `{}`",
                v.episode_id
            ));
        }
    }
    let Some(parent) = &d.parent_provenance else {
        problems.push(format!(
            "parent_unsigned: the parent `{}` had no provenance",
            v.parent_episode_id
        ));
        return;
    };
    match Provenance::from_tag(parent) {
        Err(e) => problems.push(format!("parent_{e}")),
        Ok(p) => {
            let grant = &p.statement.value.grant;
            check.operator_id = Some(grant.grant.operator_id.clone());
            let signer = hex(&grant.signer);
            *report.coordinator_keys.entry(signer.clone()).or_default() += 1;
            check.coordinator_key = Some(signer);
            if p.statement.value.episode_id != v.parent_episode_id {
                problems.push(format!(
                    "parent_episode_id: the parent's provenance is for `{}`, the derivation names `{}`",
                    p.statement.value.episode_id, v.parent_episode_id
                ));
            }
            let mut parent_problems = Vec::new();
            check_collected(
                &p,
                None,
                &v.parent_content_hash,
                None,
                anchors,
                &mut parent_problems,
            );
            problems.extend(parent_problems.into_iter().map(|p| format!("parent {p}")));
        }
    }
}

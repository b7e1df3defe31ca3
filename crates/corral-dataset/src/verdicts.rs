//! The gate over a whole dataset, now: every episode checked by the current gate
//! ([`crate::validate::check_episode`]) plus the dataset-level checks (content duplicates),
//! beside the verdict stored when it was committed.
//!
//! A stored verdict is the archiver's at commit time, by the gate of that day; a later gate
//! may judge differently (it checks more, or its thresholds changed). `corral dataset
//! validate`, `info` and `audit` report the current verdicts, and the stored ones beside them
//! wherever the two disagree, so that "42 passed" is never printed for episodes today's gate
//! fails.

use std::collections::BTreeMap;

use serde::Serialize;

use corral_wire::worker_to_archiver::EpisodeRecord;

use crate::hash::content_fingerprint;
use crate::merge::Progress;
use crate::reader::DatasetReader;
use crate::stats::EpisodeStats;
use crate::validate::{
    Defect, Duplicates, Finding, GateConfig, GateReport, JointLimits, check_episode_with,
    defect_codes,
};
use crate::writer::FINGERPRINT_TAG;
use crate::writer::Validation;

/// Version of the gate's checks: raised whenever a check is added or changes what it finds.
/// Stored with every committed episode in the `validation_gate` tag.
///
/// 1: the checks before the tag existed (episodes without the tag); 2: commanded clipping and
/// absurd commands, sim-time period, content duplicates; 3: executed joint targets of
/// end-effector spaces against the URDF's joint limits, success re-derived from the recorded
/// state.
pub const GATE_VERSION: u32 = 3;

/// The metadata tag holding the [`GATE_VERSION`] that made the stored verdict.
pub const GATE_VERSION_TAG: &str = "validation_gate";

/// One episode's stored and current verdicts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeVerdict {
    /// Episode id.
    pub episode_id: String,
    /// Operator id.
    pub operator_id: String,
    /// `passed` or `quarantined`: the verdict stored at commit.
    pub stored: &'static str,
    /// The stored reasons (empty when it passed).
    pub stored_reasons: Vec<String>,
    /// Gate version of the stored verdict (1 for episodes written before the tag existed).
    pub stored_gate: u32,
    /// The current gate passes it.
    pub passed: bool,
    /// What the current gate found.
    pub report: GateReport,
}

impl EpisodeVerdict {
    /// Stored and current verdicts differ: pass against fail, or other defect codes.
    pub fn disagrees(&self) -> bool {
        defect_codes(&self.stored_reasons) != defect_codes(&self.report.reasons())
    }
}

/// An episode the gate could not read.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Unreadable {
    /// Episode id.
    pub episode_id: String,
    /// Why.
    pub error: String,
}

/// Every episode's verdicts, in commit order.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DatasetVerdicts {
    /// The current gate's version.
    pub gate_version: u32,
    /// Its thresholds.
    pub gate: GateConfig,
    /// Per episode.
    pub episodes: Vec<EpisodeVerdict>,
    /// Episodes that could not be read (and so were not judged).
    pub unreadable: Vec<Unreadable>,
}

/// Counts of a set of verdicts.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct VerdictCounts {
    /// Passed.
    pub passed: u64,
    /// Failed (current) or quarantined (stored).
    pub failed: u64,
    /// Failing episodes per defect code; an episode with several defects counts under each.
    pub by_code: BTreeMap<String, u64>,
}

impl DatasetVerdicts {
    /// Counts of the current gate's verdicts.
    pub fn current(&self) -> VerdictCounts {
        count(self.episodes.iter().map(|e| e.report.reasons()))
    }

    /// Counts of the stored verdicts.
    pub fn stored(&self) -> VerdictCounts {
        count(self.episodes.iter().map(|e| e.stored_reasons.clone()))
    }

    /// Episodes whose stored and current verdicts differ.
    pub fn disagreeing(&self) -> impl Iterator<Item = &EpisodeVerdict> {
        self.episodes.iter().filter(|e| e.disagrees())
    }
}

fn count(reasons: impl Iterator<Item = Vec<String>>) -> VerdictCounts {
    let mut c = VerdictCounts::default();
    for reasons in reasons {
        if reasons.is_empty() {
            c.passed += 1;
            continue;
        }
        c.failed += 1;
        for code in defect_codes(&reasons) {
            *c.by_code.entry(code.to_owned()).or_default() += 1;
        }
    }
    c
}

/// The current verdict on one stored episode: the gate ([`check_episode_with`], with the joint
/// limits of its stored URDF, `limits`, from [`DatasetReader::joint_limits`]), content duplicates
/// (`duplicates` holds the episodes judged before it), and its `stats` and `fingerprint` tags
/// (from `tags`, the metadata record) against what its steps give. `corral dataset validate`, `info` and
/// `audit` all judge through this one function.
pub fn judge_episode(
    record: &EpisodeRecord,
    tags: Option<&BTreeMap<String, String>>,
    limits: Option<Result<JointLimits, String>>,
    gate: &GateConfig,
    duplicates: &mut Duplicates,
) -> GateReport {
    let (limits, limits_note) = match limits {
        Some(Ok(l)) => (Some(l), None),
        Some(Err(why)) => (None, Some(why)),
        None => (None, None),
    };
    let mut report = check_episode_with(record, gate, limits.as_ref());
    if let Some(why) = limits_note {
        report.skipped.push(format!(
            "joint limits from the stored URDF of {}: {why}",
            record.meta.embodiment
        ));
    }
    let id = &record.meta.episode_id;
    let fingerprint = content_fingerprint(record);
    if let Some(finding) = duplicates.check(id, &fingerprint) {
        report.add(finding);
    }
    let mut wrong = Vec::new();
    if let Some(tag) = tags.and_then(|t| t.get("stats")) {
        match EpisodeStats::from_tag(tag) {
            Err(e) => wrong.push(format!("the stats tag does not parse: {e}")),
            Ok(stored) if stored != EpisodeStats::of_steps(&record.steps) => wrong.push(
                "the stats tag differs from the statistics of the episode's steps (so `corral \
                 dataset stats` reports wrong figures for it)"
                    .to_owned(),
            ),
            Ok(_) => {}
        }
    }
    if let Some(tag) = tags.and_then(|t| t.get(FINGERPRINT_TAG))
        && *tag != fingerprint
    {
        wrong.push(format!(
            "the fingerprint tag is {tag}, the steps give {fingerprint} (so merge would not \
             recognise its copies)"
        ));
    }
    if !wrong.is_empty() {
        report.add(Finding {
            defect: Defect::TagMismatch,
            detail: wrong.join("; "),
        });
    }
    report
}

/// Runs the current gate on every episode of `reader` (in commit order, so the first copy of a
/// content duplicate is the one that stays clean). `progress` gets bytes of episode data done.
/// An episode that cannot be read is listed in [`DatasetVerdicts::unreadable`].
pub fn judge_dataset(
    reader: &DatasetReader,
    gate: &GateConfig,
    progress: &mut dyn FnMut(Progress),
) -> DatasetVerdicts {
    let entries = reader.entries();
    let total = entries.iter().map(|e| e.data_bytes).sum();
    let mut done = 0;
    let mut duplicates = Duplicates::default();
    let mut episodes = Vec::with_capacity(entries.len());
    let mut unreadable = Vec::new();
    for entry in entries {
        progress(Progress { done, total });
        done += entry.data_bytes;
        let id = entry.meta.episode_id.clone();
        let record = match reader.read_episode(&id) {
            Ok(r) => r,
            Err(e) => {
                unreadable.push(Unreadable {
                    episode_id: id,
                    error: e.to_string(),
                });
                continue;
            }
        };
        let report = judge_episode(
            &record,
            reader.raw_tags(&id),
            reader.joint_limits(&record.meta),
            gate,
            &mut duplicates,
        );
        let stored_gate = reader
            .raw_tags(&id)
            .and_then(|t| t.get(GATE_VERSION_TAG))
            .and_then(|v| v.parse().ok())
            .unwrap_or(1);
        episodes.push(EpisodeVerdict {
            operator_id: entry.meta.operator_id.clone(),
            stored: entry.validation.tag(),
            stored_reasons: entry.validation.reasons().to_vec(),
            stored_gate,
            passed: report.passed(),
            report,
            episode_id: id,
        });
    }
    progress(Progress { done: total, total });
    DatasetVerdicts {
        gate_version: GATE_VERSION,
        gate: gate.clone(),
        episodes,
        unreadable,
    }
}

/// The stored verdict a current report amounts to.
pub fn validation_of(report: &GateReport) -> Validation {
    if report.passed() {
        Validation::Passed
    } else {
        Validation::Quarantined(report.reasons())
    }
}

//! What the archiver checks before a commit, in two tiers:
//!
//! * [`check_structure`]: what must hold for the episode to be stored at all (an id the bus
//!   can carry, then the dataset's own structural check, [`corral_dataset::layout::validate`]:
//!   steps that belong to it and are numbered in order, no NaN, …). An episode failing it is
//!   refused.
//! * the quality gate ([`corral_dataset::validate::check_episode`]: counts, NaN/Inf, bounds,
//!   timestamps, control rate, cameras, tags). An episode failing it is still committed, in
//!   quarantine with its reasons; it never counts towards the plan.

use corral_bus::keys::is_valid_id;
use corral_dataset::DatasetError;
use corral_wire::worker_to_archiver::EpisodeRecord;

/// Returns every structural problem of the episode, or `Ok` if there is none.
pub fn check_structure(record: &EpisodeRecord) -> Result<(), Vec<String>> {
    let m = &record.meta;
    let mut problems = Vec::new();
    if !is_valid_id(&m.episode_id) {
        problems.push(format!("invalid episode id `{}`", m.episode_id));
    }
    match corral_dataset::layout::validate(record) {
        Ok(()) => {}
        Err(DatasetError::InvalidEpisode { reason, .. }) => problems.push(reason),
        Err(other) => problems.push(other.to_string()),
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(problems)
    }
}

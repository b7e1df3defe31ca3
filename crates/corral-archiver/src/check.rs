//! What the archiver checks before a commit, in two tiers:
//!
//! * [`check_structure`]: what must hold for the episode to be stored at all (a usable id,
//!   steps that belong to it and are numbered in order). An episode failing it is refused.
//! * the quality gate ([`corral_dataset::validate::check_episode`]: counts, NaN/Inf, bounds,
//!   timestamps, control rate, cameras, tags). An episode failing it is still committed, in
//!   quarantine with its reasons; it never counts towards the plan.

use corral_bus::keys::is_valid_id;
use corral_wire::worker_to_archiver::EpisodeRecord;

/// Returns every structural problem of the episode, or `Ok` if there is none.
pub fn check_structure(record: &EpisodeRecord) -> Result<(), Vec<String>> {
    let m = &record.meta;
    let mut problems = Vec::new();
    if !is_valid_id(&m.episode_id) {
        problems.push(format!("invalid episode id `{}`", m.episode_id));
    }
    if m.length as usize != record.steps.len() {
        problems.push(format!(
            "meta says {} steps, {} present",
            m.length,
            record.steps.len()
        ));
    }
    for (i, s) in record.steps.iter().enumerate() {
        if s.index as usize != i {
            problems.push(format!("step {i} has index {}", s.index));
            break;
        }
        if s.episode_id != m.episode_id || s.task_id != m.task_id {
            problems.push(format!("step {i} belongs to episode `{}`", s.episode_id));
            break;
        }
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(problems)
    }
}

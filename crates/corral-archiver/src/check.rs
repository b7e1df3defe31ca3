//! Structural checks of an incoming episode: what must hold for it to be stored at all. (The
//! quality gate — rates, bounds, frozen cameras — comes on top of this.)

use corral_bus::keys::is_valid_id;
use corral_wire::worker_to_archiver::EpisodeRecord;

/// Returns every structural problem of the episode, or `Ok` if there is none.
pub fn check_structure(record: &EpisodeRecord) -> Result<(), Vec<String>> {
    let m = &record.meta;
    let mut problems = Vec::new();
    if !is_valid_id(&m.episode_id) {
        problems.push(format!("invalid episode id `{}`", m.episode_id));
    }
    if m.operator_id.is_empty() || m.task_id.is_empty() || m.embodiment.is_empty() {
        problems.push("operator, task and embodiment tags are required".into());
    }
    if m.length as usize != record.steps.len() {
        problems.push(format!(
            "meta says {} steps, {} present",
            m.length,
            record.steps.len()
        ));
    }
    let mut last_wall = 0u64;
    let mut last_sim = f64::NEG_INFINITY;
    for (i, s) in record.steps.iter().enumerate() {
        if s.index as usize != i {
            problems.push(format!("step {i} has index {}", s.index));
            break;
        }
        if s.episode_id != m.episode_id || s.task_id != m.task_id {
            problems.push(format!("step {i} belongs to episode `{}`", s.episode_id));
            break;
        }
        if s.times.worker_wall_ns < last_wall
            || s.times.sim_time_s.partial_cmp(&last_sim) != Some(std::cmp::Ordering::Greater)
        {
            problems.push(format!("step {i}: timestamps do not increase"));
            break;
        }
        last_wall = s.times.worker_wall_ns;
        last_sim = s.times.sim_time_s;
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(problems)
    }
}

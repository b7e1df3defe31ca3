//! The structural check every writer and reader relies on ([`validate`]).

#[allow(clippy::wildcard_imports)]
use super::*;

/// Checks what the layout relies on: step `i` has index `i` and the episode's id and task,
/// `length` counts the steps, no float is NaN, raw frames have `width × height × 3` bytes, and
/// every timestamp fits a `foxglove.Timestamp`.
///
/// The writer runs it before the first byte of a commit; the archiver runs it before anything
/// else of an episode, to refuse what could never be stored. The reason is the
/// [`DatasetError::InvalidEpisode`] it returns.
pub fn validate(episode: &EpisodeRecord) -> Result<(), DatasetError> {
    let meta = &episode.meta;
    let id = meta.episode_id.as_str();
    let invalid = |reason: String| DatasetError::invalid(id, reason);
    if id.is_empty() {
        return Err(invalid("the episode id is empty".into()));
    }
    if usize::try_from(meta.length).ok() != Some(episode.steps.len()) {
        return Err(invalid(format!(
            "meta.length is {} but the episode has {} steps",
            meta.length,
            episode.steps.len()
        )));
    }
    check_not_nan("meta.control_rate_hz", &[meta.control_rate_hz]).map_err(&invalid)?;
    check_not_nan("meta.action_space.low", &meta.action_space.low).map_err(&invalid)?;
    check_not_nan("meta.action_space.high", &meta.action_space.high).map_err(&invalid)?;
    for (i, step) in episode.steps.iter().enumerate() {
        if step.episode_id != meta.episode_id {
            return Err(invalid(format!(
                "steps[{i}] belongs to episode {:?}",
                step.episode_id
            )));
        }
        if step.task_id != meta.task_id {
            return Err(invalid(format!(
                "steps[{i}] belongs to task {:?}",
                step.task_id
            )));
        }
        if usize::try_from(step.index).ok() != Some(i) {
            return Err(invalid(format!("steps[{i}] has index {}", step.index)));
        }
        if timestamp(step.times.worker_wall_ns).is_none() {
            return Err(invalid(format!(
                "steps[{i}].times.worker_wall_ns {} is past 2106",
                step.times.worker_wall_ns
            )));
        }
        let p = |field: &str| format!("steps[{i}].{field}");
        check_not_nan(&p("times.sim_time_s"), &[step.times.sim_time_s]).map_err(&invalid)?;
        check_not_nan(&p("state.joint_positions"), &step.state.joint_positions)
            .map_err(&invalid)?;
        check_not_nan(&p("state.joint_velocities"), &step.state.joint_velocities)
            .map_err(&invalid)?;
        if let Some(pose) = &step.state.ee_pose {
            check_not_nan(&p("state.ee_pose.position"), &pose.position).map_err(&invalid)?;
            check_not_nan(&p("state.ee_pose.orientation"), &pose.orientation).map_err(&invalid)?;
        }
        if let Some(g) = &step.gripper {
            check_not_nan(&p("gripper"), &[g.width_m, g.force_n]).map_err(&invalid)?;
        }
        if let Some(a) = &step.action_commanded {
            check_not_nan(&p("action_commanded"), &a.values()).map_err(&invalid)?;
        }
        check_not_nan(&p("action_executed"), &step.action_executed).map_err(&invalid)?;
        check_not_nan(&p("reward"), &[step.reward]).map_err(&invalid)?;
        for (j, image) in step.images.iter().enumerate() {
            if image.encoding == ImageEncoding::RawRgb8 {
                let expected = raw_rgb8_len(image.width, image.height);
                if image.width == 0 || image.height == 0 || image.data.len() as u64 != expected {
                    return Err(invalid(format!(
                        "steps[{i}].images[{j}] ({}) is raw RGB8 {}x{} but has {} bytes",
                        image.camera,
                        image.width,
                        image.height,
                        image.data.len()
                    )));
                }
            }
        }
    }
    Ok(())
}

fn check_not_nan(field: &str, values: &[f64]) -> Result<(), String> {
    match values.iter().position(|v| v.is_nan()) {
        None => Ok(()),
        Some(k) => Err(format!(
            "{field} [{k}] is NaN (NaN cannot be stored losslessly; fix the producer)"
        )),
    }
}

/// A `foxglove.Timestamp` for a wall-clock time, or `None` past the year 2106.
pub(crate) fn timestamp(ns: u64) -> Option<foxglove::messages::Timestamp> {
    let sec = u32::try_from(ns / 1_000_000_000).ok()?;
    // The remainder is below 10^9 and fits a u32.
    let nsec = u32::try_from(ns % 1_000_000_000).ok()?;
    foxglove::messages::Timestamp::new_checked(sec, nsec)
}

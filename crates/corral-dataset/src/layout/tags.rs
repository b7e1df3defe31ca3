//! Episode tags: the `episode/<id>` metadata record to and from `EpisodeMeta`.

#[allow(clippy::wildcard_imports)]
use super::*;

/// The `action_space` tag.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct ActionSpaceJson {
    pub(super) kind: KindJson,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) n: Option<u32>,
    pub(super) low: Vec<J64>,
    pub(super) high: Vec<J64>,
    pub(super) names: Vec<String>,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(super) enum KindJson {
    JointPositions,
    EndEffectorDelta,
    Gripper,
    Discrete,
    JointEfforts,
}

fn outcome_name(o: EpisodeOutcome) -> &'static str {
    match o {
        EpisodeOutcome::Success => "success",
        EpisodeOutcome::Failure => "failure",
        EpisodeOutcome::Truncated => "truncated",
        EpisodeOutcome::Aborted => "aborted",
    }
}

fn parse_outcome(s: &str) -> Option<EpisodeOutcome> {
    Some(match s {
        "success" => EpisodeOutcome::Success,
        "failure" => EpisodeOutcome::Failure,
        "truncated" => EpisodeOutcome::Truncated,
        "aborted" => EpisodeOutcome::Aborted,
        _ => return None,
    })
}

/// Value of the `validation` tag of an episode that passed the validation gate (`validate.rs`).
/// The writer replaces it with [`VALIDATION_QUARANTINED`] for a quarantined commit.
pub(crate) const VALIDATION_PASSED: &str = "passed";
/// Value of the `validation` tag of an episode kept in quarantine; its reasons are in the
/// `validation_reasons` tag (a JSON array of strings).
pub(crate) const VALIDATION_QUARANTINED: &str = "quarantined";

/// The key/value map of an episode's metadata record.
pub(crate) fn episode_tags(meta: &EpisodeMeta, content_hash: &str) -> BTreeMap<String, String> {
    let EpisodeMeta {
        episode_id,
        task_id,
        operator_id,
        proficiency,
        embodiment,
        instruction,
        control_rate_hz,
        seed,
        success,
        outcome,
        length,
        started_at_ns,
        ended_at_ns,
        session_id,
        worker_id,
        software_version,
        joint_names,
        action_space,
        env_config,
        lockstep,
    } = meta;
    let mut t = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        t.insert(k.to_owned(), v);
    };
    put("episode_id", episode_id.clone());
    put("task_id", task_id.clone());
    put("operator_id", operator_id.clone());
    put("proficiency", proficiency.clone());
    put("embodiment", embodiment.clone());
    put("instruction", instruction.clone());
    put("control_rate_hz", format_f64(*control_rate_hz));
    put("seed", seed.to_string());
    put("success", success.to_string());
    put("outcome", outcome_name(*outcome).to_owned());
    put("length", length.to_string());
    put("started_at_ns", started_at_ns.to_string());
    put("ended_at_ns", ended_at_ns.to_string());
    put("session_id", session_id.clone());
    put("worker_id", worker_id.clone());
    put("software_version", software_version.clone());
    // Serialising a Vec<String> and a struct of plain fields cannot fail; the fallback keeps the
    // function total without a panic.
    put(
        "joint_names",
        serde_json::to_string(joint_names).unwrap_or_default(),
    );
    put("action_space", action_space_json(action_space));
    put("env_config", env_config.clone());
    put("lockstep", lockstep.to_string());
    put("content_hash", content_hash.to_owned());
    put("validation", VALIDATION_PASSED.to_owned());
    t
}

/// An episode's metadata record, parsed.
#[derive(Debug, Clone)]
pub(crate) struct EpisodeTags {
    pub(crate) meta: EpisodeMeta,
    pub(crate) content_hash: String,
}

/// Parses an episode's metadata record. The error is a human-readable reason.
pub(crate) fn parse_episode_tags(
    name: &str,
    tags: &BTreeMap<String, String>,
) -> Result<EpisodeTags, String> {
    let get = |k: &str| {
        tags.get(k)
            .map(String::as_str)
            .ok_or_else(|| format!("metadata record {name:?} has no {k:?} tag"))
    };
    let bad = |k: &str, v: &str| format!("metadata record {name:?}: tag {k:?} has bad value {v:?}");
    let int = |k: &str| -> Result<u64, String> {
        let v = get(k)?;
        v.parse::<u64>().map_err(|_| bad(k, v))
    };
    let int32 = |k: &str| -> Result<u32, String> {
        let v = get(k)?;
        v.parse::<u32>().map_err(|_| bad(k, v))
    };

    let episode_id = get("episode_id")?.to_owned();
    if name.strip_prefix(EPISODE_METADATA_PREFIX) != Some(episode_id.as_str()) {
        return Err(format!(
            "metadata record {name:?} carries episode_id {episode_id:?}"
        ));
    }
    let success = match get("success")? {
        "true" => true,
        "false" => false,
        v => return Err(bad("success", v)),
    };
    let outcome = {
        let v = get("outcome")?;
        parse_outcome(v).ok_or_else(|| bad("outcome", v))?
    };
    let control_rate_hz = {
        let v = get("control_rate_hz")?;
        parse_f64(v).ok_or_else(|| bad("control_rate_hz", v))?
    };
    let joint_names: Vec<String> = {
        let v = get("joint_names")?;
        serde_json::from_str(v).map_err(|_| bad("joint_names", v))?
    };
    let space: ActionSpaceJson = {
        let v = get("action_space")?;
        serde_json::from_str(v).map_err(|_| bad("action_space", v))?
    };
    let kind = match (space.kind, space.n) {
        (KindJson::JointPositions, _) => ActionKind::JointPositions,
        (KindJson::EndEffectorDelta, _) => ActionKind::EndEffectorDelta,
        (KindJson::Gripper, _) => ActionKind::Gripper,
        (KindJson::JointEfforts, _) => ActionKind::JointEfforts,
        (KindJson::Discrete, Some(n)) => ActionKind::Discrete { n },
        (KindJson::Discrete, None) => {
            return Err(format!(
                "metadata record {name:?}: discrete action_space without n"
            ));
        }
    };
    let meta = EpisodeMeta {
        episode_id,
        task_id: get("task_id")?.to_owned(),
        operator_id: get("operator_id")?.to_owned(),
        proficiency: get("proficiency")?.to_owned(),
        embodiment: get("embodiment")?.to_owned(),
        instruction: get("instruction")?.to_owned(),
        control_rate_hz,
        seed: int("seed")?,
        success,
        outcome,
        length: int32("length")?,
        started_at_ns: int("started_at_ns")?,
        ended_at_ns: int("ended_at_ns")?,
        session_id: get("session_id")?.to_owned(),
        worker_id: get("worker_id")?.to_owned(),
        software_version: get("software_version")?.to_owned(),
        joint_names,
        action_space: ActionSpace {
            kind,
            low: f64s(space.low),
            high: f64s(space.high),
            names: space.names,
        },
        // Both absent in files written before they were recorded.
        env_config: tags.get("env_config").cloned().unwrap_or_default(),
        lockstep: match tags.get("lockstep").map(String::as_str) {
            None | Some("false") => false,
            Some("true") => true,
            Some(v) => return Err(bad("lockstep", v)),
        },
    };
    let content_hash = get("content_hash")?.to_owned();
    Ok(EpisodeTags { meta, content_hash })
}

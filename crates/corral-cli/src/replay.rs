//! `corral replay EPISODE_ID --dataset DIR`: re-simulates a recorded episode from its
//! environment config, seed and commanded actions, and compares every step with the recording.
//!
//! Why: a dataset is only as trustworthy as its physics. If an episode re-simulates bit for bit,
//! what it records (states, executed actions, rewards, success) is exactly what those commands
//! do in that world, and a learner can re-render or re-label it later. A divergence means the
//! recording is incomplete (something the worker applied is not in it), the simulator is not
//! deterministic, or the dataset was altered.
//!
//! What is replayed: the worker builds a fresh environment for every episode from the
//! episode's `env_config` (the task, embodiment and options; an empty config means the task on
//! that embodiment with default options), resets it with the episode's `seed`, and at every
//! tick steps it with the latest *accepted* action — which is exactly what each step records as
//! `action_commanded` (in real time the same action is applied on several ticks and recorded
//! on each; `None` before the first action arrived, where the worker applies the task's neutral
//! action with `step(None)`). Replay does the same.
//!
//! What is compared, per step, as the absolute difference of each number (0 when the bits are
//! equal; infinite when a value is missing on one side, the shapes differ, or a flag differs):
//! the state before the step (joint positions and velocities, end-effector pose, gripper width
//! and force, every object's pose), then after applying the step's action the executed action,
//! the reward, success and the simulated time; that the task does not end the episode before
//! its last recorded step; and, at the last step, the episode's `success` tag and `outcome`:
//! an episode the task ended is `success`, `failure` (terminated) or `truncated` as the task
//! says; one the operator ended with `EndEpisode` while the task was running is `success` or
//! `failure` by the task's verdict at that step, never `truncated`.

use std::path::PathBuf;

use anyhow::{Context, bail};
use corral_sim::{EnvConfig, Observed, StepResult};
use corral_wire::record::{EpisodeMeta, EpisodeOutcome, GripperState, ObjectState, Pose, Step};
use corral_wire::worker_to_archiver::EpisodeRecord;
use serde::Serialize;

/// Arguments of `corral replay`.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The episode to replay (or `--all`).
    #[arg(required_unless_present = "all", conflicts_with = "all")]
    pub episode_id: Option<String>,
    /// Replay every episode of the dataset, one line (or JSON object) each.
    #[arg(long)]
    pub all: bool,
    /// Dataset directory.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Largest absolute divergence accepted (default 0: bit for bit).
    #[arg(long, default_value_t = 0.0)]
    pub tolerance: f64,
}

/// Where the largest divergence was.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Divergence {
    /// Absolute difference (`f64::INFINITY` for a shape, presence or flag mismatch; written as
    /// `null` in JSON).
    pub value: f64,
    /// Step index.
    pub step: u32,
    /// What differed, e.g. `state.joint_positions[1]`, `objects[cube].position[2]`, `reward`.
    pub field: String,
}

/// The result of replaying one episode.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayReport {
    /// Episode.
    pub episode_id: String,
    /// Steps re-simulated and compared.
    pub steps_compared: u32,
    /// Steps the episode records.
    pub steps_recorded: u32,
    /// Largest absolute divergence over every compared value (0 = bit for bit).
    pub max_divergence: f64,
    /// Where it was (`None` when nothing diverged).
    pub worst: Option<Divergence>,
    /// The first divergence, in step order (`None` when nothing diverged): where the
    /// re-simulation started to drift.
    pub first: Option<Divergence>,
    /// The tolerance it was judged against.
    pub tolerance: f64,
    /// `max_divergence <= tolerance`.
    pub ok: bool,
}

pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    if !(args.tolerance.is_finite() && args.tolerance >= 0.0) {
        bail!(
            "--tolerance must be a non-negative number, got {}",
            args.tolerance
        );
    }
    let reader = corral_dataset::DatasetReader::open(&args.dataset)
        .with_context(|| format!("while opening {}", args.dataset.display()))?;
    let ids: Vec<String> = match &args.episode_id {
        Some(id) => vec![id.clone()],
        None => reader
            .episodes()
            .iter()
            .map(|m| m.episode_id.clone())
            .collect(),
    };
    let mut diverged = Vec::new();
    for id in &ids {
        let record = reader
            .read_episode(id)
            .with_context(|| format!("while reading episode {id}"))?;
        let report = replay(&record, args.tolerance)?;
        if args.json {
            let json = if args.all {
                serde_json::to_string(&report)
            } else {
                serde_json::to_string_pretty(&report)
            };
            println!("{}", json.context("while writing the report")?);
        } else {
            println!("{}", describe(&report));
        }
        if !report.ok {
            diverged.push(format!("{id} by {}", report.max_divergence));
        }
    }
    if !diverged.is_empty() {
        bail!(
            "{} of {} episodes diverge beyond tolerance {}: {}",
            diverged.len(),
            ids.len(),
            args.tolerance,
            diverged.join(", ")
        );
    }
    if args.all && !args.json {
        println!("replayed {} episodes: all within tolerance", ids.len());
    }
    Ok(())
}

fn describe(r: &ReplayReport) -> String {
    let worst = match (&r.worst, &r.first) {
        (Some(d), Some(f)) => format!(
            "largest divergence {} at step {} ({}); first at step {} ({}, {})",
            d.value, d.step, d.field, f.step, f.field, f.value
        ),
        _ => "no divergence (bit for bit)".to_string(),
    };
    format!(
        "replay {}: {}/{} steps compared; {worst}; tolerance {}: {}",
        r.episode_id,
        r.steps_compared,
        r.steps_recorded,
        r.tolerance,
        if r.ok { "ok" } else { "DIVERGED" }
    )
}

/// The environment config an episode ran with.
pub fn env_config_of(meta: &EpisodeMeta) -> anyhow::Result<EnvConfig> {
    if meta.env_config.trim().is_empty() {
        return Ok(EnvConfig::on(&meta.task_id, &meta.embodiment));
    }
    EnvConfig::from_json(&meta.env_config)
        .with_context(|| format!("env_config of episode {}", meta.episode_id))
}

/// Re-simulates `record` and compares it step by step (see the module docs).
pub fn replay(record: &EpisodeRecord, tolerance: f64) -> anyhow::Result<ReplayReport> {
    let meta = &record.meta;
    let config = env_config_of(meta)?;
    let mut env = corral_sim::build_env(&config)
        .with_context(|| format!("while building {} on {}", config.task_id, config.embodiment))?;
    let mut observed = env.reset(meta.seed);
    let mut worst = Worst::default();
    let mut compared = 0u32;
    let last = record.steps.len().saturating_sub(1);
    for (i, step) in record.steps.iter().enumerate() {
        let index = step.index;
        compare_state(&mut worst, index, &observed, step);
        // The worker clips a finite out-of-bounds command before applying it; so does replay.
        let applied = step
            .action_commanded
            .as_ref()
            .map(|a| corral_sim::clip_action(&meta.action_space, a).0);
        let result = match env.step(applied.as_ref()) {
            Ok(r) => r,
            Err(e) => {
                // The recorded action could not be applied (or the episode was already over):
                // nothing after this point can match.
                worst.note(index, "step", f64::INFINITY);
                tracing::debug!(error = %e, step = index, "replay step failed");
                compared += 1;
                break;
            }
        };
        compare_result(&mut worst, index, &result, step);
        if result.done() && i != last {
            // The task ended the episode here, yet more steps were recorded.
            worst.note(index, "done", f64::INFINITY);
        }
        if i == last {
            compare_ending(&mut worst, index, &result, meta);
        }
        compared += 1;
        if result.done() {
            break;
        }
        observed = result.observed;
    }
    if (compared as usize) < record.steps.len() {
        worst.note(compared, "steps (re-simulation ended early)", f64::INFINITY);
    }
    let max = worst.best.as_ref().map_or(0.0, |d| d.value);
    Ok(ReplayReport {
        episode_id: meta.episode_id.clone(),
        steps_compared: compared,
        steps_recorded: record.steps.len() as u32,
        max_divergence: max,
        worst: worst.best,
        first: worst.first,
        tolerance,
        ok: max <= tolerance,
    })
}

/// How the episode ended against the re-simulation of its last step. The task ends an episode
/// by success, failure or truncation; the operator ends one early with `EndEpisode`, and then
/// the outcome is the task's verdict at that step (`success` or `failure`), never `truncated`.
fn compare_ending(w: &mut Worst, index: u32, result: &StepResult, meta: &EpisodeMeta) {
    // The task's outcome where it ended the episode, or its verdict on a running one (success
    // holds at this step, or not).
    let expected = result.outcome().unwrap_or(EpisodeOutcome::Failure);
    if meta.outcome != expected {
        w.note(index, "outcome", f64::INFINITY);
    }
    w.flag(index, "success (episode)", result.success, meta.success);
}

/// The largest divergence seen so far (the first one wins ties).
#[derive(Debug, Default)]
struct Worst {
    best: Option<Divergence>,
    first: Option<Divergence>,
}

impl Worst {
    fn note(&mut self, step: u32, field: &str, value: f64) {
        if value > 0.0 && self.first.is_none() {
            self.first = Some(Divergence {
                value,
                step,
                field: field.to_string(),
            });
        }
        if value > 0.0 && self.best.as_ref().is_none_or(|b| value > b.value) {
            self.best = Some(Divergence {
                value,
                step,
                field: field.to_string(),
            });
        }
    }

    fn number(&mut self, step: u32, field: &str, a: f64, b: f64) {
        self.note(step, field, diff(a, b));
    }

    fn numbers(&mut self, step: u32, field: &str, a: &[f64], b: &[f64]) {
        if a.len() != b.len() {
            self.note(step, &format!("{field} (length)"), f64::INFINITY);
            return;
        }
        for (k, (x, y)) in a.iter().zip(b).enumerate() {
            self.number(step, &format!("{field}[{k}]"), *x, *y);
        }
    }

    fn flag(&mut self, step: u32, field: &str, a: bool, b: bool) {
        if a != b {
            self.note(step, field, f64::INFINITY);
        }
    }

    fn pose(&mut self, step: u32, field: &str, a: Option<&Pose>, b: Option<&Pose>) {
        match (a, b) {
            (None, None) => {}
            (Some(a), Some(b)) => {
                self.numbers(step, &format!("{field}.position"), &a.position, &b.position);
                self.numbers(
                    step,
                    &format!("{field}.orientation"),
                    &a.orientation,
                    &b.orientation,
                );
            }
            _ => self.note(step, &format!("{field} (presence)"), f64::INFINITY),
        }
    }

    fn gripper(&mut self, step: u32, a: Option<&GripperState>, b: Option<&GripperState>) {
        match (a, b) {
            (None, None) => {}
            (Some(a), Some(b)) => {
                self.number(step, "gripper.width_m", a.width_m, b.width_m);
                self.number(step, "gripper.force_n", a.force_n, b.force_n);
            }
            _ => self.note(step, "gripper (presence)", f64::INFINITY),
        }
    }

    fn objects(&mut self, step: u32, a: &[ObjectState], b: &[ObjectState]) {
        if a.len() != b.len() {
            self.note(step, "objects (count)", f64::INFINITY);
            return;
        }
        for (x, y) in a.iter().zip(b) {
            if x.name != y.name {
                self.note(step, &format!("objects[{}] (name)", y.name), f64::INFINITY);
                continue;
            }
            self.pose(
                step,
                &format!("objects[{}]", y.name),
                Some(&x.pose),
                Some(&y.pose),
            );
        }
    }
}

/// `|a - b|`, 0 for identical bits, infinite when exactly one is NaN.
fn diff(a: f64, b: f64) -> f64 {
    if a.to_bits() == b.to_bits() {
        0.0
    } else if a.is_nan() || b.is_nan() {
        f64::INFINITY
    } else {
        (a - b).abs()
    }
}

/// The re-simulated state before step `index` against the recorded one.
fn compare_state(w: &mut Worst, index: u32, sim: &Observed, rec: &Step) {
    w.numbers(
        index,
        "state.joint_positions",
        &sim.state.joint_positions,
        &rec.state.joint_positions,
    );
    w.numbers(
        index,
        "state.joint_velocities",
        &sim.state.joint_velocities,
        &rec.state.joint_velocities,
    );
    w.pose(
        index,
        "state.ee_pose",
        sim.state.ee_pose.as_ref(),
        rec.state.ee_pose.as_ref(),
    );
    w.gripper(index, sim.gripper.as_ref(), rec.gripper.as_ref());
    w.objects(index, &sim.objects, &rec.objects);
}

/// The outcome of re-applying step `index`'s action against the recorded one.
fn compare_result(w: &mut Worst, index: u32, sim: &StepResult, rec: &Step) {
    w.numbers(
        index,
        "action_executed",
        &sim.executed,
        &rec.action_executed,
    );
    w.number(index, "reward", sim.reward, rec.reward);
    w.flag(index, "success", sim.success, rec.success);
    w.number(
        index,
        "times.sim_time_s",
        sim.observed.sim_time_s,
        rec.times.sim_time_s,
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use corral_sim::scripted::ScriptedOperator;
    use corral_wire::record::{EpisodeOutcome, StepTimes};

    /// Records an episode the way the worker does (state before, latest action, executed…,
    /// every frame rendered after each reset and step), holding each command for `hold` ticks
    /// as the real-time loop does. Replay renders nothing, so this also checks that rendering
    /// leaves the physics alone.
    fn record(task: &str, seed: u64, hold: usize) -> EpisodeRecord {
        let config = EnvConfig::new(task);
        let mut env = corral_sim::build_env(&config).unwrap();
        let mut op = ScriptedOperator::expert(&config, 1).unwrap();
        let mut observed = env.reset(seed);
        let mut frames = env.frames().unwrap();
        let mut steps = Vec::new();
        let mut current = None;
        let last = loop {
            // No action yet on the first tick, then a fresh one every `hold` ticks.
            if !steps.is_empty() && steps.len() % hold == 0 {
                current = Some(op.act(&observed));
            }
            let r = env.step(current.as_ref()).unwrap();
            let next_frames = env.frames().unwrap();
            steps.push(Step {
                episode_id: "e".into(),
                task_id: task.into(),
                index: steps.len() as u32,
                times: StepTimes {
                    sim_time_s: r.observed.sim_time_s,
                    worker_wall_ns: 0,
                    operator_sent_ns: None,
                    worker_received_ns: None,
                },
                state: observed.state.clone(),
                gripper: observed.gripper,
                action_commanded: current.clone(),
                action_seq: None,
                action_executed: r.executed.clone(),
                reward: r.reward,
                success: r.success,
                images: std::mem::replace(&mut frames, next_frames),
                objects: observed.objects.clone(),
            });
            if r.done() {
                break r;
            }
            observed = r.observed;
        };
        let spec = env.spec().clone();
        // As the worker labels an episode the task ended.
        let outcome = last.outcome().unwrap();
        EpisodeRecord {
            meta: EpisodeMeta {
                episode_id: "e".into(),
                task_id: task.into(),
                operator_id: "op".into(),
                proficiency: String::new(),
                embodiment: spec.embodiment.clone(),
                instruction: spec.instruction.clone(),
                control_rate_hz: spec.control_rate_hz,
                seed,
                success: last.success,
                outcome,
                length: steps.len() as u32,
                started_at_ns: 0,
                ended_at_ns: 0,
                session_id: "s".into(),
                worker_id: "w".into(),
                software_version: String::new(),
                joint_names: spec.joint_names.clone(),
                action_space: spec.action_space.clone(),
                env_config: config.to_json(),
                lockstep: hold == 1,
            },
            steps,
        }
    }

    #[test]
    fn a_faithful_recording_replays_bit_for_bit() {
        for &task in corral_sim::tasks() {
            for hold in [1, 3] {
                let r = record(task, 4, hold);
                let report = replay(&r, 0.0).unwrap();
                assert!(report.ok, "{task} hold {hold}: {report:?}");
                assert_eq!(report.max_divergence, 0.0);
                assert_eq!(report.steps_compared as usize, r.steps.len());
            }
        }
        // An empty env_config means the task on its embodiment with default options.
        let mut r = record(corral_sim::PENDULUM_SWINGUP, 2, 1);
        r.meta.env_config.clear();
        assert!(replay(&r, 0.0).unwrap().ok);
    }

    /// The operator ended the episode with `EndEpisode` before the task did: the recording
    /// stops while the task is running, and its outcome is the task's verdict at that step.
    fn ended_by_the_operator(task: &str, steps: usize) -> EpisodeRecord {
        let mut r = record(task, 4, 1);
        r.steps.truncate(steps);
        let success = r.steps[steps - 1].success;
        r.meta.length = steps as u32;
        r.meta.success = success;
        r.meta.outcome = if success {
            EpisodeOutcome::Success
        } else {
            EpisodeOutcome::Failure
        };
        r
    }

    #[test]
    fn an_episode_the_operator_ended_replays_without_divergence() {
        for &task in corral_sim::tasks() {
            let r = ended_by_the_operator(task, 12);
            let report = replay(&r, 0.0).unwrap();
            assert!(report.ok, "{task}: {report:?}");
            assert_eq!(report.max_divergence, 0.0, "{task}: {report:?}");
        }
    }

    #[test]
    fn a_success_or_outcome_the_recording_contradicts_diverges() {
        let task = corral_sim::PENDULUM_SWINGUP;
        let mut r = ended_by_the_operator(task, 12);
        assert!(!r.meta.success);
        // Labelled a success while the task's verdict at the last step was failure.
        r.meta.success = true;
        r.meta.outcome = EpisodeOutcome::Success;
        let report = replay(&r, 0.0).unwrap();
        assert!(!report.ok);
        let first = report.first.unwrap();
        assert_eq!(
            (first.step, first.field.as_str()),
            (11, "outcome"),
            "{first:?}"
        );
        // Truncated, though the task had not reached its step limit.
        let mut r = ended_by_the_operator(task, 12);
        r.meta.outcome = EpisodeOutcome::Truncated;
        let first = replay(&r, 0.0).unwrap().first.unwrap();
        assert_eq!(first.field, "outcome");
        // The success tag alone flipped.
        let mut r = record(task, 4, 1);
        r.meta.success = !r.meta.success;
        let first = replay(&r, 0.0).unwrap().first.unwrap();
        assert_eq!(first.field, "success (episode)");
    }

    #[test]
    fn a_tampered_recording_diverges_where_it_was_changed() {
        let mut r = record(corral_sim::PENDULUM_SWINGUP, 4, 1);
        let k = 10;
        let was = r.steps[k].action_executed[0];
        r.steps[k].action_commanded =
            Some(corral_wire::teleop_to_worker::ActionPayload::JointEfforts(
                vec![if was > 0.0 { -2.0 } else { 2.0 }],
            ));
        let report = replay(&r, 0.0).unwrap();
        assert!(!report.ok);
        let worst = report.worst.unwrap();
        assert!(worst.value > 0.0);
        assert_eq!(report.max_divergence, worst.value);
        // Nothing diverges before the tampered step; it diverges at it.
        assert!(worst.step as usize >= k, "{worst:?}");
        let first = report.first.unwrap();
        assert_eq!(first.step as usize, k, "{first:?}");
        assert_eq!(first.field, "action_executed[0]");
        // A tolerance of the divergence itself accepts it (unless the episode's end moved,
        // which no tolerance excuses).
        if worst.value.is_finite() {
            assert!(replay(&r, worst.value).unwrap().ok);
        }
        // A wrong seed diverges from the first step.
        let mut r = record(corral_sim::CARTPOLE_BALANCE, 4, 1);
        r.meta.seed += 1;
        let report = replay(&r, 0.0).unwrap();
        assert!(!report.ok);
        assert_eq!(report.first.unwrap().step, 0);
    }

    #[test]
    fn differences_are_measured_bitwise() {
        assert_eq!(diff(1.0, 1.0), 0.0);
        assert_eq!(diff(f64::NAN, f64::NAN), 0.0);
        assert_eq!(diff(1.0, f64::NAN), f64::INFINITY);
        assert_eq!(diff(0.5, 0.25), 0.25);
        assert!(diff(0.1 + 0.2, 0.3) > 0.0);
    }
}

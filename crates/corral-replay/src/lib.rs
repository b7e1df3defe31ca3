//! Re-simulation of recorded episodes (`corral replay`, `corral dataset validate --replay`):
//! [`replay`] re-simulates a recorded episode from its environment config, seed and commanded
//! actions, and compares every step with the recording; [`replay_dataset`] does it for every
//! episode of a dataset on several threads. It sits between the simulator and the dataset
//! (corral-sim knows nothing of datasets).
//!
//! ```no_run
//! # fn demo(record: &corral_wire::worker_to_archiver::EpisodeRecord) -> Result<(), corral_replay::ReplayError> {
//! let report = corral_replay::replay(record, 0.0)?;
//! assert!(report.ok, "diverged by {}", report.max_divergence);
//! # Ok(()) }
//! ```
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

mod error;

use corral_sim::{EnvConfig, Observed, StepResult};
use corral_wire::record::{EpisodeMeta, EpisodeOutcome, GripperState, ObjectState, Pose, Step};
use corral_wire::worker_to_archiver::EpisodeRecord;
use serde::Serialize;

pub use error::ReplayError;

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
    /// What the recording holds there.
    pub recorded: Seen,
    /// What the re-simulation gave.
    pub replayed: Seen,
}

/// One side of a divergence. In JSON: a number (a non-finite one as the string `inf`, `-inf`
/// or `NaN`, as the dataset format writes them), a flag, or a description of what was there
/// (`absent`, `3 values`, an outcome, the simulator's error).
#[derive(Debug, Clone, PartialEq)]
pub enum Seen {
    /// A recorded or simulated number.
    Number(f64),
    /// A flag (success, done).
    Flag(bool),
    /// Anything else.
    Text(String),
}

impl Serialize for Seen {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Seen::Number(x) if x.is_finite() => s.serialize_f64(*x),
            Seen::Number(x) if x.is_nan() => s.serialize_str("NaN"),
            Seen::Number(x) if *x > 0.0 => s.serialize_str("inf"),
            Seen::Number(_) => s.serialize_str("-inf"),
            Seen::Flag(b) => s.serialize_bool(*b),
            Seen::Text(t) => s.serialize_str(t),
        }
    }
}

impl std::fmt::Display for Seen {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Seen::Number(x) => write!(f, "{x}"),
            Seen::Flag(b) => write!(f, "{b}"),
            Seen::Text(t) => f.write_str(t),
        }
    }
}

fn text(t: impl Into<String>) -> Seen {
    Seen::Text(t.into())
}

/// The outcome as the dataset's `outcome` tag spells it (the variant's name in lower case).
fn outcome_name(o: EpisodeOutcome) -> Seen {
    text(format!("{o:?}").to_lowercase())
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

/// What became of one episode of a replay over many: its report, or why it could not be
/// re-simulated (it could not be read, its env_config does not parse, its task or robot is
/// unknown here, or the simulator panicked on it).
pub type Replayed = Result<ReplayReport, String>;

/// Reads and replays every episode of `ids` on `jobs` threads taking episodes from one shared
/// counter (each holds one episode at a time), and returns the results in the order of `ids`.
/// `done` is called, from the thread that did it, after each episode. Never panics on an
/// episode: a panic in the simulator makes that one an `Err`.
pub fn replay_episodes(
    reader: &corral_dataset::DatasetReader,
    ids: &[String],
    jobs: usize,
    tolerance: f64,
    done: &(dyn Fn() + Sync),
) -> Vec<Replayed> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let jobs = jobs.clamp(1, ids.len().max(1));
    let mut results: Vec<Option<Replayed>> = ids.iter().map(|_| None).collect();
    std::thread::scope(|scope| {
        let threads: Vec<_> = (0..jobs)
            .map(|_| {
                scope.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(id) = ids.get(i) else { break };
                        mine.push((i, replay_one(reader, id, tolerance)));
                        done();
                    }
                    mine
                })
            })
            .collect();
        for thread in threads {
            // A thread only panics outside `replay_one`'s guard, i.e. never; its episodes
            // would then stay `None`, reported below.
            if let Ok(mine) = thread.join() {
                for (i, r) in mine {
                    results[i] = Some(r);
                }
            }
        }
    });
    results
        .into_iter()
        .map(|r| r.unwrap_or_else(|| Err("its replay thread died".into())))
        .collect()
}

/// Reads and replays one episode, turning every failure (a panic included) into a reason.
fn replay_one(reader: &corral_dataset::DatasetReader, id: &str, tolerance: f64) -> Replayed {
    let run = || -> Replayed {
        let record = match reader.read_episode(id) {
            Ok(r) => r,
            Err(e) => return Err(format!("it could not be read: {e}")),
        };
        replay(&record, tolerance).map_err(|e| e.to_string())
    };
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)).unwrap_or_else(|panic| {
        let message = panic
            .downcast_ref::<&str>()
            .map(|s| (*s).to_owned())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "no message".into());
        Err(format!("the simulator panicked on it: {message}"))
    })
}

/// `corral dataset validate --replay`: every episode of a dataset re-simulated and compared
/// bit for bit (tolerance 0). `identical + diverged + not_replayable + augmented = episodes`.
#[derive(Debug, Clone, Serialize)]
pub struct DatasetReplay {
    /// Episodes in the dataset.
    pub episodes: usize,
    /// Episodes that re-simulate bit for bit.
    pub identical: usize,
    /// Episodes that do not, each with its first divergence, in commit order.
    pub diverged: Vec<DivergedEpisode>,
    /// Episodes that could not be re-simulated, with the reason.
    pub not_replayable: Vec<NotReplayable>,
    /// Augmented copies (`corral dataset augment`), not replayed: their observations or actions
    /// are no longer the simulator's by design.
    pub augmented: usize,
    /// Threads that re-simulated them.
    pub jobs: usize,
}

/// An episode whose re-simulation differs from its recording, where it first did.
#[derive(Debug, Clone, Serialize)]
pub struct DivergedEpisode {
    /// Episode.
    pub episode_id: String,
    /// What differed first (see [`Divergence::field`]).
    pub field: String,
    /// At which step.
    pub step: u32,
    /// What the recording holds there.
    pub recorded: Seen,
    /// What the re-simulation gave.
    pub replayed: Seen,
}

/// An episode that could not be re-simulated.
#[derive(Debug, Clone, Serialize)]
pub struct NotReplayable {
    /// Episode.
    pub episode_id: String,
    /// Why, e.g. `while building lift on franka: unknown task …`.
    pub reason: String,
}

/// Replays every episode of `reader` but its augmented copies on `jobs` threads (see
/// [`replay_episodes`]); `done` is called once per episode of the dataset.
pub fn replay_dataset(
    reader: &corral_dataset::DatasetReader,
    jobs: usize,
    done: &(dyn Fn() + Sync),
) -> DatasetReplay {
    let entries = reader.entries();
    let ids: Vec<String> = entries
        .iter()
        .filter(|e| !corral_dataset::augment::is_augmented(e))
        .map(|e| e.meta.episode_id.clone())
        .collect();
    let mut summary = DatasetReplay {
        episodes: entries.len(),
        identical: 0,
        diverged: Vec::new(),
        not_replayable: Vec::new(),
        augmented: entries.len() - ids.len(),
        jobs: jobs.clamp(1, ids.len().max(1)),
    };
    // Augmented copies are done as soon as they are set aside.
    (0..summary.augmented).for_each(|_| done());
    for (id, result) in ids
        .iter()
        .zip(replay_episodes(reader, &ids, jobs, 0.0, done))
    {
        match result {
            Ok(r) => match r.first {
                None => summary.identical += 1,
                Some(d) => summary.diverged.push(DivergedEpisode {
                    episode_id: r.episode_id,
                    field: d.field,
                    step: d.step,
                    recorded: d.recorded,
                    replayed: d.replayed,
                }),
            },
            Err(reason) => summary.not_replayable.push(NotReplayable {
                episode_id: id.clone(),
                reason,
            }),
        }
    }
    summary
}

/// The environment config an episode ran with.
pub fn env_config_of(meta: &EpisodeMeta) -> Result<EnvConfig, ReplayError> {
    if meta.env_config.trim().is_empty() {
        return Ok(EnvConfig::on(&meta.task_id, &meta.embodiment));
    }
    EnvConfig::from_json(&meta.env_config).map_err(|source| ReplayError::EnvConfig {
        episode_id: meta.episode_id.clone(),
        source: Box::new(source),
    })
}

/// Re-simulates `record` and compares it step by step (see the module docs).
pub fn replay(record: &EpisodeRecord, tolerance: f64) -> Result<ReplayReport, ReplayError> {
    let meta = &record.meta;
    let config = env_config_of(meta)?;
    let mut env = corral_sim::build_env(&config).map_err(|source| ReplayError::Build {
        task_id: config.task_id.clone(),
        embodiment: config.embodiment.clone(),
        source: Box::new(source),
    })?;
    let mut observed = env.reset(meta.seed);
    let mut worst = Worst::default();
    let mut compared = 0u32;
    let last = record.steps.len().saturating_sub(1);
    for (i, step) in record.steps.iter().enumerate() {
        let index = step.index;
        compare_state(&mut worst, index, &observed, step);
        // The worker clips a finite out-of-bounds command before applying it; so does replay.
        let applied = step.action_commanded.as_ref().map(|a| {
            meta.action_space
                .clip(a, corral_wire::record::Unclippable::Keep)
                .action
        });
        let result = match env.step(applied.as_ref()) {
            Ok(r) => r,
            Err(e) => {
                // The recorded action could not be applied (or the episode was already over):
                // nothing after this point can match.
                worst.note(
                    index,
                    "step",
                    f64::INFINITY,
                    text("applied"),
                    text(format!("refused: {e}")),
                );
                tracing::debug!(error = %e, step = index, "replay step failed");
                compared += 1;
                break;
            }
        };
        compare_result(&mut worst, index, &result, step);
        if result.done() && i != last {
            // The task ended the episode here, yet more steps were recorded.
            worst.note(
                index,
                "done",
                f64::INFINITY,
                Seen::Flag(false),
                Seen::Flag(true),
            );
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
        worst.note(
            compared,
            "steps (re-simulation ended early)",
            f64::INFINITY,
            Seen::Number(record.steps.len() as f64),
            Seen::Number(f64::from(compared)),
        );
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
        w.note(
            index,
            "outcome",
            f64::INFINITY,
            outcome_name(meta.outcome),
            outcome_name(expected),
        );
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
    /// A divergence of `value` (0: none) at `step` in `field`, between what the recording holds
    /// and what the re-simulation gave.
    fn note(&mut self, step: u32, field: &str, value: f64, recorded: Seen, replayed: Seen) {
        if value <= 0.0 {
            return;
        }
        let d = Divergence {
            value,
            step,
            field: field.to_string(),
            recorded,
            replayed,
        };
        if self.best.as_ref().is_none_or(|b| value > b.value) {
            self.best = Some(d.clone());
        }
        if self.first.is_none() {
            self.first = Some(d);
        }
    }

    /// `sim` is the re-simulated number, `rec` the recorded one (as in every method below).
    fn number(&mut self, step: u32, field: &str, sim: f64, rec: f64) {
        self.note(
            step,
            field,
            diff(sim, rec),
            Seen::Number(rec),
            Seen::Number(sim),
        );
    }

    fn numbers(&mut self, step: u32, field: &str, sim: &[f64], rec: &[f64]) {
        if sim.len() != rec.len() {
            let values = |n: usize| text(format!("{n} values"));
            self.note(
                step,
                &format!("{field} (length)"),
                f64::INFINITY,
                values(rec.len()),
                values(sim.len()),
            );
            return;
        }
        for (k, (x, y)) in sim.iter().zip(rec).enumerate() {
            self.number(step, &format!("{field}[{k}]"), *x, *y);
        }
    }

    fn flag(&mut self, step: u32, field: &str, sim: bool, rec: bool) {
        if sim != rec {
            self.note(step, field, f64::INFINITY, Seen::Flag(rec), Seen::Flag(sim));
        }
    }

    /// One side is there and the other is not.
    fn presence(&mut self, step: u32, field: &str, sim: bool, rec: bool) {
        let seen = |there: bool| text(if there { "present" } else { "absent" });
        self.note(
            step,
            &format!("{field} (presence)"),
            f64::INFINITY,
            seen(rec),
            seen(sim),
        );
    }

    fn pose(&mut self, step: u32, field: &str, sim: Option<&Pose>, rec: Option<&Pose>) {
        match (sim, rec) {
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
            _ => self.presence(step, field, sim.is_some(), rec.is_some()),
        }
    }

    fn gripper(&mut self, step: u32, sim: Option<&GripperState>, rec: Option<&GripperState>) {
        match (sim, rec) {
            (None, None) => {}
            (Some(a), Some(b)) => {
                self.number(step, "gripper.width_m", a.width_m, b.width_m);
                self.number(step, "gripper.force_n", a.force_n, b.force_n);
            }
            _ => self.presence(step, "gripper", sim.is_some(), rec.is_some()),
        }
    }

    fn objects(&mut self, step: u32, sim: &[ObjectState], rec: &[ObjectState]) {
        if sim.len() != rec.len() {
            let objects = |n: usize| text(format!("{n} objects"));
            self.note(
                step,
                "objects (count)",
                f64::INFINITY,
                objects(rec.len()),
                objects(sim.len()),
            );
            return;
        }
        for (x, y) in sim.iter().zip(rec) {
            if x.name != y.name {
                self.note(
                    step,
                    &format!("objects[{}] (name)", y.name),
                    f64::INFINITY,
                    text(y.name.clone()),
                    text(x.name.clone()),
                );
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
    fn a_divergence_names_what_was_recorded_and_what_was_replayed() {
        let mut r = record(corral_sim::CARTPOLE_BALANCE, 4, 1);
        let k = 6;
        let original = r.steps[k].state.joint_velocities[1];
        r.steps[k].state.joint_velocities[1] = 9.5;
        let first = replay(&r, 0.0).unwrap().first.unwrap();
        assert_eq!(
            (first.step as usize, first.field.as_str()),
            (k, "state.joint_velocities[1]")
        );
        assert_eq!(first.recorded, Seen::Number(9.5));
        assert_eq!(first.replayed, Seen::Number(original));
        // A recorded flag and outcome, and non-finite numbers, as JSON.
        let mut r = record(corral_sim::PENDULUM_SWINGUP, 4, 1);
        r.meta.outcome = EpisodeOutcome::Aborted;
        let first = replay(&r, 0.0).unwrap().first.unwrap();
        assert_eq!(first.field, "outcome");
        assert_eq!(first.recorded, Seen::Text("aborted".into()));
        assert_ne!(first.replayed, first.recorded);
        let json = serde_json::to_string(&[
            Seen::Number(f64::INFINITY),
            Seen::Number(f64::NEG_INFINITY),
            Seen::Number(f64::NAN),
            Seen::Number(0.5),
            Seen::Flag(true),
        ])
        .unwrap();
        assert_eq!(json, r#"["inf","-inf","NaN",0.5,true]"#);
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

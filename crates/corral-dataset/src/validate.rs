//! The validation gate: quality checks of one episode, as pure functions over an
//! [`EpisodeRecord`].
//!
//! The archiver runs the gate before every commit and stores a failing episode *quarantined*
//! (kept, with its reasons; see `docs/dataset-format.md` §4), and `corral dataset validate` runs
//! it again on any dataset. Each defect is one [`Finding`] with a [`Defect`] code and a reason a
//! person can act on; a defect found on many steps is reported once, with the count and the
//! first occurrence.
//!
//! What the gate checks, and what it does not:
//!
//! * **counts**: `length` against the steps; joint positions and velocities against
//!   `joint_names`; the executed action against the action space where they share coordinates
//!   (joint efforts, joint positions, gripper: one value per dimension), otherwise (end-effector
//!   deltas, discrete choices, whose executed action is per actuator) a constant dimension; the
//!   commanded action's kind and dimension against the space.
//! * **non-finite numbers** (NaN, ±∞) in state, gripper, commanded and executed actions,
//!   reward, object poses, sim time and the nominal rate. (±∞ bounds of the action space are
//!   legitimate: an unbounded dimension.)
//! * **bounds**: executed actions against the embodiment's own declared `action_space` bounds;
//!   discrete choices `>= n`. A commanded value outside the bounds is not by itself a defect:
//!   the worker clipped it to the bound and recorded both (`docs/protocol.md`, the `…/action` key). It is one
//!   when the episode was clipped on more than [`GateConfig::max_clipped_fraction`] of its
//!   commanded steps (the operator fought the bounds, or a client scaled its input wrongly),
//!   and when one value lies further outside than [`GateConfig::absurd_command_factor`] times
//!   the dimension's range (no hand on a stick does that: a bug, or an attack).
//! * **too short**: fewer than [`GateConfig::min_steps`] steps. A successful classic-control
//!   episode is never that short: the pendulum must hold upright for 20 steps, the cart-pole
//!   succeeds by surviving 500.
//! * **timestamps**: sim time and worker wall time strictly increasing; operator send and
//!   worker receive times never decreasing.
//! * **sim-time period**: every step advances simulation time by `1 / control_rate_hz`
//!   (within [`GateConfig::sim_time_tolerance`] of the period), in lockstep too: a larger step
//!   means skipped ticks, a smaller one a duplicated or interleaved tick.
//! * **control rate**: achieved rate `(n − 1) / (wall[n−1] − wall[0])` below
//!   [`GateConfig::min_rate_fraction`] of `control_rate_hz`. Not applicable to lockstep
//!   episodes (the worker steps per action, not on its clock): reported in
//!   [`GateReport::skipped`].
//! * **cameras**: a camera present in some steps and absent in others (missing frames); a
//!   camera whose frame bytes stay identical for more than [`GateConfig::frozen_max_identical`]
//!   consecutive steps while some joint moved by more than [`GateConfig::frozen_min_motion`].
//! * **tags**: missing language instruction; missing operator, embodiment, task, session or
//!   worker tag; a `success` tag that contradicts the `outcome` (the worker sets both from the
//!   task's verdict at the last step: success if and only if the outcome is `success`).

use std::collections::BTreeMap;
use std::fmt;

use corral_wire::record::{ActionKind, ActionSpace, EpisodeMeta, EpisodeOutcome, Step};
use corral_wire::teleop_to_worker::ActionPayload;
use corral_wire::worker_to_archiver::EpisodeRecord;
use serde::{Deserialize, Serialize};

/// Thresholds of the gate. Every field has a default; `[archiver.validation]` in the config
/// file overrides them one by one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GateConfig {
    /// Fewest steps an episode may have, steps. Default 5.
    pub min_steps: u32,
    /// Lowest acceptable achieved control rate as a fraction of the nominal
    /// `control_rate_hz`, in `(0, 1]`. Default 0.9.
    pub min_rate_fraction: f64,
    /// A camera may repeat the same frame bytes for at most this many consecutive steps while
    /// the robot moves, steps. Default 25 (half a second at 50 Hz).
    pub frozen_max_identical: u32,
    /// Motion that makes a repeated frame suspicious: the largest range of any joint position
    /// over the run of identical frames, rad or m. Default 0.1.
    pub frozen_min_motion: f64,
    /// Largest share of the commanded steps on which the worker had to clip the command to the
    /// action-space bounds, in `[0, 1]`. Default 0.25.
    pub max_clipped_fraction: f64,
    /// A commanded value further outside its bound than this many times the dimension's range
    /// (`high − low`; 1 for a dimension of zero range) is absurd. Default 1000.
    pub absurd_command_factor: f64,
    /// Largest deviation of a step-to-step increase of `sim_time_s` from the period
    /// `1 / control_rate_hz`, as a fraction of the period, in `[0, 1)`. Default 0.01.
    pub sim_time_tolerance: f64,
    /// Allowance for the last control step's motion when success is re-derived from the last
    /// recorded state (which precedes the state success was declared in by one step), metres.
    /// Default 0.02.
    pub success_tolerance_m: f64,
}

impl Default for GateConfig {
    fn default() -> Self {
        GateConfig {
            min_steps: 5,
            min_rate_fraction: 0.9,
            frozen_max_identical: 25,
            frozen_min_motion: 0.1,
            max_clipped_fraction: 0.25,
            absurd_command_factor: 1000.0,
            sim_time_tolerance: 0.01,
            success_tolerance_m: 0.02,
        }
    }
}

impl GateConfig {
    /// Checks the thresholds; the error names the key.
    pub fn check(&self) -> Result<(), String> {
        if !(self.min_rate_fraction.is_finite()
            && self.min_rate_fraction > 0.0
            && self.min_rate_fraction <= 1.0)
        {
            return Err(format!(
                "min_rate_fraction must be in (0, 1], not {}",
                self.min_rate_fraction
            ));
        }
        if !(self.frozen_min_motion.is_finite() && self.frozen_min_motion >= 0.0) {
            return Err(format!(
                "frozen_min_motion must be a finite number >= 0, not {}",
                self.frozen_min_motion
            ));
        }
        if !(self.max_clipped_fraction.is_finite()
            && (0.0..=1.0).contains(&self.max_clipped_fraction))
        {
            return Err(format!(
                "max_clipped_fraction must be in [0, 1], not {}",
                self.max_clipped_fraction
            ));
        }
        if !(self.absurd_command_factor.is_finite() && self.absurd_command_factor > 0.0) {
            return Err(format!(
                "absurd_command_factor must be a finite number > 0, not {}",
                self.absurd_command_factor
            ));
        }
        if !(self.sim_time_tolerance.is_finite()
            && self.sim_time_tolerance >= 0.0
            && self.sim_time_tolerance < 1.0)
        {
            return Err(format!(
                "sim_time_tolerance must be in [0, 1), not {}",
                self.sim_time_tolerance
            ));
        }
        if !(self.success_tolerance_m.is_finite() && self.success_tolerance_m >= 0.0) {
            return Err(format!(
                "success_tolerance_m must be a finite number >= 0, not {}",
                self.success_tolerance_m
            ));
        }
        Ok(())
    }
}

/// The kinds of defect the gate finds. The [`Defect::code`] is what `validation_reasons`
/// starts with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Defect {
    /// `length` differs from the number of steps.
    LengthMismatch,
    /// Joint positions or velocities do not match `joint_names`.
    StateDimension,
    /// An executed or commanded action has the wrong number of values.
    ActionDimension,
    /// A commanded action of another kind than the action space.
    ActionKind,
    /// The action space itself is malformed (bounds of unequal length, `low > high`, NaN).
    BadActionSpace,
    /// A NaN or infinity in a recorded number.
    NonFinite,
    /// An action outside the embodiment's declared bounds, or a discrete choice `>= n`.
    ActionOutOfBounds,
    /// Fewer steps than [`GateConfig::min_steps`].
    TooShort,
    /// Timestamps that go backwards (or stand still where they must increase).
    NonMonotonicTime,
    /// Achieved control rate below [`GateConfig::min_rate_fraction`] of nominal.
    LowControlRate,
    /// A camera repeating its frame while the robot moves.
    FrozenCamera,
    /// A camera present in some steps and absent in others.
    MissingFrames,
    /// Commands clipped to the bounds on more than [`GateConfig::max_clipped_fraction`] of the
    /// commanded steps.
    CommandsClipped,
    /// A commanded value more than [`GateConfig::absurd_command_factor`] ranges outside its
    /// bound.
    AbsurdCommand,
    /// A sim-time increment that is not the control period.
    SimTimeGap,
    /// The same content fingerprint as an episode committed before: a copy under another id.
    /// A finding of the dataset ([`Duplicates`]), not of one episode.
    ContentDuplicate,
    /// A stored tag derived from the steps (`stats`, `fingerprint`) is not what the steps
    /// give. A finding of the stored episode ([`crate::verdicts::judge_episode`]), not of the
    /// record.
    TagMismatch,
    /// The `success` tag and the `outcome` disagree (success without the outcome `success`, or
    /// the outcome `success` without the tag), or the success claimed is contradicted by the
    /// recorded state (the task's success predicate re-derived from it, [`crate::success`]).
    SuccessContradicted,
    /// No language instruction.
    MissingInstruction,
    /// An empty operator, embodiment, task, session or worker tag.
    MissingTag,
}

impl Defect {
    /// Every defect, in the order of the enum.
    pub const ALL: [Defect; 20] = [
        Defect::LengthMismatch,
        Defect::StateDimension,
        Defect::ActionDimension,
        Defect::ActionKind,
        Defect::BadActionSpace,
        Defect::NonFinite,
        Defect::ActionOutOfBounds,
        Defect::TooShort,
        Defect::NonMonotonicTime,
        Defect::LowControlRate,
        Defect::FrozenCamera,
        Defect::MissingFrames,
        Defect::CommandsClipped,
        Defect::AbsurdCommand,
        Defect::SimTimeGap,
        Defect::ContentDuplicate,
        Defect::TagMismatch,
        Defect::SuccessContradicted,
        Defect::MissingInstruction,
        Defect::MissingTag,
    ];

    /// Stable snake_case name, e.g. `action_out_of_bounds`.
    pub fn code(self) -> &'static str {
        match self {
            Defect::LengthMismatch => "length_mismatch",
            Defect::StateDimension => "state_dimension",
            Defect::ActionDimension => "action_dimension",
            Defect::ActionKind => "action_kind",
            Defect::BadActionSpace => "bad_action_space",
            Defect::NonFinite => "non_finite",
            Defect::ActionOutOfBounds => "action_out_of_bounds",
            Defect::TooShort => "too_short",
            Defect::NonMonotonicTime => "non_monotonic_time",
            Defect::LowControlRate => "low_control_rate",
            Defect::FrozenCamera => "frozen_camera",
            Defect::MissingFrames => "missing_frames",
            Defect::CommandsClipped => "commands_clipped",
            Defect::AbsurdCommand => "absurd_command",
            Defect::SimTimeGap => "sim_time_gap",
            Defect::ContentDuplicate => "content_duplicate",
            Defect::TagMismatch => "tag_mismatch",
            Defect::SuccessContradicted => "success_contradicted",
            Defect::MissingInstruction => "missing_instruction",
            Defect::MissingTag => "missing_tag",
        }
    }
}

impl fmt::Display for Defect {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.code())
    }
}

/// The defect codes of `code: detail` reasons (the part before the first `:`), sorted, each
/// once.
pub fn defect_codes(reasons: &[String]) -> Vec<&str> {
    let mut codes: Vec<&str> = reasons
        .iter()
        .map(|r| r.split(':').next().unwrap_or(r).trim())
        .collect();
    codes.sort_unstable();
    codes.dedup();
    codes
}

/// One defect of an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Finding {
    /// What kind of defect.
    pub defect: Defect,
    /// What exactly: where, how often, the first offending value.
    pub detail: String,
}

impl Finding {
    /// `code: detail`, the form stored in `validation_reasons`.
    pub fn reason(&self) -> String {
        format!("{}: {}", self.defect.code(), self.detail)
    }
}

impl fmt::Display for Finding {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.defect.code(), self.detail)
    }
}

/// What the gate found in one episode.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GateReport {
    /// Every defect, at most one per [`Defect`], in the order of the enum.
    pub findings: Vec<Finding>,
    /// Checks that did not apply, with why (e.g. the control rate of a lockstep episode).
    pub skipped: Vec<String>,
    /// Achieved control rate from the worker wall clock, Hz; `None` when not measurable.
    pub achieved_rate_hz: Option<f64>,
}

impl GateReport {
    /// No defect found.
    pub fn passed(&self) -> bool {
        self.findings.is_empty()
    }

    /// Every finding as `code: detail`, the value of the `validation_reasons` tag.
    pub fn reasons(&self) -> Vec<String> {
        self.findings.iter().map(Finding::reason).collect()
    }

    /// The defects found, in order.
    pub fn defects(&self) -> Vec<Defect> {
        self.findings.iter().map(|f| f.defect).collect()
    }

    /// Adds a finding made outside the per-episode gate (e.g. [`Defect::ContentDuplicate`]),
    /// in the order of the enum; it replaces an earlier finding of the same defect.
    pub fn add(&mut self, finding: Finding) {
        match self
            .findings
            .binary_search_by(|f| f.defect.cmp(&finding.defect))
        {
            Ok(i) => self.findings[i] = finding,
            Err(i) => self.findings.insert(i, finding),
        }
    }
}

/// Finds content duplicates across a dataset: episodes fed in commit order, each later copy of
/// a [`crate::content_fingerprint`] is a [`Defect::ContentDuplicate`].
#[derive(Debug, Default)]
pub struct Duplicates {
    first: std::collections::HashMap<String, String>,
}

impl Duplicates {
    /// Records `episode_id` with `fingerprint`; the finding if an earlier episode had it.
    pub fn check(&mut self, episode_id: &str, fingerprint: &str) -> Option<Finding> {
        match self.first.get(fingerprint) {
            Some(first) if first != episode_id => Some(content_duplicate(first)),
            Some(_) => None,
            None => {
                self.first
                    .insert(fingerprint.to_owned(), episode_id.to_owned());
                None
            }
        }
    }
}

/// The finding for a copy of `first`.
pub fn content_duplicate(first: &str) -> Finding {
    Finding {
        defect: Defect::ContentDuplicate,
        detail: format!(
            "the same content fingerprint as episode {first}: the same demonstration under \
             another id"
        ),
    }
}

/// Collects occurrences per defect: the count and the first description.
#[derive(Default)]
struct Tally {
    by_defect: BTreeMap<Defect, (u64, String)>,
}

impl Tally {
    fn add(&mut self, defect: Defect, describe: impl FnOnce() -> String) {
        let entry = self
            .by_defect
            .entry(defect)
            .or_insert_with(|| (0, String::new()));
        if entry.0 == 0 {
            entry.1 = describe();
        }
        entry.0 += 1;
    }

    /// A finding reported as a whole, not per occurrence.
    fn once(&mut self, defect: Defect, detail: String) {
        self.by_defect.insert(defect, (1, detail));
    }

    fn into_findings(self) -> Vec<Finding> {
        self.by_defect
            .into_iter()
            .map(|(defect, (count, first))| Finding {
                defect,
                detail: if count > 1 {
                    format!("{count} occurrences; first: {first}")
                } else {
                    first
                },
            })
            .collect()
    }
}

/// Position limits of an embodiment's joints, in an episode's `joint_names` order: what the
/// executed joint targets of an end-effector action space (after inverse kinematics) must stay
/// within. The simulator clamps every target to them.
#[derive(Debug, Clone, PartialEq)]
pub struct JointLimits {
    /// Lower limit per joint, rad or m.
    pub lower: Vec<f64>,
    /// Upper limit per joint, rad or m.
    pub upper: Vec<f64>,
}

impl JointLimits {
    /// The limits of `joint_names` in `urdf` (the embodiment's URDF, as a shard stores it): a
    /// revolute or prismatic joint's `<limit lower upper>`; a continuous joint is unbounded.
    pub fn from_urdf(urdf: &str, joint_names: &[String]) -> Result<JointLimits, String> {
        let robot =
            urdf_rs::read_from_string(urdf).map_err(|e| format!("the URDF does not parse: {e}"))?;
        let mut lower = Vec::with_capacity(joint_names.len());
        let mut upper = Vec::with_capacity(joint_names.len());
        for name in joint_names {
            let joint = robot
                .joints
                .iter()
                .find(|j| &j.name == name)
                .ok_or_else(|| format!("the URDF has no joint {name:?}"))?;
            let (lo, hi) = match joint.joint_type {
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Prismatic => {
                    (joint.limit.lower, joint.limit.upper)
                }
                _ => (f64::NEG_INFINITY, f64::INFINITY),
            };
            if lo.is_nan() || hi.is_nan() || lo > hi {
                return Err(format!("joint {name:?} has limits [{lo}, {hi}]"));
            }
            lower.push(lo);
            upper.push(hi);
        }
        Ok(JointLimits { lower, upper })
    }
}

/// Runs every check of the gate on `episode`, without joint limits: the executed joint targets
/// of an end-effector space are then not checked against bounds (noted in
/// [`GateReport::skipped`]). Where the embodiment's URDF is at hand, use
/// [`check_episode_with`].
pub fn check_episode(episode: &EpisodeRecord, config: &GateConfig) -> GateReport {
    check_episode_with(episode, config, None)
}

/// Runs every check of the gate on `episode`; `limits` are its embodiment's joint limits (from
/// its URDF), for the executed joint targets of end-effector action spaces.
pub fn check_episode_with(
    episode: &EpisodeRecord,
    config: &GateConfig,
    limits: Option<&JointLimits>,
) -> GateReport {
    let mut tally = Tally::default();
    let mut skipped = Vec::new();
    let meta = &episode.meta;
    let steps = &episode.steps;

    check_tags(meta, &mut tally);
    if usize::try_from(meta.length).ok() != Some(steps.len()) {
        tally.once(
            Defect::LengthMismatch,
            format!(
                "meta.length is {} but the episode has {} steps",
                meta.length,
                steps.len()
            ),
        );
    }
    if steps.len() < config.min_steps as usize {
        tally.once(
            Defect::TooShort,
            format!(
                "{} steps, fewer than the minimum of {}",
                steps.len(),
                config.min_steps
            ),
        );
    }
    if !meta.control_rate_hz.is_finite() {
        tally.add(Defect::NonFinite, || {
            format!("meta.control_rate_hz is {}", meta.control_rate_hz)
        });
    }
    let space_ok = check_space(&meta.action_space, &mut tally);
    let mut executed_dim: Option<usize> = None;
    let mut clips = Clips::default();
    for (i, step) in steps.iter().enumerate() {
        check_step_numbers(i, step, meta, &mut tally);
        check_commanded(
            i,
            step,
            &meta.action_space,
            space_ok,
            config,
            &mut clips,
            &mut tally,
        );
        check_executed(
            i,
            step,
            &meta.action_space,
            space_ok,
            &mut executed_dim,
            &mut tally,
        );
        if let Some(limits) = limits {
            check_joint_targets(i, step, meta, limits, &mut tally);
        }
    }
    if limits.is_none() && matches!(meta.action_space.kind, ActionKind::EndEffectorDelta) {
        skipped.push(
            "executed joint targets: the embodiment's joint limits are not known (no URDF), \
             so they were not checked against bounds"
                .to_owned(),
        );
    }
    // An augmented copy's state is perturbed by design (noise, subsampling) and its success is
    // its source's; the source's own verdict stands for it.
    let rederived = if crate::augment::is_derived_id(&meta.episode_id) {
        crate::success::Rederived::NotApplicable(
            "success re-derivation: an augmented copy (its state is perturbed by design; the \
             source episode's verdict stands)"
                .to_owned(),
        )
    } else {
        crate::success::rederive(meta, steps, config)
    };
    match rederived {
        crate::success::Rederived::Consistent => {}
        crate::success::Rederived::Contradicted(why) => {
            tally.add(Defect::SuccessContradicted, || why);
        }
        crate::success::Rederived::NotApplicable(why) => skipped.push(why),
    }
    clips.report(config, &mut tally);
    check_times(steps, &mut tally);
    check_sim_period(steps, meta, config, &mut tally, &mut skipped);
    let achieved_rate_hz = check_rate(episode, config, &mut tally, &mut skipped);
    check_cameras(steps, config, &mut tally);
    GateReport {
        findings: tally.into_findings(),
        skipped,
        achieved_rate_hz,
    }
}

fn check_tags(meta: &EpisodeMeta, tally: &mut Tally) {
    let outcome_success = matches!(meta.outcome, EpisodeOutcome::Success);
    if meta.success != outcome_success {
        tally.once(
            Defect::SuccessContradicted,
            format!(
                "the success tag is {} but the outcome is {:?}",
                meta.success, meta.outcome
            ),
        );
    }
    if meta.instruction.trim().is_empty() {
        tally.once(
            Defect::MissingInstruction,
            "the episode has no language instruction".into(),
        );
    }
    let missing: Vec<&str> = [
        ("operator_id", &meta.operator_id),
        ("embodiment", &meta.embodiment),
        ("task_id", &meta.task_id),
        ("session_id", &meta.session_id),
        ("worker_id", &meta.worker_id),
    ]
    .into_iter()
    .filter(|(_, v)| v.trim().is_empty())
    .map(|(k, _)| k)
    .collect();
    if !missing.is_empty() {
        tally.once(
            Defect::MissingTag,
            format!("empty tag(s): {}", missing.join(", ")),
        );
    }
}

/// Whether the space's bounds can be checked against (equal lengths, `low <= high`, no NaN).
fn check_space(space: &ActionSpace, tally: &mut Tally) -> bool {
    if space.low.len() != space.high.len() {
        tally.once(
            Defect::BadActionSpace,
            format!(
                "action_space has {} lower and {} upper bounds",
                space.low.len(),
                space.high.len()
            ),
        );
        return false;
    }
    for (d, (low, high)) in space.low.iter().zip(&space.high).enumerate() {
        if low.is_nan() || high.is_nan() || low > high {
            tally.once(
                Defect::BadActionSpace,
                format!("action_space dimension {d} has bounds [{low}, {high}]"),
            );
            return false;
        }
    }
    true
}

fn non_finite(tally: &mut Tally, i: usize, field: &str, values: &[f64]) {
    if let Some((d, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        tally.add(Defect::NonFinite, || {
            format!("steps[{i}].{field}[{d}] is {v}")
        });
    }
}

fn check_step_numbers(i: usize, step: &Step, meta: &EpisodeMeta, tally: &mut Tally) {
    let state = &step.state;
    let joints = meta.joint_names.len();
    if state.joint_positions.len() != joints || state.joint_velocities.len() != joints {
        tally.add(Defect::StateDimension, || {
            format!(
                "steps[{i}] has {} joint positions and {} velocities for {joints} joints",
                state.joint_positions.len(),
                state.joint_velocities.len()
            )
        });
    }
    non_finite(tally, i, "state.joint_positions", &state.joint_positions);
    non_finite(tally, i, "state.joint_velocities", &state.joint_velocities);
    if let Some(pose) = &state.ee_pose {
        non_finite(tally, i, "state.ee_pose.position", &pose.position);
        non_finite(tally, i, "state.ee_pose.orientation", &pose.orientation);
    }
    if let Some(g) = &step.gripper {
        non_finite(tally, i, "gripper", &[g.width_m, g.force_n]);
    }
    if let Some(a) = &step.action_commanded {
        non_finite(tally, i, "action_commanded", &a.values());
    }
    non_finite(tally, i, "action_executed", &step.action_executed);
    non_finite(tally, i, "reward", &[step.reward]);
    non_finite(tally, i, "times.sim_time_s", &[step.times.sim_time_s]);
    for (o, object) in step.objects.iter().enumerate() {
        let mut values = object.pose.position.to_vec();
        values.extend_from_slice(&object.pose.orientation);
        if values.iter().any(|v| !v.is_finite()) {
            tally.add(Defect::NonFinite, || {
                format!(
                    "steps[{i}].objects[{o}] ({}) has a non-finite pose",
                    object.name
                )
            });
        }
    }
}

/// The first finite value outside `[low, high]` (non-finite values are the NaN/Inf check's).
fn out_of_bounds(values: &[f64], space: &ActionSpace) -> Option<(usize, f64, f64, f64)> {
    values
        .iter()
        .zip(space.low.iter().zip(&space.high))
        .enumerate()
        .find(|(_, (v, (low, high)))| v.is_finite() && (*v < *low || *v > *high))
        .map(|(d, (v, (low, high)))| (d, *v, *low, *high))
}

fn kind_name(kind: ActionKind) -> String {
    match kind {
        ActionKind::JointEfforts => "joint_efforts".into(),
        ActionKind::JointPositions => "joint_positions".into(),
        ActionKind::EndEffectorDelta => "end_effector_delta".into(),
        ActionKind::Gripper => "gripper".into(),
        ActionKind::Discrete { n } => format!("discrete (n = {n})"),
    }
}

/// Commanded steps, and those the worker had to clip.
#[derive(Default)]
struct Clips {
    commanded: u64,
    clipped: u64,
    first: Option<String>,
}

impl Clips {
    fn report(&self, config: &GateConfig, tally: &mut Tally) {
        if self.commanded == 0 {
            return;
        }
        // Step counts are far below 2^53.
        #[allow(clippy::cast_precision_loss)]
        let share = self.clipped as f64 / self.commanded as f64;
        if share > config.max_clipped_fraction {
            tally.once(
                Defect::CommandsClipped,
                format!(
                    "{} of {} commanded steps ({:.1} %) were outside the action-space bounds and \
                     clipped, more than {:.1} %; first: {}",
                    self.clipped,
                    self.commanded,
                    share * 100.0,
                    config.max_clipped_fraction * 100.0,
                    self.first.as_deref().unwrap_or("-")
                ),
            );
        }
    }
}

fn check_commanded(
    i: usize,
    step: &Step,
    space: &ActionSpace,
    space_ok: bool,
    config: &GateConfig,
    clips: &mut Clips,
    tally: &mut Tally,
) {
    let Some(action) = &step.action_commanded else {
        return;
    };
    let got = action.kind();
    let same_kind = match space.kind {
        ActionKind::Discrete { .. } => matches!(got, ActionKind::Discrete { .. }),
        kind => kind == got,
    };
    if !same_kind {
        tally.add(Defect::ActionKind, || {
            format!(
                "steps[{i}].action_commanded is {} but the action space is {}",
                kind_name(got),
                kind_name(space.kind)
            )
        });
        return;
    }
    if let (ActionKind::Discrete { n }, ActionPayload::Discrete(value)) = (space.kind, action) {
        if *value >= n {
            tally.add(Defect::ActionOutOfBounds, || {
                format!("steps[{i}].action_commanded is choice {value} of {n}")
            });
        }
        return;
    }
    if !space_ok {
        return;
    }
    let values = action.values();
    if values.len() != space.low.len() {
        tally.add(Defect::ActionDimension, || {
            format!(
                "steps[{i}].action_commanded has {} values, the action space {}",
                values.len(),
                space.low.len()
            )
        });
        return;
    }
    // A finite command outside the bounds is clipped by the worker, which records both (the
    // executed action is checked against the bounds below). Often, or absurdly far, it is a
    // defect.
    clips.commanded += 1;
    let mut clipped = None;
    for (d, ((&v, &low), &high)) in values.iter().zip(&space.low).zip(&space.high).enumerate() {
        if !v.is_finite() || (low..=high).contains(&v) {
            continue;
        }
        clipped.get_or_insert((d, v, low, high));
        let excess = if v < low { low - v } else { v - high };
        let range = high - low;
        let scale = if range > 0.0 { range } else { 1.0 };
        // An infinite bound never has a value outside it; a finite one has a finite excess.
        if range.is_finite() && excess > config.absurd_command_factor * scale {
            tally.add(Defect::AbsurdCommand, || {
                format!(
                    "steps[{i}].action_commanded[{d}] = {v:e} lies {:.3e} ranges outside \
                     [{low}, {high}] (at most {} allowed)",
                    excess / scale,
                    config.absurd_command_factor
                )
            });
        }
    }
    if let Some((d, v, low, high)) = clipped {
        clips.clipped += 1;
        clips.first.get_or_insert_with(|| {
            format!("steps[{i}].action_commanded[{d}] = {v} outside [{low}, {high}]")
        });
    }
}

/// Whether the executed action is in the space's own coordinates (one value per dimension).
fn executed_in_space_coordinates(kind: ActionKind) -> bool {
    matches!(
        kind,
        ActionKind::JointEfforts | ActionKind::JointPositions | ActionKind::Gripper
    )
}

fn check_executed(
    i: usize,
    step: &Step,
    space: &ActionSpace,
    space_ok: bool,
    executed_dim: &mut Option<usize>,
    tally: &mut Tally,
) {
    let values = &step.action_executed;
    if executed_in_space_coordinates(space.kind) {
        if !space_ok {
            return;
        }
        if values.len() != space.low.len() {
            tally.add(Defect::ActionDimension, || {
                format!(
                    "steps[{i}].action_executed has {} values, the action space {}",
                    values.len(),
                    space.low.len()
                )
            });
            return;
        }
        if let Some((d, v, low, high)) = out_of_bounds(values, space) {
            tally.add(Defect::ActionOutOfBounds, || {
                format!("steps[{i}].action_executed[{d}] = {v} is outside [{low}, {high}]")
            });
        }
    } else {
        // Per actuator after IK or the discrete mapping: no bounds in the space, but the
        // dimension must not change within the episode.
        match *executed_dim {
            None => *executed_dim = Some(values.len()),
            Some(dim) if dim != values.len() => tally.add(Defect::ActionDimension, || {
                format!(
                    "steps[{i}].action_executed has {} values, earlier steps {dim}",
                    values.len()
                )
            }),
            Some(_) => {}
        }
    }
}

/// The executed action of an end-effector space is one joint target per joint (after inverse
/// kinematics), then the gripper command in `[0, 1]` if the robot has a gripper: each target
/// within its joint's limits.
fn check_joint_targets(
    i: usize,
    step: &Step,
    meta: &EpisodeMeta,
    limits: &JointLimits,
    tally: &mut Tally,
) {
    if !matches!(meta.action_space.kind, ActionKind::EndEffectorDelta)
        || limits.lower.len() != meta.joint_names.len()
    {
        return;
    }
    let n = limits.lower.len();
    let values = &step.action_executed;
    for (j, &v) in values.iter().enumerate().take(n) {
        let (lo, hi) = (limits.lower[j], limits.upper[j]);
        // NaN is the non-finite check's.
        if v < lo || v > hi {
            tally.add(Defect::ActionOutOfBounds, || {
                format!(
                    "steps[{i}].action_executed[{j}] = {v} (the target of joint {}) is outside \
                     its limits [{lo}, {hi}]",
                    meta.joint_names[j]
                )
            });
            return;
        }
    }
    if values.len() == n + 1 {
        let g = values[n];
        if !(0.0..=1.0).contains(&g) && !g.is_nan() {
            tally.add(Defect::ActionOutOfBounds, || {
                format!(
                    "steps[{i}].action_executed[{n}] = {g} (the gripper command) is outside [0, 1]"
                )
            });
        }
    }
}

fn check_times(steps: &[Step], tally: &mut Tally) {
    let mut sent: Option<u64> = None;
    let mut received: Option<u64> = None;
    for (i, pair) in steps.windows(2).enumerate() {
        let (a, b) = (&pair[0].times, &pair[1].times);
        let j = i + 1;
        // NaN sim times are the non-finite check's.
        if a.sim_time_s.is_finite() && b.sim_time_s.is_finite() && b.sim_time_s <= a.sim_time_s {
            tally.add(Defect::NonMonotonicTime, || {
                format!(
                    "steps[{j}].times.sim_time_s {} does not increase from {}",
                    b.sim_time_s, a.sim_time_s
                )
            });
        }
        if b.worker_wall_ns <= a.worker_wall_ns {
            tally.add(Defect::NonMonotonicTime, || {
                format!(
                    "steps[{j}].times.worker_wall_ns {} does not increase from {}",
                    b.worker_wall_ns, a.worker_wall_ns
                )
            });
        }
    }
    for (i, step) in steps.iter().enumerate() {
        for (field, value, last) in [
            ("operator_sent_ns", step.times.operator_sent_ns, &mut sent),
            (
                "worker_received_ns",
                step.times.worker_received_ns,
                &mut received,
            ),
        ] {
            let Some(value) = value else { continue };
            if let Some(prev) = *last
                && value < prev
            {
                tally.add(Defect::NonMonotonicTime, || {
                    format!("steps[{i}].times.{field} {value} is before the previous {prev}")
                });
            }
            *last = Some(value);
        }
    }
}

/// Every step advances sim time by one control period.
fn check_sim_period(
    steps: &[Step],
    meta: &EpisodeMeta,
    config: &GateConfig,
    tally: &mut Tally,
    skipped: &mut Vec<String>,
) {
    let rate = meta.control_rate_hz;
    if !(rate.is_finite() && rate > 0.0) {
        skipped.push(format!(
            "sim-time period: the nominal rate {rate} Hz is not a positive number"
        ));
        return;
    }
    let period = 1.0 / rate;
    let tolerance = config.sim_time_tolerance * period;
    for (i, pair) in steps.windows(2).enumerate() {
        let (a, b) = (pair[0].times.sim_time_s, pair[1].times.sim_time_s);
        // Non-finite and non-increasing times are other checks' findings.
        if !(a.is_finite() && b.is_finite()) || b <= a {
            continue;
        }
        let dt = b - a;
        if (dt - period).abs() > tolerance {
            tally.add(Defect::SimTimeGap, || {
                format!(
                    "steps[{}].times.sim_time_s advances {dt:.6} s from steps[{i}], {:.2} \
                     periods of {period:.6} s (1 / {rate} Hz)",
                    i + 1,
                    dt / period
                )
            });
        }
    }
}

/// Achieved rate over the whole episode, Hz.
fn achieved_rate(steps: &[Step]) -> Option<f64> {
    let (first, last) = (steps.first()?, steps.last()?);
    let span_ns = last
        .times
        .worker_wall_ns
        .checked_sub(first.times.worker_wall_ns)?;
    if steps.len() < 2 || span_ns == 0 {
        return None;
    }
    // Step counts and nanosecond spans are far below 2^53 in practice; rounding is harmless.
    #[allow(clippy::cast_precision_loss)]
    Some((steps.len() - 1) as f64 * 1e9 / span_ns as f64)
}

fn check_rate(
    episode: &EpisodeRecord,
    config: &GateConfig,
    tally: &mut Tally,
    skipped: &mut Vec<String>,
) -> Option<f64> {
    let meta = &episode.meta;
    let rate = achieved_rate(&episode.steps);
    if meta.lockstep {
        skipped.push(
            "control rate: not applicable, the episode ran in lockstep (one step per action)"
                .into(),
        );
        return rate;
    }
    if !(meta.control_rate_hz.is_finite() && meta.control_rate_hz > 0.0) {
        skipped.push(format!(
            "control rate: the nominal rate {} Hz is not a positive number",
            meta.control_rate_hz
        ));
        return rate;
    }
    let Some(achieved) = rate else {
        skipped.push("control rate: fewer than two steps with increasing wall times".into());
        return None;
    };
    let floor = config.min_rate_fraction * meta.control_rate_hz;
    if achieved < floor {
        tally.once(
            Defect::LowControlRate,
            format!(
                "achieved {achieved:.2} Hz, below {:.0} % of the nominal {} Hz ({floor:.2} Hz)",
                config.min_rate_fraction * 100.0,
                meta.control_rate_hz
            ),
        );
    }
    rate
}

/// Run of identical frames of one camera.
struct Run<'a> {
    data: &'a [u8],
    start: usize,
    len: u32,
    /// Per joint, (min, max) of its position over the run.
    range: Vec<(f64, f64)>,
}

impl Run<'_> {
    fn motion(&self) -> f64 {
        self.range
            .iter()
            .map(|(lo, hi)| hi - lo)
            .filter(|m| m.is_finite())
            .fold(0.0, f64::max)
    }
}

fn check_cameras(steps: &[Step], config: &GateConfig, tally: &mut Tally) {
    let mut present: BTreeMap<&str, usize> = BTreeMap::new();
    for step in steps {
        let mut seen: Vec<&str> = step.images.iter().map(|im| im.camera.as_str()).collect();
        seen.sort_unstable();
        seen.dedup();
        for camera in seen {
            *present.entry(camera).or_default() += 1;
        }
    }
    for (camera, count) in &present {
        if *count != steps.len() {
            tally.add(Defect::MissingFrames, || {
                format!(
                    "camera {camera:?} has frames in {count} of {} steps",
                    steps.len()
                )
            });
        }
    }
    for camera in present.keys() {
        let mut run: Option<Run<'_>> = None;
        let mut flagged = false;
        for (i, step) in steps.iter().enumerate() {
            let frame = step.images.iter().find(|im| im.camera == *camera);
            let Some(frame) = frame else {
                run = None;
                continue;
            };
            let positions = &step.state.joint_positions;
            match run.as_mut() {
                Some(r) if r.data == frame.data.as_slice() && r.range.len() == positions.len() => {
                    r.len += 1;
                    for (range, p) in r.range.iter_mut().zip(positions) {
                        range.0 = range.0.min(*p);
                        range.1 = range.1.max(*p);
                    }
                }
                _ => {
                    run = Some(Run {
                        data: frame.data.as_slice(),
                        start: i,
                        len: 1,
                        range: positions.iter().map(|p| (*p, *p)).collect(),
                    });
                }
            }
            if let Some(r) = &run
                && !flagged
                && r.len > config.frozen_max_identical
                && r.motion() > config.frozen_min_motion
            {
                flagged = true;
                let (start, len, motion) = (r.start, r.len, r.motion());
                tally.add(Defect::FrozenCamera, || {
                    format!(
                        "camera {camera:?} repeats the same frame for {len} steps from \
                         steps[{start}] while a joint moved {motion:.3} (rad or m)"
                    )
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_defaults_are_valid_and_bad_values_are_named() {
        assert!(GateConfig::default().check().is_ok());
        let bad = GateConfig {
            min_rate_fraction: 1.5,
            ..GateConfig::default()
        };
        assert!(bad.check().unwrap_err().contains("min_rate_fraction"));
    }

    #[test]
    fn later_copies_are_content_duplicates_of_the_first() {
        let mut d = Duplicates::default();
        assert!(d.check("a", "f1").is_none());
        assert!(d.check("b", "f2").is_none());
        let finding = d.check("c", "f1").unwrap();
        assert_eq!(finding.defect, Defect::ContentDuplicate);
        assert!(
            finding.reason().contains("episode a"),
            "{}",
            finding.reason()
        );
        // The first copy seen again (a re-read) is not its own duplicate.
        assert!(d.check("a", "f1").is_none());
        let mut report = GateReport {
            findings: vec![Finding {
                defect: Defect::NonFinite,
                detail: "x".into(),
            }],
            ..GateReport::default()
        };
        report.add(finding);
        report.add(Finding {
            defect: Defect::LengthMismatch,
            detail: "y".into(),
        });
        assert_eq!(
            report.defects(),
            [
                Defect::LengthMismatch,
                Defect::NonFinite,
                Defect::ContentDuplicate
            ]
        );
    }

    #[test]
    fn a_defect_on_many_steps_is_one_finding_with_a_count() {
        let mut t = Tally::default();
        t.add(Defect::NonFinite, || "first".into());
        t.add(Defect::NonFinite, || "second".into());
        let f = t.into_findings();
        assert_eq!(f.len(), 1);
        assert_eq!(f[0].detail, "2 occurrences; first: first");
        assert_eq!(f[0].reason(), "non_finite: 2 occurrences; first: first");
    }
}

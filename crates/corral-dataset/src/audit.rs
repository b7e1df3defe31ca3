//! `corral dataset audit`: who collected what, how well, in which style, and where the dataset
//! is lopsided.
//!
//! A dataset collected from many operators is only as diverse as its operators: one person's
//! habits dominating a task, an operator far rougher than the others, a few episodes from a
//! stalled worker, or a plan line that is short of people are all invisible in `dataset info`.
//! The audit reads every episode once and computes, per operator and per task × embodiment:
//!
//! * success rates with Wilson 95 % intervals (honest for the small counts of one operator);
//! * episode length and duration, **action magnitude** (mean |a| per dimension, divided by the
//!   action space's bound `max(|low|, |high|)`), **jerk** (mean |Δ²a| per control step², divided
//!   by the dimension's range `high − low`), so that robots with different units compare, the
//!   **clip rate** (commanded steps outside the bounds) and the **idle share** (steps
//!   commanding no motion);
//! * achieved control rate from the worker's wall clock (not for lockstep episodes) and the
//!   operator → worker latency (`worker_received_ns − operator_sent_ns`, once per distinct
//!   action; the two clocks belong to different machines, so offsets show up here too);
//! * style-bias flags (one operator above a share, or a single operator, per task × embodiment)
//!   and, given a plan, how far each plan line is;
//! * **operator flags** (quality: chatter, clip rate or idle share far above the other
//!   operators of the same task × embodiment, or a success rate far below theirs), **style
//!   profiles** (magnitude and speed against the others: never a flag) and a 0–100 **quality
//!   score** per operator ([`quality_scores`]); the rules are leave-one-operator-out
//!   comparisons with floored spreads (`judged.rs`, `docs/audit.md`);
//! * outlier episodes: far from their task × embodiment's median both in floored spreads and as
//!   a ratio ([`floored_spread`], [`AuditOptions::outlier_ratio`]).
//!
//! Everything but [`audit_dir`] is pure: [`EpisodeMetrics::from_record`] turns one episode into
//! numbers and [`audit`] turns those into an [`AuditReport`], which prints as aligned text
//! ([`std::fmt::Display`]), serialises as JSON and renders as a self-contained HTML page with SVG
//! plots ([`render_html`]).
//!
//! ```
//! use corral_dataset::audit::{floored_spread, robust_z_scores, wilson_interval};
//!
//! let ci = wilson_interval(8, 10).unwrap();
//! assert!((ci.low - 0.4902).abs() < 1e-4 && (ci.high - 0.9433).abs() < 1e-4);
//! let z = robust_z_scores(&[20.0, 21.0, 22.0, 19.0, 20.0, 200.0]);
//! assert!(z[5] > 3.5 && z[..5].iter().all(|z| z.abs() < 3.5));
//! // Four identical values: the MAD is 0, the floors (10 % of the reference, 0.5) hold.
//! assert_eq!(floored_spread(&[10.0, 10.0, 10.0, 10.0, 13.6], 10.0, 0.1, 0.5), 1.0);
//! ```

mod html;
mod judged;

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::Path;

use corral_plan::{Plan, PlanCount, PlanRow};
use corral_wire::quantile::{median, quantile_sorted};
use corral_wire::record::{ActionKind, ActionSpace, EpisodeOutcome};
use corral_wire::teleop_to_worker::ActionPayload;
use corral_wire::worker_to_archiver::EpisodeRecord;
use serde::Serialize;

pub use html::render_html;
pub use judged::{
    Comparison, OperatorFlag, OperatorQuality, QualityComponents, StyleProfile, is_judged,
    quality_scores,
};

use crate::validate::{Duplicates, GateConfig};
use crate::{DatasetError, DatasetReader};

/// Two-sided 95 % normal quantile, used by [`wilson_interval`].
const Z95: f64 = 1.959_963_984_540_054;

/// Scale factor that makes the MAD a consistent estimator of the standard deviation of a normal
/// distribution (Iglewicz and Hoaglin's modified z-score: `0.6745 (x − median) / MAD`).
const MAD_Z: f64 = 0.6745;

/// Fallback when the MAD is zero (more than half the values equal): `(x − median) / (1.253314 ·
/// mean absolute deviation)`.
const MEAN_AD_Z: f64 = 1.253_314;

/// Tunable thresholds of an audit. Every default is stated with its field; `docs/audit.md`
/// explains the rules they feed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AuditOptions {
    /// A task × embodiment is flagged when one operator's share of its episodes exceeds this, in
    /// (0, 1]. A plan line's own `max_share` replaces it for that line when a plan is given.
    /// Default 0.5.
    pub max_share: f64,
    /// An episode is an outlier when its floored z-score `(x − median) / spread` (see
    /// [`floored_spread`]) exceeds this in absolute value … Default 3.5.
    pub outlier_z: f64,
    /// … and its value is at least this many times the median of its task × embodiment, or at
    /// most its inverse. Default 3.
    pub outlier_ratio: f64,
    /// Fewest episodes (with a value for the metric) a task × embodiment needs before outliers
    /// are looked for in it. Default 5.
    pub outlier_min_episodes: usize,
    /// An operator is judged on a metric in a task × embodiment only with at least this many of
    /// its own episodes there (with a value for the metric). Default 3.
    pub operator_min_episodes: usize,
    /// … and at least this many episodes of the other operators there (one other operator is
    /// enough). Default 3.
    pub others_min_episodes: usize,
    /// A flagged quality metric where higher is worse (chatter, clip rate, idle share) is
    /// flagged when the operator's median is at least this many times the others' reference
    /// (per metric, see [`FlagRatios`]) …
    pub flag_ratios: FlagRatios,
    /// … and at least this many spreads above it (the standardized difference). Default 3.
    pub flag_z: f64,
    /// Relative floor of every spread, as a share of |reference|: near-identical episodes
    /// cannot shrink a spread below it. Default 0.1.
    pub spread_relative_floor: f64,
    /// Absolute floor of every spread, per metric.
    pub spread_floors: SpreadFloors,
    /// A style comparison is labelled (gentle / aggressive, faster / slower) when its ratio is
    /// at least this or at most its inverse. Labels are a profile, never a flag. Default 1.5.
    pub style_ratio: f64,
    /// Weights of the operator quality score's components.
    pub quality_weights: QualityWeights,
    /// The validation gate the audit re-runs on every episode.
    pub gate: GateConfig,
}

impl Default for AuditOptions {
    fn default() -> Self {
        AuditOptions {
            max_share: 0.5,
            outlier_z: 3.5,
            outlier_ratio: 3.0,
            outlier_min_episodes: 5,
            operator_min_episodes: 3,
            others_min_episodes: 3,
            flag_ratios: FlagRatios::default(),
            flag_z: 3.0,
            spread_relative_floor: 0.1,
            spread_floors: SpreadFloors::default(),
            style_ratio: 1.5,
            quality_weights: QualityWeights::default(),
            gate: GateConfig::default(),
        }
    }
}

/// The ratio to the others' reference at which each higher-is-worse quality metric flags an
/// operator (see [`AuditOptions::flag_ratios`]; `docs/audit.md` gives the measurements the
/// defaults come from).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FlagRatios {
    /// Chatter: back-and-forth commands. Clean operators stay within about 1.3× of each other
    /// (2× on the pendulum), a sawing operator is 4.5× or more, so default 2.5.
    pub chatter: f64,
    /// Clip rate. Default 2.
    pub clip_rate: f64,
    /// Idle share. Default 2.
    pub idle_share: f64,
}

impl Default for FlagRatios {
    fn default() -> Self {
        FlagRatios {
            chatter: 2.5,
            clip_rate: 2.0,
            idle_share: 2.0,
        }
    }
}

impl FlagRatios {
    /// The ratio of `metric`; `None` for a metric that is not flagged by a ratio (relative
    /// jerk is scored, never flagged: style shows in it).
    pub fn of(&self, metric: Metric) -> Option<f64> {
        match metric {
            Metric::Chatter => Some(self.chatter),
            Metric::ClipRate => Some(self.clip_rate),
            Metric::IdleShare => Some(self.idle_share),
            Metric::Length
            | Metric::ActionMagnitude
            | Metric::Jerk
            | Metric::RelativeJerk
            | Metric::TimeToSuccess
            | Metric::SuccessRate => None,
        }
    }
}

/// Absolute floors of the spreads, in each metric's unit: the smallest difference that is
/// worth a spread whatever the data say. They also smooth the quality score's ratios (see
/// [`quality_scores`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SpreadFloors {
    /// Episode length, steps. Default 5.
    pub length: f64,
    /// Action magnitude (dimensionless, 1 = at the bound). Default 0.01.
    pub action_magnitude: f64,
    /// Jerk (dimensionless per step²; smooth driving is around 1e-3). Default 1e-4.
    pub jerk: f64,
    /// Relative jerk (jerk per unit of action magnitude; scripted operators drive at about
    /// 0.15–0.25). Default 0.01.
    pub relative_jerk: f64,
    /// Chatter (1 = never alternating; clean driving 1–1.7). Default 0.05.
    pub chatter: f64,
    /// Clip rate, share of commanded steps. Default 0.02.
    pub clip_rate: f64,
    /// Idle share, share of steps. Default 0.02.
    pub idle_share: f64,
    /// Time to success, seconds. Default 0.5.
    pub time_to_success_s: f64,
}

impl Default for SpreadFloors {
    fn default() -> Self {
        SpreadFloors {
            length: 5.0,
            action_magnitude: 0.01,
            jerk: 1e-4,
            relative_jerk: 0.01,
            chatter: 0.05,
            clip_rate: 0.02,
            idle_share: 0.02,
            time_to_success_s: 0.5,
        }
    }
}

/// Weights of the operator quality score's components (any non-negative numbers; a component
/// without data drops out and the others are renormalised).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct QualityWeights {
    /// Success rate. Default 0.35.
    pub success_rate: f64,
    /// Time to success. Default 0.15.
    pub time_to_success: f64,
    /// Smoothness (jerk). Default 0.2.
    pub jerk: f64,
    /// Clip rate. Default 0.15.
    pub clip_rate: f64,
    /// Idle share. Default 0.15.
    pub idle_share: f64,
}

impl Default for QualityWeights {
    fn default() -> Self {
        QualityWeights {
            success_rate: 0.35,
            time_to_success: 0.15,
            jerk: 0.2,
            clip_rate: 0.15,
            idle_share: 0.15,
        }
    }
}

/// A closed interval `[low, high]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Interval {
    /// Lower end.
    pub low: f64,
    /// Upper end.
    pub high: f64,
}

/// The numbers of one episode that the audit aggregates.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeMetrics {
    /// Episode id.
    pub episode_id: String,
    /// Operator id.
    pub operator_id: String,
    /// Operator proficiency label; empty if unknown.
    pub proficiency: String,
    /// Embodiment.
    pub embodiment: String,
    /// Task id.
    pub task_id: String,
    /// Whether the task's success condition was met.
    pub success: bool,
    /// How the episode ended.
    pub outcome: EpisodeOutcome,
    /// Steps.
    pub length: u32,
    /// Mean over steps and bounded dimensions of |a_d| / max(|low_d|, |high_d|), dimensionless
    /// (0 = neutral, 1 = at the bound); `None` when no step has a commanded action of the
    /// episode's kind or no dimension is bounded (discrete actions have no magnitude).
    pub action_magnitude: Option<f64>,
    /// Mean over steps and bounded dimensions of |a_t − 2a_{t−1} + a_{t−2}| / (high_d − low_d),
    /// per control step² (dimensionless); `None` without three consecutive commanded actions.
    /// Discrete actions use the choice index over `n − 1`.
    pub jerk: Option<f64>,
    /// Command chatter: `1 / max(1 − p, 0.01)`, where `p` is the share of windows of three
    /// consecutive non-zero increments of a bounded dimension (`a_{t−2} − a_{t−3}`,
    /// `a_{t−1} − a_{t−2}`, `a_t − a_{t−1}`) whose sign flips twice (up, down, up): the
    /// back-and-forth of tremor or over-correction. Smooth driving is about 1, smooth driving
    /// plus independent noise at most about 1.7 (`p = 10/24`), a command that saws back and
    /// forth on every step up to 100. Held or clipped values (a zero increment) drop out. `None`
    /// for discrete actions and without such a window.
    pub chatter: Option<f64>,
    /// Share of the commanded steps (continuous actions of the space's kind and size) with a
    /// finite value outside the action space's bounds, which the worker clipped: the gate's
    /// `commands_clipped` count, as a share in [0, 1]. `None` without such steps (discrete
    /// actions are never clipped).
    pub clip_rate: Option<f64>,
    /// Share of the steps, in [0, 1], on which the operator commanded no motion: no command had
    /// arrived yet, or every dimension was idle — a rate-like dimension (efforts, end-effector
    /// translation and rotation) within [`IDLE_TOLERANCE`] of its bound from zero, a hold-like
    /// one (joint positions, gripper) within [`IDLE_TOLERANCE`] of its range from the previous
    /// command. Discrete actions have no neutral choice: only steps without a command count.
    /// `None` for an episode without steps.
    pub idle_share: Option<f64>,
    /// Duration, seconds of simulated time (`length / control_rate_hz`); `None` when the rate
    /// is not positive.
    pub duration_s: Option<f64>,
    /// Steps per second of worker wall clock, `(length − 1) / (last − first worker_wall_ns)`,
    /// Hz; `None` for lockstep episodes and episodes shorter than two steps.
    pub achieved_rate_hz: Option<f64>,
    /// Nominal control rate, Hz.
    pub control_rate_hz: f64,
    /// Stepped once per action instead of on the clock.
    pub lockstep: bool,
    /// `worker_received_ns − operator_sent_ns` of every distinct applied action, ns (negative
    /// when the operator's clock runs ahead of the worker's).
    #[serde(skip)]
    pub latencies_ns: Vec<i64>,
    /// What the current gate finds (`code: detail` each, content duplicates included): empty
    /// when it passes, `None` when not known (metrics built without a dataset).
    pub quarantine_reasons: Option<Vec<String>>,
    /// The reasons stored at commit (the `validation` tag; empty when it passed), `None` when
    /// not known.
    #[serde(skip)]
    pub stored_reasons: Option<Vec<String>>,
}

/// The smallest `1 − p` of [`EpisodeMetrics::chatter`]: a command that alternates on every
/// step scores 100, not infinity.
pub const CHATTER_FLOOR: f64 = 0.01;

/// A dimension is idle within this share of its bound (rate-like: from zero) or of its range
/// (hold-like: from the previous command); see [`EpisodeMetrics::idle_share`].
pub const IDLE_TOLERANCE: f64 = 0.01;

/// Per-dimension normalisers of an action space.
#[derive(Debug, Clone, Copy)]
struct Dim {
    /// Divisor of |a| for the magnitude, `max(|low|, |high|)`; `None` if unbounded or zero.
    scale: Option<f64>,
    /// Divisor of |Δ²a| for the jerk, `high − low`; `None` if unbounded or zero.
    range: Option<f64>,
    /// A hold-like dimension (a position target: holding it still is idle) rather than a
    /// rate-like one (an effort or a velocity: zero is idle).
    hold: bool,
}

impl Dim {
    /// Whether `v` commands no motion on this dimension, `previous` being the last command.
    fn idle(&self, v: f64, previous: Option<f64>) -> bool {
        if self.hold {
            let Some(p) = previous else { return false };
            return (v - p).abs() <= self.range.map_or(0.0, |r| IDLE_TOLERANCE * r);
        }
        v.abs() <= self.scale.map_or(0.0, |s| IDLE_TOLERANCE * s)
    }
}

fn dims_of(space: &ActionSpace) -> Vec<Dim> {
    if let ActionKind::Discrete { n } = space.kind {
        let range = (n >= 2).then(|| f64::from(n - 1));
        return vec![Dim {
            scale: None,
            range,
            hold: false,
        }];
    }
    let positive = |v: f64| (v.is_finite() && v > 0.0).then_some(v);
    space
        .low
        .iter()
        .zip(&space.high)
        .enumerate()
        .map(|(d, (&low, &high))| Dim {
            scale: positive(low.abs().max(high.abs())),
            range: positive(high - low),
            // An end-effector delta's seventh value is the gripper's closure, a position.
            hold: match space.kind {
                ActionKind::JointPositions | ActionKind::Gripper => true,
                ActionKind::EndEffectorDelta => d >= 6,
                ActionKind::JointEfforts | ActionKind::Discrete { .. } => false,
            },
        })
        .collect()
}

/// Whether a command is of the space's kind and size, the gate's notion of a commanded step
/// for the clip rate (continuous actions only; values may be non-finite).
fn commanded_continuous(space: &ActionSpace, action: &ActionPayload) -> Option<Vec<f64>> {
    let same_kind = matches!(
        (space.kind, action),
        (ActionKind::JointEfforts, ActionPayload::JointEfforts(_))
            | (ActionKind::JointPositions, ActionPayload::JointPositions(_))
            | (
                ActionKind::EndEffectorDelta,
                ActionPayload::EndEffectorDelta { .. }
            )
            | (ActionKind::Gripper, ActionPayload::Gripper(_))
    );
    let values = action.values();
    (same_kind && values.len() == space.low.len() && space.low.len() == space.high.len())
        .then_some(values)
}

/// The commanded action as one value per dimension of `space`, or `None` when its kind or size
/// does not match the space (the worker would have refused it; nothing to measure).
fn action_values(space: &ActionSpace, action: &ActionPayload) -> Option<Vec<f64>> {
    let values = match (space.kind, action) {
        (ActionKind::Discrete { .. }, ActionPayload::Discrete(v)) => {
            return Some(vec![f64::from(*v)]);
        }
        (ActionKind::JointEfforts, ActionPayload::JointEfforts(_))
        | (ActionKind::JointPositions, ActionPayload::JointPositions(_))
        | (ActionKind::EndEffectorDelta, ActionPayload::EndEffectorDelta { .. })
        | (ActionKind::Gripper, ActionPayload::Gripper(_)) => action.values(),
        _ => return None,
    };
    (values.len() == space.low.len() && values.iter().all(|v| v.is_finite())).then_some(values)
}

/// Running mean.
#[derive(Debug, Default, Clone, Copy)]
struct Mean {
    sum: f64,
    n: u64,
}

impl Mean {
    fn add(&mut self, v: f64) {
        self.sum += v;
        self.n += 1;
    }

    fn get(self) -> Option<f64> {
        // Counts stay far below 2^53.
        #[allow(clippy::cast_precision_loss)]
        (self.n > 0).then(|| self.sum / self.n as f64)
    }
}

impl EpisodeMetrics {
    /// Measures one episode. Never fails: malformed or missing values only make a metric
    /// `None`.
    pub fn from_record(record: &EpisodeRecord) -> EpisodeMetrics {
        let meta = &record.meta;
        let dims = dims_of(&meta.action_space);
        let mut magnitude = Mean::default();
        let mut jerk = Mean::default();
        let discrete = matches!(meta.action_space.kind, ActionKind::Discrete { .. });
        // Chatter windows seen and those whose increments alternate.
        let (mut windows, mut alternating) = (0u64, 0u64);
        // The last three consecutive commanded actions, oldest first.
        let mut history: Vec<Vec<f64>> = Vec::with_capacity(4);
        let mut latencies = Vec::new();
        let mut last_action_times = None;
        let (mut commanded, mut clipped, mut idle) = (0u64, 0u64, 0u64);
        // The previous commanded action's values, for hold-like idle dimensions.
        let mut previous: Option<Vec<f64>> = None;
        for step in &record.steps {
            let space = &meta.action_space;
            let Some(action) = &step.action_commanded else {
                // Nothing arrived yet: the worker holds the neutral action.
                idle += 1;
                history.clear();
                continue;
            };
            if let Some(raw) = commanded_continuous(space, action) {
                commanded += 1;
                let outside = raw
                    .iter()
                    .zip(space.low.iter().zip(&space.high))
                    .any(|(&v, (&low, &high))| v.is_finite() && !(low..=high).contains(&v));
                clipped += u64::from(outside);
            }
            let values = action_values(space, action);
            let Some(values) = values else {
                history.clear();
                previous = None;
                continue;
            };
            if !matches!(space.kind, ActionKind::Discrete { .. })
                && dims
                    .iter()
                    .enumerate()
                    .all(|(d, dim)| dim.idle(values[d], previous.as_ref().map(|p| p[d])))
            {
                idle += 1;
            }
            previous = Some(values.clone());
            for (dim, v) in dims.iter().zip(&values) {
                if let Some(scale) = dim.scale {
                    magnitude.add(v.abs() / scale);
                }
            }
            let h = history.len();
            if h >= 2 {
                for (d, dim) in dims.iter().enumerate() {
                    if let Some(range) = dim.range {
                        let second = values[d] - 2.0 * history[h - 1][d] + history[h - 2][d];
                        jerk.add(second.abs() / range);
                    }
                }
            }
            if h == 3 {
                if !discrete {
                    for (d, dim) in dims.iter().enumerate() {
                        if dim.range.is_none() {
                            continue;
                        }
                        let u = history[1][d] - history[0][d];
                        let v = history[2][d] - history[1][d];
                        let w = values[d] - history[2][d];
                        // Exact zeros: a held or clipped value is no increment.
                        #[allow(clippy::float_cmp)]
                        if u != 0.0 && v != 0.0 && w != 0.0 {
                            windows += 1;
                            alternating += u64::from(u * v < 0.0 && v * w < 0.0);
                        }
                    }
                }
                history.remove(0);
            }
            history.push(values);

            let times = &step.times;
            if let (Some(sent), Some(received)) = (times.operator_sent_ns, times.worker_received_ns)
            {
                let key = (step.action_seq, sent, received);
                if last_action_times != Some(key) {
                    last_action_times = Some(key);
                    let latency = i128::from(received) - i128::from(sent);
                    latencies.push(i64::try_from(latency).unwrap_or(if latency < 0 {
                        i64::MIN
                    } else {
                        i64::MAX
                    }));
                }
            }
        }
        let achieved_rate_hz = match (record.steps.first(), record.steps.last()) {
            (Some(first), Some(last)) if !meta.lockstep && record.steps.len() >= 2 => {
                let span_ns = last
                    .times
                    .worker_wall_ns
                    .saturating_sub(first.times.worker_wall_ns);
                // Display statistics; nanosecond spans and step counts are far below 2^53.
                #[allow(clippy::cast_precision_loss)]
                (span_ns > 0).then(|| (record.steps.len() - 1) as f64 / (span_ns as f64 * 1e-9))
            }
            _ => None,
        };
        EpisodeMetrics {
            episode_id: meta.episode_id.clone(),
            operator_id: meta.operator_id.clone(),
            proficiency: meta.proficiency.clone(),
            embodiment: meta.embodiment.clone(),
            task_id: meta.task_id.clone(),
            success: meta.success,
            outcome: meta.outcome,
            length: meta.length,
            action_magnitude: magnitude.get(),
            jerk: jerk.get(),
            chatter: (windows > 0)
                .then(|| 1.0 / (1.0 - share(alternating, windows)).max(CHATTER_FLOOR)),
            clip_rate: (commanded > 0).then(|| share(clipped, commanded)),
            idle_share: (!record.steps.is_empty()).then(|| share(idle, record.steps.len() as u64)),
            duration_s: (meta.control_rate_hz.is_finite() && meta.control_rate_hz > 0.0)
                .then(|| f64::from(meta.length) / meta.control_rate_hz),
            achieved_rate_hz,
            control_rate_hz: meta.control_rate_hz,
            lockstep: meta.lockstep,
            latencies_ns: latencies,
            quarantine_reasons: None,
            stored_reasons: None,
        }
    }
}

/// One row of the per-operator table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OperatorRow {
    /// Operator id.
    pub operator_id: String,
    /// Proficiency labels seen on the operator's episodes (normally one), `,`-joined.
    pub proficiency: String,
    /// Episodes.
    pub episodes: u64,
    /// Successful episodes.
    pub successes: u64,
    /// `successes / episodes`.
    pub success_rate: Option<f64>,
    /// Wilson 95 % interval of the success rate.
    pub success_interval: Option<Interval>,
    /// Mean episode length, steps.
    pub length_mean: Option<f64>,
    /// Sample standard deviation of the episode length, steps (`None` below two episodes).
    pub length_std: Option<f64>,
    /// Mean over episodes of [`EpisodeMetrics::action_magnitude`] (dimensionless).
    pub action_magnitude: Option<f64>,
    /// Mean over episodes of [`EpisodeMetrics::jerk`] (dimensionless, per step²).
    pub jerk: Option<f64>,
    /// Mean over episodes of [`EpisodeMetrics::clip_rate`], in [0, 1].
    pub clip_rate: Option<f64>,
    /// Mean over episodes of [`EpisodeMetrics::idle_share`], in [0, 1].
    pub idle_share: Option<f64>,
    /// Quality score, 0–100 (50 = on par with the other operators of the same tasks); `None`
    /// when the operator never shared a task × embodiment with another operator. See
    /// [`quality_scores`].
    pub quality_score: Option<f64>,
    /// The score's components, each 0–100.
    pub quality_components: QualityComponents,
    /// Mean achieved control rate of the non-lockstep episodes, Hz.
    pub achieved_rate_hz: Option<f64>,
    /// Mean nominal control rate of those same episodes, Hz.
    pub nominal_rate_hz: Option<f64>,
    /// Episodes run in lockstep (no achieved rate).
    pub lockstep_episodes: u64,
    /// Median operator → worker latency over all distinct actions, ms.
    pub latency_p50_ms: Option<f64>,
    /// 99th percentile of that latency, ms.
    pub latency_p99_ms: Option<f64>,
    /// Distinct actions the latency figures come from.
    pub latency_samples: u64,
    /// Embodiments the operator collected on.
    pub embodiments: Vec<String>,
    /// Tasks the operator collected.
    pub tasks: Vec<String>,
}

/// One row of the per task × embodiment table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroupRow {
    /// Task id.
    pub task_id: String,
    /// Embodiment.
    pub embodiment: String,
    /// Episodes.
    pub episodes: u64,
    /// Successful episodes.
    pub successes: u64,
    /// `successes / episodes`.
    pub success_rate: Option<f64>,
    /// Wilson 95 % interval of the success rate.
    pub success_interval: Option<Interval>,
    /// Episodes per operator.
    pub per_operator: BTreeMap<String, u64>,
    /// The operator with the most episodes (the first by id on a tie).
    pub top_operator: String,
    /// That operator's share of the episodes, in [0, 1].
    pub top_share: f64,
}

/// Why a task × embodiment is flagged for style bias.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BiasKind {
    /// Only one operator contributed.
    SingleOperator,
    /// One operator's share is above the threshold.
    ShareExceeded,
}

/// A style-bias flag.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BiasFlag {
    /// Task id.
    pub task_id: String,
    /// Embodiment.
    pub embodiment: String,
    /// Why.
    pub kind: BiasKind,
    /// The dominating operator.
    pub operator_id: String,
    /// Their share of the episodes, in [0, 1].
    pub share: f64,
    /// The share allowed here, in (0, 1].
    pub threshold: f64,
    /// Episodes of the task × embodiment.
    pub episodes: u64,
}

/// A number the audit compares: per episode (all but [`Metric::SuccessRate`]) or per set of
/// episodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    /// Episode length, steps (episode outliers only).
    Length,
    /// [`EpisodeMetrics::action_magnitude`] (style).
    ActionMagnitude,
    /// [`EpisodeMetrics::jerk`] (descriptive: an aggressive operator's commands change harder,
    /// and so have more jerk, without being any less smooth).
    Jerk,
    /// [`EpisodeMetrics::jerk`] per unit of [`EpisodeMetrics::action_magnitude`]: how rough the
    /// commands are for how hard they are (quality, higher is worse: the quality score's
    /// smoothness, never a flag). Jerk alone grows with style (on the arms an aggressive
    /// scripted operator has about 3× a gentle one's jerk at about the same relative jerk), and
    /// style still shows in relative jerk where good driving is bang-bang (an aggressive
    /// pendulum swing-up reaches 4.4× a gentle and a nominal one's); noise and tremor raise
    /// both.
    RelativeJerk,
    /// [`EpisodeMetrics::chatter`] (quality, higher is worse): commands sawing back and forth,
    /// which style does not produce.
    Chatter,
    /// [`EpisodeMetrics::clip_rate`] (quality, higher is worse).
    ClipRate,
    /// [`EpisodeMetrics::idle_share`] (quality, higher is worse).
    IdleShare,
    /// [`EpisodeMetrics::duration_s`] of the successful episodes (success not contradicted by
    /// the gate), seconds (style: speed; a component of the quality score).
    TimeToSuccess,
    /// Share of successful episodes (quality, lower is worse); episodes whose success the
    /// current gate contradicts (`success_contradicted`) are left out.
    SuccessRate,
}

/// What a metric says about an operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MetricRole {
    /// A defect when far worse than the other operators: can raise an [`OperatorFlag`].
    Quality,
    /// A way of driving, neither right nor wrong: part of a [`StyleProfile`], never a flag.
    Style,
    /// Only describes episodes (length: the episode outliers).
    Descriptive,
}

impl Metric {
    /// Every metric, in table order.
    pub const ALL: [Metric; 9] = [
        Metric::Length,
        Metric::ActionMagnitude,
        Metric::Jerk,
        Metric::RelativeJerk,
        Metric::Chatter,
        Metric::ClipRate,
        Metric::IdleShare,
        Metric::TimeToSuccess,
        Metric::SuccessRate,
    ];

    /// The metrics episode outliers are looked for in: what can make one episode unusable
    /// (style metrics are left to the operator's style profile).
    pub const OUTLIER: [Metric; 4] = [
        Metric::Length,
        Metric::RelativeJerk,
        Metric::ClipRate,
        Metric::IdleShare,
    ];

    /// The quality metrics operators are flagged on.
    pub const QUALITY: [Metric; 4] = [
        Metric::Chatter,
        Metric::ClipRate,
        Metric::IdleShare,
        Metric::SuccessRate,
    ];

    /// The style metrics of a [`StyleProfile`].
    pub const STYLE: [Metric; 2] = [Metric::ActionMagnitude, Metric::TimeToSuccess];

    /// Name as printed (and in JSON).
    pub fn name(self) -> &'static str {
        match self {
            Metric::Length => "length",
            Metric::ActionMagnitude => "action_magnitude",
            Metric::Jerk => "jerk",
            Metric::RelativeJerk => "relative_jerk",
            Metric::Chatter => "chatter",
            Metric::ClipRate => "clip_rate",
            Metric::IdleShare => "idle_share",
            Metric::TimeToSuccess => "time_to_success",
            Metric::SuccessRate => "success_rate",
        }
    }

    /// Quality, style or descriptive.
    pub fn role(self) -> MetricRole {
        match self {
            Metric::RelativeJerk
            | Metric::Chatter
            | Metric::ClipRate
            | Metric::IdleShare
            | Metric::SuccessRate => MetricRole::Quality,
            Metric::ActionMagnitude | Metric::TimeToSuccess => MetricRole::Style,
            Metric::Length | Metric::Jerk => MetricRole::Descriptive,
        }
    }

    /// The metric's value for an episode (success rate: 1 for a success, 0 otherwise).
    pub fn of(self, e: &EpisodeMetrics) -> Option<f64> {
        match self {
            Metric::Length => Some(f64::from(e.length)),
            Metric::ActionMagnitude => e.action_magnitude,
            Metric::Jerk => e.jerk,
            Metric::RelativeJerk => match (e.jerk, e.action_magnitude) {
                (Some(j), Some(m)) if m > 1e-9 => Some(j / m),
                _ => None,
            },
            Metric::Chatter => e.chatter,
            Metric::ClipRate => e.clip_rate,
            Metric::IdleShare => e.idle_share,
            Metric::TimeToSuccess => e.duration_s.filter(|_| e.success && success_trusted(e)),
            Metric::SuccessRate => success_trusted(e).then_some(if e.success { 1.0 } else { 0.0 }),
        }
    }

    /// The metric's absolute spread floor (success rate has none: it is judged by intervals).
    pub fn floor(self, floors: &SpreadFloors) -> f64 {
        match self {
            Metric::Length => floors.length,
            Metric::ActionMagnitude => floors.action_magnitude,
            Metric::Jerk => floors.jerk,
            Metric::RelativeJerk => floors.relative_jerk,
            Metric::Chatter => floors.chatter,
            Metric::ClipRate => floors.clip_rate,
            Metric::IdleShare => floors.idle_share,
            Metric::TimeToSuccess => floors.time_to_success_s,
            Metric::SuccessRate => 0.0,
        }
    }

    /// Digits after the decimal point in text output.
    pub(crate) fn decimals(self) -> usize {
        match self {
            Metric::Length => 0,
            Metric::TimeToSuccess => 2,
            Metric::ActionMagnitude
            | Metric::RelativeJerk
            | Metric::ClipRate
            | Metric::IdleShare => 3,
            Metric::Chatter => 2,
            Metric::SuccessRate => 2,
            Metric::Jerk => 5,
        }
    }
}

/// Whether an episode's success tag can be believed: the current gate (when known) does not
/// find it `success_contradicted` by the outcome or the recorded state.
fn success_trusted(e: &EpisodeMetrics) -> bool {
    !e.quarantine_reasons.as_ref().is_some_and(|reasons| {
        crate::validate::defect_codes(reasons)
            .contains(&crate::validate::Defect::SuccessContradicted.code())
    })
}

/// An outlier episode: far from its task × embodiment's median both in spreads and as a ratio.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outlier {
    /// Episode id.
    pub episode_id: String,
    /// Operator id.
    pub operator_id: String,
    /// Task id.
    pub task_id: String,
    /// Embodiment.
    pub embodiment: String,
    /// Which metric.
    pub metric: Metric,
    /// The episode's value.
    pub value: f64,
    /// Median of the metric over the task × embodiment.
    pub median: f64,
    /// The floored spread `z` is measured in ([`floored_spread`]).
    pub spread: f64,
    /// `value / median`; `None` when the median is 0.
    pub ratio: Option<f64>,
    /// Floored z-score `(value − median) / spread`.
    pub z: f64,
}

/// Progress of one plan line.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanProgress {
    /// The line (in JSON: its task, embodiment, target, `min_operators` and `max_share`).
    #[serde(serialize_with = "plan_line_json")]
    pub line: PlanRow,
    /// Episodes that count towards the target (per the plan's count mode).
    pub counted: u64,
    /// Successful non-aborted episodes.
    pub successful: u64,
    /// Non-aborted episodes, successful or not.
    pub committed: u64,
    /// Distinct operators among the counted episodes.
    pub operators: u64,
    /// Largest share of one operator among the counted episodes, in [0, 1].
    pub top_share: f64,
    /// Target reached and enough distinct operators.
    pub complete: bool,
}

/// What a report says of a plan line: the fields the audit measures against.
fn plan_line_json<S: serde::Serializer>(line: &PlanRow, s: S) -> Result<S::Ok, S::Error> {
    #[derive(Serialize)]
    struct Line<'a> {
        task_id: &'a str,
        embodiment: &'a str,
        target: u32,
        min_operators: u32,
        max_share: f64,
    }
    Line {
        task_id: &line.task_id,
        embodiment: &line.embodiment,
        target: line.target,
        min_operators: line.min_operators,
        max_share: line.max_share,
    }
    .serialize(s)
}

/// The plan section of a report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanReport {
    /// What counts towards targets.
    pub count: PlanCount,
    /// One entry per plan line, in plan order.
    pub lines: Vec<PlanProgress>,
    /// Task × embodiment pairs in the dataset that no plan line names.
    pub unplanned: Vec<(String, String)>,
}

/// A quarantined episode and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct QuarantinedEpisode {
    /// Episode id.
    pub episode_id: String,
    /// Operator id.
    pub operator_id: String,
    /// Reasons.
    pub reasons: Vec<String>,
}

/// The validation section of a report: the current gate's verdicts (re-run by the audit), and
/// the verdicts stored at commit beside them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ValidationSummary {
    /// Whether any episode carries validation results; when false the other fields are empty.
    pub available: bool,
    /// Version of the gate that made the current verdicts.
    pub gate_version: u32,
    /// Episodes the current gate passes.
    pub passed: u64,
    /// Failing episodes per reason.
    pub reasons: BTreeMap<String, u64>,
    /// Every episode the current gate fails.
    pub quarantined: Vec<QuarantinedEpisode>,
    /// Episodes stored as passed at commit.
    pub stored_passed: u64,
    /// Episodes stored as quarantined at commit.
    pub stored_quarantined: u64,
    /// Episodes whose stored verdict differs from the current one (other defect codes, or pass
    /// against fail).
    pub judged_differently: Vec<String>,
}

/// An episode the audit could not read (listed, not fatal: the audit covers the rest).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct UnreadableEpisode {
    /// Episode id.
    pub episode_id: String,
    /// The error.
    pub error: String,
}

/// Everything `corral dataset audit` reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AuditReport {
    /// Dataset audited (as given).
    pub dataset: String,
    /// Episodes audited.
    pub episodes: u64,
    /// Steps over those episodes.
    pub steps: u64,
    /// Thresholds used.
    pub options: AuditOptions,
    /// Per operator, by id.
    pub operators: Vec<OperatorRow>,
    /// Per task × embodiment, by task then embodiment.
    pub groups: Vec<GroupRow>,
    /// Style-bias flags, in group order.
    pub bias_flags: Vec<BiasFlag>,
    /// Outlier episodes, largest |z| first.
    pub outliers: Vec<Outlier>,
    /// Quality flags: operators far worse than the other operators of the same task ×
    /// embodiment, by operator, task, embodiment and metric.
    pub operator_flags: Vec<OperatorFlag>,
    /// How each operator drives relative to the others of each task × embodiment it shares
    /// with them (never a flag), by operator, task and embodiment.
    pub style_profiles: Vec<StyleProfile>,
    /// Plan completion, when a plan was given.
    pub plan: Option<PlanReport>,
    /// Validation and quarantine.
    pub validation: ValidationSummary,
    /// Episodes listed by the dataset that could not be read.
    pub unreadable: Vec<UnreadableEpisode>,
    /// Augmented episodes (`corral dataset augment`, [`crate::augment::is_augmented`]) in the
    /// dataset: listed, and left out of every figure above (nobody collected them).
    pub augmented: Vec<String>,
    /// The per-episode numbers everything above comes from (the HTML plots use them; left out of
    /// the JSON to keep it small).
    #[serde(skip)]
    pub episode_metrics: Vec<EpisodeMetrics>,
}

/// Wilson score interval (95 %) for `successes` out of `n`; `None` when `n` is 0.
pub fn wilson_interval(successes: u64, n: u64) -> Option<Interval> {
    if n == 0 {
        return None;
    }
    // Counts stay far below 2^53.
    #[allow(clippy::cast_precision_loss)]
    let (k, n) = (successes.min(n) as f64, n as f64);
    let p = k / n;
    let z2 = Z95 * Z95;
    let denominator = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denominator;
    let half = Z95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denominator;
    Some(Interval {
        low: (centre - half).max(0.0),
        high: (centre + half).min(1.0),
    })
}

/// Robust z-scores: `0.6745 (x − median) / MAD`; when the MAD is zero, `(x − median) / (1.253314
/// × mean absolute deviation)`; all zeros when every value is the same. Same length as `values`.
pub fn robust_z_scores(values: &[f64]) -> Vec<f64> {
    let Some(centre) = median(values) else {
        return Vec::new();
    };
    let deviations: Vec<f64> = values.iter().map(|v| (v - centre).abs()).collect();
    let mad = median(&deviations).unwrap_or(0.0);
    if mad > 0.0 {
        return values.iter().map(|v| MAD_Z * (v - centre) / mad).collect();
    }
    let mut mean_ad = Mean::default();
    deviations.iter().for_each(|&d| mean_ad.add(d));
    match mean_ad.get() {
        Some(m) if m > 0.0 => values
            .iter()
            .map(|v| (v - centre) / (MEAN_AD_Z * m))
            .collect(),
        _ => vec![0.0; values.len()],
    }
}

/// The spread that z-scores and standardized differences are measured in: `max(1.4826 · MAD of
/// values, relative_floor · |reference|, absolute_floor)`, so that near-identical values (or
/// duplicates) cannot shrink it towards zero. `1.4826 · MAD` estimates the standard deviation of
/// normal data.
pub fn floored_spread(
    values: &[f64],
    reference: f64,
    relative_floor: f64,
    absolute_floor: f64,
) -> f64 {
    let mad = median(values)
        .map(|centre| {
            let deviations: Vec<f64> = values.iter().map(|v| (v - centre).abs()).collect();
            median(&deviations).unwrap_or(0.0)
        })
        .unwrap_or(0.0);
    (mad / MAD_Z)
        .max(relative_floor * reference.abs())
        .max(absolute_floor)
}

fn mean_std(values: &[f64]) -> (Option<f64>, Option<f64>) {
    let mut mean = Mean::default();
    values.iter().for_each(|&v| mean.add(v));
    let Some(m) = mean.get() else {
        return (None, None);
    };
    if values.len() < 2 {
        return (Some(m), None);
    }
    let squares: f64 = values.iter().map(|v| (v - m) * (v - m)).sum();
    // Counts stay far below 2^53.
    #[allow(clippy::cast_precision_loss)]
    let std = (squares / (values.len() - 1) as f64).sqrt();
    (Some(m), Some(std))
}

fn mean_of(values: impl Iterator<Item = f64>) -> Option<f64> {
    let mut mean = Mean::default();
    values.for_each(|v| mean.add(v));
    mean.get()
}

fn share(part: u64, whole: u64) -> f64 {
    // Counts stay far below 2^53.
    #[allow(clippy::cast_precision_loss)]
    if whole == 0 {
        0.0
    } else {
        part as f64 / whole as f64
    }
}

fn rate(successes: u64, n: u64) -> Option<f64> {
    (n > 0).then(|| share(successes, n))
}

/// The operator with the most episodes (first by id on a tie) and their count.
fn top(per_operator: &BTreeMap<String, u64>) -> (String, u64) {
    per_operator
        .iter()
        .fold((String::new(), 0), |(best, most), (op, &n)| {
            if n > most {
                (op.clone(), n)
            } else {
                (best, most)
            }
        })
}

fn operator_row(operator_id: &str, episodes: &[&EpisodeMetrics]) -> OperatorRow {
    let n = episodes.len() as u64;
    let successes = episodes.iter().filter(|e| e.success).count() as u64;
    let lengths: Vec<f64> = episodes.iter().map(|e| f64::from(e.length)).collect();
    let (length_mean, length_std) = mean_std(&lengths);
    let clocked: Vec<&&EpisodeMetrics> = episodes
        .iter()
        .filter(|e| e.achieved_rate_hz.is_some())
        .collect();
    let mut latencies: Vec<f64> = episodes
        .iter()
        .flat_map(|e| e.latencies_ns.iter())
        // Display statistics: ns → ms.
        .map(|&ns| {
            #[allow(clippy::cast_precision_loss)]
            let ms = ns as f64 / 1e6;
            ms
        })
        .collect();
    latencies.sort_by(f64::total_cmp);
    let labels: BTreeSet<&str> = episodes
        .iter()
        .map(|e| e.proficiency.as_str())
        .filter(|p| !p.is_empty())
        .collect();
    OperatorRow {
        operator_id: operator_id.to_owned(),
        proficiency: labels.into_iter().collect::<Vec<_>>().join(","),
        episodes: n,
        successes,
        success_rate: rate(successes, n),
        success_interval: wilson_interval(successes, n),
        length_mean,
        length_std,
        action_magnitude: mean_of(episodes.iter().filter_map(|e| e.action_magnitude)),
        jerk: mean_of(episodes.iter().filter_map(|e| e.jerk)),
        clip_rate: mean_of(episodes.iter().filter_map(|e| e.clip_rate)),
        idle_share: mean_of(episodes.iter().filter_map(|e| e.idle_share)),
        quality_score: None,
        quality_components: QualityComponents::default(),
        achieved_rate_hz: mean_of(clocked.iter().filter_map(|e| e.achieved_rate_hz)),
        nominal_rate_hz: mean_of(clocked.iter().map(|e| e.control_rate_hz)),
        lockstep_episodes: episodes.iter().filter(|e| e.lockstep).count() as u64,
        latency_p50_ms: quantile_sorted(&latencies, 0.5),
        latency_p99_ms: quantile_sorted(&latencies, 0.99),
        latency_samples: latencies.len() as u64,
        embodiments: episodes
            .iter()
            .map(|e| e.embodiment.clone())
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect(),
        tasks: episodes
            .iter()
            .map(|e| e.task_id.clone())
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect(),
    }
}

fn counts_for_plan(e: &EpisodeMetrics, count: PlanCount) -> bool {
    e.outcome != EpisodeOutcome::Aborted && (count == PlanCount::Committed || e.success)
}

/// Audits measured episodes. Pure: the same input gives the same report.
pub fn audit(
    dataset: &str,
    episodes: Vec<EpisodeMetrics>,
    options: &AuditOptions,
    plan: Option<&Plan>,
) -> AuditReport {
    let mut by_operator: BTreeMap<&str, Vec<&EpisodeMetrics>> = BTreeMap::new();
    let mut by_group: BTreeMap<(&str, &str), Vec<&EpisodeMetrics>> = BTreeMap::new();
    for e in &episodes {
        by_operator.entry(&e.operator_id).or_default().push(e);
        by_group
            .entry((&e.task_id, &e.embodiment))
            .or_default()
            .push(e);
    }
    let operators: Vec<OperatorRow> = by_operator
        .iter()
        .map(|(op, list)| operator_row(op, list))
        .collect();

    let plan_share = |task: &str, embodiment: &str| {
        plan.and_then(|p| {
            p.rows
                .iter()
                .find(|l| l.task_id == task && l.embodiment == embodiment)
                .map(|l| l.max_share)
        })
    };
    let mut groups = Vec::new();
    let mut bias_flags = Vec::new();
    let mut outliers = Vec::new();
    for (&(task, embodiment), list) in &by_group {
        let n = list.len() as u64;
        let successes = list.iter().filter(|e| e.success).count() as u64;
        let mut per_operator: BTreeMap<String, u64> = BTreeMap::new();
        for e in list {
            *per_operator.entry(e.operator_id.clone()).or_default() += 1;
        }
        let (top_operator, most) = top(&per_operator);
        let top_share = share(most, n);
        let threshold = plan_share(task, embodiment).unwrap_or(options.max_share);
        let kind = if per_operator.len() == 1 {
            Some(BiasKind::SingleOperator)
        } else if top_share > threshold {
            Some(BiasKind::ShareExceeded)
        } else {
            None
        };
        if let Some(kind) = kind {
            bias_flags.push(BiasFlag {
                task_id: task.to_owned(),
                embodiment: embodiment.to_owned(),
                kind,
                operator_id: top_operator.clone(),
                share: top_share,
                threshold,
                episodes: n,
            });
        }
        for metric in Metric::OUTLIER {
            let valued: Vec<(&EpisodeMetrics, f64)> = list
                .iter()
                .filter(|e| judged::is_judged(e))
                .filter_map(|e| Some((*e, metric.of(e)?)))
                .collect();
            if valued.len() < options.outlier_min_episodes.max(1) {
                continue;
            }
            let values: Vec<f64> = valued.iter().map(|(_, v)| *v).collect();
            let centre = median(&values).unwrap_or(0.0);
            let spread = floored_spread(
                &values,
                centre,
                options.spread_relative_floor,
                metric.floor(&options.spread_floors),
            );
            for (e, value) in &valued {
                let z = if spread > 0.0 {
                    (value - centre) / spread
                } else {
                    0.0
                };
                let ratio = (centre > 0.0).then(|| value / centre);
                let far = match ratio {
                    Some(r) => r >= options.outlier_ratio || r * options.outlier_ratio <= 1.0,
                    None => *value > 0.0,
                };
                if z.abs() > options.outlier_z && far {
                    outliers.push(Outlier {
                        episode_id: e.episode_id.clone(),
                        operator_id: e.operator_id.clone(),
                        task_id: task.to_owned(),
                        embodiment: embodiment.to_owned(),
                        metric,
                        value: *value,
                        median: centre,
                        spread,
                        ratio,
                        z,
                    });
                }
            }
        }
        groups.push(GroupRow {
            task_id: task.to_owned(),
            embodiment: embodiment.to_owned(),
            episodes: n,
            successes,
            success_rate: rate(successes, n),
            success_interval: wilson_interval(successes, n),
            per_operator,
            top_operator,
            top_share,
        });
    }
    outliers.sort_by(|a, b| {
        b.z.abs()
            .total_cmp(&a.z.abs())
            .then_with(|| a.episode_id.cmp(&b.episode_id))
    });

    let judgement = judged::judge(&episodes, options);
    let mut operators = operators;
    for row in &mut operators {
        if let Some(q) = judgement.quality.get(&row.operator_id) {
            row.quality_score = q.score;
            row.quality_components = q.components;
        }
    }

    let plan = plan.map(|p| plan_report(p, &by_group));
    let validation = validation_summary(&episodes);
    AuditReport {
        dataset: dataset.to_owned(),
        episodes: episodes.len() as u64,
        steps: episodes.iter().map(|e| u64::from(e.length)).sum(),
        options: options.clone(),
        operators,
        groups,
        bias_flags,
        outliers,
        operator_flags: judgement.flags,
        style_profiles: judgement.styles,
        plan,
        validation,
        unreadable: Vec::new(),
        augmented: Vec::new(),
        episode_metrics: episodes,
    }
}

fn plan_report(plan: &Plan, by_group: &BTreeMap<(&str, &str), Vec<&EpisodeMetrics>>) -> PlanReport {
    let lines = plan
        .rows
        .iter()
        .map(|line| {
            let list = by_group
                .get(&(line.task_id.as_str(), line.embodiment.as_str()))
                .map_or(&[][..], Vec::as_slice);
            let counted: Vec<&&EpisodeMetrics> = list
                .iter()
                .filter(|e| counts_for_plan(e, plan.count))
                .collect();
            let mut per_operator: BTreeMap<String, u64> = BTreeMap::new();
            for e in &counted {
                *per_operator.entry(e.operator_id.clone()).or_default() += 1;
            }
            let n = counted.len() as u64;
            let operators = per_operator.len() as u64;
            PlanProgress {
                line: line.clone(),
                counted: n,
                successful: list
                    .iter()
                    .filter(|e| counts_for_plan(e, PlanCount::Successes))
                    .count() as u64,
                committed: list
                    .iter()
                    .filter(|e| counts_for_plan(e, PlanCount::Committed))
                    .count() as u64,
                operators,
                top_share: share(top(&per_operator).1, n),
                complete: n >= u64::from(line.target) && operators >= u64::from(line.min_operators),
            }
        })
        .collect();
    let unplanned = by_group
        .keys()
        .filter(|(task, embodiment)| {
            !plan
                .rows
                .iter()
                .any(|l| l.task_id == *task && l.embodiment == *embodiment)
        })
        .map(|(t, e)| ((*t).to_owned(), (*e).to_owned()))
        .collect();
    PlanReport {
        count: plan.count,
        lines,
        unplanned,
    }
}

fn validation_summary(episodes: &[EpisodeMetrics]) -> ValidationSummary {
    let mut summary = ValidationSummary {
        available: false,
        gate_version: crate::verdicts::GATE_VERSION,
        passed: 0,
        reasons: BTreeMap::new(),
        quarantined: Vec::new(),
        stored_passed: 0,
        stored_quarantined: 0,
        judged_differently: Vec::new(),
    };
    for e in episodes {
        let Some(reasons) = &e.quarantine_reasons else {
            continue;
        };
        summary.available = true;
        if let Some(stored) = &e.stored_reasons {
            if stored.is_empty() {
                summary.stored_passed += 1;
            } else {
                summary.stored_quarantined += 1;
            }
            if crate::validate::defect_codes(stored) != crate::validate::defect_codes(reasons) {
                summary.judged_differently.push(e.episode_id.clone());
            }
        }
        if reasons.is_empty() {
            summary.passed += 1;
            continue;
        }
        for r in reasons {
            *summary.reasons.entry(r.clone()).or_default() += 1;
        }
        summary.quarantined.push(QuarantinedEpisode {
            episode_id: e.episode_id.clone(),
            operator_id: e.operator_id.clone(),
            reasons: reasons.clone(),
        });
    }
    summary
}

/// Opens the dataset at `path`, measures every episode and audits them. `progress` is called
/// with (episodes done, episodes in total) after each episode. An episode that cannot be read is
/// listed in [`AuditReport::unreadable`] and left out of the numbers; only failing to open the
/// dataset is an error.
pub fn audit_dir(
    path: &Path,
    options: &AuditOptions,
    plan: Option<&Plan>,
    mut progress: impl FnMut(u64, u64),
) -> Result<AuditReport, DatasetError> {
    let reader = DatasetReader::open(path)?;
    let entries = reader.entries();
    let total = entries.len() as u64;
    let mut metrics = Vec::with_capacity(entries.len());
    let mut unreadable = Vec::new();
    let mut augmented = Vec::new();
    let mut duplicates = Duplicates::default();
    for (done, entry) in entries.iter().enumerate() {
        let id = &entry.meta.episode_id;
        if crate::augment::is_augmented(entry) {
            augmented.push(id.clone());
            progress(done as u64 + 1, total);
            continue;
        }
        match reader.read_episode(id) {
            Ok(record) => {
                let mut m = EpisodeMetrics::from_record(&record);
                let gate = crate::verdicts::judge_episode(
                    &record,
                    reader.raw_tags(id),
                    reader.joint_limits(&record.meta),
                    &options.gate,
                    &mut duplicates,
                );
                m.quarantine_reasons = Some(gate.reasons());
                m.stored_reasons = Some(entry.validation.reasons().to_vec());
                metrics.push(m);
            }
            Err(e) => unreadable.push(UnreadableEpisode {
                episode_id: id.clone(),
                error: e.to_string(),
            }),
        }
        progress(done as u64 + 1, total);
    }
    let mut report = audit(&path.display().to_string(), metrics, options, plan);
    report.unreadable = unreadable;
    report.augmented = augmented;
    Ok(report)
}

// ---------------------------------------------------------------------------------------------
// Text output.

/// `0.123` with `decimals` digits, or `n/a`.
fn num(v: Option<f64>, decimals: usize) -> String {
    v.filter(|v| v.is_finite())
        .map_or_else(|| "n/a".to_owned(), |v| format!("{v:.decimals$}"))
}

fn percent(v: f64) -> String {
    format!("{:.0} %", v * 100.0)
}

/// `80 % [49–94]`, or `n/a`.
pub(crate) fn rate_with_interval(rate: Option<f64>, interval: Option<Interval>) -> String {
    match (rate, interval) {
        (Some(r), Some(i)) => format!(
            "{:.0} % [{:.0}–{:.0}]",
            r * 100.0,
            i.low * 100.0,
            i.high * 100.0
        ),
        _ => "n/a".to_owned(),
    }
}

/// Prints rows as an aligned table: numbers (cells that start with a digit, `-` or `n/a`)
/// right-aligned, text left-aligned.
fn table(f: &mut fmt::Formatter<'_>, headers: &[&str], rows: &[Vec<String>]) -> fmt::Result {
    let widths: Vec<usize> = (0..headers.len())
        .map(|c| {
            rows.iter()
                .filter_map(|r| r.get(c))
                .map(|s| s.chars().count())
                .chain([headers[c].chars().count()])
                .max()
                .unwrap_or(0)
        })
        .collect();
    let numeric = |c: usize| {
        rows.iter()
            .filter_map(|r| r.get(c))
            .all(|s| s == "n/a" || s.starts_with(|ch: char| ch.is_ascii_digit() || ch == '-'))
            && !rows.is_empty()
    };
    let line = |f: &mut fmt::Formatter<'_>, cells: &[String]| -> fmt::Result {
        let mut out = String::from("  ");
        for (c, cell) in cells.iter().enumerate() {
            let w = widths.get(c).copied().unwrap_or(0);
            if c > 0 {
                out.push_str("  ");
            }
            if numeric(c) {
                out.push_str(&format!("{cell:>w$}"));
            } else {
                out.push_str(&format!("{cell:<w$}"));
            }
        }
        writeln!(f, "{}", out.trim_end())
    };
    line(
        f,
        &headers.iter().map(|h| (*h).to_owned()).collect::<Vec<_>>(),
    )?;
    for r in rows {
        line(f, r)?;
    }
    Ok(())
}

impl AuditReport {
    pub(crate) fn operator_cells(o: &OperatorRow) -> Vec<String> {
        let rate = match (o.achieved_rate_hz, o.nominal_rate_hz) {
            (Some(a), Some(n)) => format!("{a:.1}/{n:.0}"),
            _ => "n/a".to_owned(),
        };
        vec![
            o.operator_id.clone(),
            if o.proficiency.is_empty() {
                "-".to_owned()
            } else {
                o.proficiency.clone()
            },
            o.episodes.to_string(),
            rate_with_interval(o.success_rate, o.success_interval),
            format!("{} ± {}", num(o.length_mean, 1), num(o.length_std, 1)),
            num(o.action_magnitude, 3),
            num(o.jerk, 4),
            num(o.clip_rate.map(|v| v * 100.0), 1),
            num(o.idle_share.map(|v| v * 100.0), 1),
            num(o.quality_score, 0),
            rate,
            format!(
                "{} / {}",
                num(o.latency_p50_ms, 1),
                num(o.latency_p99_ms, 1)
            ),
            o.embodiments.join(","),
            o.tasks.join(","),
        ]
    }

    pub(crate) const OPERATOR_HEADERS: [&'static str; 14] = [
        "operator",
        "proficiency",
        "episodes",
        "success [95 % CI]",
        "length mean ± std",
        "|a| norm",
        "jerk norm",
        "clip %",
        "idle %",
        "quality",
        "rate Hz (achieved/nominal)",
        "latency p50/p99 ms",
        "embodiments",
        "tasks",
    ];

    pub(crate) fn group_cells(g: &GroupRow) -> Vec<String> {
        vec![
            g.task_id.clone(),
            g.embodiment.clone(),
            g.episodes.to_string(),
            g.per_operator.len().to_string(),
            rate_with_interval(g.success_rate, g.success_interval),
            format!("{} ({})", percent(g.top_share), g.top_operator),
        ]
    }

    pub(crate) const GROUP_HEADERS: [&'static str; 6] = [
        "task",
        "embodiment",
        "episodes",
        "operators",
        "success [95 % CI]",
        "largest share",
    ];

    pub(crate) fn bias_text(b: &BiasFlag) -> String {
        match b.kind {
            BiasKind::SingleOperator => format!(
                "{} on {}: only {} contributed ({} episodes)",
                b.task_id, b.embodiment, b.operator_id, b.episodes
            ),
            BiasKind::ShareExceeded => format!(
                "{} on {}: {} has {} of {} episodes, above the {} share limit",
                b.task_id,
                b.embodiment,
                b.operator_id,
                percent(b.share),
                b.episodes,
                percent(b.threshold)
            ),
        }
    }

    pub(crate) fn outlier_cells(o: &Outlier) -> Vec<String> {
        let decimals = o.metric.decimals();
        vec![
            o.episode_id.clone(),
            o.operator_id.clone(),
            format!("{}/{}", o.task_id, o.embodiment),
            o.metric.name().to_owned(),
            num(Some(o.value), decimals),
            num(Some(o.median), decimals),
            o.ratio
                .map_or_else(|| "n/a".to_owned(), |r| format!("{r:.2}")),
            format!("{:.1}", o.z),
        ]
    }

    pub(crate) const OUTLIER_HEADERS: [&'static str; 8] = [
        "episode",
        "operator",
        "task/embodiment",
        "metric",
        "value",
        "median",
        "ratio",
        "z",
    ];

    pub(crate) fn flag_text(flag: &OperatorFlag) -> String {
        format!(
            "{} on {}/{}: {}",
            flag.operator, flag.task, flag.embodiment, flag.reason
        )
    }

    pub(crate) fn style_cells(p: &StyleProfile) -> Vec<String> {
        let side = |c: &Option<Comparison>| match c {
            Some(c) => format!(
                "{} ({}/{})",
                c.ratio
                    .map_or_else(|| "n/a".to_owned(), |r| format!("{r:.2}×")),
                c.n_operator,
                c.n_others
            ),
            None => "n/a".to_owned(),
        };
        vec![
            p.operator.clone(),
            format!("{}/{}", p.task, p.embodiment),
            side(&p.action_magnitude),
            side(&p.time_to_success),
            if p.labels.is_empty() {
                "-".to_owned()
            } else {
                p.labels.join(", ")
            },
        ]
    }

    pub(crate) const STYLE_HEADERS: [&'static str; 5] = [
        "operator",
        "task/embodiment",
        "|a| vs others (n/n)",
        "time to success vs others (n/n)",
        "style",
    ];

    pub(crate) fn plan_cells(p: &PlanProgress) -> Vec<String> {
        vec![
            p.line.task_id.clone(),
            p.line.embodiment.clone(),
            format!("{}/{}", p.counted, p.line.target),
            percent(share(p.counted, u64::from(p.line.target)).min(1.0)),
            p.successful.to_string(),
            p.committed.to_string(),
            format!("{}/{}", p.operators, p.line.min_operators),
            format!(
                "{} (max {})",
                percent(p.top_share),
                percent(p.line.max_share)
            ),
            if p.complete { "complete" } else { "open" }.to_owned(),
        ]
    }

    pub(crate) const PLAN_HEADERS: [&'static str; 9] = [
        "task",
        "embodiment",
        "counted/target",
        "done",
        "successful",
        "committed",
        "operators/min",
        "largest share",
        "state",
    ];

    /// The one line that says what the validation section holds when there is no data.
    pub const NO_VALIDATION: &'static str = "validation: all passed (no quarantine data)";
}

impl fmt::Display for AuditReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "dataset   {}", self.dataset)?;
        writeln!(
            f,
            "episodes  {} ({} steps) from {} operators on {} task × embodiment pairs",
            self.episodes,
            self.steps,
            self.operators.len(),
            self.groups.len()
        )?;

        writeln!(f, "\nOperators")?;
        let rows: Vec<Vec<String>> = self.operators.iter().map(Self::operator_cells).collect();
        table(f, &Self::OPERATOR_HEADERS, &rows)?;
        writeln!(
            f,
            "  |a| and jerk are normalised by the action space's bounds (1 = at the bound; jerk \
             per step²). clip %: commanded steps outside the bounds; idle %: steps commanding no \
             motion. quality: 0–100, 50 = on par with the other operators of the same tasks. \
             Latency compares the operator's and the worker's clocks, which may belong to \
             different machines: offsets between them show up as latency."
        )?;

        writeln!(f, "\nTask × embodiment")?;
        let rows: Vec<Vec<String>> = self.groups.iter().map(Self::group_cells).collect();
        table(f, &Self::GROUP_HEADERS, &rows)?;

        writeln!(f, "\nStyle bias")?;
        if self.bias_flags.is_empty() {
            writeln!(
                f,
                "  none (no operator above {} of a task × embodiment, none collected alone)",
                percent(self.options.max_share)
            )?;
        }
        for b in &self.bias_flags {
            writeln!(f, "  FLAG {}", Self::bias_text(b))?;
        }

        writeln!(
            f,
            "\nOperator flags (quality: far worse than the other operators of the same task × \
             embodiment)"
        )?;
        if self.operator_flags.is_empty() {
            writeln!(f, "  none")?;
        }
        for flag in &self.operator_flags {
            writeln!(f, "  FLAG {}", Self::flag_text(flag))?;
        }

        writeln!(
            f,
            "\nStyle profiles (how each operator drives against the others; never a flag)"
        )?;
        if self.style_profiles.is_empty() {
            writeln!(f, "  none (no task × embodiment shared by two operators)")?;
        } else {
            let rows: Vec<Vec<String>> =
                self.style_profiles.iter().map(Self::style_cells).collect();
            table(f, &Self::STYLE_HEADERS, &rows)?;
        }

        writeln!(
            f,
            "\nOutlier episodes (floored |z| > {} and at least {}× from the median of their \
             task × embodiment)",
            self.options.outlier_z, self.options.outlier_ratio
        )?;
        if self.outliers.is_empty() {
            writeln!(f, "  none")?;
        } else {
            let rows: Vec<Vec<String>> = self.outliers.iter().map(Self::outlier_cells).collect();
            table(f, &Self::OUTLIER_HEADERS, &rows)?;
        }

        if let Some(plan) = &self.plan {
            let mode = match plan.count {
                PlanCount::Successes => "successful episodes",
                PlanCount::Committed => "committed episodes",
            };
            writeln!(
                f,
                "\nPlan completion (counting {mode}; aborted never count)"
            )?;
            let rows: Vec<Vec<String>> = plan.lines.iter().map(Self::plan_cells).collect();
            table(f, &Self::PLAN_HEADERS, &rows)?;
            for (task, embodiment) in &plan.unplanned {
                writeln!(f, "  not in the plan: {task} on {embodiment}")?;
            }
        }

        writeln!(f)?;
        if self.validation.available {
            let v = &self.validation;
            writeln!(
                f,
                "Validation (current gate v{}): {} pass, {} fail",
                v.gate_version,
                v.passed,
                v.quarantined.len()
            )?;
            if v.judged_differently.is_empty() {
                writeln!(f, "  the verdicts stored at commit agree")?;
            } else {
                writeln!(
                    f,
                    "  stored at commit: {} passed, {} quarantined; judged differently now: {}",
                    v.stored_passed,
                    v.stored_quarantined,
                    v.judged_differently.join(", ")
                )?;
            }
            for (reason, n) in &self.validation.reasons {
                writeln!(f, "  {n:>6}  {reason}")?;
            }
            for q in &self.validation.quarantined {
                writeln!(
                    f,
                    "  {} ({}): {}",
                    q.episode_id,
                    q.operator_id,
                    q.reasons.join("; ")
                )?;
            }
        } else {
            writeln!(f, "{}", Self::NO_VALIDATION)?;
        }
        if !self.augmented.is_empty() {
            writeln!(
                f,
                "\nAugmented episodes: {} (not collected; left out of every figure above)",
                self.augmented.len()
            )?;
        }
        if !self.unreadable.is_empty() {
            writeln!(f, "\nUnreadable episodes (left out of every figure above)")?;
            for u in &self.unreadable {
                writeln!(f, "  {}: {}", u.episode_id, u.error)?;
            }
        }
        Ok(())
    }
}

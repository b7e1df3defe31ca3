//! Scripted operators: a task's [`Expert`] wrapped with the habits of a person, standing in for
//! people in tests, demos and load runs.
//!
//! An [`OperatorProfile`] says how the operator drives:
//!
//! - **style** ([`Style`]): how hard it drives. It sets the expert's `pace` (gentle 0.6,
//!   nominal 1, aggressive 1.8) and, for gentle operators, smooths continuous commands (an
//!   exponential moving average with weight [`GENTLE_SMOOTHING`] on the new command).
//! - **proficiency** ([`Proficiency`]): how well. Worse, okay and better operators add seeded
//!   noise to the expert's command (a fraction of each dimension's half-range; for discrete
//!   actions, a chance of the other choice), hesitate (repeat their previous command), slip (a
//!   uniformly random command) and, on embodiments with a gripper, sometimes grasp wrongly
//!   once per episode: close the gripper prematurely (on nothing, for a moment) or close and
//!   open it late. The expert proficiency does none of this.
//! - **reaction delay** (steps): the operator acts on the observation that many steps old, as
//!   a person lags behind the camera image.
//! - **recovery**: once per episode, at a random step, the operator drives off the expert's
//!   path on purpose (a random command held for [`RECOVERY_SECONDS`], at least
//!   [`RECOVERY_MIN_STEPS`] steps) and then lets the expert
//!   recover: the demonstration of a recovery.
//!
//! Every random draw comes from the operator's seed and the episode seed given to
//! [`ScriptedOperator::reset`], so the same seeds give the same commands. Every command is
//! valid for the environment's action space: continuous values are clipped to the bounds and
//! non-finite values replaced before they leave the operator.
//!
//! The experts of the classic-control tasks live here too ([`classic_expert`]):
//!
//! - `pendulum-swingup`: energy pumping (full torque in the direction of motion while the energy
//!   is below the upright energy, against it above) handing over to a PD balance controller
//!   near upright. `pace` scales the pumping effort and the balance gains.
//! - `cartpole-balance`: linear state feedback `k · [x, ẋ, θ, θ̇]` turned into a push by its
//!   sign, with a hysteresis band that shrinks with `pace`: a gentle expert switches direction
//!   less often, an aggressive one at the slightest lean.

use corral_wire::record::{ActionKind, ActionSpace, Unclippable};
use corral_wire::teleop_to_worker::ActionPayload;

use crate::config::EnvConfig;
use crate::expert::Expert;
use crate::{CARTPOLE_BALANCE, Observed, PENDULUM_SWINGUP, SimError, unknown_task};
use corral_wire::rng::SplitMix64;

/// How hard an operator drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Style {
    /// Slow and smooth: pace 0.6, smoothed commands.
    Gentle,
    /// The expert's own pace.
    #[default]
    Nominal,
    /// Fast and hard: pace 1.8.
    Aggressive,
}

impl Style {
    /// Every style, gentlest first.
    pub const ALL: [Style; 3] = [Style::Gentle, Style::Nominal, Style::Aggressive];

    /// The expert's `pace` for this style.
    pub fn pace(self) -> f64 {
        match self {
            Style::Gentle => 0.6,
            Style::Nominal => 1.0,
            Style::Aggressive => 1.8,
        }
    }

    /// The name used on the command line and in logs.
    pub fn as_str(self) -> &'static str {
        match self {
            Style::Gentle => "gentle",
            Style::Nominal => "nominal",
            Style::Aggressive => "aggressive",
        }
    }
}

impl std::fmt::Display for Style {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Style {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, SimError> {
        Style::ALL
            .into_iter()
            .find(|v| v.as_str() == s)
            .ok_or_else(|| SimError::InvalidConfig {
                reason: format!("style `{s}`: expected gentle, nominal or aggressive"),
            })
    }
}

/// How well an operator drives. The label is what the coordinator's registry records and what
/// lands in `EpisodeMeta::proficiency`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub enum Proficiency {
    /// Noisy, hesitant, slips often.
    Worse,
    /// Some noise and hesitation.
    Okay,
    /// A little noise.
    Better,
    /// The expert itself: no noise, no hesitation, no slips, no wrong grasps.
    #[default]
    Expert,
}

/// What a proficiency does to the expert's commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Imperfection {
    /// Standard deviation of the command noise, as a fraction of each dimension's half-range;
    /// for discrete actions, the chance per step of taking another choice.
    pub noise: f64,
    /// Chance per step of repeating the previous command.
    pub hesitation: f64,
    /// Chance per step of a uniformly random command.
    pub slip: f64,
    /// Chance per episode of a wrong grasp (embodiments with a gripper).
    pub wrong_grasp: f64,
}

impl Proficiency {
    /// Every proficiency, least skilled first.
    pub const ALL: [Proficiency; 4] = [
        Proficiency::Worse,
        Proficiency::Okay,
        Proficiency::Better,
        Proficiency::Expert,
    ];

    /// The label, as in the coordinator's registry.
    pub fn as_str(self) -> &'static str {
        match self {
            Proficiency::Worse => "worse",
            Proficiency::Okay => "okay",
            Proficiency::Better => "better",
            Proficiency::Expert => "expert",
        }
    }

    /// What this proficiency does to the expert's commands.
    pub fn imperfection(self) -> Imperfection {
        let (noise, hesitation, slip, wrong_grasp) = match self {
            Proficiency::Worse => (0.35, 0.3, 0.08, 0.5),
            Proficiency::Okay => (0.15, 0.15, 0.03, 0.2),
            Proficiency::Better => (0.05, 0.05, 0.01, 0.05),
            Proficiency::Expert => (0.0, 0.0, 0.0, 0.0),
        };
        Imperfection {
            noise,
            hesitation,
            slip,
            wrong_grasp,
        }
    }

    /// The proficiency closest to a skill in `[0, 1]` (the older scale: 1 = expert): 1 is
    /// expert, from 0.75 better, from 0.5 okay, below that worse.
    pub fn from_skill(skill: f64) -> Result<Proficiency, SimError> {
        if !(0.0..=1.0).contains(&skill) {
            return Err(SimError::InvalidSkill { skill });
        }
        Ok(if skill >= 1.0 {
            Proficiency::Expert
        } else if skill >= 0.75 {
            Proficiency::Better
        } else if skill >= 0.5 {
            Proficiency::Okay
        } else {
            Proficiency::Worse
        })
    }
}

impl std::fmt::Display for Proficiency {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Proficiency {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, SimError> {
        Proficiency::ALL
            .into_iter()
            .find(|v| v.as_str() == s)
            .ok_or_else(|| SimError::InvalidConfig {
                reason: format!("proficiency `{s}`: expected worse, okay, better or expert"),
            })
    }
}

/// How a scripted operator drives (see the [module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct OperatorProfile {
    /// How hard.
    pub style: Style,
    /// How well.
    pub proficiency: Proficiency,
    /// Steps between an observation and the command that answers it (0 = the latest).
    pub reaction_delay: u32,
    /// Perturb once per episode and let the expert recover.
    pub recovery: bool,
}

impl OperatorProfile {
    /// Largest reaction delay accepted, steps.
    pub const MAX_REACTION_DELAY: u32 = 100;

    /// The expert: nominal style, no imperfection, no delay, no perturbation.
    pub fn expert() -> Self {
        Self::default()
    }

    /// Checks the reaction delay.
    pub fn validate(&self) -> Result<(), SimError> {
        if self.reaction_delay > Self::MAX_REACTION_DELAY {
            return Err(SimError::InvalidConfig {
                reason: format!(
                    "reaction_delay: {} steps is more than {}",
                    self.reaction_delay,
                    Self::MAX_REACTION_DELAY
                ),
            });
        }
        Ok(())
    }
}

impl std::fmt::Display for OperatorProfile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}/{}, delay {} steps{}",
            self.proficiency,
            self.style,
            self.reaction_delay,
            if self.recovery { ", recovery" } else { "" }
        )
    }
}

/// For discrete actions, the chance of another choice is this times [`Imperfection::noise`].
const DISCRETE_NOISE_FACTOR: f64 = 0.1;
/// Weight of the new command in a gentle operator's moving average.
pub const GENTLE_SMOOTHING: f64 = 0.5;
/// How long a recovery perturbation lasts, seconds of simulated time (at least
/// [`RECOVERY_MIN_STEPS`] steps). Short on purpose: a cart-pole pushed one way for 0.2 s is
/// past saving.
pub const RECOVERY_SECONDS: f64 = 0.1;
/// Fewest steps of a recovery perturbation.
pub const RECOVERY_MIN_STEPS: u32 = 3;
/// A premature grasp holds the gripper closed for this long, seconds.
const PREMATURE_GRASP_SECONDS: f64 = 0.4;
/// A late grasp keeps the previous gripper command this long after the expert changed it,
/// seconds.
const LATE_GRASP_SECONDS: f64 = 0.3;

/// One episode's wrong grasp, drawn at reset.
#[derive(Debug, Clone, Copy, PartialEq)]
enum WrongGrasp {
    None,
    /// Close the gripper at step `at` for `steps` steps, whatever the expert says.
    Premature {
        at: u32,
        steps: u32,
    },
    /// Follow the expert's gripper changes `steps` steps late.
    Late {
        steps: u32,
    },
}

/// A scripted operator for one task on one robot (see the [module docs](self)).
#[derive(Debug)]
pub struct ScriptedOperator {
    expert: Box<dyn Expert>,
    profile: OperatorProfile,
    imperfection: Imperfection,
    space: ActionSpace,
    /// Index of the gripper value in [`ActionPayload::values`], if the action has one.
    gripper_index: Option<usize>,
    control_rate_hz: f64,
    max_steps: u32,
    seed: u64,
    rng: SplitMix64,
    /// The last observations, newest last; at most `reaction_delay + 1`.
    history: std::collections::VecDeque<Observed>,
    /// The previous command sent.
    last: Option<ActionPayload>,
    /// Steps taken in this episode.
    step: u32,
    /// Recovery perturbation of this episode: first step and the command held.
    perturbation: Option<(u32, u32, ActionPayload)>,
    wrong_grasp: WrongGrasp,
    /// Late grasp: the expert's gripper value the operator still holds, and until which step.
    held_gripper: Option<(f64, u32)>,
    /// The expert's previous gripper value (to see it change).
    expert_gripper: Option<f64>,
}

impl ScriptedOperator {
    /// An operator for the task and robot `config` describes (built once to read its action
    /// space and rate), driving like `profile`; its randomness is fixed by `seed`. Starts as
    /// if [`ScriptedOperator::reset`] was called with episode seed 0.
    pub fn new(config: &EnvConfig, seed: u64, profile: &OperatorProfile) -> Result<Self, SimError> {
        profile.validate()?;
        let expert = crate::expert_for(config)?;
        let env = crate::build_env(config)?;
        let spec = env.spec();
        let gripper_index = match (spec.action_space.kind, spec.action_space.low.len()) {
            (ActionKind::Gripper, 1) => Some(0),
            (ActionKind::EndEffectorDelta, 7) => Some(6),
            _ => None,
        };
        let mut op = Self {
            expert,
            profile: *profile,
            imperfection: profile.proficiency.imperfection(),
            space: spec.action_space.clone(),
            gripper_index,
            control_rate_hz: spec.control_rate_hz,
            max_steps: spec.max_steps,
            seed,
            rng: SplitMix64::new(seed),
            history: std::collections::VecDeque::new(),
            last: None,
            step: 0,
            perturbation: None,
            wrong_grasp: WrongGrasp::None,
            held_gripper: None,
            expert_gripper: None,
        };
        op.reset(0);
        Ok(op)
    }

    /// The expert operator of the task `config` describes.
    pub fn expert(config: &EnvConfig, seed: u64) -> Result<Self, SimError> {
        Self::new(config, seed, &OperatorProfile::expert())
    }

    /// How this operator drives.
    pub fn profile(&self) -> &OperatorProfile {
        &self.profile
    }

    /// Starts a new episode: forgets what it saw, restarts the expert, and draws this episode's
    /// perturbation and wrong grasp from the operator seed and `episode_seed`.
    pub fn reset(&mut self, episode_seed: u64) {
        self.expert.reset();
        self.rng = SplitMix64::new(
            self.seed ^ episode_seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x5c21_97ed_0b5e_7a11,
        );
        self.history.clear();
        self.last = None;
        self.step = 0;
        self.held_gripper = None;
        self.expert_gripper = None;
        let rate = self.control_rate_hz;
        let seconds = |s: f64| ((s * rate).round() as u32).max(1);
        self.perturbation = None;
        if self.profile.recovery {
            // Somewhere in the first 40 % of the episode, after a short start.
            let earliest = seconds(0.5).min(self.max_steps / 4);
            let latest = (self.max_steps * 2 / 5).max(earliest + 1);
            let at = earliest + self.rng.below((latest - earliest) as usize) as u32;
            let command = self.random_command();
            let steps = seconds(RECOVERY_SECONDS).max(RECOVERY_MIN_STEPS);
            self.perturbation = Some((at, steps, command));
        }
        self.wrong_grasp = WrongGrasp::None;
        if self.gripper_index.is_some() && self.rng.chance(self.imperfection.wrong_grasp) {
            self.wrong_grasp = if self.rng.chance(0.5) {
                let earliest = seconds(0.2);
                let span = (self.max_steps / 3).max(1);
                WrongGrasp::Premature {
                    at: earliest + self.rng.below(span as usize) as u32,
                    steps: seconds(PREMATURE_GRASP_SECONDS),
                }
            } else {
                WrongGrasp::Late {
                    steps: seconds(LATE_GRASP_SECONDS),
                }
            };
        }
    }

    /// Whether the command of the current step is part of the recovery perturbation.
    pub fn perturbing(&self) -> bool {
        self.perturbation
            .as_ref()
            .is_some_and(|(at, len, _)| (*at..at + len).contains(&self.step))
    }

    /// The next command, given what the robot senses now. Always valid for the environment's
    /// action space.
    pub fn act(&mut self, observed: &Observed) -> ActionPayload {
        self.history.push_back(observed.clone());
        while self.history.len() > self.profile.reaction_delay as usize + 1 {
            self.history.pop_front();
        }
        // The oldest kept observation: `reaction_delay` steps old once enough have arrived.
        let seen = self
            .history
            .front()
            .cloned()
            .unwrap_or_else(|| observed.clone());
        // The expert sees every (delayed) observation, so its internal state stays coherent
        // even on steps the operator does something else.
        let expert = self.expert.act(&seen, self.profile.style.pace());
        let imp = self.imperfection;
        let perturbation = self
            .perturbation
            .as_ref()
            .filter(|(at, len, _)| (*at..at + len).contains(&self.step))
            .map(|(_, _, c)| c.clone());
        let mut action = if let Some(p) = perturbation {
            p
        } else if self.last.is_some() && self.rng.chance(imp.hesitation) {
            self.last.clone().unwrap_or_else(|| expert.clone())
        } else if self.rng.chance(imp.slip) {
            self.random_command()
        } else {
            self.noisy(&expert)
        };
        self.apply_wrong_grasp(&expert, &mut action);
        if self.profile.style == Style::Gentle
            && let Some(last) = &self.last
        {
            action = blend(last, &action, GENTLE_SMOOTHING);
        }
        let action = self.valid(action);
        self.last = Some(action.clone());
        self.step += 1;
        action
    }

    /// The expert's command with this operator's noise.
    fn noisy(&mut self, expert: &ActionPayload) -> ActionPayload {
        let noise = self.imperfection.noise;
        if noise == 0.0 {
            return expert.clone();
        }
        if let (ActionPayload::Discrete(v), ActionKind::Discrete { n }) = (expert, self.space.kind)
        {
            // A wrong push is far costlier than a slightly wrong torque: a tenth of the
            // continuous noise level.
            if n > 1 && self.rng.chance(DISCRETE_NOISE_FACTOR * noise) {
                let other = 1 + self.rng.below((n - 1) as usize) as u32;
                return ActionPayload::Discrete((v + other) % n);
            }
            return expert.clone();
        }
        let mut values = expert.values();
        for (i, v) in values.iter_mut().enumerate() {
            let half = half_range(&self.space, i);
            *v += noise * half * self.rng.normal();
        }
        with_values(expert, &values)
    }

    /// A uniformly random valid command.
    fn random_command(&mut self) -> ActionPayload {
        match self.space.kind {
            ActionKind::Discrete { n } => {
                ActionPayload::Discrete(self.rng.below(n as usize) as u32)
            }
            kind => {
                let values: Vec<f64> = (0..self.space.low.len())
                    .map(|i| {
                        let (lo, hi) = bounds(&self.space, i);
                        self.rng.uniform(lo, hi)
                    })
                    .collect();
                ActionPayload::from_values(kind, &values)
            }
        }
    }

    /// Overrides the gripper value for a premature or late grasp.
    fn apply_wrong_grasp(&mut self, expert: &ActionPayload, action: &mut ActionPayload) {
        let Some(gi) = self.gripper_index else { return };
        let Some(expert_g) = expert.values().get(gi).copied() else {
            return;
        };
        let changed = self
            .expert_gripper
            .is_some_and(|prev| (prev >= 0.5) != (expert_g >= 0.5));
        let previous = self.expert_gripper;
        self.expert_gripper = Some(expert_g);
        let forced = match self.wrong_grasp {
            WrongGrasp::None => None,
            WrongGrasp::Premature { at, steps } => {
                (at..at + steps).contains(&self.step).then_some(1.0)
            }
            WrongGrasp::Late { steps } => {
                if changed && let Some(prev) = previous {
                    self.held_gripper = Some((prev, self.step + steps));
                }
                match self.held_gripper {
                    Some((g, until)) if self.step < until => Some(g),
                    _ => None,
                }
            }
        };
        if let Some(g) = forced {
            let mut values = action.values();
            if let Some(v) = values.get_mut(gi) {
                *v = g;
            }
            *action = with_values(action, &values);
        }
    }

    /// `action` made valid by the one clipping rule with unclippable values neutral
    /// ([`ActionSpace::clip`], [`Unclippable::Neutral`]: a non-finite value becomes the bound
    /// nearest 0, a discrete choice past the end the last one); a payload of the wrong shape
    /// (an expert bug) becomes the neutral action of the space.
    fn valid(&self, action: ActionPayload) -> ActionPayload {
        let right_shape = match self.space.kind {
            ActionKind::Discrete { .. } => matches!(action, ActionPayload::Discrete(_)),
            kind => action.kind() == kind && action.values().len() == self.space.low.len(),
        };
        let action = if right_shape {
            action
        } else {
            ActionPayload::from_values(self.space.kind, &vec![f64::NAN; self.space.low.len()])
        };
        self.space.clip(&action, Unclippable::Neutral).action
    }
}

/// The finite bounds of dimension `i` (an unbounded side is read as ±1).
fn bounds(space: &ActionSpace, i: usize) -> (f64, f64) {
    let lo = space.low.get(i).copied().filter(|v| v.is_finite());
    let hi = space.high.get(i).copied().filter(|v| v.is_finite());
    match (lo, hi) {
        (Some(lo), Some(hi)) if lo <= hi => (lo, hi),
        (Some(lo), None) => (lo, lo + 2.0),
        (None, Some(hi)) => (hi - 2.0, hi),
        _ => (-1.0, 1.0),
    }
}

fn half_range(space: &ActionSpace, i: usize) -> f64 {
    let (lo, hi) = bounds(space, i);
    0.5 * (hi - lo)
}

/// `template` with its continuous values replaced (same shape).
fn with_values(template: &ActionPayload, values: &[f64]) -> ActionPayload {
    match template {
        ActionPayload::Discrete(v) => ActionPayload::Discrete(*v),
        other => ActionPayload::from_values(other.kind(), values),
    }
}

/// `(1 - w) · old + w · new` for continuous payloads of the same shape; `new` otherwise.
fn blend(old: &ActionPayload, new: &ActionPayload, w: f64) -> ActionPayload {
    let (a, b) = (old.values(), new.values());
    if old.kind() != new.kind() || a.len() != b.len() || b.is_empty() {
        return new.clone();
    }
    let mixed: Vec<f64> = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (1.0 - w) * x + w * y)
        .collect();
    with_values(new, &mixed)
}

/// `v[i]`, or 0 when missing or not finite.
fn read(v: &[f64], i: usize) -> f64 {
    v.get(i).copied().filter(|x| x.is_finite()).unwrap_or(0.0)
}

/// Pendulum balance gains at pace 1: `u = -(KP θ + KD θ̇)`, N·m per rad and per rad/s.
const PENDULUM_KP: f64 = 10.0;
const PENDULUM_KD: f64 = 2.0;
/// Hand over to the balance controller when `|θ|` is below this, rad.
const PENDULUM_BALANCE_ANGLE: f64 = 0.5;

/// The pendulum swing-up expert (see the [module docs](self)).
#[derive(Debug, Default)]
struct PendulumExpert;

impl Expert for PendulumExpert {
    fn reset(&mut self) {}

    fn act(&mut self, observed: &Observed, pace: f64) -> ActionPayload {
        use crate::pendulum::{GRAVITY, LENGTH, MASS, MAX_TORQUE};
        let pace = if pace.is_finite() {
            pace.clamp(0.25, 3.0)
        } else {
            1.0
        };
        let state = &observed.state;
        let theta = crate::wrap_angle(read(&state.joint_positions, 0));
        let omega = read(&state.joint_velocities, 0);
        let u = if theta.abs() < PENDULUM_BALANCE_ANGLE {
            // Gains stay well above the gravity stiffness (m g l / 2 = 5 N·m/rad) at any pace.
            let gain = 0.6 + 0.4 * pace;
            -gain * (PENDULUM_KP * theta + PENDULUM_KD * omega)
        } else {
            // Energy relative to hanging still upright (0 = enough to just reach the top).
            let inertia = MASS * LENGTH * LENGTH / 3.0;
            let energy =
                0.5 * inertia * omega * omega - MASS * GRAVITY * LENGTH / 2.0 * (1.0 - theta.cos());
            let direction = if omega == 0.0 { 1.0 } else { omega.signum() };
            // Pump (or brake), tapering as the energy error vanishes; a gentler pace pumps
            // less firmly.
            let effort = (-energy * 4.0 * pace).clamp(-1.0, 1.0) * (0.4 + 0.6 * pace).min(1.0);
            MAX_TORQUE * effort * direction
        };
        let u = if u.is_finite() { u } else { 0.0 };
        ActionPayload::JointEfforts(vec![u.clamp(-MAX_TORQUE, MAX_TORQUE)])
    }
}

/// Cart-pole feedback gains on `[x, ẋ, θ, θ̇]`; push right when the sum is positive.
const CARTPOLE_K: [f64; 4] = [0.05, 0.1, 1.0, 0.2];
/// Hysteresis half-width of the push decision at pace 1, in units of the feedback sum (rad).
const CARTPOLE_BAND: f64 = 0.02;

/// The cart-pole balance expert (see the [module docs](self)).
#[derive(Debug, Default)]
struct CartPoleExpert {
    /// The push being held: 0 left, 1 right.
    push: Option<u32>,
}

impl Expert for CartPoleExpert {
    fn reset(&mut self) {
        self.push = None;
    }

    fn act(&mut self, observed: &Observed, pace: f64) -> ActionPayload {
        let pace = if pace.is_finite() {
            pace.clamp(0.25, 3.0)
        } else {
            1.0
        };
        let state = &observed.state;
        let s = [
            read(&state.joint_positions, 0),
            read(&state.joint_velocities, 0),
            crate::wrap_angle(read(&state.joint_positions, 1)),
            read(&state.joint_velocities, 1),
        ];
        let u: f64 = CARTPOLE_K.iter().zip(&s).map(|(k, v)| k * v).sum();
        // Keep pushing the same way until the sum crosses the band on the other side.
        let band = CARTPOLE_BAND * (1.0 / pace - 0.5).max(0.0) * 2.0;
        let push = match self.push {
            Some(1) if u > -band => 1,
            Some(0) if u < band => 0,
            _ => u32::from(u > 0.0),
        };
        self.push = Some(push);
        ActionPayload::Discrete(push)
    }
}

/// The expert of a classic-control task (pendulum swing-up, cart-pole balance).
pub(crate) fn classic_expert(task_id: &str) -> Result<Box<dyn Expert>, SimError> {
    match task_id {
        PENDULUM_SWINGUP => Ok(Box::new(PendulumExpert)),
        CARTPOLE_BALANCE => Ok(Box::new(CartPoleExpert::default())),
        _ => Err(unknown_task(task_id)),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::{build_env, embodiments_for, tasks, validate_action};

    /// What one episode looked like.
    #[derive(Debug, Clone)]
    pub(crate) struct Run {
        pub success: bool,
        pub steps: u32,
        pub actions: Vec<ActionPayload>,
        /// Mean |angle| of the last joint over the episode's observations, rad (the pole of
        /// the cart-pole).
        pub mean_lean: f64,
    }

    impl Run {
        /// Mean |Δ action| between consecutive commands (continuous values; a change of
        /// discrete choice counts 1).
        pub fn mean_change(&self) -> f64 {
            let d: Vec<f64> = self
                .actions
                .windows(2)
                .map(|w| match (&w[0], &w[1]) {
                    (ActionPayload::Discrete(a), ActionPayload::Discrete(b)) => {
                        f64::from(u8::from(a != b))
                    }
                    (a, b) => a
                        .values()
                        .iter()
                        .zip(b.values())
                        .map(|(x, y)| (x - y).abs())
                        .sum(),
                })
                .collect();
            d.iter().sum::<f64>() / d.len().max(1) as f64
        }
    }

    /// Every task × embodiment pair the registry lists that has an expert.
    pub(crate) fn configs() -> Vec<EnvConfig> {
        let mut out = Vec::new();
        for &task in tasks() {
            for e in embodiments_for(task).unwrap_or_default() {
                let c = EnvConfig::on(task, &e);
                if crate::expert_for(&c).is_ok() {
                    out.push(c);
                }
            }
        }
        out
    }

    pub(crate) fn episode(config: &EnvConfig, seed: u64, profile: &OperatorProfile) -> Run {
        let mut env = build_env(config).unwrap();
        let mut op = ScriptedOperator::new(config, 1000 + seed, profile).unwrap();
        op.reset(seed);
        let mut obs = env.reset(seed);
        let mut actions = Vec::new();
        let mut lean = 0.0;
        loop {
            lean +=
                crate::wrap_angle(obs.state.joint_positions.last().copied().unwrap_or(0.0)).abs();
            let a = op.act(&obs);
            validate_action(&env.spec().action_space, &a).unwrap();
            let r = env.step(Some(&a)).unwrap();
            actions.push(a);
            if r.done() {
                return Run {
                    success: r.success,
                    steps: actions.len() as u32,
                    mean_lean: lean / actions.len() as f64,
                    actions,
                };
            }
            obs = r.observed;
        }
    }

    fn profile(proficiency: Proficiency, style: Style) -> OperatorProfile {
        OperatorProfile {
            style,
            proficiency,
            ..OperatorProfile::default()
        }
    }

    /// Over a set of seeds: successes, mean length of the successful episodes, mean |Δ action|
    /// and mean lean (see [`Run`]).
    #[derive(Debug, Clone, Copy)]
    pub(crate) struct Stats {
        pub ok: u32,
        pub len: f64,
        pub change: f64,
        pub lean: f64,
    }

    pub(crate) fn stats(
        config: &EnvConfig,
        p: &OperatorProfile,
        seeds: std::ops::Range<u64>,
    ) -> Stats {
        let (mut ok, mut len, mut change, mut lean, mut n) = (0u32, 0u32, 0.0, 0.0, 0u32);
        for seed in seeds {
            let r = episode(config, seed, p);
            if r.success {
                ok += 1;
                len += r.steps;
            }
            change += r.mean_change();
            lean += r.mean_lean;
            n += 1;
        }
        let n = f64::from(n.max(1));
        Stats {
            ok,
            len: f64::from(len) / f64::from(ok.max(1)),
            change: change / n,
            lean: lean / n,
        }
    }

    // Seeds 0..20, nominal style (the assertions below; `profile_table` measures 200 seeds
    // and every style):
    //
    // | proficiency | pendulum: successes, mean steps, mean |Δ torque| | cart-pole: successes |
    // |-------------|--------------------------------------------------|----------------------|
    // | worse       | 20/20, 61, 0.86 N·m                              |  5/20                |
    // | okay        | 20/20, 52, 0.75 N·m                              | 17/20                |
    // | better      | 20/20, 49, 0.71 N·m                              | 20/20                |
    // | expert      | 20/20, 49, 0.62 N·m                              | 20/20                |

    #[test]
    fn the_expert_succeeds_on_every_classic_task() {
        // Pendulum and cart-pole: every seed (measured 200/200).
        for task in [PENDULUM_SWINGUP, CARTPOLE_BALANCE] {
            let c = EnvConfig::new(task);
            let s = stats(&c, &OperatorProfile::expert(), 0..20);
            assert_eq!(s.ok, 20, "{task}");
            if task == PENDULUM_SWINGUP {
                // Swing-up plus the one-second hold, well inside the 200-step limit.
                assert!(s.len < 100.0, "{s:?}");
            }
        }
    }

    /// On every task the registry has an expert for, the expert profile is the bare expert:
    /// the same commands, step for step, so it succeeds exactly as often as the expert does
    /// (whose own rate is the task's business; printed here).
    #[test]
    fn the_expert_profile_is_the_bare_expert_on_every_registered_task() {
        for c in configs() {
            let mut env = build_env(&c).unwrap();
            let mut op = ScriptedOperator::expert(&c, 77).unwrap();
            let mut bare = crate::expert_for(&c).unwrap();
            let (mut ok, seeds) = (0, 3);
            for seed in 0..seeds {
                op.reset(seed);
                bare.reset();
                let mut obs = env.reset(seed);
                loop {
                    let a = op.act(&obs);
                    assert_eq!(a, bare.act(&obs, 1.0), "{} seed {seed}", c.task_id);
                    let r = env.step(Some(&a)).unwrap();
                    if r.done() {
                        ok += u32::from(r.success);
                        break;
                    }
                    obs = r.observed;
                }
            }
            eprintln!("{} on {}: expert {ok}/{seeds}", c.task_id, c.embodiment);
        }
    }

    /// Worse < okay < better < expert: never less successful with more skill, and at equal
    /// success strictly better in the task's quality measure — the pendulum: mean |Δ torque|
    /// per step (jerk: a noisy operator shakes the rod); the cart-pole: mean |pole angle|
    /// (a noisy operator lets the pole lean further).
    #[test]
    fn proficiency_orders_success_and_quality() {
        for task in [PENDULUM_SWINGUP, CARTPOLE_BALANCE] {
            let c = EnvConfig::new(task);
            let rows: Vec<Stats> = Proficiency::ALL
                .iter()
                .map(|&p| stats(&c, &profile(p, Style::Nominal), 0..20))
                .collect();
            eprintln!("{task}: worse, okay, better, expert = {rows:#?}");
            let cost = |s: &Stats| {
                if task == PENDULUM_SWINGUP {
                    s.change
                } else {
                    s.lean
                }
            };
            for w in rows.windows(2) {
                let (lo, hi) = (&w[0], &w[1]);
                assert!(lo.ok <= hi.ok, "{task}: {rows:?}");
                assert!(lo.ok < hi.ok || cost(lo) > cost(hi), "{task}: {rows:?}");
            }
            // Worse operators still manage the task some of the time.
            assert!(rows[0].ok >= 1, "{task}: {rows:?}");
        }
    }

    #[test]
    fn worse_operators_fail_more_than_better_ones() {
        // The cart-pole punishes noise: the failure rate climbs with lower proficiency.
        let c = EnvConfig::new(CARTPOLE_BALANCE);
        let worse = stats(&c, &profile(Proficiency::Worse, Style::Nominal), 0..20).ok;
        let better = stats(&c, &profile(Proficiency::Better, Style::Nominal), 0..20).ok;
        eprintln!("cart-pole: worse {worse}/20, better {better}/20");
        assert!(worse < better, "worse {worse}, better {better}");
        assert!(better >= 18, "better {better}/20");
    }

    #[test]
    fn gentle_changes_its_commands_less_than_aggressive() {
        for c in configs() {
            let gentle = stats(&c, &profile(Proficiency::Expert, Style::Gentle), 0..10).change;
            let aggressive =
                stats(&c, &profile(Proficiency::Expert, Style::Aggressive), 0..10).change;
            eprintln!(
                "{} on {}: mean |Δa| gentle {gentle:.4}, aggressive {aggressive:.4}",
                c.task_id, c.embodiment
            );
            assert!(
                gentle < aggressive,
                "{}: gentle {gentle} aggressive {aggressive}",
                c.task_id
            );
        }
    }

    #[test]
    fn every_style_of_expert_still_succeeds() {
        for style in Style::ALL {
            for task in [PENDULUM_SWINGUP, CARTPOLE_BALANCE] {
                let c = EnvConfig::new(task);
                let ok = stats(&c, &profile(Proficiency::Expert, style), 0..10).ok;
                assert!(ok >= 9, "{task} {style}: {ok}/10");
            }
        }
    }

    #[test]
    fn reaction_delay_lags_the_expert() {
        // A delayed expert's command at step t is what the undelayed expert commanded for the
        // observation of step t - d (fed the same observations).
        for c in configs() {
            let d = 3u32;
            let mut env = build_env(&c).unwrap();
            let mut obs = env.reset(5);
            let mut delayed = ScriptedOperator::new(
                &c,
                1,
                &OperatorProfile {
                    reaction_delay: d,
                    ..OperatorProfile::expert()
                },
            )
            .unwrap();
            let mut seen = Vec::new();
            let mut cmds = Vec::new();
            for _ in 0..30 {
                seen.push(obs.clone());
                let a = delayed.act(&obs);
                cmds.push(a.clone());
                let r = env.step(Some(&a)).unwrap();
                if r.done() {
                    break;
                }
                obs = r.observed;
            }
            // The undelayed expert, fed the observations lagged by d.
            let mut reference = ScriptedOperator::expert(&c, 1).unwrap();
            let lagged: Vec<ActionPayload> = (0..seen.len())
                .map(|t| reference.act(&seen[t.saturating_sub(d as usize)]))
                .collect();
            assert_eq!(cmds, lagged, "{}", c.task_id);
            // And it really is different from acting on the latest observation.
            let mut fresh = ScriptedOperator::expert(&c, 1).unwrap();
            let now: Vec<ActionPayload> = seen.iter().map(|o| fresh.act(o)).collect();
            assert_ne!(cmds, now, "{}", c.task_id);
        }
    }

    #[test]
    fn same_seeds_same_actions_and_other_seeds_differ() {
        for c in configs() {
            let p = OperatorProfile {
                style: Style::Aggressive,
                proficiency: Proficiency::Okay,
                reaction_delay: 1,
                recovery: true,
            };
            let run = |op_seed: u64, ep_seed: u64| {
                let mut env = build_env(&c).unwrap();
                let mut op = ScriptedOperator::new(&c, op_seed, &p).unwrap();
                op.reset(ep_seed);
                let mut obs = env.reset(ep_seed);
                let mut out = Vec::new();
                for _ in 0..40 {
                    let a = op.act(&obs);
                    let r = env.step(Some(&a)).unwrap();
                    out.push(a);
                    if r.done() {
                        break;
                    }
                    obs = r.observed;
                }
                out
            };
            assert_eq!(run(1, 7), run(1, 7), "{}", c.task_id);
            assert_ne!(run(1, 7), run(2, 7), "{}", c.task_id);
            assert_ne!(run(1, 7), run(1, 8), "{}", c.task_id);
        }
    }

    #[test]
    fn recovery_perturbs_once_and_the_expert_recovers() {
        let c = EnvConfig::new(CARTPOLE_BALANCE);
        let p = OperatorProfile {
            recovery: true,
            ..OperatorProfile::expert()
        };
        let mut ok = 0;
        for seed in 0..10 {
            let mut env = build_env(&c).unwrap();
            let mut op = ScriptedOperator::new(&c, 3, &p).unwrap();
            op.reset(seed);
            let mut reference = ScriptedOperator::expert(&c, 3).unwrap();
            let mut obs = env.reset(seed);
            let (mut perturbed, mut off_path) = (0, 0);
            loop {
                let was = op.perturbing();
                let a = op.act(&obs);
                if was {
                    perturbed += 1;
                    if a != reference.act(&obs) {
                        off_path += 1;
                    }
                } else {
                    reference.act(&obs);
                }
                let r = env.step(Some(&a)).unwrap();
                if r.done() {
                    ok += u32::from(r.success);
                    break;
                }
                obs = r.observed;
            }
            // 0.1 s at 50 Hz, one stretch per episode.
            assert_eq!(perturbed, 5, "seed {seed}");
            // A held random push disagrees with the expert some of the time.
            assert!(off_path > 0, "seed {seed}");
        }
        // The expert catches the pole again nearly always.
        assert!(ok >= 8, "{ok}/10");
    }

    #[test]
    fn actions_are_always_valid_and_finite() {
        let garbage = Observed {
            state: corral_wire::record::RobotState {
                joint_positions: vec![f64::NAN, f64::INFINITY, 3.0],
                joint_velocities: vec![f64::NEG_INFINITY],
                ee_pose: None,
            },
            gripper: None,
            objects: vec![],
            sim_time_s: f64::NAN,
        };
        for c in configs() {
            let env = build_env(&c).unwrap();
            let space = env.spec().action_space.clone();
            for proficiency in Proficiency::ALL {
                for style in Style::ALL {
                    let p = OperatorProfile {
                        style,
                        proficiency,
                        reaction_delay: 2,
                        recovery: true,
                    };
                    let mut op = ScriptedOperator::new(&c, 9, &p).unwrap();
                    for obs in [garbage.clone(), env.observe()] {
                        for _ in 0..60 {
                            let a = op.act(&obs);
                            validate_action(&space, &a).unwrap();
                            assert!(a.values().iter().all(|v| v.is_finite()));
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn wrong_shapes_and_bounds_are_clipped() {
        let c = EnvConfig::new(PENDULUM_SWINGUP);
        let op = ScriptedOperator::expert(&c, 0).unwrap();
        assert_eq!(
            op.valid(ActionPayload::JointEfforts(vec![9.0])),
            ActionPayload::JointEfforts(vec![2.0])
        );
        assert_eq!(
            op.valid(ActionPayload::JointEfforts(vec![f64::NAN])),
            ActionPayload::JointEfforts(vec![0.0])
        );
        assert_eq!(
            op.valid(ActionPayload::Discrete(1)),
            ActionPayload::JointEfforts(vec![0.0])
        );
    }

    #[test]
    fn profiles_parse_and_refuse_bad_values() {
        assert_eq!("gentle".parse::<Style>().unwrap(), Style::Gentle);
        assert_eq!("worse".parse::<Proficiency>().unwrap(), Proficiency::Worse);
        assert!("sloppy".parse::<Proficiency>().is_err());
        assert!("fast".parse::<Style>().is_err());
        assert_eq!(Proficiency::from_skill(1.0).unwrap(), Proficiency::Expert);
        assert_eq!(Proficiency::from_skill(0.8).unwrap(), Proficiency::Better);
        assert_eq!(Proficiency::from_skill(0.6).unwrap(), Proficiency::Okay);
        assert_eq!(Proficiency::from_skill(0.0).unwrap(), Proficiency::Worse);
        assert!(Proficiency::from_skill(f64::NAN).is_err());
        let c = EnvConfig::new(PENDULUM_SWINGUP);
        let p = OperatorProfile {
            reaction_delay: 1000,
            ..OperatorProfile::default()
        };
        assert!(matches!(
            ScriptedOperator::new(&c, 0, &p),
            Err(SimError::InvalidConfig { .. })
        ));
        assert!(matches!(
            ScriptedOperator::expert(&EnvConfig::new("nope"), 0),
            Err(SimError::UnknownTask { .. })
        ));
    }
}

/// Reproduces the measurements behind the tests above (slow in debug builds):
/// `cargo test -p corral-sim --release profile_table -- --ignored --nocapture`.
#[cfg(test)]
mod measure {
    use super::tests::{configs, stats};
    use super::*;

    #[test]
    #[ignore = "measurement, not a check; run on demand"]
    fn profile_table() {
        for c in configs() {
            for proficiency in Proficiency::ALL {
                for style in Style::ALL {
                    let p = OperatorProfile {
                        style,
                        proficiency,
                        ..OperatorProfile::default()
                    };
                    let s = stats(&c, &p, 0..200);
                    eprintln!(
                        "{} on {}: {proficiency}/{style}: {}/200, mean success length {:.0}, mean |Δa| {:.3}, mean lean {:.4} rad",
                        c.task_id, c.embodiment, s.ok, s.len, s.change, s.lean
                    );
                }
            }
        }
    }
}

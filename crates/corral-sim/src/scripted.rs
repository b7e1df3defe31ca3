//! Scripted operators: controllers that drive a task from observations, standing in for people
//! in tests, demos and load runs.
//!
//! `skill = 1` is the expert: deterministic, and it succeeds from (nearly) every start the
//! task's reset can produce. Lower skill makes an operator noisier and slower, the way people
//! are: its commands carry seeded noise, it sometimes hesitates (repeats its previous command,
//! a reaction lag), it sometimes slips (a random command), and its gains are off by a per-operator
//! factor. All of that is drawn from the seed, so an operator is reproducible. At `skill = 0` an
//! operator still succeeds some of the time.
//!
//! - `pendulum-swingup`: energy-pumping swing-up (`u = ±2 N·m` in the direction of motion
//!   while the energy is below the upright energy, against it above) handing over to a PD
//!   balance controller near upright.
//! - `cartpole-balance`: linear state feedback `k · [x, ẋ, θ, θ̇]` turned into a push by its
//!   sign.

use corral_wire::record::RobotState;
use corral_wire::teleop_to_worker::ActionPayload;

use crate::rng::SplitMix64;
use crate::{CARTPOLE_BALANCE, PENDULUM_SWINGUP, SimError, pendulum, unknown_task, wrap_angle};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Task {
    Pendulum,
    CartPole,
}

/// A scripted operator for one task (see the [module docs](self)).
#[derive(Debug, Clone)]
pub struct ScriptedOperator {
    task: Task,
    skill: f64,
    rng: SplitMix64,
    /// Per-operator gain factor (1 for the expert).
    gain: f64,
    /// Probability per step of repeating the previous command.
    hesitation: f64,
    /// Probability per step of a random command.
    slip: f64,
    /// Standard deviation of the command noise (pendulum, N·m) or of the angle misjudgement
    /// (cart-pole, rad).
    noise: f64,
    last: Option<ActionPayload>,
}

/// Pendulum balance gains: `u = -(KP θ + KD θ̇)`.
const PENDULUM_KP: f64 = 10.0;
const PENDULUM_KD: f64 = 2.0;
/// Hand over to the balance controller when `|θ|` is below this, rad.
const PENDULUM_BALANCE_ANGLE: f64 = 0.5;

/// Cart-pole feedback gains on `[x, ẋ, θ, θ̇]`; push right when the sum is positive.
const CARTPOLE_K: [f64; 4] = [0.05, 0.1, 1.0, 0.2];

impl ScriptedOperator {
    /// An operator for `task_id` (one of [`crate::tasks`]) whose behaviour is fixed by `seed`
    /// and `skill` in `[0, 1]` (1 = expert).
    pub fn new(task_id: &str, seed: u64, skill: f64) -> Result<Self, SimError> {
        let task = match task_id {
            PENDULUM_SWINGUP => Task::Pendulum,
            CARTPOLE_BALANCE => Task::CartPole,
            _ => return Err(unknown_task(task_id)),
        };
        if !(0.0..=1.0).contains(&skill) {
            return Err(SimError::InvalidSkill { skill });
        }
        let mut rng = SplitMix64::new(seed ^ 0x5c21_97ed_0b5e_7a11);
        let clumsiness = 1.0 - skill;
        // Gains off by up to ±40 % at skill 0.
        let gain = 1.0 + 0.4 * clumsiness * rng.uniform(-1.0, 1.0);
        let (hesitation, slip, noise) = match task {
            Task::Pendulum => (0.5 * clumsiness, 0.1 * clumsiness, 1.2 * clumsiness),
            Task::CartPole => (0.3 * clumsiness, 0.1 * clumsiness, 0.02 * clumsiness),
        };
        Ok(Self {
            task,
            skill,
            rng,
            gain,
            hesitation,
            slip,
            noise,
            last: None,
        })
    }

    /// The operator's skill, `[0, 1]`.
    pub fn skill(&self) -> f64 {
        self.skill
    }

    /// The next command given the observed robot state. Always a valid action for the task
    /// (missing or non-finite state values are read as 0).
    pub fn act(&mut self, state: &RobotState) -> ActionPayload {
        let action = if self.last.is_some() && self.rng.chance(self.hesitation) {
            self.last.clone()
        } else {
            None
        };
        let action = action.unwrap_or_else(|| match self.task {
            Task::Pendulum => self.pendulum(state),
            Task::CartPole => self.cartpole(state),
        });
        self.last = Some(action.clone());
        action
    }

    fn pendulum(&mut self, state: &RobotState) -> ActionPayload {
        use pendulum::{GRAVITY, LENGTH, MASS, MAX_TORQUE};
        let theta = wrap_angle(read(&state.joint_positions, 0));
        let omega = read(&state.joint_velocities, 0);
        let u = if self.rng.chance(self.slip) {
            self.rng.uniform(-MAX_TORQUE, MAX_TORQUE)
        } else if theta.abs() < PENDULUM_BALANCE_ANGLE {
            -self.gain * (PENDULUM_KP * theta + PENDULUM_KD * omega)
        } else {
            // Energy relative to hanging still upright (0 = enough to just reach the top).
            let inertia = MASS * LENGTH * LENGTH / 3.0;
            let energy =
                0.5 * inertia * omega * omega - MASS * GRAVITY * LENGTH / 2.0 * (1.0 - theta.cos());
            let direction = if omega == 0.0 { 1.0 } else { omega.signum() };
            // Pump (or brake) at full torque, tapering as the energy error vanishes; less
            // skilled operators pump less firmly.
            let effort = (-energy * 4.0).clamp(-1.0, 1.0) * (0.5 + 0.5 * self.skill);
            MAX_TORQUE * effort * direction
        };
        let u = u + self.noise * self.rng.normal();
        ActionPayload::JointEfforts(vec![u.clamp(-MAX_TORQUE, MAX_TORQUE)])
    }

    fn cartpole(&mut self, state: &RobotState) -> ActionPayload {
        if self.rng.chance(self.slip) {
            return ActionPayload::Discrete(u32::from(self.rng.chance(0.5)));
        }
        let s = [
            read(&state.joint_positions, 0),
            read(&state.joint_velocities, 0),
            wrap_angle(read(&state.joint_positions, 1)) + self.noise * self.rng.normal(),
            read(&state.joint_velocities, 1),
        ];
        let [kx, kxd, kth, kthd] = CARTPOLE_K;
        // The gain error skews how much the operator weighs the cart against the pole.
        let u = self.gain * (kx * s[0] + kxd * s[1]) + kth * s[2] + kthd * s[3];
        ActionPayload::Discrete(u32::from(u > 0.0))
    }
}

/// `v[i]`, or 0 when missing or not finite.
fn read(v: &[f64], i: usize) -> f64 {
    v.get(i).copied().filter(|x| x.is_finite()).unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::make_env;

    /// Runs one episode; returns (success, steps).
    fn episode(task: &str, seed: u64, skill: f64) -> (bool, u32) {
        let mut env = make_env(task).unwrap();
        let mut bot = ScriptedOperator::new(task, seed, skill).unwrap();
        let mut obs = env.reset(seed);
        let mut steps = 0;
        loop {
            let action = bot.act(&obs.state);
            let r = env.step(Some(&action)).unwrap();
            steps += 1;
            if r.done() {
                return (r.success, steps);
            }
            obs = r.observed;
        }
    }

    /// Successes and mean length of the successful episodes over `seeds`.
    pub(super) fn success_rate(task: &str, skill: f64, seeds: std::ops::Range<u64>) -> (u32, f64) {
        let mut successes = 0;
        let mut steps = 0;
        for seed in seeds {
            let (success, n) = episode(task, seed, skill);
            if success {
                successes += 1;
                steps += n;
            }
        }
        (successes, f64::from(steps) / f64::from(successes.max(1)))
    }

    // Success rates measured over seeds 0..200 (`success_rate_table` below):
    //
    // | skill | pendulum (mean steps to success) | cart-pole |
    // |-------|----------------------------------|-----------|
    // | 1.0   | 200/200 (51)                     | 200/200   |
    // | 0.75  | 200/200 (55)                     | 200/200   |
    // | 0.5   | 200/200 (69)                     | 194/200   |
    // | 0.25  | 164/200 (97)                     | 148/200   |
    // | 0.0   |  72/200 (125)                    |  65/200   |

    #[test]
    fn pendulum_expert_always_succeeds() {
        let (successes, mean_len) = success_rate(PENDULUM_SWINGUP, 1.0, 0..20);
        assert_eq!(successes, 20);
        // Swing-up plus the one-second hold, well inside the 200-step limit.
        assert!(mean_len < 100.0, "{mean_len}");
    }

    #[test]
    fn cartpole_expert_always_succeeds() {
        assert_eq!(success_rate(CARTPOLE_BALANCE, 1.0, 0..20).0, 20);
    }

    #[test]
    fn lower_skill_is_slower_and_less_reliable_but_not_hopeless() {
        let (_, expert_len) = success_rate(PENDULUM_SWINGUP, 1.0, 0..20);
        let (half, half_len) = success_rate(PENDULUM_SWINGUP, 0.5, 0..20);
        assert!(half >= 17, "skill 0.5: {half}/20");
        assert!(half_len > expert_len, "{half_len} vs {expert_len}");
        let (novice, _) = success_rate(PENDULUM_SWINGUP, 0.0, 0..40);
        eprintln!("pendulum skill 0: {novice}/40");
        assert!((1..=20).contains(&novice), "pendulum skill 0: {novice}/40");
        let (novice, _) = success_rate(CARTPOLE_BALANCE, 0.0, 0..20);
        eprintln!("cart-pole skill 0: {novice}/20");
        assert!((1..=15).contains(&novice), "cart-pole skill 0: {novice}/20");
    }

    #[test]
    fn operators_are_reproducible_and_differ_by_seed() {
        let actions = |seed: u64, skill: f64| {
            let mut env = make_env(PENDULUM_SWINGUP).unwrap();
            let mut bot = ScriptedOperator::new(PENDULUM_SWINGUP, seed, skill).unwrap();
            let mut obs = env.reset(0);
            let mut out = Vec::new();
            for _ in 0..30 {
                let a = bot.act(&obs.state);
                obs = env.step(Some(&a)).unwrap().observed;
                out.push(a);
            }
            out
        };
        assert_eq!(actions(1, 0.5), actions(1, 0.5));
        assert_ne!(actions(1, 0.5), actions(2, 0.5));
        // The expert ignores its seed.
        assert_eq!(actions(1, 1.0), actions(2, 1.0));
    }

    #[test]
    fn rejects_bad_arguments() {
        assert!(matches!(
            ScriptedOperator::new("nope", 0, 1.0),
            Err(SimError::UnknownTask { .. })
        ));
        for skill in [f64::NAN, -0.1, 1.1, f64::INFINITY] {
            assert!(matches!(
                ScriptedOperator::new(PENDULUM_SWINGUP, 0, skill),
                Err(SimError::InvalidSkill { .. })
            ));
        }
    }

    #[test]
    fn garbage_state_gives_a_valid_action() {
        for task in crate::tasks() {
            let env = make_env(task).unwrap();
            let mut bot = ScriptedOperator::new(task, 1, 0.3).unwrap();
            for state in [
                RobotState {
                    joint_positions: vec![],
                    joint_velocities: vec![],
                    ee_pose: None,
                },
                RobotState {
                    joint_positions: vec![f64::NAN, f64::INFINITY, 3.0],
                    joint_velocities: vec![f64::NEG_INFINITY],
                    ee_pose: None,
                },
            ] {
                for _ in 0..20 {
                    let a = bot.act(&state);
                    crate::validate_action(&env.spec().action_space, &a).unwrap();
                }
            }
        }
    }
}

/// Reproduces the success-rate table in the tests above (slow in debug builds):
/// `cargo test -p corral-sim --release success_rate_table -- --ignored --nocapture`.
#[cfg(test)]
mod measure {
    use super::*;

    #[test]
    #[ignore = "measurement, not a check; run on demand"]
    fn success_rate_table() {
        for &task in crate::tasks() {
            for skill in [1.0, 0.75, 0.5, 0.25, 0.0] {
                let (successes, mean_len) = tests::success_rate(task, skill, 0..200);
                eprintln!(
                    "{task} skill {skill}: {successes}/200, mean success length {mean_len:.0}"
                );
            }
        }
    }
}

/// The expert of a classic-control task (pendulum swing-up, cart-pole balance).
///
/// Not written yet: the classic controllers still live inside [`ScriptedOperator`].
pub(crate) fn classic_expert(task_id: &str) -> Result<Box<dyn crate::expert::Expert>, SimError> {
    Err(unknown_task(task_id))
}

//! `cartpole-balance`: keep a pole balanced on a cart pushed left or right, with the constants
//! of gymnasium's `CartPole-v1`.
//!
//! Model: a cart (1.0 kg) on a prismatic rapier3d multibody joint along world `x`, and a
//! uniform pole (0.1 kg, half-length 0.5 m, so 1 m long) on a revolute joint at the cart's
//! centre; gravity 9.8 m/s² along `-y`; no friction. Joint positions are `[x, θ]`: cart
//! position in metres (0 = track centre) and pole angle in radians from upright, positive when
//! the pole leans towards `+x` (gymnasium's sign). The robot is `config/robots/cartpole.urdf` +
//! `.toml`: both multibody links are built from the URDF's joints and inertial values, and a test
//! checks that they are gymnasium's constants.
//!
//! - Action: `Discrete { n: 2 }`: 0 pushes the cart left (−10 N), 1 pushes it right (+10 N).
//!   Neutral action (`None`, before the operator's first command): 0 N, i.e. no push; this is
//!   the one force gymnasium never applies, chosen so that a late operator does not inherit a
//!   push they never gave.
//! - Step: 0.02 s (50 Hz), simulated as [`SUBSTEPS`] semi-implicit Euler substeps (gymnasium
//!   uses one explicit Euler step).
//! - Reward: 1 per step, including the step that terminates.
//! - Termination (failure): after a step with `|x| > 2.4 m` or `|θ| > 12°` (0.2094 rad).
//! - Success: 500 steps without termination; that step is also `truncated`.
//! - Reset: `x, ẋ, θ, θ̇ ~ U(-0.05, 0.05)` each, from the seed.
//! - End effector: the pole tip, `(x + sin θ, cos θ, 0)` in the base frame (track centre at
//!   the height of the cart's centre is the origin).

use corral_wire::record::{ActionKind, ActionSpace, CameraImage, Pose, RobotState};
use corral_wire::teleop_to_worker::ActionPayload;
use rapier3d::prelude::Vector;

use crate::physics::{Chain, LinkSpec};
use crate::render::{Canvas, DEFAULT_SIZE};
use crate::{
    CARTPOLE_BALANCE, Env, EnvSpec, Observed, SimError, StepResult, check_camera, validate_action,
    wrap_angle,
};
use corral_wire::rng::SplitMix64;

/// Gravity, m/s².
pub(crate) const GRAVITY: f64 = 9.8;
// The masses are gymnasium's constants; the model takes them from the URDF, and a test checks
// that the URDF states exactly these.
/// Cart mass, kg.
#[cfg_attr(not(test), allow(dead_code))]
pub(crate) const CART_MASS: f64 = 1.0;
/// Pole mass, kg.
#[cfg_attr(not(test), allow(dead_code))]
pub(crate) const POLE_MASS: f64 = 0.1;
/// Half the pole's length, m.
pub(crate) const POLE_HALF_LENGTH: f64 = 0.5;
/// Magnitude of a push, N.
pub(crate) const FORCE: f64 = 10.0;
/// Control period, s.
pub(crate) const DT: f64 = 0.02;
/// Physics substeps per control step (5 ms each).
pub(crate) const SUBSTEPS: u32 = 4;
/// Truncation limit (and success), steps.
pub(crate) const MAX_STEPS: u32 = corral_wire::tasks::CARTPOLE_STEPS;
/// Termination: `|x|` above this, m.
pub(crate) const X_LIMIT: f64 = corral_wire::tasks::CARTPOLE_X_LIMIT;
/// Termination: `|θ|` above this, rad (12°).
pub(crate) const THETA_LIMIT: f64 = corral_wire::tasks::CARTPOLE_THETA_LIMIT;

/// Cart drawing size, m (gymnasium's 50 × 30 px at its 125 px/m).
const CART_HALF_WIDTH: f64 = 0.2;
const CART_HALF_HEIGHT: f64 = 0.12;

/// The cart-pole balancing environment.
#[derive(Debug)]
pub(crate) struct CartPole {
    spec: EnvSpec,
    links: [LinkSpec; 2],
    chain: Chain,
    steps: u32,
    done: bool,
}

/// The cart and the pole with their joints, from `config/robots/cartpole.urdf`.
fn links() -> Result<[LinkSpec; 2], SimError> {
    let robot = crate::embodiment::builtin("cartpole")?;
    Ok([
        LinkSpec::from_urdf(&robot.chain_link("cart")?, None),
        LinkSpec::from_urdf(&robot.chain_link("pole")?, Some(0)),
    ])
}

fn build_chain(links: &[LinkSpec]) -> Result<Chain, SimError> {
    Chain::new(
        Vector::new(0.0, -(GRAVITY as f32), 0.0),
        DT,
        SUBSTEPS,
        links,
    )
}

impl CartPole {
    pub(crate) fn new() -> Result<Self, SimError> {
        let spec = EnvSpec {
            task_id: CARTPOLE_BALANCE.to_owned(),
            embodiment: "cartpole".to_owned(),
            instruction: "push the cart left or right to keep the pole balanced upright".to_owned(),
            joint_names: vec!["cart".to_owned(), "pole".to_owned()],
            action_space: ActionSpace {
                kind: ActionKind::Discrete { n: 2 },
                low: Vec::new(),
                high: Vec::new(),
                names: vec!["push".to_owned()],
            },
            control_rate_hz: 1.0 / DT,
            max_steps: MAX_STEPS,
            cameras: vec!["front".to_owned()],
        };
        let links = links()?;
        let mut env = Self {
            spec,
            chain: build_chain(&links)?,
            links,
            steps: 0,
            done: false,
        };
        env.reset(0);
        Ok(env)
    }

    /// Puts the system at state `[x, ẋ, θ, θ̇]` (gymnasium's order) and restarts the episode.
    pub(crate) fn set_state(&mut self, s: [f64; 4]) {
        // Fresh chain: the episode is a function of the state alone (see the pendulum).
        if let Ok(chain) = build_chain(&self.links) {
            self.chain = chain;
        }
        self.chain.set_state(&[s[0], s[2]], &[s[1], s[3]]);
        self.steps = 0;
        self.done = false;
    }

    /// `[x, ẋ, θ, θ̇]` now, θ wrapped to `[-π, π)`.
    pub(crate) fn state(&self) -> [f64; 4] {
        let q = self.chain.positions();
        let v = self.chain.velocities();
        let get = |v: &[f64], i: usize| v.get(i).copied().unwrap_or(f64::NAN);
        [get(&q, 0), get(&v, 0), wrap_angle(get(&q, 1)), get(&v, 1)]
    }

    fn tip_pose(&self) -> Option<Pose> {
        self.chain.link_tip_pose(1, 2.0 * POLE_HALF_LENGTH)
    }
}

impl Env for CartPole {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Observed {
        let mut rng = SplitMix64::new(seed);
        let mut s = [0.0; 4];
        for v in &mut s {
            *v = rng.uniform(-0.05, 0.05);
        }
        self.set_state(s);
        self.observe()
    }

    fn observe(&self) -> Observed {
        let [x, x_dot, theta, theta_dot] = self.state();
        Observed {
            state: RobotState {
                joint_positions: vec![x, theta],
                joint_velocities: vec![x_dot, theta_dot],
                ee_pose: self.tip_pose(),
            },
            gripper: None,
            objects: Vec::new(),
            sim_time_s: f64::from(self.steps) * DT,
        }
    }

    fn step(&mut self, action: Option<&ActionPayload>) -> Result<StepResult, SimError> {
        if self.done {
            return Err(SimError::EpisodeOver { steps: self.steps });
        }
        let force = match action {
            None => 0.0,
            Some(action) => {
                validate_action(&self.spec.action_space, action)?;
                match action {
                    ActionPayload::Discrete(1) => FORCE,
                    _ => -FORCE,
                }
            }
        };
        // Efforts per joint: the cart is pushed, the pole hinge is passive.
        self.chain.step(&[force, 0.0]);
        self.steps += 1;

        let [x, x_dot, theta, theta_dot] = self.state();
        if ![x, x_dot, theta, theta_dot].iter().all(|v| v.is_finite()) {
            self.done = true;
            return Err(SimError::Physics {
                reason: format!("non-finite cart-pole state {:?}", self.state()),
            });
        }
        let terminated = x.abs() > X_LIMIT || theta.abs() > THETA_LIMIT;
        let truncated = !terminated && self.steps >= MAX_STEPS;
        self.done = terminated || truncated;
        Ok(StepResult {
            observed: self.observe(),
            executed: vec![force],
            reward: 1.0,
            success: truncated,
            terminated,
            truncated,
        })
    }

    fn render(&self, camera: &str) -> Result<CameraImage, SimError> {
        check_camera(&self.spec, camera)?;
        let [x, _, theta, _] = self.state();
        let size = DEFAULT_SIZE;
        // The whole track (±2.4 m plus the cart) fits across; the pole's top above the centre.
        let mut canvas = Canvas::new(
            size,
            size,
            [236, 236, 230],
            f64::from(size) / 5.4,
            [0.0, 0.3],
        );
        let track_y = -CART_HALF_HEIGHT - 0.02;
        // At ~18 px/m the rail is about 1.4 px thick, so it always covers a pixel row.
        canvas.rect([-2.7, track_y - 0.08], [2.7, track_y], [60, 60, 60]);
        for limit in [-X_LIMIT, X_LIMIT] {
            canvas.rect(
                [limit - 0.03, track_y],
                [limit + 0.03, track_y + 0.25],
                [170, 60, 60],
            );
        }
        canvas.rect(
            [x - CART_HALF_WIDTH, -CART_HALF_HEIGHT],
            [x + CART_HALF_WIDTH, CART_HALF_HEIGHT],
            [51, 92, 204],
        );
        let len = 2.0 * POLE_HALF_LENGTH;
        canvas.capsule(
            [x, 0.0],
            [x + len * theta.sin(), len * theta.cos()],
            0.05,
            [204, 153, 77],
        );
        canvas.disc([x, 0.0], 0.05, [40, 40, 40]);
        canvas.into_image(camera)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::decode_png;

    /// gymnasium `CartPole-v1.step`, verbatim (Euler integrator) at step `tau`.
    fn gym_step(s: [f64; 4], force: f64, tau: f64) -> [f64; 4] {
        let [x, x_dot, theta, theta_dot] = s;
        let total_mass = CART_MASS + POLE_MASS;
        let polemass_length = POLE_MASS * POLE_HALF_LENGTH;
        let (sin, cos) = theta.sin_cos();
        let temp = (force + polemass_length * theta_dot * theta_dot * sin) / total_mass;
        let thetaacc = (GRAVITY * sin - cos * temp)
            / (POLE_HALF_LENGTH * (4.0 / 3.0 - POLE_MASS * cos * cos / total_mass));
        let xacc = temp - polemass_length * thetaacc * cos / total_mass;
        [
            x + tau * x_dot,
            x_dot + tau * xacc,
            theta + tau * theta_dot,
            theta_dot + tau * thetaacc,
        ]
    }

    fn env() -> CartPole {
        CartPole::new().unwrap()
    }

    /// gymnasium's accelerations with a semi-implicit ("symplectic") Euler update, the
    /// update rapier makes at each substep.
    fn semi_implicit_step(s: [f64; 4], force: f64, tau: f64) -> [f64; 4] {
        let d = gym_step(s, force, tau);
        let (x_dot, theta_dot) = (d[1], d[3]);
        [s[0] + tau * x_dot, x_dot, s[2] + tau * theta_dot, theta_dot]
    }

    #[test]
    fn matches_gymnasium_dynamics_at_the_substep() {
        // gymnasium's equations of motion with rapier's update at rapier's substep: this
        // isolates the model (masses, inertia, signs) from the integrator. Measured worst over
        // these 0.5 s: 2e-6 m, 1.3e-5 m/s, 5e-6 rad, 3e-5 rad/s (f32 and rapier's Coriolis
        // terms).
        let mut env = env();
        let mut s = [0.1, -0.2, 0.08, 0.3];
        env.set_state(s);
        let mut worst = [0.0f64; 4];
        for k in 0..25 {
            let a = if k % 3 == 0 { 0 } else { 1 };
            let f = if a == 1 { FORCE } else { -FORCE };
            env.step(Some(&ActionPayload::Discrete(a))).unwrap();
            for _ in 0..SUBSTEPS {
                s = semi_implicit_step(s, f, DT / f64::from(SUBSTEPS));
            }
            for (w, (sim, gym)) in worst.iter_mut().zip(env.state().iter().zip(s)) {
                *w = w.max((sim - gym).abs());
            }
        }
        eprintln!("cartpole vs gymnasium at the substep, worst |Δ| over 25 steps: {worst:?}");
        assert!(
            worst.iter().all(|&w| w < 1e-3),
            "worst |Δ| over 25 steps: {worst:?}"
        );
    }

    #[test]
    fn close_to_gymnasium_coarse_update_over_a_few_steps() {
        // gymnasium's own step: one explicit Euler step of 20 ms, whose positions lag by one
        // step's velocity. Measured worst over these 5 steps: 0.012 m, 0.001 m/s, 0.018 rad,
        // 0.019 rad/s.
        let mut env = env();
        let mut s = [0.0, 0.0, 0.05, 0.0];
        env.set_state(s);
        let mut worst = [0.0f64; 4];
        for k in 0..5 {
            env.step(Some(&ActionPayload::Discrete(1))).unwrap();
            s = gym_step(s, FORCE, DT);
            for (w, (sim, gym)) in worst.iter_mut().zip(env.state().iter().zip(s)) {
                *w = w.max((sim - gym).abs());
                assert!(
                    (sim - gym).abs() < 0.03,
                    "step {k}: {:?} vs {s:?}",
                    env.state()
                );
            }
        }
        eprintln!("cartpole vs gymnasium's 20 ms step, worst |Δ| over 5 steps: {worst:?}");
    }

    #[test]
    fn urdf_states_gymnasium_constants() {
        let robot = crate::embodiment::builtin("cartpole").unwrap();
        let cart = robot.chain_link("cart").unwrap();
        let pole = robot.chain_link("pole").unwrap();
        assert_eq!(cart.mass, CART_MASS);
        assert_eq!(pole.mass, POLE_MASS);
        assert_eq!(cart.joint.effort, FORCE);
        assert_eq!(cart.axis, [1.0, 0.0, 0.0]);
        assert_eq!(pole.axis, [0.0, 0.0, -1.0]);
        // The centre of mass sits half-way up the pole: gymnasium's `length` is half the pole.
        assert_eq!(pole.com, [0.0, POLE_HALF_LENGTH, 0.0]);
        let len = 2.0 * POLE_HALF_LENGTH;
        assert!((pole.inertia[0] - POLE_MASS * len * len / 12.0).abs() < 1e-15);
        assert!(X_LIMIT < cart.joint.upper && -X_LIMIT > cart.joint.lower);
    }

    #[test]
    fn push_signs() {
        let mut env = env();
        env.set_state([0.0; 4]);
        let r = env.step(Some(&ActionPayload::Discrete(1))).unwrap();
        assert_eq!(r.executed, vec![FORCE]);
        let [x, x_dot, theta, theta_dot] = env.state();
        // Pushing right moves the cart right and tips the pole left.
        assert!(x > 0.0 && x_dot > 0.0, "{x} {x_dot}");
        assert!(theta < 0.0 && theta_dot < 0.0, "{theta} {theta_dot}");
        let r = env.step(Some(&ActionPayload::Discrete(0))).unwrap();
        assert_eq!(r.executed, vec![-FORCE]);
        let r = env.step(None).unwrap();
        assert_eq!(r.executed, vec![0.0]);
    }

    #[test]
    fn terminates_when_the_pole_falls() {
        let mut env = env();
        env.set_state([0.0, 0.0, 0.15, 0.0]);
        let mut steps = 0;
        loop {
            let r = env.step(None).unwrap();
            steps += 1;
            assert_eq!(r.reward, 1.0);
            if r.terminated {
                assert!(!r.success && !r.truncated);
                assert!(r.observed.state.joint_positions[1] > THETA_LIMIT);
                // The step before was still within the limit.
                break;
            }
            assert!(r.observed.state.joint_positions[1] <= THETA_LIMIT);
            assert!(steps < 100, "pole never fell");
        }
        assert!(matches!(env.step(None), Err(SimError::EpisodeOver { .. })));
    }

    #[test]
    fn terminates_when_the_cart_leaves_the_track() {
        let mut env = env();
        // Sliding right at 3 m/s from x = 2.38 with the pole upright and still: 2.44 m after.
        env.set_state([2.38, 3.0, 0.0, 0.0]);
        let r = env.step(None).unwrap();
        assert!(r.terminated, "{:?}", env.state());
        assert!(r.observed.state.joint_positions[0] > X_LIMIT);
        env.set_state([-2.38, -3.0, 0.0, 0.0]);
        assert!(env.step(None).unwrap().terminated);
    }

    #[test]
    fn success_at_the_step_limit() {
        let mut env = env();
        // Exactly balanced and still: with no push it stays up for the whole episode.
        env.set_state([0.0; 4]);
        for k in 1..=MAX_STEPS {
            let r = env.step(None).unwrap();
            assert!(!r.terminated, "step {k}");
            assert_eq!(r.success, k == MAX_STEPS);
            assert_eq!(r.truncated, k == MAX_STEPS);
        }
        assert!(env.step(None).is_err());
    }

    #[test]
    fn same_seed_same_trajectory() {
        let run = |seed: u64| {
            let mut env = env();
            env.reset(seed.wrapping_add(1));
            env.step(Some(&ActionPayload::Discrete(1))).unwrap();
            let mut out = vec![env.reset(seed)];
            for k in 0..40u32 {
                let r = env.step(Some(&ActionPayload::Discrete(k / 3 % 2))).unwrap();
                let done = r.done();
                out.push(r.observed);
                if done {
                    break;
                }
            }
            out
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3)[0], run(4)[0]);
    }

    #[test]
    fn reset_distribution() {
        let mut env = env();
        for seed in 0..200 {
            env.reset(seed);
            for v in env.state() {
                assert!((-0.05..0.05).contains(&v), "{v}");
            }
        }
    }

    #[test]
    fn invalid_actions_are_errors() {
        let mut env = env();
        let before = env.observe();
        for bad in [
            ActionPayload::Discrete(2),
            ActionPayload::JointEfforts(vec![10.0]),
            ActionPayload::JointEfforts(vec![f64::NAN]),
            ActionPayload::Gripper(0.5),
        ] {
            assert!(env.step(Some(&bad)).is_err(), "{bad:?}");
        }
        assert_eq!(env.observe(), before);
    }

    #[test]
    fn render_is_a_decodable_png() {
        let mut env = env();
        env.set_state([1.0, 0.0, 0.1, 0.0]);
        let image = env.render("front").unwrap();
        let (w, h, rgb) = decode_png(&image.data);
        assert_eq!((w, h), (DEFAULT_SIZE, DEFAULT_SIZE));
        assert_eq!(rgb.len(), (w * h * 3) as usize);
        // The cart (blue) is right of centre at x = 1 m: its centre is at column
        // 48 + 1 × 96/5.4 ≈ 65.8 and, 0.3 m below the image centre, row ≈ 53.3.
        let i = ((54 * w + 63) * 3) as usize;
        assert_eq!(&rgb[i..i + 3], &[51, 92, 204]);
        assert!(env.render("top").is_err());
    }
}

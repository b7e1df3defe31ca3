//! `pendulum-swingup`: a torque-limited pendulum that must be swung up and held upright, with
//! the constants of gymnasium's `Pendulum-v1`.
//!
//! Model: a uniform rod (mass `m = 1 kg`, length `l = 1 m`, so `I = m l² / 3` about the pivot)
//! on a revolute rapier3d multibody joint about the world `+z` axis, gravity `g = 10 m/s²` along
//! `-y`. The joint position `θ` is 0 with the rod pointing straight up and grows
//! counter-clockwise seen from the camera (`+z` towards the viewer); it is reported wrapped to
//! `[-π, π)`. The equation of motion is gymnasium's, `θ̈ = 3g/(2l) sin θ + 3/(m l²) u`.
//! The robot is `config/robots/pendulum.urdf` + `.toml`: the multibody link is built from the
//! URDF's joint (axis, origin, velocity limit) and inertial values, and a test checks that they
//! are gymnasium's constants.
//!
//! - Action: `JointEfforts([u])`, `u ∈ [-2, 2]` N·m. Neutral action (`None`): `u = 0`.
//! - Step: 0.05 s (20 Hz), simulated as [`SUBSTEPS`] semi-implicit Euler substeps; the joint
//!   speed is clamped to ±8 rad/s after every substep, as gymnasium clamps after its update.
//! - Reward: `-(θ² + 0.1 θ̇² + 0.001 u²)`, from the state *before* the step (gymnasium's
//!   convention), with `θ` wrapped to `[-π, π)`.
//! - Success (terminates the episode): the state after each of the last
//!   [`SUCCESS_HOLD_STEPS`] consecutive steps had `|θ| < 0.1 rad` and `|θ̇| < 1 rad/s`, i.e. the
//!   rod has been held upright and nearly still for one second.
//! - Truncation: after 200 steps (10 s) without success.
//! - Reset: `θ ~ U(-π, π)`, `θ̇ ~ U(-1, 1)` rad/s from the seed.
//! - End effector: the rod tip, `(-l sin θ, l cos θ, 0)` in the base frame (pivot at the origin),
//!   oriented as the rod.

use corral_wire::record::{ActionKind, ActionSpace, CameraImage, Pose, RobotState};
use corral_wire::teleop_to_worker::ActionPayload;
use rapier3d::prelude::Vector;

use crate::physics::{Chain, LinkSpec};
use crate::render::{Canvas, DEFAULT_SIZE};
use crate::{
    Env, EnvSpec, Observed, PENDULUM_SWINGUP, SimError, StepResult, check_camera, validate_action,
    wrap_angle,
};
use corral_wire::rng::SplitMix64;

/// Gravity, m/s².
pub(crate) const GRAVITY: f64 = 10.0;
/// Rod mass, kg.
pub(crate) const MASS: f64 = 1.0;
/// Rod length, m.
pub(crate) const LENGTH: f64 = 1.0;
/// Torque limit, N·m.
pub(crate) const MAX_TORQUE: f64 = 2.0;
/// Joint speed limit, rad/s (the model takes it from the URDF; a test checks they agree).
#[cfg_attr(not(test), allow(dead_code))]
pub(crate) const MAX_SPEED: f64 = 8.0;
/// Control period, s.
pub(crate) const DT: f64 = 0.05;
/// Physics substeps per control step (5 ms each).
pub(crate) const SUBSTEPS: u32 = 10;
/// Truncation limit, steps.
pub(crate) const MAX_STEPS: u32 = 200;
/// Success: `|θ|` below this, rad.
pub(crate) const SUCCESS_ANGLE: f64 = corral_wire::tasks::PENDULUM_UPRIGHT_ANGLE;
/// Success: `|θ̇|` below this, rad/s.
pub(crate) const SUCCESS_SPEED: f64 = corral_wire::tasks::PENDULUM_UPRIGHT_SPEED;
/// Success: for this many consecutive steps (1 s at 20 Hz).
pub(crate) const SUCCESS_HOLD_STEPS: u32 = corral_wire::tasks::PENDULUM_HOLD_STEPS;

/// The pendulum swing-up environment.
#[derive(Debug)]
pub(crate) struct Pendulum {
    spec: EnvSpec,
    links: [LinkSpec; 1],
    chain: Chain,
    steps: u32,
    upright_steps: u32,
    done: bool,
}

/// The rod and its hinge, from `config/robots/pendulum.urdf`.
fn links() -> Result<[LinkSpec; 1], SimError> {
    let robot = crate::embodiment::builtin("pendulum")?;
    Ok([LinkSpec::from_urdf(&robot.chain_link("hinge")?, None)])
}

fn build_chain(links: &[LinkSpec]) -> Result<Chain, SimError> {
    Chain::new(
        Vector::new(0.0, -(GRAVITY as f32), 0.0),
        DT,
        SUBSTEPS,
        links,
    )
}

impl Pendulum {
    pub(crate) fn new() -> Result<Self, SimError> {
        let spec = EnvSpec {
            task_id: PENDULUM_SWINGUP.to_owned(),
            embodiment: "pendulum".to_owned(),
            instruction: "swing the pendulum up and balance it upright".to_owned(),
            joint_names: vec!["hinge".to_owned()],
            action_space: ActionSpace {
                kind: ActionKind::JointEfforts,
                low: vec![-MAX_TORQUE],
                high: vec![MAX_TORQUE],
                names: vec!["hinge".to_owned()],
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
            upright_steps: 0,
            done: false,
        };
        env.reset(0);
        Ok(env)
    }

    /// Puts the pendulum at `theta` (rad, 0 = upright) with `theta_dot` (rad/s) and restarts
    /// the episode clock.
    pub(crate) fn set_state(&mut self, theta: f64, theta_dot: f64) {
        // A fresh chain makes the state exactly a function of the arguments, whatever ran
        // before. Building it cannot fail for this constant model (`new` built one already);
        // if it ever did, the old chain is reused.
        if let Ok(chain) = build_chain(&self.links) {
            self.chain = chain;
        }
        self.chain.set_state(&[theta], &[theta_dot]);
        self.steps = 0;
        self.upright_steps = 0;
        self.done = false;
    }

    /// `(θ wrapped, θ̇)` now.
    fn theta(&self) -> (f64, f64) {
        let q = self.chain.positions().first().copied().unwrap_or(f64::NAN);
        let v = self.chain.velocities().first().copied().unwrap_or(f64::NAN);
        (wrap_angle(q), v)
    }

    fn tip_pose(&self) -> Option<Pose> {
        self.chain.link_tip_pose(0, LENGTH)
    }
}

impl Env for Pendulum {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Observed {
        let mut rng = SplitMix64::new(seed);
        let theta = rng.uniform(-std::f64::consts::PI, std::f64::consts::PI);
        let theta_dot = rng.uniform(-1.0, 1.0);
        self.set_state(theta, theta_dot);
        self.observe()
    }

    fn observe(&self) -> Observed {
        let (theta, theta_dot) = self.theta();
        Observed {
            state: RobotState {
                joint_positions: vec![theta],
                joint_velocities: vec![theta_dot],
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
        let torque = match action {
            None => 0.0,
            Some(action) => {
                validate_action(&self.spec.action_space, action)?;
                // Validated: exactly one finite value within the bounds.
                action.values().first().copied().unwrap_or(0.0)
            }
        };
        let (theta, theta_dot) = self.theta();
        let reward = -(theta * theta + 0.1 * theta_dot * theta_dot + 0.001 * torque * torque);

        self.chain.step(&[torque]);
        self.steps += 1;

        let (theta, theta_dot) = self.theta();
        if !(theta.is_finite() && theta_dot.is_finite()) {
            self.done = true;
            return Err(SimError::Physics {
                reason: format!("non-finite pendulum state θ = {theta}, θ̇ = {theta_dot}"),
            });
        }
        if theta.abs() < SUCCESS_ANGLE && theta_dot.abs() < SUCCESS_SPEED {
            self.upright_steps += 1;
        } else {
            self.upright_steps = 0;
        }
        let success = self.upright_steps >= SUCCESS_HOLD_STEPS;
        let terminated = success;
        let truncated = !terminated && self.steps >= MAX_STEPS;
        self.done = terminated || truncated;
        Ok(StepResult {
            observed: self.observe(),
            executed: vec![torque],
            reward,
            success,
            terminated,
            truncated,
        })
    }

    fn render(&self, camera: &str) -> Result<CameraImage, SimError> {
        check_camera(&self.spec, camera)?;
        let (theta, _) = self.theta();
        let size = DEFAULT_SIZE;
        // ±1.3 m around the pivot.
        let mut canvas = Canvas::new(
            size,
            size,
            [236, 236, 230],
            f64::from(size) / 2.6,
            [0.0, 0.0],
        );
        // A faint upright marker: where the rod should end up.
        canvas.capsule([0.0, 0.0], [0.0, 1.15 * LENGTH], 0.012, [200, 200, 190]);
        let tip = [-LENGTH * theta.sin(), LENGTH * theta.cos()];
        canvas.capsule([0.0, 0.0], tip, 0.07, [204, 77, 64]);
        canvas.disc(tip, 0.09, [150, 40, 30]);
        canvas.disc([0.0, 0.0], 0.06, [40, 40, 40]);
        canvas.into_image(camera)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::decode_png;

    /// gymnasium `Pendulum-v1.step`, verbatim: semi-implicit Euler over `dt`.
    fn gym_step(th: f64, thdot: f64, u: f64, dt: f64) -> (f64, f64) {
        let (g, m, l) = (GRAVITY, MASS, LENGTH);
        let u = u.clamp(-MAX_TORQUE, MAX_TORQUE);
        let newthdot = (thdot + (3.0 * g / (2.0 * l) * th.sin() + 3.0 / (m * l * l) * u) * dt)
            .clamp(-MAX_SPEED, MAX_SPEED);
        (th + newthdot * dt, newthdot)
    }

    fn ang_diff(a: f64, b: f64) -> f64 {
        wrap_angle(a - b).abs()
    }

    fn env() -> Pendulum {
        Pendulum::new().unwrap()
    }

    #[test]
    fn matches_gymnasium_update_at_the_substep() {
        // Same update rule at the same 5 ms step. What separates the two is f32 arithmetic and
        // rapier's velocity-dependent (Coriolis) terms: measured worst over these 0.5 s,
        // 6e-5 rad and 2e-4 rad/s, growing with speed (relative error ~3e-5).
        let mut env = env();
        let (mut th, mut thdot) = (2.0, -0.5);
        env.set_state(th, thdot);
        let mut worst: (f64, f64) = (0.0, 0.0);
        for k in 0..10 {
            let u = [1.5, -2.0, 0.0, 0.7, 2.0][k % 5];
            env.step(Some(&ActionPayload::JointEfforts(vec![u])))
                .unwrap();
            for _ in 0..SUBSTEPS {
                (th, thdot) = gym_step(th, thdot, u, DT / f64::from(SUBSTEPS));
            }
            let (sim_th, sim_thdot) = env.theta();
            worst.0 = worst.0.max(ang_diff(sim_th, th));
            worst.1 = worst.1.max((sim_thdot - thdot).abs());
        }
        eprintln!(
            "pendulum vs gymnasium at the substep, worst |Δθ|, |Δθ̇| over 10 steps: {worst:?}"
        );
        assert!(worst.0 < 1e-3 && worst.1 < 1e-3, "worst error {worst:?}");
    }

    #[test]
    fn close_to_gymnasium_coarse_update_over_a_few_steps() {
        // gymnasium takes one 50 ms Euler step where we take ten 5 ms ones; the difference is
        // the coarse step's discretisation error, about θ̈ dt² / 2 ≈ 0.01 rad per step here.
        // Measured worst over these 5 steps: 0.049 rad and 0.012 rad/s.
        let mut env = env();
        let (mut th, mut thdot) = (0.5, 0.0);
        env.set_state(th, thdot);
        let mut worst: (f64, f64) = (0.0, 0.0);
        for k in 0..5 {
            let u = if k % 2 == 0 { 1.0 } else { -1.0 };
            env.step(Some(&ActionPayload::JointEfforts(vec![u])))
                .unwrap();
            (th, thdot) = gym_step(th, thdot, u, DT);
            let (sim_th, sim_thdot) = env.theta();
            worst.0 = worst.0.max(ang_diff(sim_th, th));
            worst.1 = worst.1.max((sim_thdot - thdot).abs());
            assert!(
                ang_diff(sim_th, th) < 0.08 && (sim_thdot - thdot).abs() < 0.05,
                "step {k}: sim ({sim_th}, {sim_thdot}) vs gym ({th}, {thdot})"
            );
        }
        eprintln!("pendulum vs gymnasium's 50 ms step, worst |Δθ|, |Δθ̇| over 5 steps: {worst:?}");
    }

    #[test]
    fn urdf_states_gymnasium_constants() {
        let robot = crate::embodiment::builtin("pendulum").unwrap();
        let rod = robot.chain_link("hinge").unwrap();
        assert_eq!(rod.mass, MASS);
        assert_eq!(rod.com, [0.0, LENGTH / 2.0, 0.0]);
        assert!((rod.inertia[0] - MASS * LENGTH * LENGTH / 12.0).abs() < 1e-15);
        assert_eq!(rod.joint.effort, MAX_TORQUE);
        assert_eq!(rod.joint.velocity, MAX_SPEED);
        assert_eq!(rod.axis, [0.0, 0.0, 1.0]);
        assert_eq!(robot.declaration.control_rate_hz, 1.0 / DT);
    }

    #[test]
    fn speed_is_clamped() {
        let mut env = env();
        env.set_state(0.0, 7.9);
        for _ in 0..20 {
            let r = env
                .step(Some(&ActionPayload::JointEfforts(vec![2.0])))
                .unwrap();
            let v = r.observed.state.joint_velocities[0];
            assert!(v.abs() <= MAX_SPEED + 1e-5, "{v}");
        }
    }

    #[test]
    fn same_seed_same_trajectory() {
        let run = |seed: u64| {
            let mut env = env();
            // Dirty the environment first: the episode must not depend on history.
            env.reset(seed ^ 0xdead);
            for _ in 0..7 {
                env.step(Some(&ActionPayload::JointEfforts(vec![1.3])))
                    .unwrap();
            }
            let mut out = vec![env.reset(seed)];
            for k in 0..50 {
                let u = ((k as f64) * 0.37).sin() * 2.0;
                let r = env
                    .step(Some(&ActionPayload::JointEfforts(vec![u])))
                    .unwrap();
                out.push(r.observed);
            }
            out
        };
        assert_eq!(run(11), run(11));
        assert_ne!(run(11)[0], run(12)[0]);
    }

    #[test]
    fn reset_distribution() {
        let mut env = env();
        for seed in 0..200 {
            let obs = env.reset(seed);
            let th = obs.state.joint_positions[0];
            let thdot = obs.state.joint_velocities[0];
            assert!((-std::f64::consts::PI..std::f64::consts::PI).contains(&th));
            assert!((-1.0..=1.0).contains(&thdot));
        }
    }

    #[test]
    fn reward_follows_the_pre_step_state() {
        let mut env = env();
        env.set_state(1.0, -2.0);
        let r = env
            .step(Some(&ActionPayload::JointEfforts(vec![2.0])))
            .unwrap();
        let expected = -(1.0 + 0.1 * 4.0 + 0.001 * 4.0);
        assert!(
            (r.reward - expected).abs() < 1e-6,
            "{} vs {expected}",
            r.reward
        );
        assert_eq!(r.executed, vec![2.0]);
        assert!((r.observed.sim_time_s - DT).abs() < 1e-12);
    }

    #[test]
    fn tip_pose_follows_theta() {
        let mut env = env();
        env.set_state(0.8, 0.0);
        let obs = env.observe();
        let pose = obs.state.ee_pose.unwrap();
        assert!((pose.position[0] + 0.8f64.sin()).abs() < 1e-5, "{pose:?}");
        assert!((pose.position[1] - 0.8f64.cos()).abs() < 1e-5, "{pose:?}");
        // Rotation of 0.8 rad about +z.
        assert!(
            (pose.orientation[2] - 0.4f64.sin()).abs() < 1e-5,
            "{pose:?}"
        );
        assert!(
            (pose.orientation[3] - 0.4f64.cos()).abs() < 1e-5,
            "{pose:?}"
        );
    }

    #[test]
    fn neutral_action_lets_it_fall() {
        let mut env = env();
        env.set_state(0.05, 0.0);
        let r = env.step(None).unwrap();
        assert_eq!(r.executed, vec![0.0]);
        assert!(r.observed.state.joint_positions[0] > 0.05);
    }

    #[test]
    fn held_upright_succeeds_and_terminates() {
        let mut env = env();
        env.set_state(0.0, 0.0);
        // At exact balance with zero torque the rod stays up (unstable, but nothing perturbs
        // it), so success comes exactly at the hold length.
        for k in 1..=SUCCESS_HOLD_STEPS {
            let r = env.step(None).unwrap();
            assert_eq!(r.success, k == SUCCESS_HOLD_STEPS, "step {k}");
            assert_eq!(r.terminated, r.success);
            assert!(!r.truncated);
        }
        let err = env.step(None).unwrap_err();
        assert!(matches!(err, SimError::EpisodeOver { steps: 20 }), "{err}");
    }

    #[test]
    fn truncates_at_the_step_limit() {
        let mut env = env();
        env.set_state(std::f64::consts::PI - 0.01, 0.0);
        for k in 1..=MAX_STEPS {
            let r = env.step(None).unwrap();
            assert!(!r.success && !r.terminated);
            assert_eq!(r.truncated, k == MAX_STEPS, "step {k}");
        }
        assert!(env.step(None).is_err());
        env.reset(3);
        env.step(None).unwrap();
    }

    #[test]
    fn invalid_actions_are_errors_and_leave_the_state_alone() {
        let mut env = env();
        env.reset(5);
        let before = env.observe();
        for bad in [
            ActionPayload::JointEfforts(vec![f64::NAN]),
            ActionPayload::JointEfforts(vec![2.5]),
            ActionPayload::JointEfforts(vec![0.0, 0.0]),
            ActionPayload::Discrete(1),
        ] {
            assert!(env.step(Some(&bad)).is_err(), "{bad:?}");
        }
        assert_eq!(env.observe(), before);
    }

    #[test]
    fn render_is_a_decodable_png_with_the_rod_in_it() {
        let mut env = env();
        env.set_state(0.0, 0.0);
        let image = env.render("front").unwrap();
        assert_eq!(image.camera, "front");
        assert_eq!(image.encoding, corral_wire::record::ImageEncoding::PngRgb8);
        let (w, h, rgb) = decode_png(&image.data);
        assert_eq!((w, h), (DEFAULT_SIZE, DEFAULT_SIZE));
        assert_eq!(rgb.len(), (w * h * 3) as usize);
        // Upright: the pixel a little above the centre is rod-coloured.
        let px = |x: u32, y: u32| {
            let i = ((y * w + x) * 3) as usize;
            [rgb[i], rgb[i + 1], rgb[i + 2]]
        };
        assert_eq!(px(48, 30), [204, 77, 64]);
        assert_eq!(px(5, 5), [236, 236, 230]);
        assert!(matches!(
            env.render("wrist"),
            Err(SimError::UnknownCamera { .. })
        ));
    }
}

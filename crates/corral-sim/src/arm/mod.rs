//! Table-top arm tasks: an embodiment from `config/robots/` (URDF + declaration) as a rapier
//! multibody in front of a table, with task objects, distractors, cameras and exact success
//! rules computed every step.
//!
//! | task id      | objects                         | success (terminates at once)                         | steps |
//! |--------------|---------------------------------|------------------------------------------------------|-------|
//! | `reach`      | `target` (marker, no collider)  | tool centre point within 5 cm of the target          | 150   |
//! | `push`       | `block`, `goal` (marker)        | block centre within 5 cm of the goal (xy), on table  | 400   |
//! | `lift`       | `cube`                          | cube 4 cm above its resting height                   | 250   |
//! | `pick-place` | `cube`, `coaster` (fixed disc)  | cube resting on the coaster within its radius, both fingers off it, gripper open | 500 |
//!
//! `reach` runs on every arm (`franka`, `ur5`, `planar2`); the others need a gripper. Distractors
//! (`distractor-<i>`) follow the task objects in [`crate::Observed::objects`].
//!
//! **Action spaces.** A task id selects the embodiment's default action space, the first it
//! declares (`end_effector_delta` for the arms); the suffix `-joints` (e.g. `lift-joints`)
//! selects `joint_positions` instead. End-effector delta: `[dx, dy, dz]` metres and
//! `[rx, ry, rz]` radians (axis-angle, base frame) per control step, plus the gripper command
//! `0` open … `1` closed when the robot has a gripper; it is solved into joint targets by
//! rapier's damped least-squares multibody IK starting from the previous targets, then clipped
//! to the joint limits, to each joint's speed limit over one step and to 0.06 rad (m) around
//! the measured position (so a blocked or torque-limited arm does not wind up its targets). Joint positions: one target per declared joint within its URDF
//! limits, then the gripper command. `None` (no action yet) holds the targets and the gripper.
//! [`crate::StepResult::executed`] is the joint targets the motors got, then the gripper
//! command when there is a gripper.
//!
//! **Observation.** Joint positions and velocities of the declared arm joints (finger joints
//! are not included: the gripper's opening and force are in [`corral_wire::record::GripperState`]),
//! the tool-centre-point pose as end-effector pose (base frame = world frame: the base is at
//! the origin, z up), the grip force (contact impulses on the fingers over the solver substep),
//! the object poses, and simulation time.
//!
//! **Reward** (dense; `d(·,·)` in metres): reach `-d(tcp, target)`; lift
//! `1 - tanh(10 d(tcp, cube)) + 0.25·grasped + 1·lifted fraction`; push
//! `1 - tanh(10 d(tcp, block)) + 2·(1 - tanh(5 d(block, goal)))`; pick-place
//! `1 - tanh(10 d(tcp, cube)) + 0.25·grasped + 2·(1 - tanh(5 d_xy(cube, coaster)))`. A step
//! that succeeds is worth the task's maximum (reach 1, lift 2.25, push 3, pick-place 3.25).
//!
//! **Randomisation** from the episode seed ([`crate::Randomization`]; off = the nominal scene):
//! robot start joints around home, task object positions, 0–N distractors (random shapes,
//! colours and places clear of the task objects), light colour/intensity/direction, camera
//! pose jitter. The world is rebuilt from scratch at every reset, so the same seed and actions
//! give bitwise-identical states.

mod expert;
mod render;
mod robot;
mod scene;
#[cfg(test)]
mod tests;

use std::cell::RefCell;

use corral_wire::record::{
    ActionKind, ActionSpace, CameraImage, GripperState, ObjectState, Pose as WirePose, RobotState,
};
use corral_wire::teleop_to_worker::ActionPayload;
use rapier3d::math::{Pose, Real, Vector};
use rapier3d::prelude::*;

use crate::config::{EnvConfig, EnvOptions};
use crate::embodiment::{ActionSpaceDecl, Embodiment, ee_axis_index};
use crate::{Env, EnvSpec, Observed, SimError, StepResult, check_camera, validate_action};

pub(crate) use expert::expert_for;
use robot::Robot;
use scene::{ObjectRole, SceneObject};

/// Id of the reaching task.
pub const REACH: &str = corral_wire::tasks::REACH;
/// Id of the pushing task.
pub const PUSH: &str = corral_wire::tasks::PUSH;
/// Id of the lifting task.
pub const LIFT: &str = corral_wire::tasks::LIFT;
/// Id of the pick-and-place task.
pub const PICK_PLACE: &str = corral_wire::tasks::PICK_PLACE;
/// Task-id suffix selecting the `joint_positions` action space.
pub const JOINTS_SUFFIX: &str = corral_wire::tasks::JOINTS_SUFFIX;

/// Solver substeps per control step (rapier's `num_solver_iterations`: one physics step per
/// control step, solved in this many substeps).
pub(crate) const SOLVER_SUBSTEPS: usize = 2;

/// Natural frequency of contact constraints, Hz.
const CONTACT_HZ: Real = 120.0;

/// The four arm tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum TaskKind {
    Reach,
    Push,
    Lift,
    PickPlace,
}

impl TaskKind {
    pub(crate) const ALL: [TaskKind; 4] = [
        TaskKind::Reach,
        TaskKind::Push,
        TaskKind::Lift,
        TaskKind::PickPlace,
    ];

    pub(crate) fn id(self) -> &'static str {
        match self {
            TaskKind::Reach => REACH,
            TaskKind::Push => PUSH,
            TaskKind::Lift => LIFT,
            TaskKind::PickPlace => PICK_PLACE,
        }
    }

    /// Task and whether the joint-position action space is asked for.
    pub(crate) fn parse(task_id: &str) -> Option<(TaskKind, bool)> {
        let (base, joints) = match task_id.strip_suffix(JOINTS_SUFFIX) {
            Some(base) => (base, true),
            None => (task_id, false),
        };
        Self::ALL
            .into_iter()
            .find(|t| t.id() == base)
            .map(|t| (t, joints))
    }

    pub(crate) fn needs_gripper(self) -> bool {
        !matches!(self, TaskKind::Reach)
    }

    pub(crate) fn max_steps(self) -> u32 {
        match self {
            TaskKind::Reach => 150,
            TaskKind::Push => 400,
            TaskKind::Lift => 250,
            TaskKind::PickPlace => 500,
        }
    }

    /// Whether `embodiment` can run this task.
    pub(crate) fn supports(self, embodiment: &Embodiment) -> bool {
        embodiment.is_arm() && (!self.needs_gripper() || embodiment.has_gripper())
    }
}

/// How actions become motor targets.
#[derive(Debug, Clone)]
enum Control {
    EndEffector,
    Joints,
}

/// A table-top arm environment.
pub(crate) struct ArmEnv {
    spec: EnvSpec,
    task: TaskKind,
    embodiment: Embodiment,
    options: EnvOptions,
    control: Control,
    dt: f64,
    world: PhysicsWorld,
    robot: Robot,
    objects: Vec<SceneObject>,
    q_target: Vec<f64>,
    gripper_cmd: f64,
    /// Ramped finger target, metres from closed.
    finger_target: f64,
    steps: u32,
    done: bool,
    /// Resting height of the task's manipulated object's centre, metres.
    rest_z: f64,
    /// Tool centre point at the home pose, world frame.
    home_tcp: Vector,
    scene: scene::Look,
    /// Bumped at every rebuild, so the renderer knows its meshes are stale.
    epoch: u64,
    renderer: RefCell<render::Renderer>,
}

impl ArmEnv {
    /// The environment `config` describes on `embodiment`, reset with seed 0.
    pub(crate) fn new(config: &EnvConfig, embodiment: Embodiment) -> Result<Self, SimError> {
        let (task, joints) =
            TaskKind::parse(&config.task_id).ok_or_else(|| SimError::InvalidConfig {
                reason: format!("{:?} is not an arm task", config.task_id),
            })?;
        if !task.supports(&embodiment) {
            return Err(SimError::UnsupportedEmbodiment {
                task_id: config.task_id.clone(),
                embodiment: embodiment.name.clone(),
                supported: Vec::new(),
            });
        }
        let wanted = if joints {
            "joint_positions"
        } else {
            embodiment
                .declaration
                .action_spaces
                .first()
                .map_or("", |a| a.name())
        };
        let (control, action_space) = match embodiment.action_space(wanted) {
            Some(ActionSpaceDecl::EndEffectorDelta {
                max_translation_m,
                max_rotation_rad,
                axes,
            }) => {
                let mut high = vec![*max_translation_m; 3];
                high.extend([*max_rotation_rad; 3]);
                if let Some(axes) = axes {
                    for (i, h) in high.iter_mut().enumerate() {
                        if !axes.iter().any(|a| ee_axis_index(a) == Some(i)) {
                            *h = 0.0;
                        }
                    }
                }
                let mut low: Vec<f64> = high.iter().map(|h| -h).collect();
                let mut names: Vec<String> = ["dx", "dy", "dz", "rx", "ry", "rz"]
                    .map(str::to_owned)
                    .to_vec();
                if embodiment.has_gripper() {
                    low.push(0.0);
                    high.push(1.0);
                    names.push("gripper".to_owned());
                }
                (
                    Control::EndEffector,
                    ActionSpace {
                        kind: ActionKind::EndEffectorDelta,
                        low,
                        high,
                        names,
                    },
                )
            }
            Some(ActionSpaceDecl::JointPositions) => {
                let mut low: Vec<f64> = embodiment.joints.iter().map(|j| j.lower).collect();
                let mut high: Vec<f64> = embodiment.joints.iter().map(|j| j.upper).collect();
                let mut names: Vec<String> =
                    embodiment.joints.iter().map(|j| j.name.clone()).collect();
                if embodiment.has_gripper() {
                    low.push(0.0);
                    high.push(1.0);
                    names.push("gripper".to_owned());
                }
                (
                    Control::Joints,
                    ActionSpace {
                        kind: ActionKind::JointPositions,
                        low,
                        high,
                        names,
                    },
                )
            }
            _ => {
                return Err(SimError::InvalidConfig {
                    reason: format!(
                        "task {:?} needs the {wanted} action space, which {} does not declare",
                        config.task_id, embodiment.declaration_file
                    ),
                });
            }
        };
        let spec = EnvSpec {
            task_id: config.task_id.clone(),
            embodiment: embodiment.name.clone(),
            instruction: scene::instruction(task),
            joint_names: embodiment.joints.iter().map(|j| j.name.clone()).collect(),
            action_space,
            control_rate_hz: embodiment.declaration.control_rate_hz,
            max_steps: task.max_steps(),
            cameras: embodiment
                .declaration
                .cameras
                .iter()
                .map(|c| c.name.clone())
                .collect(),
        };
        let dt = 1.0 / embodiment.declaration.control_rate_hz;
        let mut world = PhysicsWorld::new();
        let home = embodiment.declaration.home.clone();
        let robot = Robot::insert(&mut world, &embodiment, &home)?;
        let home_tcp = robot
            .tcp_pose(&world)
            .map_or(Vector::ZERO, |p| p.translation);
        let mut env = Self {
            spec,
            task,
            options: config.options.clone(),
            control,
            dt,
            world,
            robot,
            objects: Vec::new(),
            q_target: home,
            gripper_cmd: 0.0,
            finger_target: 0.0,
            steps: 0,
            done: false,
            rest_z: 0.0,
            home_tcp,
            epoch: 0,
            scene: scene::Look::nominal(&embodiment),
            renderer: RefCell::new(render::Renderer::default()),
            embodiment,
        };
        env.rebuild(0)?;
        Ok(env)
    }

    /// Builds the world of episode `seed` from scratch.
    fn rebuild(&mut self, seed: u64) -> Result<(), SimError> {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = self.dt as Real;
        world.integration_parameters.num_solver_iterations = SOLVER_SUBSTEPS;
        // Stiffer contacts than rapier's default (30 Hz): fingers squeezing a cube must not
        // sink into it.
        world
            .integration_parameters
            .contact_softness
            .natural_frequency = CONTACT_HZ;
        let draw = scene::draw(
            self.task,
            &self.embodiment,
            self.home_tcp,
            &self.options.randomization,
            seed,
        );
        let robot = Robot::insert(&mut world, &self.embodiment, &draw.q0)?;
        let objects = scene::insert(&mut world, &draw);
        self.world = world;
        self.robot = robot;
        self.objects = objects;
        self.q_target = draw.q0;
        self.gripper_cmd = 0.0;
        self.finger_target = self.robot.open_finger_target();
        self.steps = 0;
        self.done = false;
        self.rest_z = draw.rest_z;
        self.scene = draw.look;
        self.epoch += 1;
        Ok(())
    }

    fn object(&self, role: ObjectRole) -> Option<&SceneObject> {
        self.objects.iter().find(|o| o.role == role)
    }

    fn object_pose(&self, role: ObjectRole) -> Option<Pose> {
        let o = self.object(role)?;
        self.world.bodies.get(o.body).map(|b| *b.position())
    }

    fn tcp(&self) -> Option<Vector> {
        self.robot.tcp_pose(&self.world).map(|p| p.translation)
    }

    /// Success and reward of the current state.
    fn evaluate(&self) -> (bool, f64) {
        let tcp = self.tcp().unwrap_or(Vector::splat(f32::NAN));
        let d = |a: Vector, b: Vector| f64::from(a.distance(b));
        let d_xy = |a: Vector, b: Vector| f64::from((a - b).truncate().length());
        let near = |x: f64| 1.0 - (10.0 * x).tanh();
        let grasped = |role: ObjectRole| {
            self.object(role)
                .and_then(|o| o.collider)
                .is_some_and(|c| self.robot.fingers_touch(&self.world, c))
        };
        match self.task {
            TaskKind::Reach => {
                let target = self
                    .object_pose(ObjectRole::Target)
                    .map_or(Vector::ZERO, |p| p.translation);
                let dist = d(tcp, target);
                let success = dist < corral_wire::tasks::REACH_RADIUS_M;
                (success, if success { 1.0 } else { -dist })
            }
            TaskKind::Lift => {
                let cube = self
                    .object_pose(ObjectRole::Cube)
                    .map_or(Vector::ZERO, |p| p.translation);
                let height = f64::from(cube.z) - self.rest_z;
                let success = height > corral_wire::tasks::LIFT_HEIGHT_M;
                let grasp = if grasped(ObjectRole::Cube) { 0.25 } else { 0.0 };
                let reward = if success {
                    2.25
                } else {
                    near(d(tcp, cube)) + grasp + (height / 0.04).clamp(0.0, 1.0)
                };
                (success, reward)
            }
            TaskKind::Push => {
                let block = self
                    .object_pose(ObjectRole::Block)
                    .map_or(Vector::ZERO, |p| p.translation);
                let goal = self
                    .object_pose(ObjectRole::Goal)
                    .map_or(Vector::ZERO, |p| p.translation);
                let dist = d_xy(block, goal);
                let on_table =
                    block.z > 0.0 && f64::from(block.z) < corral_wire::tasks::PUSH_MAX_Z_M;
                let success = dist < corral_wire::tasks::PUSH_RADIUS_M && on_table;
                let reward = if success {
                    3.0
                } else {
                    near(d(tcp, block)) + 2.0 * (1.0 - (5.0 * dist).tanh())
                };
                (success, reward)
            }
            TaskKind::PickPlace => {
                let cube = self
                    .object_pose(ObjectRole::Cube)
                    .map_or(Vector::ZERO, |p| p.translation);
                let coaster = self
                    .object_pose(ObjectRole::Coaster)
                    .map_or(Vector::ZERO, |p| p.translation);
                let dist = d_xy(cube, coaster);
                let resting_z = scene::COASTER_TOP + scene::CUBE_HALF;
                let resting = (f64::from(cube.z) - resting_z).abs()
                    < corral_wire::tasks::PICK_PLACE_RESTING_TOLERANCE_M;
                let still = self
                    .object(ObjectRole::Cube)
                    .and_then(|o| self.world.bodies.get(o.body))
                    .is_some_and(|b| b.linvel().length() < 0.05);
                let released = self.robot.gripper_width(&self.world)
                    > 2.0 * scene::CUBE_HALF + corral_wire::tasks::RELEASE_CLEARANCE_M
                    && !self
                        .object(ObjectRole::Cube)
                        .and_then(|o| o.collider)
                        .is_some_and(|c| self.robot.any_finger_touches(&self.world, c));
                let success = dist < scene::COASTER_RADIUS && resting && still && released;
                let grasp = if grasped(ObjectRole::Cube) { 0.25 } else { 0.0 };
                let reward = if success {
                    3.25
                } else {
                    near(d(tcp, cube)) + grasp + 2.0 * (1.0 - (5.0 * dist).tanh())
                };
                (success, reward)
            }
        }
    }

    /// Motor targets for `action` (validated).
    fn targets(&self, action: &ActionPayload) -> (Vec<f64>, f64) {
        let n = self.robot.joints.len();
        match (&self.control, action) {
            (
                Control::EndEffector,
                ActionPayload::EndEffectorDelta {
                    translation,
                    rotation,
                    gripper,
                },
            ) => {
                let v = |a: &[f64; 3]| Vector::new(a[0] as Real, a[1] as Real, a[2] as Real);
                let q = self.robot.solve_ik(
                    &self.world,
                    &self.q_target,
                    v(translation),
                    v(rotation),
                    self.dt,
                );
                (q, gripper.unwrap_or(self.gripper_cmd))
            }
            (Control::Joints, ActionPayload::JointPositions(values)) => {
                let q: Vec<f64> = values
                    .iter()
                    .take(n)
                    .zip(&self.robot.joints)
                    .map(|(v, s)| v.clamp(s.info.lower, s.info.upper))
                    .collect();
                let g = values.get(n).copied().unwrap_or(self.gripper_cmd);
                (q, g)
            }
            // Unreachable after validation; hold.
            _ => (self.q_target.clone(), self.gripper_cmd),
        }
    }
}

impl std::fmt::Debug for ArmEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ArmEnv")
            .field("task", &self.task)
            .field("embodiment", &self.embodiment.name)
            .field("steps", &self.steps)
            .field("objects", &self.objects.len())
            .finish_non_exhaustive()
    }
}

fn wire_pose(p: &Pose) -> WirePose {
    let t = p.translation;
    let r = p.rotation;
    WirePose {
        position: [f64::from(t.x), f64::from(t.y), f64::from(t.z)],
        orientation: [
            f64::from(r.x),
            f64::from(r.y),
            f64::from(r.z),
            f64::from(r.w),
        ],
    }
}

impl Env for ArmEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Observed {
        // The model was built once in `new`, so rebuilding it cannot fail; if it ever did, the
        // previous world stays and the episode starts from it.
        let _ = self.rebuild(seed);
        self.observe()
    }

    fn observe(&self) -> Observed {
        let gripper = self.embodiment.has_gripper().then(|| GripperState {
            width_m: self.robot.gripper_width(&self.world),
            force_n: self
                .robot
                .grip_force(&self.world, self.dt / SOLVER_SUBSTEPS as f64),
        });
        Observed {
            state: RobotState {
                joint_positions: self.robot.positions(&self.world),
                joint_velocities: self.robot.velocities(&self.world),
                ee_pose: self.robot.tcp_pose(&self.world).map(|p| wire_pose(&p)),
            },
            gripper,
            objects: self
                .objects
                .iter()
                .filter(|o| o.role != ObjectRole::Table)
                .filter_map(|o| {
                    self.world.bodies.get(o.body).map(|b| ObjectState {
                        name: o.name.clone(),
                        pose: wire_pose(b.position()),
                    })
                })
                .collect(),
            sim_time_s: f64::from(self.steps) * self.dt,
        }
    }

    fn step(&mut self, action: Option<&ActionPayload>) -> Result<StepResult, SimError> {
        if self.done {
            return Err(SimError::EpisodeOver { steps: self.steps });
        }
        let (q, gripper) = match action {
            None => (self.q_target.clone(), self.gripper_cmd),
            Some(action) => {
                validate_action(&self.spec.action_space, action)?;
                self.targets(action)
            }
        };
        let finger = self
            .robot
            .finger_target(self.finger_target, gripper, self.dt);
        self.robot.command(&mut self.world, &q, finger);
        self.world.step();
        self.finger_target = finger;
        self.steps += 1;
        self.q_target = q;
        self.gripper_cmd = gripper;

        let positions = self.robot.positions(&self.world);
        if positions.iter().any(|p| !p.is_finite()) {
            self.done = true;
            return Err(SimError::Physics {
                reason: format!("non-finite joint positions {positions:?}"),
            });
        }
        let (success, reward) = self.evaluate();
        let terminated = success;
        let truncated = !terminated && self.steps >= self.spec.max_steps;
        self.done = terminated || truncated;
        let mut executed = self.q_target.clone();
        if self.embodiment.has_gripper() {
            executed.push(self.gripper_cmd);
        }
        Ok(StepResult {
            observed: self.observe(),
            executed,
            reward,
            success,
            terminated,
            truncated,
        })
    }

    fn render(&self, camera: &str) -> Result<CameraImage, SimError> {
        check_camera(&self.spec, camera)?;
        let mut renderer = self.renderer.borrow_mut();
        let mut images = renderer.render(self, camera, false)?;
        images.pop().ok_or_else(|| SimError::InvalidFrame {
            reason: format!("camera {camera:?} produced no frame"),
        })
    }

    fn frames(&mut self) -> Result<Vec<CameraImage>, SimError> {
        let depth = self.options.cameras.depth;
        let mut renderer = self.renderer.borrow_mut();
        let mut out = Vec::new();
        for camera in &self.spec.cameras {
            out.extend(renderer.render(self, camera, depth)?);
        }
        Ok(out)
    }
}

/// The default arm for arm tasks.
pub(crate) const DEFAULT_ARM: &str = "franka";

/// The embodiment `config` names, or the default arm.
pub(crate) fn default_embodiment(config: &EnvConfig) -> String {
    if config.embodiment.is_empty() {
        DEFAULT_ARM.to_owned()
    } else {
        config.embodiment.clone()
    }
}

/// The embodiments (built in, then registered) arm task `task_id` runs on, the default arm
/// first; `None` if `task_id` is not an arm task.
pub(crate) fn embodiments_for(task_id: &str) -> Option<Vec<String>> {
    let (task, joints) = TaskKind::parse(task_id)?;
    let mut all: Vec<Embodiment> = crate::embodiment::builtin_names()
        .iter()
        .filter_map(|n| crate::embodiment::builtin(n).ok())
        .collect();
    all.extend(crate::embodiment::registered());
    all.sort_by_key(|e| (e.name != DEFAULT_ARM, e.name.clone()));
    Some(
        all.into_iter()
            .filter(|e| task.supports(e))
            .filter(|e| !joints || e.action_space("joint_positions").is_some())
            .map(|e| e.name)
            .collect(),
    )
}

/// Builds arm task `config` (options validated, embodiment checked by the registry).
pub(crate) fn build(config: &EnvConfig) -> Result<Box<dyn Env>, SimError> {
    let embodiment = crate::embodiment::find(&default_embodiment(config))?;
    Ok(Box::new(ArmEnv::new(config, embodiment)?))
}

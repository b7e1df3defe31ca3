//! One embodiment in a rapier world: the URDF inserted as a multibody (reduced coordinates),
//! its declared joints driven by position motors, inverse kinematics for end-effector deltas,
//! the gripper and its contact force.
//!
//! The base link is fixed at the world origin, so world and base frame coincide. Robot links
//! are gravity-compensated (their gravity scale is 0, as a robot's own controller compensates
//! its weight); everything else in the world falls. Self-contacts are off; links touch the
//! table and the objects.

use rapier3d::glamx::Quat;
use rapier3d::math::{DVector, Pose, Real, Vector};
use rapier3d::prelude::*;
use rapier3d_urdf::{UrdfLoaderOptions, UrdfMultibodyOptions, UrdfRobot};

use crate::SimError;
use crate::embodiment::{ActionSpaceDecl, Embodiment, JointInfo, JointKind, ee_axis_index};

/// Friction coefficient of every robot collider.
const ROBOT_FRICTION: Real = 1.0;
/// Finger position servo: spring (N/m) and damper (N·s/m), force-based; the force is limited
/// by the declaration's `gripper.max_force_n`.
const FINGER_STIFFNESS: Real = 4000.0;
const FINGER_DAMPING: Real = 40.0;
/// Largest distance of a joint target from the joint's actual position, rad or m: an arm that
/// is blocked, or slower than the commands (torque-limited), does not wind up targets it would
/// later overshoot to.
const MAX_TARGET_LEAD: f64 = 0.06;

/// A declared joint inside the multibody.
#[derive(Debug, Clone)]
pub(crate) struct JointSlot {
    /// Link id in the multibody.
    link: usize,
    /// Index in the multibody's generalized coordinates.
    dof: usize,
    /// The free axis (rapier's 6-slot layout).
    axis: JointAxis,
    axis_index: usize,
    /// URDF limits.
    pub(crate) info: JointInfo,
    /// Rigid body of the child link.
    body: RigidBodyHandle,
}

/// The robot's part of a world.
#[derive(Debug, Clone)]
pub(crate) struct Robot {
    /// A joint of the multibody (to look it up).
    handle: MultibodyJointHandle,
    pub(crate) joints: Vec<JointSlot>,
    pub(crate) fingers: Vec<JointSlot>,
    /// End-effector link id and body, if an arm.
    ee: Option<(usize, RigidBodyHandle)>,
    /// Tool centre point in the ee link's frame.
    tcp_offset: Pose,
    /// Colliders of the robot, with the name of their link.
    pub(crate) colliders: Vec<(ColliderHandle, String)>,
    pub(crate) finger_colliders: Vec<ColliderHandle>,
    /// Link name → body.
    link_bodies: Vec<(String, RigidBodyHandle)>,
    /// Bodies of the arm joints' links (the only ones IK moves).
    arm_bodies: Vec<RigidBodyHandle>,
    /// IK options (constrained axes from the declaration).
    ik: InverseKinematicsOption,
    gains: (Real, Real),
    max_width_m: f64,
    max_force_n: f64,
}

impl Robot {
    /// Inserts `embodiment` into `world` at rest at `q` (declared joint order; fingers open).
    pub(crate) fn insert(
        world: &mut PhysicsWorld,
        embodiment: &Embodiment,
        q: &[f64],
    ) -> Result<Self, SimError> {
        let physics = |reason: String| SimError::Physics { reason };
        let options = UrdfLoaderOptions {
            make_roots_fixed: true,
            collider_blueprint: ColliderBuilder::default()
                .density(0.0)
                .friction(ROBOT_FRICTION),
            rigid_body_blueprint: RigidBodyBuilder::dynamic()
                .gravity_scale(0.0)
                .can_sleep(false),
            ..UrdfLoaderOptions::default()
        };
        let urdf = UrdfRobot::from_robot(&embodiment.robot, options, std::path::Path::new("."));
        let link_names: Vec<String> = urdf
            .links
            .iter()
            .map(|l| {
                embodiment
                    .robot
                    .links
                    .get(l.urdf_link_index)
                    .map(|u| u.name.clone())
                    .unwrap_or_default()
            })
            .collect();
        let joint_names: Vec<String> = urdf
            .joints
            .iter()
            .map(|j| {
                embodiment
                    .robot
                    .joints
                    .get(j.source_urdf_joint_index())
                    .map(|u| u.name.clone())
                    .unwrap_or_default()
            })
            .collect();
        let handles = urdf.insert_using_multibody_joints(
            &mut world.bodies,
            &mut world.colliders,
            &mut world.multibody_joints,
            UrdfMultibodyOptions::DISABLE_SELF_CONTACTS,
        );
        let link_bodies: Vec<(String, RigidBodyHandle)> = link_names
            .iter()
            .zip(&handles.links)
            .map(|(n, l)| (n.clone(), l.body))
            .collect();
        let mut colliders = Vec::new();
        for (name, link) in link_names.iter().zip(&handles.links) {
            for c in &link.colliders {
                colliders.push((c.handle, name.clone()));
            }
        }
        let Some(handle) = handles.joints.iter().find_map(|j| j.joint) else {
            return Err(physics(format!(
                "{}: the URDF has no joint rapier accepted",
                embodiment.urdf_file
            )));
        };
        // The multibody settles its root (fixed base: no free coordinates) on its first forward
        // kinematics; coordinate indices are only final after that.
        {
            let PhysicsWorld {
                bodies,
                multibody_joints,
                ..
            } = &mut *world;
            if let Some((mb, _)) = multibody_joints.get_mut(handle) {
                mb.forward_kinematics(bodies, true);
                mb.update_rigid_bodies(bodies, true);
            }
        }
        let slot = |world: &PhysicsWorld, info: &JointInfo| -> Result<JointSlot, SimError> {
            let index = joint_names
                .iter()
                .position(|n| *n == info.name)
                .ok_or_else(|| physics(format!("joint {:?} was not loaded", info.name)))?;
            let joint = handles
                .joints
                .get(index)
                .ok_or_else(|| physics(format!("joint {:?} has no handle", info.name)))?;
            let jh = joint
                .joint
                .ok_or_else(|| physics(format!("joint {:?}: rapier refused it", info.name)))?;
            let (mb, link_id) = world
                .multibody_joints
                .get(jh)
                .ok_or_else(|| physics(format!("joint {:?}: no multibody", info.name)))?;
            let link = mb
                .link(link_id)
                .ok_or_else(|| physics(format!("joint {:?}: no link", info.name)))?;
            let (axis, axis_index) = match info.kind {
                JointKind::Revolute => (JointAxis::AngX, 3),
                JointKind::Prismatic => (JointAxis::LinX, 0),
            };
            Ok(JointSlot {
                link: link_id,
                dof: link.assembly_id(),
                axis,
                axis_index,
                info: info.clone(),
                body: joint.link2,
            })
        };
        let joints = embodiment
            .joints
            .iter()
            .map(|j| slot(world, j))
            .collect::<Result<Vec<_>, _>>()?;
        let fingers = embodiment
            .finger_joints
            .iter()
            .map(|j| slot(world, j))
            .collect::<Result<Vec<_>, _>>()?;
        let decl = &embodiment.declaration;
        let body_of = |name: &str| {
            link_bodies
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, b)| *b)
                .ok_or_else(|| physics(format!("link {name:?} has no body")))
        };
        let ee = match &decl.ee_link {
            None => None,
            Some(name) => {
                let body = body_of(name)?;
                let link_id = world
                    .multibody_joints
                    .rigid_body_link(body)
                    .map(|l| l.id)
                    .ok_or_else(|| physics(format!("link {name:?} is not in the multibody")))?;
                Some((link_id, body))
            }
        };
        let [tx, ty, tz] = decl.tcp_offset_m;
        let finger_bodies: Vec<RigidBodyHandle> = fingers.iter().map(|f| f.body).collect();
        let finger_colliders = colliders
            .iter()
            .filter(|(c, _)| {
                world
                    .colliders
                    .get(*c)
                    .and_then(|c| c.parent())
                    .is_some_and(|p| finger_bodies.contains(&p))
            })
            .map(|(c, _)| *c)
            .collect();
        let mut constrained = JointAxesMask::empty();
        let axes = decl.action_spaces.iter().find_map(|a| match a {
            ActionSpaceDecl::EndEffectorDelta { axes, .. } => Some(axes.clone()),
            _ => None,
        });
        let all = ["x", "y", "z", "rx", "ry", "rz"]
            .map(str::to_owned)
            .to_vec();
        let masks = [
            JointAxesMask::LIN_X,
            JointAxesMask::LIN_Y,
            JointAxesMask::LIN_Z,
            JointAxesMask::ANG_X,
            JointAxesMask::ANG_Y,
            JointAxesMask::ANG_Z,
        ];
        for a in axes.flatten().unwrap_or(all) {
            if let Some(i) = ee_axis_index(&a)
                && let Some(m) = masks.get(i)
            {
                constrained |= *m;
            }
        }
        let (max_width_m, max_force_n) = decl
            .gripper
            .as_ref()
            .map_or((0.0, 0.0), |g| (g.max_width_m, g.max_force_n));
        let robot = Self {
            handle,
            arm_bodies: joints.iter().map(|j| j.body).collect(),
            joints,
            fingers,
            ee,
            tcp_offset: Pose::from_translation(Vector::new(tx as Real, ty as Real, tz as Real)),
            colliders,
            finger_colliders,
            link_bodies,
            ik: InverseKinematicsOption {
                damping: 0.02,
                max_iters: 8,
                constrained_axes: constrained,
                epsilon_linear: 1.0e-4,
                epsilon_angular: 1.0e-3,
            },
            gains: (decl.motor.stiffness as Real, decl.motor.damping as Real),
            max_width_m,
            max_force_n,
        };
        if let Some(mb) = robot.multibody_mut(world) {
            // rapier adds a little default damping to angular dofs; the servo damps instead.
            mb.damping_mut().fill(0.0);
        }
        let open: Vec<f64> = robot.fingers.iter().map(|f| f.info.upper).collect();
        robot.set_positions(world, q, &open);
        robot.command(world, q, robot.open_finger_target());
        Ok(robot)
    }

    fn multibody<'w>(&self, world: &'w PhysicsWorld) -> Option<&'w Multibody> {
        world.multibody_joints.get(self.handle).map(|(mb, _)| mb)
    }

    fn multibody_mut<'w>(&self, world: &'w mut PhysicsWorld) -> Option<&'w mut Multibody> {
        world
            .multibody_joints
            .get_mut(self.handle)
            .map(|(mb, _)| mb)
    }

    fn coord(mb: &Multibody, slot: &JointSlot) -> f64 {
        mb.link(slot.link)
            .and_then(|l| l.joint.coords().get(slot.axis_index).copied())
            .map_or(f64::NAN, f64::from)
    }

    /// Joint positions (declared order), rad or m.
    pub(crate) fn positions(&self, world: &PhysicsWorld) -> Vec<f64> {
        match self.multibody(world) {
            Some(mb) => self.joints.iter().map(|s| Self::coord(mb, s)).collect(),
            None => vec![f64::NAN; self.joints.len()],
        }
    }

    fn velocities_of(&self, world: &PhysicsWorld, slots: &[JointSlot]) -> Vec<f64> {
        match self.multibody(world) {
            Some(mb) => {
                let v = mb.generalized_velocity();
                slots
                    .iter()
                    .map(|s| v.get(s.dof).copied().map_or(f64::NAN, f64::from))
                    .collect()
            }
            None => vec![f64::NAN; slots.len()],
        }
    }

    /// Joint velocities (declared order), rad/s or m/s.
    pub(crate) fn velocities(&self, world: &PhysicsWorld) -> Vec<f64> {
        self.velocities_of(world, &self.joints)
    }

    /// Finger joint positions, metres from closed.
    pub(crate) fn finger_positions(&self, world: &PhysicsWorld) -> Vec<f64> {
        match self.multibody(world) {
            Some(mb) => self.fingers.iter().map(|s| Self::coord(mb, s)).collect(),
            None => vec![f64::NAN; self.fingers.len()],
        }
    }

    /// Teleports the joints to `q` and the fingers to `fingers` (metres), at rest.
    pub(crate) fn set_positions(&self, world: &mut PhysicsWorld, q: &[f64], fingers: &[f64]) {
        let PhysicsWorld {
            bodies,
            multibody_joints,
            ..
        } = world;
        let Some((mb, _)) = multibody_joints.get_mut(self.handle) else {
            return;
        };
        let mut disp: Vec<Real> = vec![0.0; mb.ndofs()];
        for (slot, target) in self
            .joints
            .iter()
            .zip(q)
            .chain(self.fingers.iter().zip(fingers))
        {
            let now = Self::coord(mb, slot);
            if let Some(d) = disp.get_mut(slot.dof) {
                *d = (target - now) as Real;
            }
        }
        mb.apply_displacements(&disp);
        mb.generalized_velocity_mut().fill(0.0);
        mb.forward_kinematics(bodies, false);
        mb.update_rigid_bodies(bodies, true);
    }

    /// Finger target (metres from closed, the same for every finger) for gripper command
    /// `gripper` (0 = open, 1 = closed), moved from `previous` by at most the fingers' speed
    /// limit over `dt` seconds: the gripper closes at its rated speed instead of slamming.
    pub(crate) fn finger_target(&self, previous: f64, gripper: f64, dt: f64) -> f64 {
        let Some(f) = self.fingers.first() else {
            return 0.0;
        };
        let g = gripper.clamp(0.0, 1.0);
        let desired = (1.0 - g) * f.info.upper + g * f.info.lower;
        let step = f.info.velocity * dt;
        previous + (desired - previous).clamp(-step, step)
    }

    /// The finger target of a fully open gripper, metres.
    pub(crate) fn open_finger_target(&self) -> f64 {
        self.fingers.first().map_or(0.0, |f| f.info.upper)
    }

    /// Sets the motor targets: joints to `q` (rad or m, declared order), every finger to
    /// `finger` metres from closed.
    pub(crate) fn command(&self, world: &mut PhysicsWorld, q: &[f64], finger: f64) {
        let (k, d) = self.gains;
        // rapier bounds a motor's impulse in every solver substep by `max_force × dt` with the
        // whole step's `dt`; dividing by the substeps makes the limit the declared force.
        let per_substep = super::SOLVER_SUBSTEPS.max(1) as Real;
        let max_force = self.max_force_n as Real / per_substep;
        let Some(mb) = self.multibody_mut(world) else {
            return;
        };
        for (slot, target) in self.joints.iter().zip(q) {
            if let Some(link) = mb.link_mut(slot.link) {
                link.joint
                    .data
                    .set_motor_model(slot.axis, MotorModel::AccelerationBased)
                    .set_motor_position(slot.axis, *target as Real, k, d)
                    .set_motor_max_force(slot.axis, slot.info.effort as Real / per_substep);
            }
        }
        for slot in &self.fingers {
            let target = finger.clamp(slot.info.lower, slot.info.upper);
            if let Some(link) = mb.link_mut(slot.link) {
                link.joint
                    .data
                    .set_motor_model(slot.axis, MotorModel::ForceBased)
                    .set_motor_position(slot.axis, target as Real, FINGER_STIFFNESS, FINGER_DAMPING)
                    .set_motor_max_force(slot.axis, max_force);
            }
        }
    }

    /// World pose of the tool centre point, if an arm.
    pub(crate) fn tcp_pose(&self, world: &PhysicsWorld) -> Option<Pose> {
        let (_, body) = self.ee?;
        world
            .bodies
            .get(body)
            .map(|b| *b.position() * self.tcp_offset)
    }

    /// World pose of link `name`.
    pub(crate) fn link_pose(&self, world: &PhysicsWorld, name: &str) -> Option<Pose> {
        let body = self.link_bodies.iter().find(|(n, _)| n == name)?.1;
        world.bodies.get(body).map(|b| *b.position())
    }

    fn displacement_to(&self, mb: &Multibody, q: &[f64]) -> DVector {
        let mut disp = DVector::zeros(mb.ndofs());
        for (slot, target) in self.joints.iter().zip(q) {
            if let Some(d) = disp.get_mut(slot.dof) {
                *d = (target - Self::coord(mb, slot)) as Real;
            }
        }
        disp
    }

    /// Joint targets that move the TCP from where it is at `q_from` by `translation` (metres)
    /// and `rotation` (axis-angle, radians, world frame), by damped least-squares IK started at
    /// `q_from`; clipped to the joint limits, to the joint speed limits over `dt` seconds, and
    /// to [`MAX_TARGET_LEAD`] around the actual joint positions.
    pub(crate) fn solve_ik(
        &self,
        world: &PhysicsWorld,
        q_from: &[f64],
        translation: Vector,
        rotation: Vector,
        dt: f64,
    ) -> Vec<f64> {
        let (Some((link, _)), Some(mb)) = (self.ee, self.multibody(world)) else {
            return q_from.to_vec();
        };
        let mut disp = self.displacement_to(mb, q_from);
        let link_pose =
            mb.forward_kinematics_single_link(&world.bodies, link, Some(disp.as_slice()), None);
        let tcp = link_pose * self.tcp_offset;
        let target_tcp = Pose::from_parts(
            tcp.translation + translation,
            (Quat::from_scaled_axis(rotation) * tcp.rotation).normalize(),
        );
        let target_link = target_tcp * self.tcp_offset.inverse();
        let arm = &self.arm_bodies;
        mb.inverse_kinematics(
            &world.bodies,
            link,
            &self.ik,
            &target_link,
            |l| arm.contains(&l.rigid_body_handle()),
            &mut disp,
        );
        self.joints
            .iter()
            .zip(q_from)
            .map(|(slot, from)| {
                let now = Self::coord(mb, slot);
                let solved = now + disp.get(slot.dof).copied().map_or(0.0, f64::from);
                let step = slot.info.velocity * dt;
                let q = if solved.is_finite() { solved } else { *from };
                q.clamp(from - step, from + step)
                    .clamp(now - MAX_TARGET_LEAD, now + MAX_TARGET_LEAD)
                    .clamp(slot.info.lower, slot.info.upper)
            })
            .collect()
    }

    /// Opening between the fingers, metres (max width when every finger is at its upper limit).
    pub(crate) fn gripper_width(&self, world: &PhysicsWorld) -> f64 {
        let fingers = self.finger_positions(world);
        let span: f64 = self.fingers.iter().map(|f| f.info.upper).sum();
        if span <= 0.0 {
            return 0.0;
        }
        fingers.iter().sum::<f64>() / span * self.max_width_m
    }

    /// Grip force, N: the contact impulses on the finger colliders from anything but the robot
    /// in the last solver substep, divided by its length `substep_dt` seconds.
    pub(crate) fn grip_force(&self, world: &PhysicsWorld, substep_dt: f64) -> f64 {
        let robot: Vec<ColliderHandle> = self.colliders.iter().map(|(c, _)| *c).collect();
        let mut impulse = 0.0;
        for &finger in &self.finger_colliders {
            for pair in world.narrow_phase.contact_pairs_with(finger) {
                let other = if pair.collider1 == finger {
                    pair.collider2
                } else {
                    pair.collider1
                };
                if !robot.contains(&other) {
                    impulse += f64::from(pair.total_impulse_magnitude());
                }
            }
        }
        if substep_dt > 0.0 {
            impulse / substep_dt
        } else {
            0.0
        }
    }

    /// Whether every finger touches collider `other`.
    pub(crate) fn fingers_touch(&self, world: &PhysicsWorld, other: ColliderHandle) -> bool {
        !self.finger_colliders.is_empty()
            && self.finger_colliders.iter().all(|&f| {
                world
                    .narrow_phase
                    .contact_pair(f, other)
                    .is_some_and(|p| p.has_any_active_contact())
            })
    }

    /// Whether any finger touches collider `other`.
    pub(crate) fn any_finger_touches(&self, world: &PhysicsWorld, other: ColliderHandle) -> bool {
        self.finger_colliders.iter().any(|&f| {
            world
                .narrow_phase
                .contact_pair(f, other)
                .is_some_and(|p| p.has_any_active_contact())
        })
    }
}

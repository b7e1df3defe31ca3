//! A thin layer over rapier3d for the serial chains the environments are made of: a fixed base,
//! then links joined by one-degree-of-freedom multibody joints (reduced coordinates, so joint
//! positions and velocities are the simulation state, not derived from body poses).
//!
//! rapier3d is built with `f32`; the environments speak `f64` and convert at this boundary.

use rapier3d::prelude::*;

use crate::SimError;

/// Kind of a one-degree-of-freedom joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum JointKind {
    /// Rotation about the joint axis; position in radians.
    Revolute,
    /// Translation along the joint axis; position in metres.
    Prismatic,
}

/// How to build one link: its joint to the parent and its inertia.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LinkSpec {
    /// Index of the parent link, or `None` for the fixed base.
    pub(crate) parent: Option<usize>,
    /// Joint kind.
    pub(crate) kind: JointKind,
    /// Joint axis in the parent's frame (unit vector).
    pub(crate) axis: Vector,
    /// Joint anchor in the parent's frame, metres. The link's own frame origin sits on the joint.
    pub(crate) anchor: Vector,
    /// Mass, kg.
    pub(crate) mass: f32,
    /// Centre of mass in the link's frame, metres.
    pub(crate) com: Vector,
    /// Principal moments of inertia about the centre of mass, kg·m², in the link's frame axes.
    pub(crate) inertia: Vector,
    /// Speed limit of the joint (rad/s or m/s), enforced by clamping after every substep.
    pub(crate) max_speed: Option<f32>,
}

impl LinkSpec {
    /// The link of a URDF joint (see [`crate::embodiment::Embodiment::chain_link`]), attached to
    /// link `parent` of the chain (`None` = the fixed base). The joint's velocity limit becomes
    /// the speed clamp.
    pub(crate) fn from_urdf(link: &crate::embodiment::ChainLink, parent: Option<usize>) -> Self {
        let v = |a: [f64; 3]| Vector::new(a[0] as f32, a[1] as f32, a[2] as f32);
        LinkSpec {
            parent,
            kind: match link.joint.kind {
                crate::embodiment::JointKind::Revolute => JointKind::Revolute,
                crate::embodiment::JointKind::Prismatic => JointKind::Prismatic,
            },
            axis: v(link.axis),
            anchor: v(link.origin),
            mass: link.mass as f32,
            com: v(link.com),
            inertia: v(link.inertia),
            max_speed: Some(link.joint.velocity as f32),
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Link {
    body: RigidBodyHandle,
    joint: MultibodyJointHandle,
    spec: LinkSpec,
}

/// A fixed base and a chain (tree) of actuated or passive links, stepped at a fixed substep.
pub(crate) struct Chain {
    world: PhysicsWorld,
    base: RigidBodyHandle,
    links: Vec<Link>,
    substeps: u32,
}

impl std::fmt::Debug for Chain {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Chain")
            .field("links", &self.links.len())
            .field("substeps", &self.substeps)
            .field("substep_dt", &self.world.integration_parameters.dt)
            .finish_non_exhaustive()
    }
}

impl Chain {
    /// Builds the chain at rest with every joint at position 0.
    ///
    /// `step_dt` (seconds) is split into `substeps` physics steps of one solver iteration each,
    /// so every substep is one semi-implicit Euler step of the joint-space dynamics.
    pub(crate) fn new(
        gravity: Vector,
        step_dt: f64,
        substeps: u32,
        specs: &[LinkSpec],
    ) -> Result<Self, SimError> {
        let substeps = substeps.max(1);
        let mut world = PhysicsWorld::new();
        world.gravity = gravity;
        world.integration_parameters.dt = (step_dt / f64::from(substeps)) as f32;
        // No contacts and no joint limits or motors: the only thing the solver does is the
        // joint-space dynamics, which one iteration integrates exactly once per substep.
        world.integration_parameters.num_solver_iterations = 1;

        let base = world.insert_body(RigidBodyBuilder::fixed());
        let mut links: Vec<Link> = Vec::with_capacity(specs.len());
        for (i, spec) in specs.iter().enumerate() {
            let parent = match spec.parent {
                None => base,
                Some(p) => match links.get(p) {
                    Some(link) if p < i => link.body,
                    _ => {
                        return Err(SimError::Physics {
                            reason: format!("link {i}: parent {p} is not an earlier link"),
                        });
                    }
                },
            };
            let body = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .can_sleep(false)
                    .additional_mass_properties(MassProperties::new(
                        spec.com,
                        spec.mass,
                        spec.inertia,
                    )),
            );
            let joint: GenericJoint = match spec.kind {
                JointKind::Revolute => RevoluteJointBuilder::new(spec.axis)
                    .local_anchor1(spec.anchor)
                    .contacts_enabled(false)
                    .into(),
                JointKind::Prismatic => PrismaticJointBuilder::new(spec.axis)
                    .local_anchor1(spec.anchor)
                    .contacts_enabled(false)
                    .into(),
            };
            let handle = world
                .insert_multibody_joint(parent, body, joint)
                .ok_or_else(|| SimError::Physics {
                    reason: format!("link {i}: rapier rejected the multibody joint"),
                })?;
            links.push(Link {
                body,
                joint: handle,
                spec: *spec,
            });
        }

        let mut chain = Self {
            world,
            base,
            links,
            substeps,
        };
        // rapier adds a default damping of 0.1 to angular joint dofs for stability; the tasks
        // are defined without friction, so remove it.
        if let Some(mb) = chain.multibody_mut() {
            mb.damping_mut().fill(0.0);
        }
        Ok(chain)
    }

    /// Every link of the chain belongs to one multibody; this is it.
    fn multibody_mut(&mut self) -> Option<&mut Multibody> {
        let first = self.links.first()?;
        self.world
            .multibody_joints
            .get_mut(first.joint)
            .map(|(mb, _)| mb)
    }

    fn multibody(&self) -> Option<&Multibody> {
        let first = self.links.first()?;
        self.world
            .multibody_joints
            .get(first.joint)
            .map(|(mb, _)| mb)
    }

    /// Index of link `i`'s coordinate in the multibody's generalized vectors.
    fn dof_index(&self, i: usize) -> Option<usize> {
        let link = self.links.get(i)?;
        let (mb, link_id) = self.world.multibody_joints.get(link.joint)?;
        Some(mb.link(link_id)?.assembly_id())
    }

    /// The one free coordinate of a 1-dof joint, in rapier's 6-slot spatial layout.
    fn free_axis(joint: &MultibodyJoint) -> Option<usize> {
        let locked = joint.data.locked_axes.bits();
        (0..SPATIAL_DIM).find(|a| locked & (1 << a) == 0)
    }

    /// Joint positions, radians or metres, in link order.
    pub(crate) fn positions(&self) -> Vec<f64> {
        self.links
            .iter()
            .map(|link| {
                self.world
                    .multibody_joints
                    .get(link.joint)
                    .and_then(|(mb, id)| mb.link(id))
                    .and_then(|l| {
                        let joint = l.joint();
                        Self::free_axis(joint).map(|a| f64::from(joint.coords()[a]))
                    })
                    .unwrap_or(f64::NAN)
            })
            .collect()
    }

    /// Joint velocities, rad/s or m/s, in link order.
    pub(crate) fn velocities(&self) -> Vec<f64> {
        let Some(mb) = self.multibody() else {
            return vec![f64::NAN; self.links.len()];
        };
        let v = mb.generalized_velocity();
        (0..self.links.len())
            .map(|i| {
                self.dof_index(i)
                    .and_then(|d| v.get(d).copied())
                    .map_or(f64::NAN, f64::from)
            })
            .collect()
    }

    /// Puts every joint at `positions` with `velocities` (link order), and updates the link
    /// poses to match.
    pub(crate) fn set_state(&mut self, positions: &[f64], velocities: &[f64]) {
        let current = self.positions();
        let dofs: Vec<Option<usize>> = (0..self.links.len()).map(|i| self.dof_index(i)).collect();
        let Some(first) = self.links.first().map(|l| l.joint) else {
            return;
        };
        let Some((mb, _)) = self.world.multibody_joints.get_mut(first) else {
            return;
        };
        let ndofs = mb.ndofs();
        let mut disp: Vec<Real> = vec![0.0; ndofs];
        for (i, dof) in dofs.iter().enumerate() {
            let Some(d) = *dof else { continue };
            if let (Some(target), Some(now), Some(slot)) =
                (positions.get(i), current.get(i), disp.get_mut(d))
            {
                *slot = (target - now) as Real;
            }
        }
        mb.apply_displacements(&disp);
        let mut vel = mb.generalized_velocity_mut();
        for (i, dof) in dofs.iter().enumerate() {
            if let (Some(d), Some(v)) = (*dof, velocities.get(i))
                && let Some(slot) = vel.get_mut(d)
            {
                *slot = *v as Real;
            }
        }
        mb.forward_kinematics(&self.world.bodies, false);
        mb.update_rigid_bodies(&mut self.world.bodies, true);
    }

    /// Advances by one control step with the given joint efforts held constant (N·m for
    /// revolute, N for prismatic joints; missing entries are 0).
    ///
    /// An effort is applied to the link's body only (a torque about the joint axis, or a force
    /// along it through the centre of mass); the reaction on the parent is left out. That is
    /// exact when the parent is the fixed base, which holds for every actuated joint here.
    pub(crate) fn step(&mut self, efforts: &[f64]) {
        for (i, link) in self.links.iter().enumerate() {
            let effort = efforts.get(i).copied().unwrap_or(0.0) as Real;
            let parent_rot = match link.spec.parent {
                None => self.world.bodies.get(self.base).map(|b| *b.rotation()),
                Some(p) => self
                    .links
                    .get(p)
                    .and_then(|l| self.world.bodies.get(l.body))
                    .map(|b| *b.rotation()),
            }
            .unwrap_or(Rotation::IDENTITY);
            let axis = parent_rot * link.spec.axis;
            if let Some(body) = self.world.bodies.get_mut(link.body) {
                body.reset_forces(true);
                body.reset_torques(true);
                match link.spec.kind {
                    JointKind::Revolute => body.add_torque(axis * effort, true),
                    JointKind::Prismatic => body.add_force(axis * effort, true),
                }
            }
        }
        let limits: Vec<(usize, Real)> = (0..self.links.len())
            .filter_map(|i| {
                let max = self.links.get(i)?.spec.max_speed?;
                Some((self.dof_index(i)?, max))
            })
            .collect();
        for _ in 0..self.substeps {
            self.world.step();
            if limits.is_empty() {
                continue;
            }
            if let Some(mb) = self.multibody_mut() {
                let mut vel = mb.generalized_velocity_mut();
                for &(d, max) in &limits {
                    if let Some(v) = vel.get_mut(d) {
                        *v = v.clamp(-max, max);
                    }
                }
            }
        }
    }

    /// World pose of link `i`'s frame (origin on its joint).
    pub(crate) fn link_pose(&self, i: usize) -> Option<Pose> {
        let link = self.links.get(i)?;
        self.world.bodies.get(link.body).map(|b| *b.position())
    }

    /// Pose of the point `length` metres along link `i`'s local +y axis (a rod's tip), with the
    /// link's orientation, as the wire's f64 [`corral_wire::record::Pose`].
    pub(crate) fn link_tip_pose(&self, i: usize, length: f64) -> Option<corral_wire::record::Pose> {
        let pose = self.link_pose(i)?;
        let tip = pose.transform_point(Vector::new(0.0, length as Real, 0.0));
        let r = pose.rotation;
        Some(corral_wire::record::Pose {
            position: [f64::from(tip.x), f64::from(tip.y), f64::from(tip.z)],
            orientation: [
                f64::from(r.x),
                f64::from(r.y),
                f64::from(r.z),
                f64::from(r.w),
            ],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rod(parent: Option<usize>, kind: JointKind, axis: Vector) -> LinkSpec {
        LinkSpec {
            parent,
            kind,
            axis,
            anchor: Vector::ZERO,
            mass: 1.0,
            com: Vector::new(0.0, 0.5, 0.0),
            inertia: Vector::new(1.0 / 12.0, 1e-4, 1.0 / 12.0),
            max_speed: None,
        }
    }

    #[test]
    fn set_state_round_trips_and_moves_the_body() {
        let mut chain = Chain::new(
            Vector::new(0.0, -10.0, 0.0),
            0.05,
            2,
            &[rod(None, JointKind::Revolute, Vector::Z)],
        )
        .unwrap();
        chain.set_state(&[0.3], &[-0.7]);
        let q = chain.positions();
        let v = chain.velocities();
        assert!((q[0] - 0.3).abs() < 1e-6, "{q:?}");
        assert!((v[0] + 0.7).abs() < 1e-6, "{v:?}");
        let pose = chain.link_pose(0).unwrap();
        let tip = pose.transform_point(Vector::new(0.0, 1.0, 0.0));
        // Rotation by +0.3 about +z takes (0, 1) to (-sin 0.3, cos 0.3).
        assert!((f64::from(tip.x) + 0.3f64.sin()).abs() < 1e-6, "{tip:?}");
        assert!((f64::from(tip.y) - 0.3f64.cos()).abs() < 1e-6, "{tip:?}");
        // Set again from a non-zero state: displacement is relative, the result absolute.
        chain.set_state(&[-1.0], &[0.0]);
        assert!((chain.positions()[0] + 1.0).abs() < 1e-6);
    }

    #[test]
    fn bad_parent_is_an_error_not_a_panic() {
        let err = Chain::new(
            Vector::ZERO,
            0.05,
            1,
            &[rod(Some(3), JointKind::Revolute, Vector::Z)],
        )
        .unwrap_err();
        assert!(matches!(err, SimError::Physics { .. }), "{err}");
    }

    #[test]
    fn prismatic_force_accelerates_at_f_over_m() {
        let mut chain = Chain::new(
            Vector::ZERO,
            0.1,
            10,
            &[rod(None, JointKind::Prismatic, Vector::X)],
        )
        .unwrap();
        chain.step(&[2.0]);
        // a = F/m = 2 m/s² for 0.1 s.
        let v = chain.velocities()[0];
        assert!((v - 0.2).abs() < 1e-5, "{v}");
    }
}

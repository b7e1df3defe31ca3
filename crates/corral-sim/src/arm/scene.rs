//! What is on the table: the task objects, distractors, light and camera jitter of one episode,
//! drawn from its seed, and their insertion into the rapier world.
//!
//! Layout (base frame, z up, table top at z = 0): the table spans x ∈ [-0.1, 0.9] m,
//! y ∈ [-0.55, 0.55] m. Nominal positions: lift cube (0.5, 0); push block (0.45, -0.1) and goal
//! (0.55, 0.1); pick-place cube (0.45, -0.12) and coaster (0.5, 0.12); reach target 0.1 m
//! ahead, 0.15 m left of and 0.2 m below the home tool-centre point (in its plane for planar
//! arms). Every draw is made from the seed in a fixed order, so the same seed gives the same
//! scene bit for bit.

use std::f64::consts::FRAC_PI_2;

use rapier3d::glamx::Quat;
use rapier3d::math::{Pose, Real, Vector};
use rapier3d::prelude::*;

use super::TaskKind;
use crate::config::Randomization;
use crate::embodiment::Embodiment;
use crate::raster::Light;
use corral_wire::rng::SplitMix64;

/// Half side of the lift / pick-place cube, metres.
pub(crate) const CUBE_HALF: f64 = corral_wire::tasks::CUBE_HALF_M;
/// Half side of the push block, metres.
pub(crate) const BLOCK_HALF: f64 = 0.025;
/// Radius of the pick-place coaster, metres.
pub(crate) const COASTER_RADIUS: f64 = corral_wire::tasks::COASTER_RADIUS_M;
/// Height of the coaster's top above the table, metres.
pub(crate) const COASTER_TOP: f64 = corral_wire::tasks::COASTER_TOP_M;
/// Radius of the reach target marker, metres.
pub(crate) const TARGET_RADIUS: f64 = 0.02;
/// Radius of the push goal marker (the success radius), metres.
pub(crate) const GOAL_RADIUS: f64 = corral_wire::tasks::PUSH_RADIUS_M;

/// Colour names used in instructions, and their RGB.
const RED: (&str, [u8; 3]) = ("red", [200, 40, 40]);
const BLUE: (&str, [u8; 3]) = ("blue", [40, 80, 210]);
const GREEN: (&str, [u8; 3]) = ("green", [50, 180, 70]);
/// Distractor colours: none of the task colours.
const PALETTE: [[u8; 3]; 7] = [
    [220, 200, 60],
    [140, 80, 170],
    [60, 190, 200],
    [230, 230, 230],
    [110, 110, 110],
    [140, 100, 60],
    [230, 150, 190],
];

/// What an object is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ObjectRole {
    Table,
    Target,
    Cube,
    Block,
    Goal,
    Coaster,
    Distractor,
}

/// An object in the world.
#[derive(Debug, Clone)]
pub(crate) struct SceneObject {
    /// Name in observations.
    pub(crate) name: String,
    pub(crate) role: ObjectRole,
    pub(crate) body: RigidBodyHandle,
    /// `None` for markers (seen, not touched).
    pub(crate) collider: Option<ColliderHandle>,
    /// Shape and its pose in the body's frame, for rendering.
    pub(crate) shape: SharedShape,
    pub(crate) shape_pose: Pose,
    pub(crate) color: [u8; 3],
}

/// How a drawn object is simulated.
#[derive(Debug, Clone, Copy)]
enum Physics {
    /// Moves; density kg/m³, friction.
    Dynamic { density: Real, friction: Real },
    /// Fixed with a collider.
    Fixed { friction: Real },
    /// Fixed, no collider.
    Marker,
}

#[derive(Debug, Clone)]
struct ObjectSpec {
    name: String,
    role: ObjectRole,
    shape: SharedShape,
    /// Shape pose in the body frame.
    shape_pose: Pose,
    position: Vector,
    color: [u8; 3],
    physics: Physics,
}

/// Light and camera jitter of an episode.
#[derive(Debug, Clone)]
pub(crate) struct Look {
    pub(crate) light: Light,
    /// Per declared camera: translation (metres) and rotation applied to its nominal pose.
    pub(crate) camera_jitter: Vec<(Vector, Quat)>,
}

impl Look {
    /// The nominal light and unjittered cameras.
    pub(crate) fn nominal(embodiment: &Embodiment) -> Self {
        Self {
            light: nominal_light(),
            camera_jitter: vec![
                (Vector::ZERO, Quat::IDENTITY);
                embodiment.declaration.cameras.len()
            ],
        }
    }
}

fn nominal_light() -> Light {
    Light {
        direction: Vector::new(-0.4, 0.3, -1.0),
        color: [1.0; 3],
        intensity: 0.75,
        ambient: [0.35; 3],
    }
}

/// Everything drawn for one episode.
#[derive(Debug, Clone)]
pub(crate) struct Draw {
    /// Robot start joints.
    pub(crate) q0: Vec<f64>,
    objects: Vec<ObjectSpec>,
    /// Resting height of the manipulated object's centre, metres.
    pub(crate) rest_z: f64,
    pub(crate) look: Look,
}

/// The task's instruction.
pub(crate) fn instruction(task: TaskKind) -> String {
    match task {
        TaskKind::Reach => format!("move the end effector to the {} sphere", GREEN.0),
        TaskKind::Push => format!("push the {} block onto the {} target", RED.0, GREEN.0),
        TaskKind::Lift => format!("pick up the {} cube and lift it", RED.0),
        TaskKind::PickPlace => format!(
            "pick up the {} cube and place it on the {} coaster",
            RED.0, BLUE.0
        ),
    }
}

fn v(x: f64, y: f64, z: f64) -> Vector {
    Vector::new(x as Real, y as Real, z as Real)
}

/// A z-axis cylinder (parry's are along y).
fn upright() -> Pose {
    Pose::from_rotation(Quat::from_rotation_x(FRAC_PI_2 as Real))
}

/// Draws episode `seed` of `task` on `embodiment`; `home_tcp` is the tool centre point at the
/// home pose (reach targets are placed relative to it).
pub(crate) fn draw(
    task: TaskKind,
    embodiment: &Embodiment,
    home_tcp: Vector,
    r: &Randomization,
    seed: u64,
) -> Draw {
    let mut rng = SplitMix64::new(seed);
    let on = r.enabled;
    let jitter = |rng: &mut SplitMix64, amount: f64| {
        if on && amount > 0.0 {
            rng.uniform(-amount, amount)
        } else {
            0.0
        }
    };

    let q0: Vec<f64> = embodiment
        .declaration
        .home
        .iter()
        .zip(&embodiment.joints)
        .map(|(h, j)| (h + jitter(&mut rng, r.robot_joint_noise)).clamp(j.lower, j.upper))
        .collect();

    let mut objects = vec![ObjectSpec {
        name: "table".to_owned(),
        role: ObjectRole::Table,
        shape: SharedShape::cuboid(0.5, 0.55, 0.025),
        shape_pose: Pose::IDENTITY,
        position: v(0.4, 0.0, -0.025),
        color: [150, 120, 90],
        physics: Physics::Fixed { friction: 0.6 },
    }];
    let m = r.object_position_m;
    let place = |rng: &mut SplitMix64, x: f64, y: f64| (x + jitter(rng, m), y + jitter(rng, m));
    let cube = |x: f64, y: f64| ObjectSpec {
        name: "cube".to_owned(),
        role: ObjectRole::Cube,
        shape: SharedShape::cuboid(CUBE_HALF as Real, CUBE_HALF as Real, CUBE_HALF as Real),
        shape_pose: Pose::IDENTITY,
        position: v(x, y, CUBE_HALF),
        color: RED.1,
        physics: Physics::Dynamic {
            // 50 g.
            density: 781.0,
            friction: 1.0,
        },
    };
    let mut rest_z = CUBE_HALF;
    match task {
        TaskKind::Reach => {
            let planar = embodiment
                .declaration
                .action_spaces
                .iter()
                .any(|a| matches!(a, crate::embodiment::ActionSpaceDecl::EndEffectorDelta { axes: Some(axes), .. } if !axes.iter().any(|x| x == "z")));
            let (x, y) = place(
                &mut rng,
                f64::from(home_tcp.x) + 0.1,
                f64::from(home_tcp.y) + 0.15,
            );
            let z = if planar {
                f64::from(home_tcp.z)
            } else {
                (f64::from(home_tcp.z) - 0.2).max(0.08)
            };
            objects.push(ObjectSpec {
                name: "target".to_owned(),
                role: ObjectRole::Target,
                shape: SharedShape::ball(TARGET_RADIUS as Real),
                shape_pose: Pose::IDENTITY,
                position: v(x, y, z),
                color: GREEN.1,
                physics: Physics::Marker,
            });
        }
        TaskKind::Lift => {
            let (x, y) = place(&mut rng, 0.5, 0.0);
            objects.push(cube(x, y));
        }
        TaskKind::Push => {
            let (bx, by) = place(&mut rng, 0.45, -0.1);
            let (gx, gy) = place(&mut rng, 0.55, 0.1);
            rest_z = BLOCK_HALF;
            objects.push(ObjectSpec {
                name: "block".to_owned(),
                role: ObjectRole::Block,
                shape: SharedShape::cuboid(
                    BLOCK_HALF as Real,
                    BLOCK_HALF as Real,
                    BLOCK_HALF as Real,
                ),
                shape_pose: Pose::IDENTITY,
                position: v(bx, by, BLOCK_HALF),
                color: RED.1,
                physics: Physics::Dynamic {
                    // 125 g.
                    density: 1000.0,
                    friction: 0.4,
                },
            });
            objects.push(ObjectSpec {
                name: "goal".to_owned(),
                role: ObjectRole::Goal,
                shape: SharedShape::cylinder(0.001, GOAL_RADIUS as Real),
                shape_pose: upright(),
                position: v(gx, gy, 0.001),
                color: GREEN.1,
                physics: Physics::Marker,
            });
        }
        TaskKind::PickPlace => {
            let (cx, cy) = place(&mut rng, 0.45, -0.12);
            let (px, py) = place(&mut rng, 0.5, 0.12);
            objects.push(cube(cx, cy));
            objects.push(ObjectSpec {
                name: "coaster".to_owned(),
                role: ObjectRole::Coaster,
                shape: SharedShape::cylinder((COASTER_TOP / 2.0) as Real, COASTER_RADIUS as Real),
                shape_pose: upright(),
                position: v(px, py, COASTER_TOP / 2.0),
                color: BLUE.1,
                physics: Physics::Fixed { friction: 1.0 },
            });
        }
    }

    if on {
        let [lo, hi] = r.distractors;
        let count = lo + rng.below((hi - lo + 1) as usize) as u32;
        // The straight path of a pushed block stays clear too.
        let path = match (
            objects.iter().find(|o| o.role == ObjectRole::Block),
            objects.iter().find(|o| o.role == ObjectRole::Goal),
        ) {
            (Some(b), Some(g)) => Some((b.position, g.position)),
            _ => None,
        };
        let mut placed: Vec<(f64, f64, f64)> = objects
            .iter()
            .filter(|o| o.role != ObjectRole::Table)
            .map(|o| {
                (
                    f64::from(o.position.x),
                    f64::from(o.position.y),
                    f64::from(o.shape.compute_local_bounding_sphere().radius()),
                )
            })
            .collect();
        for i in 0..count {
            let kind = rng.below(3);
            let size = rng.uniform(0.015, 0.03);
            let height = rng.uniform(0.015, 0.03);
            let color = PALETTE[rng.below(PALETTE.len())];
            let (shape, shape_pose, half_z, radius) = match kind {
                0 => (
                    SharedShape::cuboid(size as Real, size as Real, height as Real),
                    Pose::IDENTITY,
                    height,
                    size * std::f64::consts::SQRT_2,
                ),
                1 => (SharedShape::ball(size as Real), Pose::IDENTITY, size, size),
                _ => (
                    SharedShape::cylinder(height as Real, size as Real),
                    upright(),
                    height,
                    size,
                ),
            };
            // Up to 30 tries; a distractor that finds no free spot is left out.
            for _ in 0..30 {
                let x = rng.uniform(0.3, 0.75);
                let y = rng.uniform(-0.35, 0.35);
                let clear = placed
                    .iter()
                    .all(|&(px, py, pr)| (x - px).hypot(y - py) > pr + radius + 0.04)
                    && path.is_none_or(|(a, b)| {
                        segment_distance(x, y, a, b) > radius + BLOCK_HALF + 0.05
                    });
                if clear {
                    placed.push((x, y, radius));
                    objects.push(ObjectSpec {
                        name: format!("distractor-{i}"),
                        role: ObjectRole::Distractor,
                        shape,
                        shape_pose,
                        position: v(x, y, half_z),
                        color,
                        physics: Physics::Dynamic {
                            density: 500.0,
                            friction: 0.8,
                        },
                    });
                    break;
                }
            }
        }
    }

    let mut look = Look::nominal(embodiment);
    if on {
        let [lo, hi] = r.light_intensity;
        look.light.intensity *= rng.uniform(lo, hi) as f32;
        for c in &mut look.light.color {
            *c *= (1.0 + jitter(&mut rng, r.light_color_jitter)) as f32;
        }
        let tilt = random_rotation(&mut rng, r.light_direction_jitter_rad);
        look.light.direction = tilt * look.light.direction;
        for j in &mut look.camera_jitter {
            let t = v(
                jitter(&mut rng, r.camera_jitter_m),
                jitter(&mut rng, r.camera_jitter_m),
                jitter(&mut rng, r.camera_jitter_m),
            );
            *j = (t, random_rotation(&mut rng, r.camera_jitter_rad));
        }
    }
    Draw {
        q0,
        objects,
        rest_z,
        look,
    }
}

/// A rotation about a uniformly random axis by an angle uniform in `[0, max]` radians.
fn random_rotation(rng: &mut SplitMix64, max: f64) -> Quat {
    let axis = loop {
        let a = v(
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
        );
        let l = a.length();
        if l > 0.1 && l <= 1.0 {
            break a / l;
        }
    };
    Quat::from_axis_angle(axis, rng.uniform(0.0, max) as Real)
}

/// Distance (xy, metres) of point `(x, y)` from the segment `a`–`b`.
fn segment_distance(x: f64, y: f64, a: Vector, b: Vector) -> f64 {
    let (ax, ay, bx, by) = (
        f64::from(a.x),
        f64::from(a.y),
        f64::from(b.x),
        f64::from(b.y),
    );
    let (dx, dy) = (bx - ax, by - ay);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((x - ax) * dx + (y - ay) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (x - ax - t * dx).hypot(y - ay - t * dy)
}

/// Inserts the drawn objects into `world`.
pub(crate) fn insert(world: &mut PhysicsWorld, draw: &Draw) -> Vec<SceneObject> {
    draw.objects
        .iter()
        .map(|o| {
            let body = match o.physics {
                Physics::Dynamic { .. } => RigidBodyBuilder::dynamic().can_sleep(false),
                Physics::Fixed { .. } | Physics::Marker => RigidBodyBuilder::fixed(),
            }
            .translation(o.position);
            let body = world.insert_body(body);
            let collider = match o.physics {
                Physics::Dynamic { density, friction } => Some(
                    ColliderBuilder::new(o.shape.clone())
                        .position(o.shape_pose)
                        .density(density)
                        .friction(friction),
                ),
                Physics::Fixed { friction } => Some(
                    ColliderBuilder::new(o.shape.clone())
                        .position(o.shape_pose)
                        .friction(friction),
                ),
                Physics::Marker => None,
            }
            .map(|c| world.insert_collider(c, Some(body)));
            SceneObject {
                name: o.name.clone(),
                role: o.role,
                body,
                collider,
                shape: o.shape.clone(),
                shape_pose: o.shape_pose,
                color: o.color,
            }
        })
        .collect()
}

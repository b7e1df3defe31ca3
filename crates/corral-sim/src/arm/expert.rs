//! Competent end-effector controllers for the arm tasks: a phase machine per task over the
//! observed tool-centre point, gripper and object poses, producing end-effector deltas.
//!
//! Translation: a proportional step from where the arm is heading (its position plus 4 steps of
//! its velocity: the arm's lag) towards the phase's way point (gain 0.15 per step), each
//! axis clipped to `pace × 6 mm` per step (0.3 m/s at 50 Hz and pace 1) and to the action
//! bounds. Orientation: the gripper points straight down, its fingers closing along the world x
//! or y axis (whichever is nearer at the first step of the episode), corrected with gain
//! `0.3 × pace` per step (with the same look-ahead). Phases: reach — go to the target; lift — above the cube, down around
//! it, close for 15 steps, up; pick-place — as lift, then carry 15 cm high over the coaster,
//! lower until the cube rests, open, retreat; push — above the point behind the block (seen
//! from the goal), down to 3 cm, push through the block towards the goal, and back up to
//! re-approach if the block slips off the line.

use corral_wire::teleop_to_worker::ActionPayload;
use rapier3d::glamx::{Quat, Vec3};

use super::TaskKind;
use super::scene::{BLOCK_HALF, COASTER_TOP, CUBE_HALF};
use crate::config::EnvConfig;
use crate::embodiment::{ActionSpaceDecl, ee_axis_index};
use crate::expert::Expert;
use crate::{Observed, SimError};

/// Proportional gain of the translation, per step.
const GAIN: f64 = 0.15;
/// How many steps the arm lags its targets (servo and torque limits). The expert steers where
/// the arm is heading (its position plus this many steps of its current velocity), not where
/// it is, so that the integrated end-effector targets do not overshoot.
const LEAD_STEPS: f64 = 4.0;
/// Nominal speed limit per axis, metres per step.
const STEP_M: f64 = 0.006;
/// Orientation gain, per step.
const ROT_GAIN: f64 = 0.3;
/// Lowest tool-centre-point height for grasping: fingertips just above the table, metres.
const GRASP_MIN_Z: f64 = 0.03;
/// Height of approach and carry way points, metres.
const HOVER_Z: f64 = 0.12;
const CARRY_Z: f64 = 0.15;

/// The phase of an expert's episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Approach,
    Descend,
    Close,
    Raise,
    Carry,
    Lower,
    Release,
    Retreat,
    PushAbove,
    PushDown,
    Push,
    PushBack,
}

/// The expert of one arm task.
#[derive(Debug, Clone)]
pub(crate) struct ArmExpert {
    task: TaskKind,
    max_translation: f64,
    max_rotation: f64,
    active: [bool; 6],
    gripper: bool,
    phase: Phase,
    counter: u32,
    down: Option<Quat>,
    /// Tool-centre-point pose at the previous step.
    last: Option<([f64; 3], Quat)>,
}

/// The expert for the task and robot `config` describes (end-effector action space only).
pub(crate) fn expert_for(config: &EnvConfig) -> Result<Box<dyn Expert>, SimError> {
    let (task, joints) =
        TaskKind::parse(&config.task_id).ok_or_else(|| SimError::InvalidConfig {
            reason: format!("{:?} is not an arm task", config.task_id),
        })?;
    if joints {
        return Err(SimError::InvalidConfig {
            reason: format!(
                "no expert for {:?}: the arm experts command end-effector deltas",
                config.task_id
            ),
        });
    }
    let embodiment = crate::embodiment::find(&super::default_embodiment(config))?;
    if !task.supports(&embodiment) {
        return Err(SimError::UnsupportedEmbodiment {
            task_id: config.task_id.clone(),
            embodiment: embodiment.name.clone(),
            supported: Vec::new(),
        });
    }
    let Some(ActionSpaceDecl::EndEffectorDelta {
        max_translation_m,
        max_rotation_rad,
        axes,
    }) = embodiment.declaration.action_spaces.first()
    else {
        return Err(SimError::InvalidConfig {
            reason: format!(
                "no expert for {:?} on {}: its default action space is not end_effector_delta",
                config.task_id, embodiment.name
            ),
        });
    };
    let mut active = [true; 6];
    if let Some(axes) = axes {
        for (i, a) in active.iter_mut().enumerate() {
            *a = axes.iter().any(|x| ee_axis_index(x) == Some(i));
        }
    }
    Ok(Box::new(ArmExpert {
        task,
        max_translation: *max_translation_m,
        max_rotation: *max_rotation_rad,
        active,
        gripper: embodiment.has_gripper(),
        phase: initial_phase(task),
        counter: 0,
        down: None,
        last: None,
    }))
}

fn initial_phase(task: TaskKind) -> Phase {
    match task {
        TaskKind::Push => Phase::PushAbove,
        _ => Phase::Approach,
    }
}

fn object(observed: &Observed, name: &str) -> Option<[f64; 3]> {
    observed
        .objects
        .iter()
        .find(|o| o.name == name)
        .map(|o| o.pose.position)
        .filter(|p| p.iter().all(|v| v.is_finite()))
}

fn dist_xy(a: [f64; 3], b: [f64; 3]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

impl ArmExpert {
    /// The gripper pointing down with its fingers along the world axis nearest to `now`'s.
    fn down_from(now: Quat) -> Quat {
        let z = now * Vec3::Z;
        let tilt = Quat::from_rotation_arc(z, -Vec3::Z);
        let level = tilt * now;
        let y = level * Vec3::Y;
        let yaw = y.y.atan2(y.x);
        let quarter = std::f32::consts::FRAC_PI_2;
        let snapped = (yaw / quarter).round() * quarter;
        (Quat::from_rotation_z(snapped - yaw) * level).normalize()
    }

    /// The way point (metres) and gripper command of this step; advances the phase.
    fn plan(&mut self, tcp: [f64; 3], observed: &Observed) -> ([f64; 3], f64) {
        let width = observed.gripper.map_or(0.0, |g| g.width_m);
        let near = |a: [f64; 3], b: [f64; 3], xy: f64, z: f64| {
            dist_xy(a, b) < xy && (a[2] - b[2]).abs() < z
        };
        match self.task {
            TaskKind::Reach => (object(observed, "target").unwrap_or(tcp), 0.0),
            TaskKind::Lift | TaskKind::PickPlace => {
                let Some(cube) = object(observed, "cube") else {
                    return (tcp, 0.0);
                };
                let grasp_z = cube[2].max(GRASP_MIN_Z);
                let held = width < 2.0 * CUBE_HALF + 0.004
                    && width > 2.0 * CUBE_HALF - 0.01
                    && dist_xy(tcp, cube) < 0.03
                    && (tcp[2] - cube[2]).abs() < 0.03;
                let dropped =
                    matches!(self.phase, Phase::Raise | Phase::Carry | Phase::Lower) && !held;
                if dropped {
                    self.phase = Phase::Approach;
                }
                match self.phase {
                    Phase::Approach => {
                        let wp = [cube[0], cube[1], cube[2] + 0.1];
                        if near(tcp, wp, 0.01, 0.03) {
                            self.phase = Phase::Descend;
                        }
                        (wp, 0.0)
                    }
                    Phase::Descend => {
                        let wp = [cube[0], cube[1], grasp_z];
                        if dist_xy(tcp, cube) > 0.03 {
                            self.phase = Phase::Approach;
                        } else if near(tcp, wp, 0.008, 0.006) {
                            self.phase = Phase::Close;
                            self.counter = 0;
                        }
                        (wp, 0.0)
                    }
                    Phase::Close => {
                        self.counter += 1;
                        if self.counter >= 15 {
                            self.phase = Phase::Raise;
                        }
                        ([cube[0], cube[1], grasp_z], 1.0)
                    }
                    Phase::Raise => {
                        let wp = [cube[0], cube[1], CARRY_Z];
                        if self.task == TaskKind::PickPlace && tcp[2] > HOVER_Z {
                            self.phase = Phase::Carry;
                        }
                        (wp, 1.0)
                    }
                    Phase::Carry | Phase::Lower | Phase::Release | Phase::Retreat => {
                        let Some(coaster) = object(observed, "coaster") else {
                            return (tcp, 1.0);
                        };
                        // Where the tool centre point sits relative to the cube it holds.
                        let offset = tcp[2] - cube[2];
                        match self.phase {
                            Phase::Carry => {
                                let wp = [coaster[0], coaster[1], CARRY_Z];
                                if near(tcp, wp, 0.008, 0.03) {
                                    self.phase = Phase::Lower;
                                }
                                (wp, 1.0)
                            }
                            Phase::Lower => {
                                let rest = COASTER_TOP + CUBE_HALF;
                                let wp = [coaster[0], coaster[1], rest + 0.004 + offset];
                                if cube[2] - rest < 0.008 {
                                    self.phase = Phase::Release;
                                    self.counter = 0;
                                }
                                (wp, 1.0)
                            }
                            Phase::Release => {
                                self.counter += 1;
                                if self.counter >= 10 {
                                    self.phase = Phase::Retreat;
                                }
                                (tcp, 0.0)
                            }
                            _ => ([tcp[0], tcp[1], CARRY_Z], 0.0),
                        }
                    }
                    _ => (tcp, 0.0),
                }
            }
            TaskKind::Push => {
                let (Some(block), Some(goal)) =
                    (object(observed, "block"), object(observed, "goal"))
                else {
                    return (tcp, 1.0);
                };
                let (dx, dy) = (goal[0] - block[0], goal[1] - block[1]);
                let len = dx.hypot(dy).max(1e-6);
                let dir = [dx / len, dy / len];
                let back = BLOCK_HALF + 0.045;
                let pre = [block[0] - dir[0] * back, block[1] - dir[1] * back, 0.03];
                // Offset of the tool centre point from the push line, and how far behind the
                // block's centre it is along the line.
                let rel = [tcp[0] - block[0], tcp[1] - block[1]];
                let along = rel[0] * dir[0] + rel[1] * dir[1];
                let across = (rel[0] * dir[1] - rel[1] * dir[0]).abs();
                match self.phase {
                    Phase::PushAbove => {
                        let wp = [pre[0], pre[1], HOVER_Z];
                        if near(tcp, wp, 0.015, 0.03) {
                            self.phase = Phase::PushDown;
                        }
                        (wp, 1.0)
                    }
                    Phase::PushDown => {
                        if dist_xy(tcp, pre) > 0.04 {
                            self.phase = Phase::PushBack;
                        } else if near(tcp, pre, 0.02, 0.01) {
                            self.phase = Phase::Push;
                        }
                        (pre, 1.0)
                    }
                    Phase::Push => {
                        if across > 0.035 || along > -BLOCK_HALF {
                            self.phase = Phase::PushBack;
                        }
                        let through = BLOCK_HALF - 0.02;
                        (
                            [
                                block[0] - dir[0] * through + dir[0] * 0.02,
                                block[1] - dir[1] * through + dir[1] * 0.02,
                                0.03,
                            ],
                            1.0,
                        )
                    }
                    _ => {
                        if tcp[2] > HOVER_Z - 0.02 {
                            self.phase = Phase::PushAbove;
                        }
                        // Back off along the line first, then up.
                        (
                            [tcp[0] - dir[0] * 0.01, tcp[1] - dir[1] * 0.01, HOVER_Z],
                            1.0,
                        )
                    }
                }
            }
        }
    }
}

impl Expert for ArmExpert {
    fn reset(&mut self) {
        self.phase = initial_phase(self.task);
        self.counter = 0;
        self.down = None;
        self.last = None;
    }

    fn act(&mut self, observed: &Observed, pace: f64) -> ActionPayload {
        let pace = if pace.is_finite() {
            pace.clamp(0.25, 3.0)
        } else {
            1.0
        };
        let mut translation = [0.0; 3];
        let mut rotation = [0.0; 3];
        let mut grip = 0.0;
        if let Some(pose) = observed.state.ee_pose
            && pose
                .position
                .iter()
                .chain(&pose.orientation)
                .all(|v| v.is_finite())
        {
            let tcp = pose.position;
            let [x, y, z, w] = pose.orientation.map(|v| v as f32);
            let now = Quat::from_xyzw(x, y, z, w).normalize();
            let down = *self.down.get_or_insert_with(|| Self::down_from(now));
            let (wp, g) = self.plan(tcp, observed);
            grip = g;
            let (last_tcp, last_rot) = self.last.unwrap_or((tcp, now));
            self.last = Some((tcp, now));
            let step = (STEP_M * pace).min(self.max_translation);
            for (i, t) in translation.iter_mut().enumerate() {
                if self.active[i] {
                    let ahead = tcp[i] + LEAD_STEPS * (tcp[i] - last_tcp[i]);
                    *t = (GAIN * (wp[i] - ahead)).clamp(-step, step);
                }
            }
            let spin = (now * last_rot.inverse()).to_scaled_axis();
            let ahead = (Quat::from_scaled_axis(spin * LEAD_STEPS as f32) * now).normalize();
            let err = (down * ahead.inverse()).to_scaled_axis();
            let max_r = (self.max_rotation * pace.min(1.0)).min(self.max_rotation);
            for (i, r) in rotation.iter_mut().enumerate() {
                if self.active[3 + i] {
                    let e = f64::from(err[i]);
                    *r = if e.is_finite() {
                        (ROT_GAIN * pace * e).clamp(-max_r, max_r)
                    } else {
                        0.0
                    };
                }
            }
        }
        ActionPayload::EndEffectorDelta {
            translation,
            rotation,
            gripper: self.gripper.then_some(grip),
        }
    }
}

//! What a policy sees: the low-dimensional state of one tick as a fixed-length vector, and the
//! dataset statistics it is normalised with.
//!
//! The vector is, in order: joint positions, joint velocities, the end-effector pose (position
//! then quaternion `[x, y, z, w]`) when the embodiment has one, the gripper's opening and force
//! when it has a gripper, and the pose of every *task* object (position then quaternion), by
//! name in the order the first training episode lists them. Distractors (`distractor-<i>`) are
//! left out: their number varies from episode to episode, and the task does not depend on them.

use corral_sim::Observed;
use corral_wire::record::{GripperState, ObjectState, RobotState, Step};
use serde::{Deserialize, Serialize};

/// Prefix of the scene's distractor objects, which the policy does not see.
pub const DISTRACTOR_PREFIX: &str = "distractor-";

/// Standard deviations below this are treated as 1: a constant feature is only centred.
const MIN_STD: f64 = 1e-6;

/// The layout of the state vector (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureLayout {
    /// Joint names, in the order of the joint positions and velocities.
    pub joints: Vec<String>,
    /// Whether the end-effector pose is part of the vector.
    pub ee_pose: bool,
    /// Whether the gripper's opening and force are part of the vector.
    pub gripper: bool,
    /// Task objects whose poses are part of the vector, in order.
    pub objects: Vec<String>,
}

impl FeatureLayout {
    /// The layout of the state recorded in `step` of an episode with joints `joints`.
    pub fn of_step(joints: &[String], step: &Step) -> Self {
        Self::of_parts(joints, &step.state, step.gripper.as_ref(), &step.objects)
    }

    fn of_parts(
        joints: &[String],
        state: &RobotState,
        gripper: Option<&GripperState>,
        objects: &[ObjectState],
    ) -> Self {
        FeatureLayout {
            joints: joints.to_vec(),
            ee_pose: state.ee_pose.is_some(),
            gripper: gripper.is_some(),
            objects: objects
                .iter()
                .filter(|o| !o.name.starts_with(DISTRACTOR_PREFIX))
                .map(|o| o.name.clone())
                .collect(),
        }
    }

    /// Length of the vector.
    pub fn len(&self) -> usize {
        2 * self.joints.len()
            + if self.ee_pose { 7 } else { 0 }
            + if self.gripper { 2 } else { 0 }
            + 7 * self.objects.len()
    }

    /// Whether the vector is empty (a layout with nothing to see).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// A name per element, e.g. `q[shoulder]`, `ee.pos.x`, `target.quat.w`.
    pub fn names(&self) -> Vec<String> {
        let mut names = Vec::with_capacity(self.len());
        names.extend(self.joints.iter().map(|j| format!("q[{j}]")));
        names.extend(self.joints.iter().map(|j| format!("qd[{j}]")));
        let pose = |names: &mut Vec<String>, prefix: &str| {
            for axis in ["x", "y", "z"] {
                names.push(format!("{prefix}.pos.{axis}"));
            }
            for axis in ["x", "y", "z", "w"] {
                names.push(format!("{prefix}.quat.{axis}"));
            }
        };
        if self.ee_pose {
            pose(&mut names, "ee");
        }
        if self.gripper {
            names.push("gripper.width".into());
            names.push("gripper.force".into());
        }
        for o in &self.objects {
            pose(&mut names, o);
        }
        names
    }

    /// The vector of a recorded step.
    pub fn extract_step(&self, step: &Step) -> Result<Vec<f64>, String> {
        self.extract(&step.state, step.gripper.as_ref(), &step.objects)
    }

    /// The vector of what the simulator observes now.
    pub fn extract_observed(&self, observed: &Observed) -> Result<Vec<f64>, String> {
        self.extract(
            &observed.state,
            observed.gripper.as_ref(),
            &observed.objects,
        )
    }

    /// The vector of a state; the error says which part is missing or of the wrong size.
    pub fn extract(
        &self,
        state: &RobotState,
        gripper: Option<&GripperState>,
        objects: &[ObjectState],
    ) -> Result<Vec<f64>, String> {
        let n = self.joints.len();
        if state.joint_positions.len() != n || state.joint_velocities.len() != n {
            return Err(format!(
                "{} joint positions and {} velocities where the policy expects {n} ({})",
                state.joint_positions.len(),
                state.joint_velocities.len(),
                self.joints.join(", ")
            ));
        }
        let mut out = Vec::with_capacity(self.len());
        out.extend_from_slice(&state.joint_positions);
        out.extend_from_slice(&state.joint_velocities);
        if self.ee_pose {
            let pose = state
                .ee_pose
                .ok_or("no end-effector pose where the policy expects one")?;
            out.extend_from_slice(&pose.position);
            out.extend_from_slice(&pose.orientation);
        }
        if self.gripper {
            let g = gripper.ok_or("no gripper state where the policy expects one")?;
            out.push(g.width_m);
            out.push(g.force_n);
        }
        for name in &self.objects {
            let o = objects
                .iter()
                .find(|o| &o.name == name)
                .ok_or_else(|| format!("no object {name:?} in the scene"))?;
            out.extend_from_slice(&o.pose.position);
            out.extend_from_slice(&o.pose.orientation);
        }
        if let Some(i) = out.iter().position(|v| !v.is_finite()) {
            let names = self.names();
            return Err(format!(
                "state value {} is {}",
                names.get(i).map_or("?", String::as_str),
                out[i]
            ));
        }
        Ok(out)
    }
}

/// Per-element mean and standard deviation of the training states: the policy sees
/// `(x - mean) / std`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalization {
    /// Mean of each element.
    pub mean: Vec<f64>,
    /// Standard deviation of each element (1 for an element that does not vary).
    pub std: Vec<f64>,
}

impl Normalization {
    /// The statistics of `rows` (each of length `dim`); the identity for no rows.
    pub fn fit(rows: &[Vec<f64>], dim: usize) -> Self {
        let mut mean = vec![0.0; dim];
        let mut m2 = vec![0.0; dim];
        // Welford's update: stable for the long, slowly varying series of joint states.
        for (k, row) in rows.iter().enumerate() {
            #[allow(clippy::cast_precision_loss)] // counts stay far below 2^53
            let count = (k + 1) as f64;
            for (i, &x) in row.iter().enumerate().take(dim) {
                let delta = x - mean[i];
                mean[i] += delta / count;
                m2[i] += delta * (x - mean[i]);
            }
        }
        #[allow(clippy::cast_precision_loss)]
        let n = rows.len().max(1) as f64;
        let std = m2
            .iter()
            .map(|s| {
                let sd = (s / n).sqrt();
                if sd.is_finite() && sd > MIN_STD {
                    sd
                } else {
                    1.0
                }
            })
            .collect();
        Normalization { mean, std }
    }

    /// Checks the statistics against a vector length.
    pub fn check(&self, dim: usize) -> Result<(), String> {
        if self.mean.len() != dim || self.std.len() != dim {
            return Err(format!(
                "normalisation has {} means and {} deviations for {dim} state values",
                self.mean.len(),
                self.std.len()
            ));
        }
        if self.mean.iter().chain(&self.std).any(|v| !v.is_finite())
            || self.std.iter().any(|&s| s <= 0.0)
        {
            return Err("normalisation holds a non-finite mean or a non-positive deviation".into());
        }
        Ok(())
    }

    /// `row` normalised, as `f32` for the network.
    pub fn apply(&self, row: &[f64]) -> Vec<f32> {
        row.iter()
            .zip(self.mean.iter().zip(&self.std))
            // The network computes in f32; the normalised values are of order 1.
            .map(|(x, (m, s))| ((x - m) / s) as f32)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use corral_wire::record::Pose;

    fn state() -> (RobotState, Vec<ObjectState>) {
        (
            RobotState {
                joint_positions: vec![0.1, 0.2],
                joint_velocities: vec![-1.0, 1.0],
                ee_pose: Some(Pose::IDENTITY),
            },
            vec![
                ObjectState {
                    name: "target".into(),
                    pose: Pose {
                        position: [0.5, 0.1, 0.0],
                        orientation: [0.0, 0.0, 0.0, 1.0],
                    },
                },
                ObjectState {
                    name: "distractor-0".into(),
                    pose: Pose::IDENTITY,
                },
            ],
        )
    }

    #[test]
    fn layout_skips_distractors_and_names_every_value() {
        let (s, objects) = state();
        let layout = FeatureLayout::of_parts(&["a".into(), "b".into()], &s, None, &objects);
        assert_eq!(layout.objects, vec!["target".to_string()]);
        assert_eq!(layout.len(), 4 + 7 + 7);
        assert_eq!(layout.names().len(), layout.len());
        let v = layout.extract(&s, None, &objects).unwrap();
        assert_eq!(&v[..4], &[0.1, 0.2, -1.0, 1.0]);
        assert_eq!(&v[11..14], &[0.5, 0.1, 0.0]);
        // Without distractors the same vector comes out.
        let v2 = layout.extract(&s, None, &objects[..1]).unwrap();
        assert_eq!(v, v2);
    }

    #[test]
    fn missing_parts_are_named() {
        let (mut s, objects) = state();
        let layout = FeatureLayout::of_parts(&["a".into(), "b".into()], &s, None, &objects);
        let err = layout.extract(&s, None, &[]).unwrap_err();
        assert!(err.contains("target"), "{err}");
        s.joint_positions.push(0.0);
        let err = layout.extract(&s, None, &objects).unwrap_err();
        assert!(err.contains("3 joint positions"), "{err}");
        s.joint_positions.pop();
        s.joint_velocities[0] = f64::NAN;
        let err = layout.extract(&s, None, &objects).unwrap_err();
        assert!(err.contains("qd[a]"), "{err}");
    }

    #[test]
    fn normalization_centres_and_scales() {
        let rows = vec![vec![1.0, 5.0], vec![3.0, 5.0]];
        let n = Normalization::fit(&rows, 2);
        assert_eq!(n.mean, vec![2.0, 5.0]);
        assert_eq!(n.std, vec![1.0, 1.0]); // second is constant → 1
        assert_eq!(n.apply(&[3.0, 6.0]), vec![1.0, 1.0]);
        n.check(2).unwrap();
        assert!(n.check(3).is_err());
        let rows = vec![vec![0.0], vec![10.0]];
        let n = Normalization::fit(&rows, 1);
        assert!((n.std[0] - 5.0).abs() < 1e-12);
    }
}

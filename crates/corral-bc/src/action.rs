//! What a policy outputs: the episode's own action space, as the network's targets and back.
//!
//! Continuous spaces: the network predicts every *free* dimension (one whose bounds differ)
//! scaled to `[-1, 1]` by its bounds, and is trained with mean squared error; a prediction is
//! clipped to the bounds, and dimensions with equal bounds (e.g. the planar arm's `dz` and
//! rotations, fixed at 0) take their only value. Discrete spaces (`Discrete { n }`): the network
//! outputs `n` logits, is trained with cross-entropy, and acts with the most likely choice.

use corral_wire::record::{ActionKind, ActionSpace, Unclippable};
use corral_wire::teleop_to_worker::ActionPayload;
use serde::{Deserialize, Serialize};

/// How actions map to the network's outputs (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionLayout {
    /// The action space of the training episodes.
    pub space: ActionSpace,
    /// Indices (into [`ActionPayload::values`]) of the dimensions the network predicts; empty
    /// for a discrete space.
    pub free: Vec<usize>,
}

/// One training target.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    /// Free dimensions, scaled to `[-1, 1]`.
    Continuous(Vec<f32>),
    /// The choice of a discrete action.
    Class(u32),
}

impl ActionLayout {
    /// The layout of `space`; an error for a space without anything to predict or with
    /// malformed bounds.
    pub fn new(space: &ActionSpace) -> Result<Self, String> {
        if let ActionKind::Discrete { n } = space.kind {
            if n < 2 {
                return Err(format!(
                    "a discrete space of {n} choices has nothing to learn"
                ));
            }
            return Ok(ActionLayout {
                space: space.clone(),
                free: Vec::new(),
            });
        }
        let dims = expected_len(space)?;
        if space.low.len() != dims || space.high.len() != dims {
            return Err(format!(
                "{:?} space with {} lower and {} upper bounds (expected {dims})",
                space.kind,
                space.low.len(),
                space.high.len()
            ));
        }
        let mut free = Vec::new();
        for (i, (&lo, &hi)) in space.low.iter().zip(&space.high).enumerate() {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(format!("dimension {i} has bounds [{lo}, {hi}]"));
            }
            if hi > lo {
                free.push(i);
            }
        }
        if free.is_empty() {
            return Err("every dimension of the action space is fixed".into());
        }
        Ok(ActionLayout {
            space: space.clone(),
            free,
        })
    }

    /// Number of network outputs.
    pub fn outputs(&self) -> usize {
        match self.space.kind {
            ActionKind::Discrete { n } => n as usize,
            _ => self.free.len(),
        }
    }

    /// Whether the network is a classifier.
    pub fn is_discrete(&self) -> bool {
        matches!(self.space.kind, ActionKind::Discrete { .. })
    }

    /// The training target of a recorded action; an error for an action of another kind or
    /// size.
    pub fn encode(&self, action: &ActionPayload) -> Result<Target, String> {
        match (self.space.kind, action) {
            (ActionKind::Discrete { n }, ActionPayload::Discrete(k)) => {
                if *k >= n {
                    return Err(format!("discrete action {k} outside 0..{n}"));
                }
                Ok(Target::Class(*k))
            }
            (kind, a) if !matches!(kind, ActionKind::Discrete { .. }) && a.kind() == kind => {
                let values = a.values();
                if values.len() != self.space.low.len() {
                    return Err(format!(
                        "action of {} values where the space has {}",
                        values.len(),
                        self.space.low.len()
                    ));
                }
                let mut out = Vec::with_capacity(self.free.len());
                for &i in &self.free {
                    let (lo, hi) = (self.space.low[i], self.space.high[i]);
                    let v = values[i];
                    if !v.is_finite() {
                        return Err(format!("action value {i} is {v}"));
                    }
                    let mid = 0.5 * (lo + hi);
                    let half = 0.5 * (hi - lo);
                    // Recorded actions are within bounds; clip anyway so a stray value cannot
                    // dominate the loss.
                    out.push(((v - mid) / half).clamp(-1.0, 1.0) as f32);
                }
                Ok(Target::Continuous(out))
            }
            (kind, a) => Err(format!(
                "a {:?} action where the space is {kind:?}",
                a.kind()
            )),
        }
    }

    /// The action for one row of network outputs (length [`ActionLayout::outputs`]); always
    /// valid for the space (non-finite outputs become the middle of the range).
    pub fn decode(&self, outputs: &[f32]) -> ActionPayload {
        if let ActionKind::Discrete { .. } = self.space.kind {
            let mut best = 0usize;
            for (i, v) in outputs.iter().enumerate() {
                if v.is_finite() && (!outputs[best].is_finite() || *v > outputs[best]) {
                    best = i;
                }
            }
            // `best < n`, which is a u32.
            return ActionPayload::Discrete(u32::try_from(best).unwrap_or(0));
        }
        let mut values: Vec<f64> = self.space.low.clone();
        for (j, &i) in self.free.iter().enumerate() {
            let (lo, hi) = (self.space.low[i], self.space.high[i]);
            let x = outputs.get(j).copied().map_or(0.0, f64::from);
            let x = if x.is_finite() {
                x.clamp(-1.0, 1.0)
            } else {
                0.0
            };
            values[i] = 0.5 * (lo + hi) + 0.5 * (hi - lo) * x;
        }
        // Rounding may land a saturated output an ulp outside its bound: the one rule moves it
        // back (the values are finite, so the choice for unclippable ones never applies).
        let action = ActionPayload::from_values(self.space.kind, &values);
        self.space.clip(&action, Unclippable::Neutral).action
    }
}

/// How many values a continuous payload of `space` holds.
fn expected_len(space: &ActionSpace) -> Result<usize, String> {
    Ok(match space.kind {
        ActionKind::EndEffectorDelta => match space.low.len() {
            6 | 7 => space.low.len(),
            n => {
                return Err(format!(
                    "end-effector delta space with {n} dimensions (6 or 7)"
                ));
            }
        },
        ActionKind::Gripper => 1,
        ActionKind::JointPositions | ActionKind::JointEfforts => space.low.len(),
        ActionKind::Discrete { .. } => 0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn planar() -> ActionSpace {
        ActionSpace {
            kind: ActionKind::EndEffectorDelta,
            low: vec![-0.01, -0.01, 0.0, 0.0, 0.0, 0.0],
            high: vec![0.01, 0.01, 0.0, 0.0, 0.0, 0.0],
            names: vec![],
        }
    }

    #[test]
    fn continuous_round_trip_keeps_fixed_dimensions() {
        let layout = ActionLayout::new(&planar()).unwrap();
        assert_eq!(layout.free, vec![0, 1]);
        assert_eq!(layout.outputs(), 2);
        let a = ActionPayload::EndEffectorDelta {
            translation: [0.005, -0.01, 0.0],
            rotation: [0.0; 3],
            gripper: None,
        };
        let Target::Continuous(t) = layout.encode(&a).unwrap() else {
            panic!("continuous")
        };
        assert_eq!(t, vec![0.5, -1.0]);
        let back = layout.decode(&t);
        corral_sim::validate_action(&layout.space, &back).unwrap();
        let v = back.values();
        assert!((v[0] - 0.005).abs() < 1e-9 && (v[1] + 0.01).abs() < 1e-12);
        // Out-of-range and non-finite outputs still give a valid action.
        let wild = layout.decode(&[7.0, f32::NAN]);
        corral_sim::validate_action(&layout.space, &wild).unwrap();
        assert_eq!(wild.values()[..2], [0.01, 0.0]);
    }

    #[test]
    fn discrete_is_a_classifier() {
        let space = ActionSpace {
            kind: ActionKind::Discrete { n: 3 },
            low: vec![],
            high: vec![],
            names: vec!["push".into()],
        };
        let layout = ActionLayout::new(&space).unwrap();
        assert_eq!(layout.outputs(), 3);
        assert_eq!(
            layout.encode(&ActionPayload::Discrete(2)).unwrap(),
            Target::Class(2)
        );
        assert!(layout.encode(&ActionPayload::Discrete(3)).is_err());
        assert_eq!(
            layout.decode(&[0.1, 0.9, f32::NAN]),
            ActionPayload::Discrete(1)
        );
    }

    #[test]
    fn wrong_kinds_and_spaces_are_refused() {
        let layout = ActionLayout::new(&planar()).unwrap();
        let err = layout
            .encode(&ActionPayload::JointPositions(vec![0.0, 0.0]))
            .unwrap_err();
        assert!(err.contains("JointPositions"), "{err}");
        let mut fixed = planar();
        fixed.high = fixed.low.clone();
        assert!(ActionLayout::new(&fixed).is_err());
        let mut bad = planar();
        bad.low.pop();
        assert!(ActionLayout::new(&bad).is_err());
    }
}

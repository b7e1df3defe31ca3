//! The one action-clipping rule (`ActionSpace::clip`): what each choice for unclippable values
//! does, for every kind of space, and that it never panics on generated input.

use corral_wire::record::{ActionKind, ActionSpace, ClipOutcome, Unclippable};
use corral_wire::teleop_to_worker::ActionPayload;
use proptest::prelude::*;

fn space(kind: ActionKind, low: Vec<f64>, high: Vec<f64>) -> ActionSpace {
    let names = (0..low.len()).map(|i| format!("d{i}")).collect();
    ActionSpace {
        kind,
        low,
        high,
        names,
    }
}

fn efforts() -> ActionSpace {
    space(ActionKind::JointEfforts, vec![-2.0, 0.5], vec![2.0, 1.0])
}

#[test]
fn finite_values_go_to_the_nearer_bound_under_either_choice() {
    for choice in [Unclippable::Keep, Unclippable::Neutral] {
        let c = efforts().clip(&ActionPayload::JointEfforts(vec![-9.0, 0.75]), choice);
        assert_eq!(c.action, ActionPayload::JointEfforts(vec![-2.0, 0.75]));
        assert_eq!(c.outcome, ClipOutcome::Clipped);
        assert!(c.clipped());
        let inside = ActionPayload::JointEfforts(vec![2.0, 0.5]);
        let c = efforts().clip(&inside, choice);
        assert_eq!((c.action, c.outcome), (inside, ClipOutcome::Within));
    }
}

#[test]
fn keep_returns_what_has_no_bound_as_it_came_and_calls_it_invalid() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let action = ActionPayload::JointEfforts(vec![bad, 7.0]);
        let c = efforts().clip(&action, Unclippable::Keep);
        assert_eq!(c.outcome, ClipOutcome::Invalid);
        // Unchanged, the finite 7.0 included (compared as text: NaN != NaN).
        assert_eq!(format!("{:?}", c.action), format!("{action:?}"));
    }
    let discrete = space(ActionKind::Discrete { n: 2 }, vec![], vec![]);
    let c = discrete.clip(&ActionPayload::Discrete(2), Unclippable::Keep);
    assert_eq!(
        (c.action, c.outcome),
        (ActionPayload::Discrete(2), ClipOutcome::Invalid)
    );
}

#[test]
fn neutral_maps_what_has_no_bound_to_the_bound_nearest_zero_and_the_last_choice() {
    let c = efforts().clip(
        &ActionPayload::JointEfforts(vec![f64::NAN, f64::INFINITY]),
        Unclippable::Neutral,
    );
    assert_eq!(c.action, ActionPayload::JointEfforts(vec![0.0, 0.5]));
    assert_eq!(c.outcome, ClipOutcome::Clipped);
    let discrete = space(ActionKind::Discrete { n: 3 }, vec![], vec![]);
    let c = discrete.clip(&ActionPayload::Discrete(9), Unclippable::Neutral);
    assert_eq!(
        (c.action, c.outcome),
        (ActionPayload::Discrete(2), ClipOutcome::Clipped)
    );
    // No choice at all: nothing to map to.
    let empty = space(ActionKind::Discrete { n: 0 }, vec![], vec![]);
    let c = empty.clip(&ActionPayload::Discrete(0), Unclippable::Neutral);
    assert_eq!(c.outcome, ClipOutcome::Invalid);
}

#[test]
fn neutral_drops_a_gripper_the_space_has_not_and_keep_leaves_it() {
    let planar = space(ActionKind::EndEffectorDelta, vec![-0.01; 6], vec![0.01; 6]);
    let action = ActionPayload::EndEffectorDelta {
        translation: [0.0; 3],
        rotation: [0.0; 3],
        gripper: Some(1.0),
    };
    let c = planar.clip(&action, Unclippable::Neutral);
    assert_eq!(c.outcome, ClipOutcome::Clipped);
    assert_eq!(c.action.values().len(), 6);
    let c = planar.clip(&action, Unclippable::Keep);
    assert_eq!((c.action, c.outcome), (action, ClipOutcome::Invalid));
}

#[test]
fn other_kinds_sizes_and_malformed_spaces_come_back_unchanged() {
    for choice in [Unclippable::Keep, Unclippable::Neutral] {
        for action in [
            ActionPayload::JointPositions(vec![9.0, 9.0]),
            ActionPayload::JointEfforts(vec![9.0]),
            ActionPayload::Discrete(0),
        ] {
            let c = efforts().clip(&action, choice);
            assert_eq!((c.action, c.outcome), (action, ClipOutcome::Invalid));
        }
        let mut malformed = efforts();
        malformed.low[1] = 3.0;
        let action = ActionPayload::JointEfforts(vec![9.0, 0.0]);
        let c = malformed.clip(&action, choice);
        assert_eq!((c.action, c.outcome), (action, ClipOutcome::Invalid));
    }
}

#[test]
fn from_values_inverts_values() {
    for action in [
        ActionPayload::JointPositions(vec![0.1, -0.2]),
        ActionPayload::JointEfforts(vec![3.0]),
        ActionPayload::Gripper(0.5),
        ActionPayload::EndEffectorDelta {
            translation: [1.0, 2.0, 3.0],
            rotation: [4.0, 5.0, 6.0],
            gripper: Some(0.0),
        },
        ActionPayload::EndEffectorDelta {
            translation: [1.0, 2.0, 3.0],
            rotation: [4.0, 5.0, 6.0],
            gripper: None,
        },
    ] {
        assert_eq!(
            ActionPayload::from_values(action.kind(), &action.values()),
            action
        );
    }
    let discrete = ActionKind::Discrete { n: 4 };
    assert_eq!(
        ActionPayload::from_values(discrete, &[]),
        ActionPayload::Discrete(0)
    );
}

proptest! {
    #[test]
    fn clip_never_panics_and_a_valid_result_is_within_bounds(
        low in proptest::collection::vec(prop_oneof![any::<f64>(), -10.0..10.0f64], 0..4),
        width in proptest::collection::vec(prop_oneof![any::<f64>(), 0.0..10.0f64], 0..4),
        values in proptest::collection::vec(prop_oneof![any::<f64>(), -20.0..20.0f64], 0..4),
        neutral in any::<bool>(),
    ) {
        let high: Vec<f64> = low.iter().zip(&width).map(|(l, w)| l + w).collect();
        let s = space(ActionKind::JointEfforts, low.clone(), high.clone());
        let choice = if neutral { Unclippable::Neutral } else { Unclippable::Keep };
        let c = s.clip(&ActionPayload::JointEfforts(values), choice);
        if c.outcome != ClipOutcome::Invalid {
            let v = c.action.values();
            for ((x, lo), hi) in v.iter().zip(&low).zip(&high) {
                prop_assert!(lo <= x && x <= hi, "{x} not in [{lo}, {hi}]");
            }
        }
    }
}

//! Behaviour cloning learns the planar arm's reach from expert demonstrations, and does not from
//! uniformly random actions; the discrete (classifier) head learns the cart-pole's pushes.

use corral_bc::{EvalOptions, Selection, TrainOptions, evaluate, train};
use corral_sim::scripted::OperatorProfile;

use crate::support;

/// Expert demonstrations for training.
const EXPERT_EPISODES: u32 = 30;
/// Evaluation seeds: enough that the thresholds below are far outside chance.
const EVAL_SEEDS: u64 = 40;

fn options() -> TrainOptions {
    TrainOptions {
        epochs: 25,
        ..TrainOptions::default()
    }
}

/// Measured (debug build, seeds 1 000 000…1 000 039): 40/40 successful. The threshold leaves
/// room for numeric differences across platforms while staying far above the random policy.
#[test]
fn expert_data_teaches_planar2_reach() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = dir.path().join("expert");
    let config = support::reach();
    let episodes = support::scripted(
        &config,
        &OperatorProfile::expert(),
        "expert",
        0,
        EXPERT_EPISODES,
    );
    let collected = episodes.iter().filter(|e| e.meta.success).count();
    assert!(
        collected >= 28,
        "the expert itself succeeded {collected}/30"
    );
    support::write(&dataset, &episodes);

    let (policy, picked) = train(&dataset, &Selection::default(), &options(), &mut |_| {}).unwrap();
    assert_eq!(picked.selected.len(), collected);
    let loss = &policy.meta().training.loss;
    assert!(
        loss.last().unwrap() < &(0.5 * loss[0]),
        "training did not reduce the loss: {loss:?}"
    );
    let report = evaluate(
        &policy,
        &EvalOptions {
            seeds: EVAL_SEEDS,
            ..EvalOptions::default()
        },
    )
    .unwrap();
    eprintln!("expert-data policy: {report}");
    assert!(
        report.success_rate >= 0.8,
        "policy trained on expert data: {report}"
    );
    assert!(report.interval[0] <= report.success_rate && report.success_rate <= report.interval[1]);
}

/// Measured: 0/40. Random actions average out to standing still, which never reaches.
#[test]
fn random_actions_teach_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = dir.path().join("random");
    let config = support::reach();
    let episodes = support::random(&config, "random", 0, EXPERT_EPISODES);
    support::write(&dataset, &episodes);
    // Random actions rarely succeed: train on every episode.
    let selection = Selection {
        include_failures: true,
        ..Selection::default()
    };
    let (policy, picked) = train(&dataset, &selection, &options(), &mut |_| {}).unwrap();
    assert_eq!(picked.selected.len(), episodes.len());
    let report = evaluate(
        &policy,
        &EvalOptions {
            seeds: EVAL_SEEDS,
            ..EvalOptions::default()
        },
    )
    .unwrap();
    eprintln!("random-data policy: {report}");
    assert!(
        report.success_rate <= 0.15,
        "policy trained on random actions: {report}"
    );
}

/// The cart-pole's action space is discrete: the policy is a classifier over its two pushes,
/// and it learns to balance from the expert.
#[test]
fn discrete_actions_train_a_classifier() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = dir.path().join("cartpole");
    let config = corral_sim::EnvConfig::new("cartpole-balance");
    let episodes = support::scripted(&config, &OperatorProfile::expert(), "expert", 0, 4);
    support::write(&dataset, &episodes);
    let (policy, _) = train(
        &dataset,
        &Selection::default(),
        &TrainOptions {
            epochs: 15,
            ..TrainOptions::default()
        },
        &mut |_| {},
    )
    .unwrap();
    assert!(policy.meta().action.is_discrete());
    assert_eq!(policy.meta().architecture.outputs, 2);
    let loss = &policy.meta().training.loss;
    // Cross-entropy of a coin flip is ln 2 ≈ 0.69.
    assert!(*loss.last().unwrap() < 0.4, "{loss:?}");
    let report = evaluate(
        &policy,
        &EvalOptions {
            seeds: 10,
            ..EvalOptions::default()
        },
    )
    .unwrap();
    eprintln!("cart-pole classifier: {report}");
    assert!(report.mean_steps > 100.0, "{report}");
}

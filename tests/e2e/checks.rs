//! Assertions on a collected dataset, shared by the end-to-end tests.

use std::collections::BTreeMap;
use std::path::Path;

use corral_dataset::DatasetReader;
use corral_wire::record::EpisodeOutcome;

/// What a test expects of each operator.
pub struct Expect<'a> {
    /// `(operator, proficiency, episodes)`.
    pub operators: &'a [(&'a str, &'a str, usize)],
    /// Worker ids that may appear.
    pub workers: &'a [&'a str],
}

/// Reads every episode back and checks it step by step:
/// - the operator/proficiency tags match the registry, each operator has its episode count;
/// - step count = the task's step limit (rate × duration) unless the task ended it earlier,
///   and matches the `length` tag;
/// - indices run 0..n, simulated time advances by exactly one control period per step, wall
///   time never goes backwards;
/// - every step has its camera frame, state of the declared size, and (after the first
///   action arrived) the action the operator commanded.
pub fn check_dataset(dir: &Path, expect: &Expect<'_>) {
    let reader = DatasetReader::open(dir).unwrap();
    let mut per_operator: BTreeMap<String, usize> = BTreeMap::new();
    let want_total: usize = expect.operators.iter().map(|o| o.2).sum();
    assert_eq!(
        reader.episodes().len(),
        want_total,
        "episodes in the dataset"
    );
    for meta in reader.episodes() {
        let (_, proficiency, _) = expect
            .operators
            .iter()
            .find(|o| o.0 == meta.operator_id)
            .unwrap_or_else(|| {
                panic!(
                    "episode {} has unknown operator {}",
                    meta.episode_id, meta.operator_id
                )
            });
        assert_eq!(
            &meta.proficiency, proficiency,
            "proficiency of {}",
            meta.episode_id
        );
        assert!(
            expect.workers.contains(&meta.worker_id.as_str()),
            "worker {}",
            meta.worker_id
        );
        assert!(
            !meta.instruction.is_empty(),
            "instruction of {}",
            meta.episode_id
        );
        assert!(
            meta.episode_id.starts_with(&meta.session_id),
            "episode id carries the session"
        );
        assert_eq!(meta.software_version, corral_wire::SOFTWARE_VERSION);
        *per_operator.entry(meta.operator_id.clone()).or_default() += 1;

        let env = corral_sim::make_env(&meta.task_id).unwrap();
        let spec = env.spec();
        assert_eq!(meta.embodiment, spec.embodiment);
        assert_eq!(meta.control_rate_hz, spec.control_rate_hz);
        let record = reader.read_episode(&meta.episode_id).unwrap();
        let n = record.steps.len();
        assert_eq!(n, meta.length as usize, "length tag of {}", meta.episode_id);
        match meta.outcome {
            EpisodeOutcome::Truncated => assert_eq!(n, spec.max_steps as usize),
            EpisodeOutcome::Success if meta.task_id == "cartpole-balance" => {
                assert_eq!(
                    n, spec.max_steps as usize,
                    "cart-pole succeeds by surviving every step"
                )
            }
            EpisodeOutcome::Success | EpisodeOutcome::Failure => {
                assert!(n > 0 && n <= spec.max_steps as usize)
            }
            EpisodeOutcome::Aborted => panic!("aborted episode {} was archived", meta.episode_id),
        }
        assert_eq!(meta.success, meta.outcome == EpisodeOutcome::Success);
        assert_eq!(record.steps.last().unwrap().success, meta.success);
        let dt = 1.0 / spec.control_rate_hz;
        let mut last_wall = 0;
        let mut seen_action = false;
        for (i, step) in record.steps.iter().enumerate() {
            assert_eq!(step.index as usize, i);
            assert_eq!(step.episode_id, meta.episode_id);
            assert_eq!(step.task_id, meta.task_id);
            let want_t = (i + 1) as f64 * dt;
            assert!(
                (step.times.sim_time_s - want_t).abs() < 1e-6,
                "sim time of step {i}: {} vs {want_t}",
                step.times.sim_time_s
            );
            assert!(
                step.times.worker_wall_ns >= last_wall,
                "wall time goes back at step {i}"
            );
            last_wall = step.times.worker_wall_ns;
            assert_eq!(step.state.joint_positions.len(), spec.joint_names.len());
            assert_eq!(step.state.joint_velocities.len(), spec.joint_names.len());
            assert_eq!(
                step.images.len(),
                spec.cameras.len(),
                "camera frames at step {i}"
            );
            assert!(
                step.images.iter().all(|im| im.data.starts_with(b"\x89PNG")),
                "PNG frames"
            );
            if step.action_commanded.is_some() {
                seen_action = true;
                let sent = step.times.operator_sent_ns.unwrap();
                let received = step.times.worker_received_ns.unwrap();
                assert!(received >= sent, "received before sent at step {i}");
                assert!(
                    step.times.worker_wall_ns >= received,
                    "applied before received at step {i}"
                );
            } else {
                assert!(!seen_action, "an action disappeared at step {i}");
            }
        }
        assert!(seen_action, "episode {} was never driven", meta.episode_id);
    }
    for (op, _, n) in expect.operators {
        assert_eq!(
            per_operator.get(*op).copied().unwrap_or(0),
            *n,
            "episodes of {op}"
        );
    }
}

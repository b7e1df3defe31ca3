//! Evaluation: roll a policy out in the simulator over a range of seeds and count successes.
//!
//! Each seed is one episode of a fresh environment built from the policy's `env_config` (the
//! training episodes' task, robot and options, randomisation included), reset with that seed and
//! stepped with the policy's action until the task ends it (success, failure or step limit).
//! The success rate comes with its Wilson 95 % interval. Seeds are split over threads; the
//! result does not depend on how many.

use corral_dataset::audit::wilson_interval;
use serde::Serialize;

use crate::{BcError, Policy};

/// First evaluation seed by default: far from the seeds collection uses (small integers), so a
/// policy is not scored on the scenes it was trained on.
pub const DEFAULT_SEED0: u64 = 1_000_000;

/// Which episodes to roll out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EvalOptions {
    /// Episodes (seeds `seed0 .. seed0 + seeds`).
    pub seeds: u64,
    /// First seed.
    pub seed0: u64,
    /// Threads to roll out on (at least 1).
    pub threads: usize,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            seeds: 100,
            seed0: DEFAULT_SEED0,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        }
    }
}

/// One rolled-out episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Rollout {
    /// Its seed.
    pub seed: u64,
    /// Whether the task's success condition was met.
    pub success: bool,
    /// Steps taken.
    pub steps: u32,
}

/// The result of an evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// Task.
    pub task_id: String,
    /// Embodiment.
    pub embodiment: String,
    /// Episodes rolled out.
    pub episodes: u64,
    /// Of which succeeded.
    pub successes: u64,
    /// `successes / episodes`.
    pub success_rate: f64,
    /// Wilson 95 % interval of the success rate, `[low, high]`.
    pub interval: [f64; 2],
    /// Mean steps per episode.
    pub mean_steps: f64,
    /// Mean steps of the successful episodes (`None` without any).
    pub mean_steps_success: Option<f64>,
    /// First seed.
    pub seed0: u64,
    /// Every episode, by seed.
    pub rollouts: Vec<Rollout>,
}

impl std::fmt::Display for EvalReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} on {}: {}/{} successful = {:.1} % (95 % CI {:.1}–{:.1} %), mean {:.1} steps",
            self.task_id,
            self.embodiment,
            self.successes,
            self.episodes,
            100.0 * self.success_rate,
            100.0 * self.interval[0],
            100.0 * self.interval[1],
            self.mean_steps
        )?;
        if let Some(s) = self.mean_steps_success {
            write!(f, " ({s:.1} when successful)")?;
        }
        write!(
            f,
            ", seeds {}..{}",
            self.seed0,
            self.seed0.saturating_add(self.episodes)
        )
    }
}

/// Rolls `policy` out over `options.seeds` seeds.
pub fn evaluate(policy: &Policy, options: &EvalOptions) -> Result<EvalReport, BcError> {
    if options.seeds == 0 {
        return Err(BcError::InvalidOption(
            "evaluate over at least one seed".into(),
        ));
    }
    let seeds: Vec<u64> = (0..options.seeds)
        .map(|i| options.seed0.wrapping_add(i))
        .collect();
    let threads = options.threads.clamp(1, seeds.len());
    let per = seeds.len().div_ceil(threads);
    let mut rollouts: Vec<Rollout> = Vec::with_capacity(seeds.len());
    let results: Vec<Result<Vec<Rollout>, BcError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = seeds
            .chunks(per)
            .map(|chunk| scope.spawn(move || roll_out_all(policy, chunk)))
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or_else(|_| {
                    Err(BcError::InvalidOption(
                        "an evaluation thread panicked".into(),
                    ))
                })
            })
            .collect()
    });
    for r in results {
        rollouts.extend(r?);
    }
    rollouts.sort_by_key(|r| r.seed);
    Ok(summarise(policy, options.seed0, rollouts))
}

fn summarise(policy: &Policy, seed0: u64, rollouts: Vec<Rollout>) -> EvalReport {
    let n = rollouts.len() as u64;
    let successes = rollouts.iter().filter(|r| r.success).count() as u64;
    let interval = wilson_interval(successes, n).map_or([0.0, 1.0], |i| [i.low, i.high]);
    let mean = |it: &mut dyn Iterator<Item = u32>| -> Option<f64> {
        let (sum, count) = it.fold((0u64, 0u64), |(s, c), v| (s + u64::from(v), c + 1));
        // Counts stay far below 2^53.
        (count > 0).then(|| sum as f64 / count as f64)
    };
    EvalReport {
        task_id: policy.meta().task_id.clone(),
        embodiment: policy.meta().embodiment.clone(),
        episodes: n,
        successes,
        success_rate: if n == 0 {
            0.0
        } else {
            successes as f64 / n as f64
        },
        interval,
        mean_steps: mean(&mut rollouts.iter().map(|r| r.steps)).unwrap_or(0.0),
        mean_steps_success: mean(&mut rollouts.iter().filter(|r| r.success).map(|r| r.steps)),
        seed0,
        rollouts,
    }
}

fn roll_out_all(policy: &Policy, seeds: &[u64]) -> Result<Vec<Rollout>, BcError> {
    let mut env = corral_sim::build_env(&policy.meta().env_config)?;
    seeds
        .iter()
        .map(|&seed| roll_out(policy, env.as_mut(), seed))
        .collect()
}

/// One episode of `policy` in `env` from `seed`.
pub fn roll_out(
    policy: &Policy,
    env: &mut dyn corral_sim::Env,
    seed: u64,
) -> Result<Rollout, BcError> {
    let mut observed = env.reset(seed);
    let mut steps = 0u32;
    loop {
        let action = policy.act(&observed)?;
        let result = env.step(Some(&action))?;
        steps += 1;
        if result.done() {
            return Ok(Rollout {
                seed,
                success: result.success,
                steps,
            });
        }
        observed = result.observed;
    }
}

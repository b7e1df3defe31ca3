//! The one error type of re-simulation.

/// Why an episode cannot be re-simulated. Each message carries its cause, as the binary and
/// `replay_dataset`'s reasons print it.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The episode's `env_config` does not parse.
    #[error("env_config of episode {episode_id}: {source}")]
    EnvConfig {
        /// The episode.
        episode_id: String,
        /// Why (boxed: a simulator error is large).
        #[source]
        source: Box<corral_sim::SimError>,
    },
    /// Its environment cannot be built here (unknown task or robot).
    #[error("while building {task_id} on {embodiment}: {source}")]
    Build {
        /// The task.
        task_id: String,
        /// The embodiment.
        embodiment: String,
        /// Why (boxed: a simulator error is large).
        #[source]
        source: Box<corral_sim::SimError>,
    },
}

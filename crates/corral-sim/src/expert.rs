//! Competent controllers, one per task: what a skilled operator would command. Scripted
//! operators ([`crate::scripted`]) wrap an expert with a style and a proficiency.

use corral_wire::teleop_to_worker::ActionPayload;

use crate::Observed;

/// A competent controller for one task on one robot.
///
/// Experts read privileged simulator state (object poses in [`Observed::objects`]) the way a
/// person reads the camera image. They are deterministic: randomness belongs to the operator
/// that wraps them.
pub trait Expert: Send + std::fmt::Debug {
    /// Restarts the controller's internal state (phase of a pick, integrators) for a new
    /// episode.
    fn reset(&mut self);

    /// The command for this observation; always valid for the environment's action space
    /// (missing or non-finite state values must not produce NaN or out-of-bounds actions).
    ///
    /// `pace` scales how hard the expert drives: 1 is its nominal speed; below 1 is gentler
    /// (lower gains, lower speed limits), above 1 more aggressive. Callers keep it within
    /// `[0.25, 3]`.
    fn act(&mut self, observed: &Observed, pace: f64) -> ActionPayload;
}

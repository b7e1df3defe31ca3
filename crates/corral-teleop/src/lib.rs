//! Teleop clients. Today: the scripted operator (`corral teleop --bot`), which joins through the
//! coordinator like a person would, drives its assigned task from observations (robot state,
//! gripper, object poses, episode time) with the task's expert wrapped in an operator profile
//! (style, proficiency, reaction delay, recovery: see `corral_sim::scripted`), and reports the
//! round-trip latency it measured.
//!
//! ```no_run
//! # async fn demo() -> Result<(), corral_teleop::TeleopError> {
//! use corral_teleop::{run_bot, BotConfig};
//! let bus = corral_bus::BusConfig::client(vec!["tcp/127.0.0.1:7447".into()]);
//! let report = run_bot(BotConfig::new("alice", "s3cret", bus), std::future::pending()).await?;
//! println!("{} episodes", report.episodes.len());
//! # Ok(()) }
//! ```

pub mod auth;
mod bot;
pub mod client;
mod error;
pub mod gamepad;
pub mod input;
pub mod terminal;

pub use bot::{BotConfig, BotEpisode, BotReport, run_bot};
pub use corral_sim::scripted::{OperatorProfile, Proficiency, Style};
pub use error::TeleopError;
pub use input::{Mapper, Mapping, PadButton, PadState, UiCommand, key_from_browser_code};

/// Percentile of a sample of durations (nearest rank); `None` for an empty sample.
pub fn percentile(sorted: &[std::time::Duration], p: f64) -> Option<std::time::Duration> {
    if sorted.is_empty() {
        return None;
    }
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, sorted.len()) - 1])
}

#[cfg(test)]
mod tests {
    use super::percentile;
    use std::time::Duration;

    #[test]
    fn nearest_rank_percentiles() {
        let v: Vec<Duration> = (1..=100).map(Duration::from_micros).collect();
        assert_eq!(percentile(&v, 50.0), Some(Duration::from_micros(50)));
        assert_eq!(percentile(&v, 99.0), Some(Duration::from_micros(99)));
        assert_eq!(percentile(&v, 100.0), Some(Duration::from_micros(100)));
        assert_eq!(percentile(&v[..1], 99.0), Some(Duration::from_micros(1)));
        assert_eq!(percentile(&[], 50.0), None);
    }
}

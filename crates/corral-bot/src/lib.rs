//! The scripted operator (`corral teleop --bot`): joins through the coordinator like a person
//! would, drives its assigned task from observations (robot state, gripper, object poses,
//! episode time) with the task's expert wrapped in an operator profile (style, proficiency,
//! reaction delay, recovery: see [`corral_sim::scripted`]), and reports the round-trip latency it
//! measured. It speaks the protocol through `corral_teleop`'s client side (join, session
//! authentication, control requests); it is a crate of its own because the simulator it needs
//! for the experts links the physics engine, which the terminal client and the web gateway do
//! not need.
//!
//! ```no_run
//! # async fn demo() -> Result<(), corral_bot::BotError> {
//! use corral_bot::{run_bot, BotConfig};
//! let bus = corral_bus::BusConfig::client(vec!["tcp/127.0.0.1:7447".into()]);
//! let report = run_bot(BotConfig::new("alice", "s3cret", bus), std::future::pending()).await?;
//! println!("{} episodes", report.episodes.len());
//! # Ok(()) }
//! ```

mod bot;
mod error;

pub use bot::{BotConfig, BotEpisode, BotReport, run_bot};
pub use corral_sim::scripted::{OperatorProfile, Proficiency, Style};
pub use error::BotError;

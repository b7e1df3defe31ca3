//! corral's benchmarks, each measured against a baseline run in the same process and printed
//! as the `corral bench` subcommands print them (the binary only maps its arguments here):
//!
//! - [`assign`]: coordinator assignment decisions, in memory and on SQLite.
//! - [`dataset`]: dataset ingest, merge and scan against raw writes, JSON and PyPI `mcap`.
//! - [`rtt`]: the teleop round trip through the in-process stack against raw Zenoh.
//! - [`sim`]: session density, how many sessions one worker process sustains.
//! - [`bc`]: behaviour-cloning training steps/s, candle against a plain-Rust MLP.
//! - [`export`]: LeRobot and robomimic export throughput.
//! - [`teleop`]: key → frame for the direct client, the terminal client and the web gateway.
//!
//! ```no_run
//! # async fn demo() -> Result<(), corral_bench::BenchError> {
//! corral_bench::rtt::run(200, vec!["pendulum-swingup".into()]).await?;
//! # Ok(()) }
//! ```

mod error;

/// Returns early with a [`BenchError::Invalid`] built from a format string.
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::BenchError::Invalid(format!($($arg)*)))
    };
}

/// [`bail!`] unless the condition holds.
macro_rules! ensure {
    ($cond:expr, $($arg:tt)*) => {
        if !$cond {
            $crate::bail!($($arg)*);
        }
    };
}

pub(crate) use {bail, ensure};

pub mod assign;
pub mod bc;
pub mod dataset;
pub mod export;
pub mod rtt;
pub mod sim;
pub mod teleop;

pub use error::{BenchError, Context};

/// A benchmark's result: it prints its report as it goes.
pub type Result<T, E = BenchError> = std::result::Result<T, E>;

/// A scratch directory of this process under the system's temporary directory.
fn tempdir() -> Result<std::path::PathBuf> {
    let dir = std::env::temp_dir().join(format!("corral-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("while creating {}", dir.display()))?;
    Ok(dir)
}

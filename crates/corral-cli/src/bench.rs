//! `corral bench`: maps each subcommand's arguments to its benchmark in `corral-bench`;
//! blocking benchmarks run off the async runtime's threads.

use anyhow::Context;

use crate::args::{BenchArgs, BenchWhich};

pub async fn run(args: BenchArgs) -> anyhow::Result<()> {
    match args.which {
        BenchWhich::Assign {
            operators,
            workers,
            decisions,
        } => corral_bench::assign::run(operators, workers, decisions)?,
        BenchWhich::Dataset {
            episodes,
            steps_per_episode,
        } => tokio::task::spawn_blocking(move || {
            corral_bench::dataset::run(episodes, steps_per_episode)
        })
        .await
        .context("the dataset benchmark panicked")??,
        BenchWhich::Sim(args) => corral_bench::sim::run(args).await?,
        BenchWhich::Bc(args) => tokio::task::spawn_blocking(move || corral_bench::bc::run(args))
            .await
            .context("the bc benchmark panicked")??,
        BenchWhich::Export(args) => {
            tokio::task::spawn_blocking(move || corral_bench::export::run(args))
                .await
                .context("the export benchmark panicked")??
        }
        BenchWhich::Teleop(args) => corral_bench::teleop::run(args).await?,
        BenchWhich::Rtt { samples, tasks } => corral_bench::rtt::run(samples, tasks).await?,
    }
    Ok(())
}

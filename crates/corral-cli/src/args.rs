//! Raw command-line arguments: the command tree. The roles' own arguments are in
//! `role_args.rs`, each other command's beside its code; resolved into role configs by
//! `config.rs`.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use crate::role_args::{
    ArchiverArgs, CoordinatorArgs, RouterArgs, StatusArgs, TeleopArgs, UpArgs, WorkerArgs,
};

/// corral: collect robot demonstrations from many operators at once.
#[derive(Debug, Parser)]
#[command(name = "corral", version, about, long_about = None)]
pub struct Cli {
    /// Configuration file (TOML); see config/corral.toml for every key.
    #[arg(long, global = true, env = "CORRAL_CONFIG")]
    pub config: Option<PathBuf>,
    /// More logging (-v: info for every crate, -vv: debug). RUST_LOG overrides.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    /// A directory of extra robots (`<name>.urdf` + `<name>.toml` declarations, as in
    /// config/robots/), loaded at start: workers simulate them, the archiver stores their URDFs,
    /// replay rebuilds them. Built-in robots keep their names.
    #[arg(long, global = true, env = "CORRAL_ROBOTS")]
    pub robots: Option<PathBuf>,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
// Parsed once per run: the size of the largest variant costs nothing worth boxing for.
#[allow(clippy::large_enum_variant)]
pub enum Command {
    /// Run everything on this machine: router, coordinator, workers, archiver and scripted
    /// operators on loopback; collect; print a summary.
    Up(UpArgs),
    /// A Zenoh router: the rendezvous point of a multi-machine deployment.
    Router(RouterArgs),
    /// The coordinator.
    Coordinator(CoordinatorArgs),
    /// A simulator worker.
    Worker(WorkerArgs),
    /// The archiver.
    Archiver(ArchiverArgs),
    /// A teleop client: the terminal client by default (keyboard, `--gamepad` too), the scripted
    /// operator with `--bot`, or a recorded episode's commands with `--replay`.
    Teleop(TeleopArgs),
    /// Dataset tools.
    #[command(subcommand)]
    Dataset(DatasetCommand),
    /// Benchmarks.
    Bench(BenchArgs),
    /// Ask the coordinator how collection stands: operators, plan progress, workers and load.
    Status(StatusArgs),
    /// Re-simulate a recorded episode from its config, seed and actions and compare every step.
    Replay(crate::replay_cmd::ReplayArgs),
    /// Behaviour cloning: train a policy on a dataset, evaluate it in the simulator, compare
    /// operators and augmentations.
    #[command(subcommand)]
    Bc(crate::bc_cmd::BcCommand),
    /// The web teleop page: operators open http://GATEWAY:8090/ in a browser and drive.
    Gateway(crate::gateway_cmd::GatewayArgs),
    /// Several scripted operators in one process (ID=TOKEN each), e.g. a container of bots.
    Bots(crate::bots_cmd::BotsArgs),
    /// Check that a role is up (container health checks): exit 0 if healthy.
    Health(crate::health_cmd::HealthArgs),
    /// Manage the operator registry file: add (prints a new token once), list, revoke, rotate.
    Operators(crate::operators_cmd::OperatorsArgs),
    /// Show and rotate the signing keys of the coordinator, workers, archiver and site, and
    /// list the worker keys the coordinator trusts.
    #[command(subcommand)]
    Keys(crate::keys_cmd::KeysCommand),
}

#[derive(Debug, Subcommand)]
pub enum DatasetCommand {
    /// Episodes, steps, operators, robots, tasks, success rate and size of a dataset.
    Info {
        /// Dataset directory or one shard file.
        path: PathBuf,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
        /// Report only the verdicts stored at commit, without re-running the gate on every
        /// episode (reads no episode data: instant on any size).
        #[arg(long)]
        stored: bool,
    },
    /// Re-run the validation gate on every episode and print the findings; with `--replay`,
    /// also re-simulate every episode and compare it with its recording. Exits non-zero if
    /// any episode fails.
    Validate(crate::dataset_cmd::ValidateArgs),
    /// Per-dimension mean, std, min, max and quantiles of state, action and reward, from the
    /// statistics stored with each episode, with the validation verdicts: the current gate's
    /// (re-run on every episode unless `--stored`) beside those stored at commit.
    Stats(crate::dataset_cmd::StatsArgs),
    /// Merge datasets into a new one: unique ids, duplicates dropped, statistics carried over.
    Merge(crate::dataset_cmd::MergeArgs),
    /// Copy the episodes matching every given criterion into a new dataset.
    Filter(crate::dataset_cmd::FilterArgs),
    /// Keep every whole episode of damaged shards and report exactly what was lost.
    Recover(crate::dataset_cmd::RecoverArgs),
    /// Who collected what and how: per-operator success (Wilson 95 %), length, action
    /// magnitude, jerk, rate and latency; style-bias flags, outlier episodes, plan completion,
    /// quarantine reasons; optionally a self-contained HTML report with plots.
    Audit(crate::audit_cmd::AuditArgs),
    /// Seeded, tagged augmented copies of every episode (observation noise, action perturbation,
    /// temporal subsampling, image noise and crops) into a new dataset.
    Augment(crate::augment_cmd::AugmentArgs),
    /// Export to LeRobot v3.0 (parquet) or robomimic (HDF5) for training.
    Export(crate::export_cmd::ExportArgs),
    /// Re-check every episode's provenance offline: signatures, tags against the grant,
    /// content hashes, worker keys, and derived episodes back to their parents. Exits non-zero
    /// naming each episode that fails.
    Verify(crate::keys_cmd::VerifyArgs),
}

#[derive(Debug, Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub which: BenchWhich,
}

#[derive(Debug, Subcommand)]
pub enum BenchWhich {
    /// Coordinator assignment decisions: simulated operators and workers, no bus (in memory
    /// and on a SQLite file).
    Assign {
        /// Simulated operators.
        #[arg(long, default_value_t = 1000)]
        operators: usize,
        /// Simulated workers.
        #[arg(long, default_value_t = 200)]
        workers: usize,
        /// Join decisions to time (in memory; a tenth of them on the file).
        #[arg(long, default_value_t = 50_000)]
        decisions: usize,
    },
    /// Dataset ingest, merge and scan against baselines measured in the same run (raw
    /// sequential write, naive JSON per episode, file copy, the PyPI `mcap` reader).
    Dataset {
        /// Episodes to write (split over two datasets for the merge).
        #[arg(long, default_value_t = 200)]
        episodes: usize,
        /// Steps per episode, one 96×96 RGB camera frame each.
        #[arg(long, default_value_t = 250)]
        steps_per_episode: usize,
    },
    /// Teleop round trip through corral vs raw Zenoh ping-pong at the same payload sizes.
    Rtt {
        /// Round trips to measure for each.
        #[arg(long, default_value_t = 2000)]
        samples: usize,
        /// Task to drive (its observations set the payload size); repeatable. Default: every
        /// task, one after the other.
        #[arg(long = "task")]
        tasks: Vec<String>,
    },
    /// Session density: how many sessions one worker process sustains at the control rate.
    Sim(corral_bench::sim::SimArgs),
    /// Behaviour-cloning training steps/s on the CPU (candle) vs a plain-Rust MLP, same batch.
    Bc(corral_bench::bc::BcBenchArgs),
    /// Export throughput to LeRobot and robomimic (frames/s) next to reading the source.
    Export(corral_bench::export::ExportBenchArgs),
    /// The operator's round trip, key → frame, for the direct client and through the web
    /// gateway, next to raw Zenoh ping-pong.
    Teleop(corral_bench::teleop::BenchTeleopArgs),
}

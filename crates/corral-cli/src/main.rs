//! `corral`: one binary for every role. Thin by design: parse arguments, resolve them with the
//! config file into each role's validated config, call the role's `run`.

mod args;
mod audit_cmd;
mod augment_cmd;
mod bc_cmd;
mod bench;
mod bots_cmd;
mod config;
mod dataset_cmd;
mod export_cmd;
mod gateway_cmd;
mod health_cmd;
mod keys_cmd;
mod operators_cmd;
mod replay_cmd;
mod role_args;
mod status;
mod teleop_cmd;
mod up;

use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;

use args::{BenchArgs, BenchWhich, Cli, Command, DatasetCommand};

/// Behaviour cloning's tensor library (candle) looks its thread count up on every matrix
/// product: without `RAYON_NUM_THREADS` that means reading the CPU topology from /proc and
/// sysfs each time, and then splitting even a 64×256 product over the cores. For the small
/// MLPs of `corral bc` that costs more than the arithmetic (the default `bc compare` took
/// 410 s without the variable and 156 s with it on a 2-core machine, same results). So `bc` and
/// `bench bc` run candle on one thread unless the user sets the variable; evaluation still
/// rolls out on every core (its own threads).
fn pin_candle_threads(command: &Command) {
    let bc = matches!(
        command,
        Command::Bc(_)
            | Command::Bench(BenchArgs {
                which: BenchWhich::Bc(_)
            })
    );
    if bc && std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY: called first thing in `main`, before the runtime, the logger or anything
        // else has started a thread, so no other thread can be reading the environment.
        #[allow(unsafe_code)]
        unsafe {
            std::env::set_var("RAYON_NUM_THREADS", "1");
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    pin_candle_threads(&cli.command);
    // `up` runs every role in one process: their per-episode logs would drown the summary.
    let quiet = matches!(
        cli.command,
        Command::Up(_)
            | Command::Bench(_)
            | Command::Dataset(_)
            | Command::Status(_)
            | Command::Replay(_)
            | Command::Health(_)
            | Command::Operators(_)
    );
    let log_file = teleop_cmd::log_file(&cli.command);
    init_logging(cli.verbose, quiet, log_file.as_deref());
    // Zenoh needs a multi-threaded runtime (it panics on current_thread).
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match runtime.block_on(dispatch(cli)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes joined by `: `, as `{:#}` prints them, except that a cause whose
/// text its parent's message already ends with is not printed again (several library errors
/// put their source in their message and also return it as the source).
fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    let mut parent = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if parent.is_empty() || !parent.ends_with(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
        parent = text;
    }
    out
}

fn init_logging(verbose: u8, quiet: bool, file: Option<&std::path::Path>) {
    let default = match (verbose, quiet) {
        (0, true) => "warn",
        (0, false) => {
            // Every crate that runs a role or a client, including those the CLI's code moved
            // into (a crate missing here logs only warnings).
            "warn,corral_cli=info,corral_worker=info,corral_coordinator=info,corral_archiver=info,\
             corral_teleop=info,corral_gateway=info,corral_bot=info,corral_stack=info,corral_replay=info,\
             corral_bench=info"
        }
        (1, _) => "info",
        _ => "debug",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let fmt = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_target(false);
    // The terminal client's screen is its HUD: its log goes to a file (none if unwritable).
    let opened = file.map(|p| std::fs::File::options().create(true).append(true).open(p));
    match opened {
        Some(Ok(f)) => fmt
            .with_writer(std::sync::Mutex::new(f))
            .with_ansi(false)
            .init(),
        Some(Err(_)) => fmt.with_writer(std::io::sink).init(),
        None => fmt
            .with_writer(std::io::stderr)
            .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
            .init(),
    }
}

async fn dispatch(cli: Cli) -> anyhow::Result<()> {
    let file = config::FileConfig::load(cli.config.as_deref())?;
    if let Some(dir) = &cli.robots {
        let robots = corral_sim::embodiment::load_dir(dir)
            .with_context(|| format!("while loading the robots in {}", dir.display()))?;
        if robots.is_empty() {
            anyhow::bail!("{} holds no robot declaration (<name>.toml)", dir.display());
        }
        corral_sim::embodiment::register(robots);
    }
    match cli.command {
        Command::Up(args) => up::run(args).await,
        Command::Router(args) => {
            let bus = config::router_bus(&args, &file)?;
            let endpoints = bus.listen.join(", ");
            let b = corral_bus::Bus::open(&bus)
                .await
                .context("while starting the router")?;
            eprintln!("corral router listening on {endpoints}; Ctrl-C stops it");
            shutdown_signal().await;
            b.close().await;
            Ok(())
        }
        Command::Coordinator(args) => {
            let cfg = config::coordinator(&args, &file)?;
            if args.print_key {
                if cfg.key_file().is_none() && cfg.signing_key.is_none() {
                    anyhow::bail!(
                        "the coordinator has no key file (its state is in memory): give --key FILE or [coordinator] state_path"
                    );
                }
                let key = cfg.resolve_signing_key()?;
                println!("{}", corral_wire::auth::hex(&key.public()));
                return Ok(());
            }
            let progress = corral_coordinator::run(cfg, shutdown_signal(), None)
                .await
                .context("coordinator")?;
            eprintln!(
                "coordinator stopped: {} episodes committed",
                progress.total_committed()
            );
            Ok(())
        }
        Command::Worker(args) => {
            let cfg = config::worker(&args, &file)?;
            let report = corral_worker::run(cfg, shutdown_signal())
                .await
                .context("worker")?;
            eprintln!(
                "worker stopped: {} sessions, {} episodes committed, {} undelivered",
                report.sessions, report.episodes_committed, report.episodes_undelivered
            );
            Ok(())
        }
        Command::Archiver(args) => {
            let cfg = config::archiver(&args, &file)?;
            if args.print_key {
                let key = cfg.resolve_signing_key()?;
                println!("{}", corral_wire::auth::hex(&key.public()));
                return Ok(());
            }
            let report = corral_archiver::run(cfg, shutdown_signal())
                .await
                .context("archiver")?;
            eprintln!(
                "archiver stopped: {} committed, {} quarantined, {} duplicates, {} refused, {} refused for their provenance",
                report.committed,
                report.quarantined,
                report.duplicates,
                report.refused,
                report.unproven
            );
            Ok(())
        }
        Command::Teleop(args) => teleop_cmd::run(args, &file).await,
        Command::Dataset(DatasetCommand::Info { path, json, stored }) => {
            dataset_cmd::info(&path, json, stored, &file)
        }
        Command::Dataset(DatasetCommand::Validate(args)) => dataset_cmd::validate(args, &file),
        Command::Dataset(DatasetCommand::Stats(args)) => dataset_cmd::stats(args, &file),
        Command::Dataset(DatasetCommand::Merge(args)) => dataset_cmd::merge_cmd(args),
        Command::Dataset(DatasetCommand::Filter(args)) => dataset_cmd::filter(args),
        Command::Dataset(DatasetCommand::Recover(args)) => dataset_cmd::recover_cmd(args),
        Command::Dataset(DatasetCommand::Audit(args)) => audit_cmd::run(args, &file),
        Command::Dataset(DatasetCommand::Augment(args)) => augment_cmd::run(args),
        Command::Dataset(DatasetCommand::Export(args)) => export_cmd::run(args),
        Command::Dataset(DatasetCommand::Verify(args)) => keys_cmd::verify(args),
        Command::Keys(command) => keys_cmd::run(command, &file),
        Command::Bench(args) => bench::run(args).await,
        Command::Status(args) => status::run(args, &file).await,
        Command::Replay(args) => replay_cmd::run(args),
        Command::Bc(command) => bc_cmd::run(command),
        Command::Gateway(args) => gateway_cmd::run(args, &file).await,
        Command::Bots(args) => bots_cmd::run(args, &file).await,
        Command::Health(args) => health_cmd::run(args, &file).await,
        Command::Operators(args) => operators_cmd::run(args, &file),
    }
}

/// Resolves on Ctrl-C or SIGTERM (containers stop with SIGTERM).
pub(crate) async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

#[cfg(test)]
mod tests {
    use super::error_chain;

    #[test]
    fn a_cause_already_in_its_parents_message_is_printed_once() {
        /// Its message includes its source, which it also returns as the source.
        #[derive(Debug)]
        struct Outer {
            source: std::io::Error,
        }
        impl std::fmt::Display for Outer {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "dataset at /d: {}", self.source)
            }
        }
        impl std::error::Error for Outer {
            fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
                Some(&self.source)
            }
        }
        let inner = std::io::Error::other("/d is not a corral dataset");
        let e = anyhow::Error::new(Outer { source: inner }).context("the archiver failed");
        assert_eq!(
            error_chain(&e),
            "the archiver failed: dataset at /d: /d is not a corral dataset"
        );
        let plain = anyhow::anyhow!("no such file").context("while reading plan.toml");
        assert_eq!(error_chain(&plain), "while reading plan.toml: no such file");
    }
}

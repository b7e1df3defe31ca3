//! `corral replay EPISODE_ID --dataset DIR` (or `--all`): re-simulates recorded episodes with
//! `corral-replay` and prints one report each.

use std::path::PathBuf;

use anyhow::{Context, bail};
use corral_replay::{ReplayReport, replay_episodes};

/// Arguments of `corral replay`.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The episode to replay (or `--all`).
    #[arg(required_unless_present = "all", conflicts_with = "all")]
    pub episode_id: Option<String>,
    /// Replay every episode of the dataset, one line (or JSON object) each.
    #[arg(long)]
    pub all: bool,
    /// Dataset directory.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Largest absolute divergence accepted (default 0: bit for bit).
    #[arg(long, default_value_t = 0.0)]
    pub tolerance: f64,
}

pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    if !(args.tolerance.is_finite() && args.tolerance >= 0.0) {
        bail!(
            "--tolerance must be a non-negative number, got {}",
            args.tolerance
        );
    }
    let reader = corral_dataset::DatasetReader::open(&args.dataset)
        .with_context(|| format!("while opening {}", args.dataset.display()))?;
    let ids: Vec<String> = match &args.episode_id {
        Some(id) => vec![id.clone()],
        None => reader
            .episodes()
            .iter()
            .map(|m| m.episode_id.clone())
            .collect(),
    };
    let jobs = if ids.len() > 1 {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    } else {
        1
    };
    let mut diverged = Vec::new();
    for (id, result) in ids
        .iter()
        .zip(replay_episodes(&reader, &ids, jobs, args.tolerance, &|| {}))
    {
        let report = match result {
            Ok(report) => report,
            Err(reason) => bail!("episode {id} cannot be replayed: {reason}"),
        };
        if args.json {
            let json = if args.all {
                serde_json::to_string(&report)
            } else {
                serde_json::to_string_pretty(&report)
            };
            println!("{}", json.context("while writing the report")?);
        } else {
            println!("{}", describe(&report));
        }
        if !report.ok {
            diverged.push(format!("{id} by {}", report.max_divergence));
        }
    }
    if !diverged.is_empty() {
        bail!(
            "{} of {} episodes diverge beyond tolerance {}: {}",
            diverged.len(),
            ids.len(),
            args.tolerance,
            diverged.join(", ")
        );
    }
    if args.all && !args.json {
        println!("replayed {} episodes: all within tolerance", ids.len());
    }
    Ok(())
}

fn describe(r: &ReplayReport) -> String {
    let worst = match (&r.worst, &r.first) {
        (Some(d), Some(f)) => format!(
            "largest divergence {} at step {} ({}); first at step {} ({}, {})",
            d.value, d.step, d.field, f.step, f.field, f.value
        ),
        _ => "no divergence (bit for bit)".to_string(),
    };
    format!(
        "replay {}: {}/{} steps compared; {worst}; tolerance {}: {}",
        r.episode_id,
        r.steps_compared,
        r.steps_recorded,
        r.tolerance,
        if r.ok { "ok" } else { "DIVERGED" }
    )
}

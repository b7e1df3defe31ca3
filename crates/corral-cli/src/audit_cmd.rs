//! `corral dataset audit`: arguments, the plan file, the progress bar, and where the report goes.
//! The numbers come from `corral_dataset::audit`; this module only wires them to the terminal.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use corral_coordinator::{Plan, PlanFile};
use corral_dataset::audit::{AuditOptions, FlagRatios};

/// `corral dataset audit DIR [--json] [--html REPORT.html] [--plan plan.toml]`.
#[derive(Debug, Args)]
pub struct AuditArgs {
    /// Dataset directory or one shard file.
    pub path: PathBuf,
    /// Print the report as JSON instead of tables.
    #[arg(long)]
    pub json: bool,
    /// Also write a self-contained HTML report with plots to this file.
    #[arg(long, value_name = "REPORT.html")]
    pub html: Option<PathBuf>,
    /// Collection plan (e.g. config/plan.toml): adds plan completion, and each plan line's
    /// `max_share` replaces `--max-share` for that line.
    #[arg(long, value_name = "PLAN.toml")]
    pub plan: Option<PathBuf>,
    /// Flag a task × embodiment where one operator's share of episodes exceeds this, in (0, 1].
    #[arg(long, default_value_t = 0.5)]
    pub max_share: f64,
    /// Outlier episodes: floored z-score (median and 1.4826·MAD within their task ×
    /// embodiment, the spread floored) above this in absolute value …
    #[arg(long, default_value_t = 3.5)]
    pub outlier_z: f64,
    /// … and at least this many times the median, or at most its inverse.
    #[arg(long, default_value_t = 3.0)]
    pub outlier_ratio: f64,
    /// Operator flags: the operator's median clip rate or idle share at least this many times
    /// the other operators' reference in the same task × embodiment …
    #[arg(long, default_value_t = FlagRatios::default().clip_rate)]
    pub flag_ratio: f64,
    /// … or its median chatter (commands sawing back and forth) at least this many times
    /// theirs …
    #[arg(long, default_value_t = FlagRatios::default().chatter)]
    pub chatter_flag_ratio: f64,
    /// … and at least this many (floored) spreads above it.
    #[arg(long, default_value_t = 3.0)]
    pub flag_z: f64,
    /// Fewest episodes of an operator, and of the other operators together, in a task ×
    /// embodiment before the operator is judged (flagged or given a style label) there.
    #[arg(long, default_value_t = 3)]
    pub min_episodes: usize,
}

/// Reads the plan with the coordinator's own parser and validation.
fn load_plan(path: &std::path::Path) -> anyhow::Result<Plan> {
    Plan::load(path).with_context(|| format!("while reading the plan {}", path.display()))
}

/// A progress bar on stderr, hidden when stderr is not a terminal.
fn progress_bar() -> indicatif::ProgressBar {
    if !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(0);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "auditing {bar:40} {pos}/{len} episodes ({eta} left)",
    ) {
        bar.set_style(style);
    }
    bar
}

/// Runs the audit and prints or writes the report.
pub fn run(args: AuditArgs, file: &crate::config::FileConfig) -> anyhow::Result<()> {
    if !(args.max_share > 0.0 && args.max_share <= 1.0) {
        anyhow::bail!("--max-share must be in (0, 1], got {}", args.max_share);
    }
    for (name, value, least) in [
        ("--outlier-z", args.outlier_z, 0.0),
        ("--outlier-ratio", args.outlier_ratio, 1.0),
        ("--flag-ratio", args.flag_ratio, 1.0),
        ("--chatter-flag-ratio", args.chatter_flag_ratio, 1.0),
        ("--flag-z", args.flag_z, 0.0),
    ] {
        if !(value.is_finite() && value > least) {
            anyhow::bail!("{name} must be a number above {least}, got {value}");
        }
    }
    if args.min_episodes == 0 {
        anyhow::bail!("--min-episodes must be at least 1");
    }
    let plan = args.plan.as_deref().map(load_plan).transpose()?;
    let options = AuditOptions {
        max_share: args.max_share,
        outlier_z: args.outlier_z,
        outlier_ratio: args.outlier_ratio,
        flag_ratios: FlagRatios {
            chatter: args.chatter_flag_ratio,
            clip_rate: args.flag_ratio,
            idle_share: args.flag_ratio,
        },
        flag_z: args.flag_z,
        operator_min_episodes: args.min_episodes,
        others_min_episodes: args.min_episodes,
        gate: crate::config::gate_config(file)?,
        ..AuditOptions::default()
    };
    let bar = progress_bar();
    let report = corral_dataset::audit_dir(&args.path, &options, plan.as_ref(), |done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })
    .with_context(|| format!("while auditing {}", args.path.display()))?;
    bar.finish_and_clear();

    if args.json {
        let json = serde_json::to_string_pretty(&report).context("while encoding the report")?;
        println!("{json}");
    } else {
        print!("{report}");
    }
    if let Some(out) = &args.html {
        let html = corral_dataset::render_html(&report).context("while rendering the report")?;
        std::fs::write(out, html).with_context(|| format!("while writing {}", out.display()))?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}

//! `corral dataset export lerobot | robomimic`: thin wrappers around `corral_export`.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use corral_export::{
    ActionView, LeRobotOptions, RobomimicOptions, SourceOptions, export_lerobot, export_robomimic,
};

/// `corral dataset export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The format to export to.
    #[command(subcommand)]
    pub format: ExportFormat,
}

/// The export formats.
#[derive(Debug, Subcommand)]
pub enum ExportFormat {
    /// A LeRobot v3.0 dataset (parquet + JSON metadata) for one embodiment, loadable with
    /// `LeRobotDataset(repo_id, root=OUT)`.
    Lerobot(LerobotArgs),
    /// robomimic HDF5 files, one per embodiment and task, with operator and proficiency
    /// filter keys.
    Robomimic(RobomimicArgs),
}

/// Which action to export.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ActionArg {
    /// The operator's command in the embodiment's native action space.
    Commanded,
    /// The standardized cross-embodiment view [dx, dy, dz, rx, ry, rz, gripper].
    Standard,
    /// What the actuators received, per actuator.
    Executed,
}

impl From<ActionArg> for ActionView {
    fn from(a: ActionArg) -> Self {
        match a {
            ActionArg::Commanded => ActionView::Commanded,
            ActionArg::Standard => ActionView::Standard,
            ActionArg::Executed => ActionView::Executed,
        }
    }
}

/// Options shared by both formats.
#[derive(Debug, Args)]
pub struct SourceArgs {
    /// Dataset directory or one shard file.
    pub dataset: PathBuf,
    /// Output directory; must not exist or be empty.
    #[arg(short = 'o', long = "out")]
    pub out: PathBuf,
    /// Export only this embodiment (LeRobot needs it when the dataset mixes several).
    #[arg(long)]
    pub embodiment: Option<String>,
    /// Which action the export's `action` holds.
    #[arg(long, value_enum, default_value = "commanded")]
    pub action: ActionArg,
    /// Also export episodes the validation gate quarantined.
    #[arg(long)]
    pub include_quarantined: bool,
}

impl SourceArgs {
    fn options(&self) -> SourceOptions {
        SourceOptions {
            embodiment: self.embodiment.clone(),
            action: self.action.into(),
            include_quarantined: self.include_quarantined,
        }
    }
}

/// `corral dataset export lerobot`.
#[derive(Debug, Args)]
pub struct LerobotArgs {
    #[command(flatten)]
    pub source: SourceArgs,
    /// Frames per second (timestamps are frame_index / fps); default: the episodes' control
    /// rate.
    #[arg(long)]
    pub fps: Option<f64>,
}

/// `corral dataset export robomimic`.
#[derive(Debug, Args)]
pub struct RobomimicArgs {
    #[command(flatten)]
    pub source: SourceArgs,
}

/// Runs the export and prints what it wrote.
pub fn run(args: ExportArgs) -> anyhow::Result<()> {
    match args.format {
        ExportFormat::Lerobot(a) => {
            let options = LeRobotOptions {
                source: a.source.options(),
                fps: a.fps,
            };
            let summary =
                export_lerobot(&a.source.dataset, &a.source.out, &options).with_context(|| {
                    format!(
                        "while exporting {} to LeRobot in {}",
                        a.source.dataset.display(),
                        a.source.out.display()
                    )
                })?;
            println!(
                "exported {} episodes, {} frames as LeRobot v3.0 to {}",
                summary.episodes,
                summary.frames,
                a.source.out.display()
            );
        }
        ExportFormat::Robomimic(a) => {
            let options = RobomimicOptions {
                source: a.source.options(),
            };
            let summary = export_robomimic(&a.source.dataset, &a.source.out, &options)
                .with_context(|| {
                    format!(
                        "while exporting {} to robomimic in {}",
                        a.source.dataset.display(),
                        a.source.out.display()
                    )
                })?;
            println!(
                "exported {} episodes, {} frames as robomimic HDF5:",
                summary.episodes, summary.frames
            );
            for file in &summary.files {
                println!("  {}", file.display());
            }
        }
    }
    Ok(())
}

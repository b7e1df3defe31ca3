//! `corral bc train | eval | compare`: behaviour cloning on a dataset, rollouts in the
//! simulator, and the operator/augmentation comparison (library: `corral-bc`).

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};
use corral_bc::compare::{Augmentation, CompareOptions, Preset};
use corral_bc::{
    AugmentMode, EvalOptions, Policy, Selection, TagFilter, TrainOptions, TrainProgress,
};

/// The `bc` subcommands.
#[derive(Debug, Subcommand)]
pub enum BcCommand {
    /// Train an MLP policy (state → action) on a dataset's successful, non-quarantined,
    /// original episodes, optionally filtered by tags and augmented.
    Train(TrainArgs),
    /// Roll a policy out in the simulator over N seeds: success rate with a Wilson 95 %
    /// interval, mean steps.
    Eval(EvalArgs),
    /// End to end: collect with gentle/aggressive × worse/okay/better scripted operators, train
    /// one policy per group with and without each augmentation, evaluate, and write a table and
    /// a chart.
    Compare(CompareArgs),
}

/// Arguments of `corral bc train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Dataset directory.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Keep only episodes whose tag matches: KEY=VALUE[,VALUE…] with KEY one of operator,
    /// proficiency, task, embodiment, session, episode (repeatable; different keys must all
    /// match, values of one key are alternatives).
    #[arg(long = "filter", value_name = "KEY=VALUE")]
    pub filters: Vec<String>,
    /// Augment: obs-noise:STD, action-noise:STD, subsample:K, image-noise:STD, crop:FRACTION
    /// (repeatable; applied together, in order, to each copy).
    #[arg(long = "augment", value_name = "SPEC")]
    pub augment: Vec<String>,
    /// Augmented copies per episode.
    #[arg(long, default_value_t = 1)]
    pub augment_copies: usize,
    /// `add`: train on the originals and the copies; `replace`: on the copies alone.
    #[arg(long, default_value = "add")]
    pub augment_mode: String,
    /// Also train on episodes that did not succeed.
    #[arg(long)]
    pub include_failures: bool,
    /// Also train on quarantined episodes.
    #[arg(long)]
    pub include_quarantined: bool,
    /// Also train on episodes that `corral dataset augment` produced.
    #[arg(long)]
    pub include_augmented: bool,
    /// Passes over the training set.
    #[arg(long, default_value_t = TrainOptions::default().epochs)]
    pub epochs: usize,
    /// Samples per gradient step.
    #[arg(long, default_value_t = TrainOptions::default().batch_size)]
    pub batch_size: usize,
    /// Peak learning rate (AdamW, cosine decay).
    #[arg(long, default_value_t = TrainOptions::default().learning_rate)]
    pub learning_rate: f64,
    /// Hidden layer widths, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "128,128")]
    pub hidden: Vec<usize>,
    /// Seed of initialisation, minibatch order and augmentation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Policy directory to write (policy.json + weights.safetensors).
    #[arg(short = 'o', long = "out")]
    pub out: PathBuf,
}

/// Arguments of `corral bc eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Policy directory written by `corral bc train`.
    #[arg(long)]
    pub policy: PathBuf,
    /// Episodes to roll out (seeds seed0, seed0 + 1, …).
    #[arg(long, default_value_t = 100)]
    pub seeds: u64,
    /// First seed (default far from the small seeds collection uses).
    #[arg(long, default_value_t = corral_bc::eval::DEFAULT_SEED0)]
    pub seed0: u64,
    /// Threads (default: every core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print the report (with every rollout) as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `corral bc compare`.
#[derive(Debug, Args)]
pub struct CompareArgs {
    /// Ready-made comparison: `lift` (Franka lift from state, 50 episodes per operator, MLP
    /// 256×256×256, no augmentation; under 3 minutes in a release build) or `reach` (planar
    /// reach, 12 episodes, MLP 128×128, three augmentations; seconds, and every policy
    /// succeeds). The options below override it.
    #[arg(long, default_value_t = Preset::default())]
    pub preset: Preset,
    /// Task to collect and learn (default: the preset's).
    #[arg(long)]
    pub task: Option<String>,
    /// Robot (default: the preset's).
    #[arg(long)]
    pub embodiment: Option<String>,
    /// Episodes each of the six scripted operators records (default: the preset's).
    #[arg(long)]
    pub episodes: Option<u32>,
    /// Hidden layer widths, comma-separated (default: the preset's).
    #[arg(long, value_delimiter = ',')]
    pub hidden: Option<Vec<usize>>,
    /// Evaluation episodes per policy.
    #[arg(long, default_value_t = 100)]
    pub seeds: u64,
    /// First evaluation seed.
    #[arg(long, default_value_t = corral_bc::eval::DEFAULT_SEED0)]
    pub seed0: u64,
    /// Training epochs per policy.
    #[arg(long, default_value_t = TrainOptions::default().epochs)]
    pub epochs: usize,
    /// Training seed (the same for every policy).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Augmentation added to the originals (repeatable; replaces the preset's list: none on
    /// lift; obs-noise:0.01, action-noise:0.003 added and subsample:2 replacing on reach).
    #[arg(long = "augment", value_name = "SPEC")]
    pub augment: Vec<String>,
    /// Augmentation whose copies replace the originals (repeatable; replaces the preset's list).
    #[arg(long = "augment-replace", value_name = "SPEC")]
    pub augment_replace: Vec<String>,
    /// Train no augmented policies (whatever the preset).
    #[arg(long, conflicts_with_all = ["augment", "augment_replace"])]
    pub no_augment: bool,
    /// Skip the per-operator policies (and with them the rank correlation between the quality
    /// score and policy success).
    #[arg(long)]
    pub no_per_operator: bool,
    /// Threads for evaluation (default: every core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Report directory (compare.md, compare.html, compare.json, dataset/, policies/); its
    /// `dataset` must not exist yet.
    #[arg(short = 'o', long = "out", default_value = "bc-compare")]
    pub out: PathBuf,
}

/// Runs a `bc` subcommand.
pub fn run(command: BcCommand) -> anyhow::Result<()> {
    match command {
        BcCommand::Train(args) => train(args),
        BcCommand::Eval(args) => eval(args),
        BcCommand::Compare(args) => compare(args),
    }
}

fn train(args: TrainArgs) -> anyhow::Result<()> {
    let filters = args
        .filters
        .iter()
        .map(|f| f.parse::<TagFilter>())
        .collect::<Result<Vec<_>, _>>()?;
    let selection = Selection {
        filters,
        include_failures: args.include_failures,
        include_quarantined: args.include_quarantined,
        include_augmented: args.include_augmented,
    };
    let options = TrainOptions {
        hidden: args.hidden,
        epochs: args.epochs,
        batch_size: args.batch_size,
        learning_rate: args.learning_rate,
        seed: args.seed,
        augment: args.augment,
        copies: args.augment_copies,
        mode: args.augment_mode.parse::<AugmentMode>()?,
    };
    options.check()?;
    let every = (options.epochs / 10).max(1);
    let (policy, picked) =
        corral_bc::train(&args.dataset, &selection, &options, &mut |p| match p {
            TrainProgress::Samples { episodes, samples } => {
                eprintln!("training on {samples} samples from {episodes} episodes");
            }
            TrainProgress::Epoch {
                epoch,
                epochs,
                loss,
            } if epoch % every == 0 || epoch == epochs => {
                eprintln!("epoch {epoch}/{epochs}: loss {loss:.5}");
            }
            TrainProgress::Epoch { .. } => {}
        })
        .with_context(|| format!("while training on {}", args.dataset.display()))?;
    println!("{picked}");
    policy
        .save(&args.out)
        .with_context(|| format!("while saving the policy to {}", args.out.display()))?;
    let meta = policy.meta();
    let t = &meta.training;
    for w in &t.warnings {
        eprintln!("warning: {w}");
    }
    println!(
        "policy for {} on {} saved to {}: {} → {:?} → {} ({} parameters), {} samples, {} \
         epochs, final loss {:.5}, {:.1} s",
        meta.task_id,
        meta.embodiment,
        args.out.display(),
        meta.architecture.inputs,
        meta.architecture.hidden,
        meta.architecture.outputs,
        meta.architecture.parameters(),
        t.samples,
        t.epochs,
        t.final_loss().unwrap_or(f64::NAN),
        t.seconds
    );
    Ok(())
}

fn eval(args: EvalArgs) -> anyhow::Result<()> {
    let policy = Policy::load(&args.policy)?;
    let mut options = EvalOptions {
        seeds: args.seeds,
        seed0: args.seed0,
        ..EvalOptions::default()
    };
    if let Some(t) = args.threads {
        options.threads = t.max(1);
    }
    let report = corral_bc::evaluate(&policy, &options)
        .with_context(|| format!("while evaluating {}", args.policy.display()))?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).context("while writing the report")?
        );
    } else {
        println!("{report}");
    }
    Ok(())
}

fn compare(args: CompareArgs) -> anyhow::Result<()> {
    let mut options = CompareOptions::preset(args.preset);
    if let Some(task) = args.task {
        options.task = task;
    }
    if let Some(embodiment) = args.embodiment {
        options.embodiment = embodiment;
    }
    if let Some(episodes) = args.episodes {
        options.episodes = episodes;
    }
    if let Some(hidden) = args.hidden {
        options.train.hidden = hidden;
    }
    options.seeds = args.seeds;
    options.seed0 = args.seed0;
    options.out = args.out;
    options.per_operator = !args.no_per_operator;
    options.train.epochs = args.epochs;
    options.train.seed = args.seed;
    if let Some(t) = args.threads {
        options.threads = t.max(1);
    }
    if !args.augment.is_empty() || !args.augment_replace.is_empty() {
        options.augmentations = args
            .augment
            .into_iter()
            .map(|spec| (spec, AugmentMode::Add))
            .chain(
                args.augment_replace
                    .into_iter()
                    .map(|spec| (spec, AugmentMode::Replace)),
            )
            .map(|(spec, mode)| Augmentation { spec, mode })
            .collect();
    }
    if args.no_augment {
        options.augmentations.clear();
    }
    for a in &options.augmentations {
        corral_dataset::augment::Transform::parse(&a.spec)?;
    }
    let report = corral_bc::compare(&options, &mut |line| eprintln!("{line}"))
        .context("while running the comparison")?;
    println!("{}", report.operators_markdown());
    println!("{}", report.table_markdown());
    println!("{}.", report.ordering());
    println!("{}.", report.correlation_sentence());
    println!(
        "report: {}, {} ({:.0} s)",
        options.out.join("compare.md").display(),
        options.out.join("compare.html").display(),
        report.seconds
    );
    Ok(())
}

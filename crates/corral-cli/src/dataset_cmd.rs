//! `corral dataset validate | stats | merge | filter | recover`: thin wrappers around
//! `corral_dataset`'s library functions (and, for `validate --replay`, [`crate::replay`]), with
//! tables or `--json` on stdout and progress bars on stderr (hidden when stderr is not a
//! terminal).

use std::collections::BTreeMap;
use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use corral_dataset::filter::{Filter, ValidationFilter, filter_dataset, parse_time};
use corral_dataset::merge::{Progress, merge};
use corral_dataset::recover::recover;
use corral_dataset::stats::{GroupBy, dataset_stats};
use corral_dataset::validate::GateConfig;
use corral_dataset::verdicts::{EpisodeVerdict, GATE_VERSION_TAG, judge_dataset};
use corral_dataset::{CurrentVerdicts, DatasetReader, WriterOptions};
use serde::Serialize;

use crate::config::{FileConfig, gate_config};
use corral_replay::{DatasetReplay, replay_dataset};

/// `println!` that reports a write error instead of panicking, and stops quietly when the
/// reader of stdout has gone (`corral dataset stats DIR | head`).
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        match writeln!(std::io::stdout().lock(), $($arg)*) {
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {}
            r => r.context("while writing to stdout")?,
        }
    }};
}

/// `corral dataset info`: the summary, as text or JSON (`| head` stops it quietly).
pub fn info(path: &Path, json: bool, stored: bool, file: &FileConfig) -> anyhow::Result<()> {
    let reader = corral_dataset::DatasetReader::open(path)
        .with_context(|| format!("while opening {}", path.display()))?;
    let mut info = reader.info().context("while reading the dataset")?;
    if !stored {
        let gate = gate_config(file)?;
        let bar = progress_bar("checking");
        let verdicts = judge_dataset(&reader, &gate, &mut update(&bar));
        bar.finish_and_clear();
        info.set_current(&verdicts);
    }
    if json {
        let text = serde_json::to_string_pretty(&info).context("while writing the summary")?;
        say!("{text}");
    } else {
        say!("{info}");
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct ValidateArgs {
    /// Dataset directory or one shard file.
    pub path: PathBuf,
    /// Print the findings as JSON.
    #[arg(long)]
    pub json: bool,
    /// Also re-simulate every episode from its env_config, seed and recorded actions and
    /// compare every recorded field bit for bit, as `corral replay` does; an episode that
    /// diverges, or cannot be re-simulated, fails validation. Augmented copies are skipped.
    #[arg(long)]
    pub replay: bool,
    /// Episodes re-simulated at once with `--replay` (default: one per core).
    #[arg(long, requires = "replay")]
    pub jobs: Option<NonZeroUsize>,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ByArg {
    Operator,
    Embodiment,
    Task,
}

#[derive(Debug, Args)]
pub struct StatsArgs {
    /// Dataset directory or one shard file.
    pub path: PathBuf,
    /// Group episodes by operator, embodiment or task.
    #[arg(long)]
    pub by: Option<ByArg>,
    /// Print the statistics as JSON.
    #[arg(long)]
    pub json: bool,
    /// Report only the verdicts stored at commit, without re-running the gate on every
    /// episode (reads no episode data).
    #[arg(long)]
    pub stored: bool,
}

#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Input datasets, in order of precedence (the first keeps a contested episode id).
    #[arg(required = true, num_args = 1..)]
    pub inputs: Vec<PathBuf>,
    /// Output dataset directory (must not exist or be empty).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ValidationArg {
    Passed,
    Quarantined,
}

#[derive(Debug, Args)]
pub struct FilterArgs {
    /// Input dataset directory or shard file.
    pub path: PathBuf,
    /// Output dataset directory (must not exist or be empty).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Keep episodes of this operator (repeatable: any of them).
    #[arg(long)]
    pub operator: Vec<String>,
    /// Keep episodes of this embodiment (repeatable).
    #[arg(long)]
    pub embodiment: Vec<String>,
    /// Keep episodes of this task (repeatable).
    #[arg(long)]
    pub task: Vec<String>,
    /// Keep successful (`true`) or unsuccessful (`false`) episodes.
    #[arg(long)]
    pub success: Option<bool>,
    /// Keep episodes started at or after this time (UTC `2026-12-14T19:30:00Z`, or ns since
    /// the Unix epoch).
    #[arg(long)]
    pub since: Option<String>,
    /// Keep episodes started before this time.
    #[arg(long)]
    pub until: Option<String>,
    /// Keep passed or quarantined episodes.
    #[arg(long)]
    pub validation: Option<ValidationArg>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct RecoverArgs {
    /// Damaged shard file or dataset directory.
    pub path: PathBuf,
    /// Write the episodes that survive to this new dataset directory; without it, only report.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

fn open(path: &Path) -> anyhow::Result<DatasetReader> {
    DatasetReader::open(path).with_context(|| format!("while opening {}", path.display()))
}

fn print_json<T: Serialize>(value: &T) -> anyhow::Result<()> {
    say!(
        "{}",
        serde_json::to_string_pretty(value).context("while encoding JSON")?
    );
    Ok(())
}

/// A progress bar over bytes on stderr; hidden when stderr is not a terminal.
fn progress_bar(what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(0);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{msg} [{bar:30}] {bytes}/{total_bytes} ({bytes_per_sec}, {eta})",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(what.to_owned());
    bar
}

fn update(bar: &indicatif::ProgressBar) -> impl FnMut(Progress) + '_ {
    move |p: Progress| {
        bar.set_length(p.total);
        bar.set_position(p.done);
    }
}

#[derive(Serialize)]
struct ValidateSummary<'a> {
    dataset: PathBuf,
    episodes: usize,
    failed: usize,
    /// Episodes whose verdict stored at commit differs from the current one.
    judged_differently: usize,
    gate_version: u32,
    gate: &'a GateConfig,
    results: &'a [EpisodeVerdict],
    unreadable: &'a [corral_dataset::verdicts::Unreadable],
    /// Every episode re-simulated (`--replay`).
    #[serde(skip_serializing_if = "Option::is_none")]
    replay: Option<&'a DatasetReplay>,
}

/// A progress bar over episodes on stderr; hidden when stderr is not a terminal.
fn episode_bar(what: &str, episodes: usize) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(episodes as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{msg} [{bar:30}] {pos}/{len} episodes ({per_sec}, {eta})",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(what.to_owned());
    bar
}

/// `corral dataset validate`.
pub fn validate(args: ValidateArgs, file: &FileConfig) -> anyhow::Result<()> {
    let gate = gate_config(file)?;
    let reader = open(&args.path)?;
    let bar = progress_bar("validating");
    let verdicts = judge_dataset(&reader, &gate, &mut update(&bar));
    bar.finish_and_clear();
    let replay = args.replay.then(|| {
        let jobs = args.jobs.map_or_else(
            || std::thread::available_parallelism().map_or(1, NonZeroUsize::get),
            NonZeroUsize::get,
        );
        let bar = episode_bar("replaying", reader.episodes().len());
        let replay = replay_dataset(&reader, jobs, &|| bar.inc(1));
        bar.finish_and_clear();
        replay
    });
    let failed = verdicts.episodes.iter().filter(|r| !r.passed).count();
    let summary = ValidateSummary {
        dataset: args.path.clone(),
        episodes: verdicts.episodes.len(),
        failed,
        judged_differently: verdicts.disagreeing().count(),
        gate_version: verdicts.gate_version,
        gate: &verdicts.gate,
        results: &verdicts.episodes,
        unreadable: &verdicts.unreadable,
        replay: replay.as_ref(),
    };
    if args.json {
        print_json(&summary)?;
    } else {
        print_validate(&summary)?;
    }
    let mut problems = Vec::new();
    if !summary.unreadable.is_empty() {
        problems.push(format!(
            "{} episodes could not be read (see above)",
            summary.unreadable.len()
        ));
    }
    if failed > 0 {
        problems.push(format!(
            "{failed} of {} episodes fail the validation gate",
            summary.episodes
        ));
    }
    if let Some(r) = &replay {
        if !r.diverged.is_empty() {
            problems.push(format!(
                "{} of {} episodes diverge from their re-simulation",
                r.diverged.len(),
                r.episodes
            ));
        }
        if !r.not_replayable.is_empty() {
            problems.push(format!(
                "{} of {} episodes cannot be re-simulated",
                r.not_replayable.len(),
                r.episodes
            ));
        }
    }
    if !problems.is_empty() {
        bail!("{}", problems.join("; "));
    }
    Ok(())
}

/// The text form of `validate`: only what needs a look, then the counts.
fn print_validate(summary: &ValidateSummary<'_>) -> anyhow::Result<()> {
    for r in summary.results {
        if r.passed && !r.disagrees() {
            continue;
        }
        if r.passed {
            say!(
                "{}  passes now (stored as {} by gate v{})",
                r.episode_id,
                r.stored,
                r.stored_gate
            );
            for reason in &r.stored_reasons {
                say!("    stored: {reason}");
            }
            continue;
        }
        say!(
            "{}  FAILED (stored as {} by gate v{})",
            r.episode_id,
            r.stored,
            r.stored_gate
        );
        for f in &r.report.findings {
            say!("    {f}");
        }
    }
    for u in summary.unreadable {
        say!("{}  UNREADABLE: {}", u.episode_id, u.error);
    }
    if let Some(r) = summary.replay {
        for d in &r.diverged {
            say!(
                "{}  REPLAY DIVERGED at step {}: {} recorded {}, replayed {}",
                d.episode_id,
                d.step,
                d.field,
                d.recorded,
                d.replayed
            );
        }
        for n in &r.not_replayable {
            say!("{}  NOT REPLAYABLE: {}", n.episode_id, n.reason);
        }
    }
    let failed = summary.failed;
    say!(
        "{} episodes checked by gate v{}: {} passed, {} failed, {} judged differently from \
         their stored verdict{}",
        summary.episodes,
        summary.gate_version,
        summary.episodes - failed,
        failed,
        summary.judged_differently,
        if summary.unreadable.is_empty() {
            String::new()
        } else {
            format!(", {} unreadable", summary.unreadable.len())
        }
    );
    if let Some(r) = summary.replay {
        say!(
            "{} episodes re-simulated on {} threads: {} identical, {} diverged, {} not \
             replayable{}",
            r.episodes - r.augmented,
            r.jobs,
            r.identical,
            r.diverged.len(),
            r.not_replayable.len(),
            if r.augmented > 0 {
                format!(" ({} augmented copies not replayed)", r.augmented)
            } else {
                String::new()
            }
        );
    }
    Ok(())
}

fn fmt_num(v: Option<f64>) -> String {
    v.map_or_else(|| "-".to_owned(), |v| format!("{v:.4}"))
}

/// The verdicts `stats` prints beside the statistics: those stored at commit and, unless
/// `--stored`, the current gate's (re-run on every episode, as `info` does), so that figures
/// are never read as those of clean data when today's gate fails some of the episodes.
#[derive(Debug, Serialize)]
struct StatsVerdicts {
    /// Stored at commit.
    stored: StoredVerdicts,
    /// The current gate's; `null` with `--stored`.
    current: Option<CurrentVerdicts>,
}

#[derive(Debug, Serialize)]
struct StoredVerdicts {
    passed: u64,
    quarantined: u64,
    /// Quarantined episodes per defect code; an episode with several defects counts under each.
    quarantine_reasons: BTreeMap<String, u64>,
    /// Episodes per version of the gate that made their stored verdict (1: before the
    /// `validation_gate` tag existed).
    gate_versions: BTreeMap<u32, u64>,
}

/// The stored verdicts (from the tags only) and, unless `stored`, the current gate's.
fn stats_verdicts(
    reader: &DatasetReader,
    stored: bool,
    file: &FileConfig,
) -> anyhow::Result<StatsVerdicts> {
    let mut info = reader.info().context("while reading the dataset")?;
    if !stored {
        let gate = gate_config(file)?;
        let bar = progress_bar("checking");
        let verdicts = judge_dataset(reader, &gate, &mut update(&bar));
        bar.finish_and_clear();
        info.set_current(&verdicts);
    }
    let mut gate_versions = BTreeMap::new();
    for meta in reader.episodes() {
        // As `judge_dataset` reads it: an episode without the tag was judged by gate 1.
        let version = reader
            .raw_tags(&meta.episode_id)
            .and_then(|t| t.get(GATE_VERSION_TAG))
            .and_then(|v| v.parse::<u32>().ok())
            .unwrap_or(1);
        *gate_versions.entry(version).or_default() += 1;
    }
    Ok(StatsVerdicts {
        stored: StoredVerdicts {
            passed: info.passed,
            quarantined: info.quarantined,
            quarantine_reasons: info.quarantine_reasons,
            gate_versions,
        },
        current: info.current,
    })
}

/// `too_short 2, non_finite 1`, or `none`.
fn codes(counts: &BTreeMap<String, u64>) -> String {
    if counts.is_empty() {
        return "none".to_owned();
    }
    let parts: Vec<String> = counts.iter().map(|(c, n)| format!("{c} {n}")).collect();
    parts.join(", ")
}

impl std::fmt::Display for StatsVerdicts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = &self.stored;
        let gates: Vec<String> = s
            .gate_versions
            .iter()
            .map(|(v, n)| format!("v{v}: {n}"))
            .collect();
        let stored = format!(
            "{} passed, {} quarantined (by gate {})",
            s.passed,
            s.quarantined,
            gates.join(", ")
        );
        match &self.current {
            None => writeln!(
                f,
                "validation: stored at commit, not re-checked: {stored}; quarantine reasons: {}",
                codes(&s.quarantine_reasons)
            ),
            Some(c) => {
                writeln!(
                    f,
                    "validation: {}; failing checks: {}",
                    c.headline(),
                    codes(&c.failing_checks)
                )?;
                writeln!(
                    f,
                    "            stored at commit: {stored}; quarantine reasons: {}; {} judged \
                     differently now",
                    codes(&s.quarantine_reasons),
                    c.judged_differently
                )
            }
        }
    }
}

/// `corral dataset stats`.
pub fn stats(args: StatsArgs, file: &FileConfig) -> anyhow::Result<()> {
    let reader = open(&args.path)?;
    let by = args.by.map(|b| match b {
        ByArg::Operator => GroupBy::Operator,
        ByArg::Embodiment => GroupBy::Embodiment,
        ByArg::Task => GroupBy::Task,
    });
    let groups = dataset_stats(&reader, by).context("while reading statistics")?;
    let verdicts = stats_verdicts(&reader, args.stored, file)?;
    if args.json {
        #[derive(Serialize)]
        struct Group<'a> {
            key: &'a str,
            episodes: u64,
            steps: u64,
            dimensions: Vec<corral_dataset::stats::DimSummary>,
        }
        #[derive(Serialize)]
        struct Out<'a> {
            groups: Vec<Group<'a>>,
            validation: &'a StatsVerdicts,
        }
        let groups = groups
            .iter()
            .map(|g| Group {
                key: &g.key,
                episodes: g.episodes,
                steps: g.stats.steps,
                dimensions: g.summary(),
            })
            .collect();
        return print_json(&Out {
            groups,
            validation: &verdicts,
        });
    }
    // First, so that `| head` keeps it.
    say!("{}", verdicts.to_string().trim_end());
    if groups.is_empty() {
        say!("no episodes");
    }
    for g in &groups {
        say!(
            "{}: {} episodes, {} steps",
            g.key,
            g.episodes,
            g.stats.steps
        );
        say!(
            "  {:<34} {:>8} {:>11} {:>11} {:>11} {:>11} {:>11} {:>11} {:>11}",
            "dimension",
            "n",
            "mean",
            "std",
            "min",
            "q01",
            "q50",
            "q99",
            "max"
        );
        for d in g.summary() {
            say!(
                "  {:<34} {:>8} {:>11} {:>11} {:>11} {:>11} {:>11} {:>11} {:>11}",
                format!("{}.{}", d.group, d.name),
                d.n,
                fmt_num(d.mean),
                fmt_num(d.std),
                fmt_num(d.min),
                fmt_num(d.q01),
                fmt_num(d.q50),
                fmt_num(d.q99),
                fmt_num(d.max)
            );
        }
    }
    Ok(())
}

/// `corral dataset merge`.
pub fn merge_cmd(args: MergeArgs) -> anyhow::Result<()> {
    let bar = progress_bar("merging");
    let summary = merge(
        &args.inputs,
        &args.output,
        WriterOptions::default(),
        &mut update(&bar),
    )
    .with_context(|| format!("while merging into {}", args.output.display()))?;
    bar.finish_and_clear();
    if args.json {
        return print_json(&summary);
    }
    say!(
        "{}: {} episodes ({} shards copied as they were with {} episodes, {} episodes \
         rewritten), {} duplicates dropped, {} content duplicates dropped, {} renamed",
        summary.output.display(),
        summary.episodes,
        summary.shards_copied,
        summary.episodes_copied,
        summary.episodes_rewritten,
        summary.duplicates,
        summary.content_duplicates.len(),
        summary.renamed.len()
    );
    for d in &summary.content_duplicates {
        say!(
            "  dropped {} (from {}): the same demonstration as {}",
            d.episode_id,
            d.dataset.display(),
            d.same_as
        );
    }
    for r in &summary.renamed {
        say!(
            "  renamed {} → {} (from {})",
            r.from,
            r.to,
            r.dataset.display()
        );
    }
    Ok(())
}

/// `corral dataset filter`.
pub fn filter(args: FilterArgs) -> anyhow::Result<()> {
    let time = |s: &Option<String>, flag: &str| -> anyhow::Result<Option<u64>> {
        s.as_deref()
            .map(parse_time)
            .transpose()
            .map_err(|e| anyhow::anyhow!("{flag}: {e}"))
    };
    let filter = Filter {
        operators: args.operator,
        embodiments: args.embodiment,
        tasks: args.task,
        success: args.success,
        since_ns: time(&args.since, "--since")?,
        until_ns: time(&args.until, "--until")?,
        validation: args.validation.map(|v| match v {
            ValidationArg::Passed => ValidationFilter::Passed,
            ValidationArg::Quarantined => ValidationFilter::Quarantined,
        }),
    };
    let bar = progress_bar("filtering");
    let summary = filter_dataset(
        &args.path,
        &args.output,
        &filter,
        WriterOptions::default(),
        &mut update(&bar),
    )
    .with_context(|| format!("while filtering {}", args.path.display()))?;
    bar.finish_and_clear();
    if args.json {
        return print_json(&summary);
    }
    say!(
        "{}: {} of {} episodes selected",
        summary.output.display(),
        summary.selected.len(),
        summary.considered
    );
    Ok(())
}

/// `corral dataset recover`.
pub fn recover_cmd(args: RecoverArgs) -> anyhow::Result<()> {
    let report = recover(&args.path, args.output.as_deref(), WriterOptions::default())
        .with_context(|| format!("while recovering {}", args.path.display()))?;
    if args.json {
        return print_json(&report);
    }
    for s in &report.shards {
        say!(
            "{}: {} episodes kept{}",
            s.path.display(),
            s.kept.len(),
            if s.finished { "" } else { " (no footer)" }
        );
    }
    if report.lost.is_empty() {
        say!("nothing lost");
    }
    for l in &report.lost {
        say!(
            "  lost {} ({} bytes{}): {}",
            l.episode_id.as_deref().unwrap_or("an unnamed episode"),
            l.bytes,
            l.offset
                .map_or_else(String::new, |o| format!(" at byte {o}")),
            l.reason
        );
    }
    match &report.output {
        Some(out) => say!(
            "{} episodes written to {}",
            report.kept().len(),
            out.display()
        ),
        None => say!("(report only: pass -o DIR to write the episodes that survive)"),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use corral_dataset::{CommitTags, DatasetWriter, Validation};
    use corral_wire::record::{
        ActionKind, ActionSpace, EpisodeMeta, EpisodeOutcome, RobotState, Step, StepTimes,
    };
    use corral_wire::worker_to_archiver::EpisodeRecord;

    use super::*;

    fn episode(id: &str, steps: u32) -> EpisodeRecord {
        let start: u64 = 1_760_000_000_000_000_000;
        let steps: Vec<Step> = (0..steps)
            .map(|i| Step {
                episode_id: id.into(),
                task_id: "pendulum-swingup".into(),
                index: i,
                times: StepTimes {
                    sim_time_s: 0.02 * f64::from(i + 1),
                    worker_wall_ns: start + u64::from(i + 1) * 20_000_000,
                    operator_sent_ns: None,
                    worker_received_ns: None,
                },
                state: RobotState {
                    joint_positions: vec![0.1 * f64::from(i)],
                    joint_velocities: vec![0.0],
                    ee_pose: None,
                },
                gripper: None,
                action_commanded: None,
                action_seq: None,
                action_executed: vec![0.0],
                reward: 0.0,
                success: false,
                images: vec![],
                objects: vec![],
            })
            .collect();
        EpisodeRecord {
            meta: EpisodeMeta {
                episode_id: id.into(),
                task_id: "pendulum-swingup".into(),
                operator_id: "alice".into(),
                proficiency: String::new(),
                embodiment: "pendulum".into(),
                instruction: "swing up".into(),
                control_rate_hz: 50.0,
                seed: 0,
                success: false,
                outcome: EpisodeOutcome::Truncated,
                length: steps.len() as u32,
                started_at_ns: start,
                ended_at_ns: start + 1,
                session_id: "s1".into(),
                worker_id: "w1".into(),
                software_version: "0.1.0".into(),
                joint_names: vec!["hinge".into()],
                action_space: ActionSpace {
                    kind: ActionKind::JointEfforts,
                    low: vec![-2.0],
                    high: vec![2.0],
                    names: vec!["hinge".into()],
                },
                env_config: String::new(),
                lockstep: false,
            },
            steps,
        }
    }

    fn dataset(dir: &Path, episodes: &[EpisodeRecord]) {
        let mut w = DatasetWriter::create_or_open(dir, WriterOptions::default()).unwrap();
        for e in episodes {
            let v = if e.steps.len() < 5 {
                Validation::Quarantined(vec!["too_short: 2 steps".into()])
            } else {
                Validation::Passed
            };
            let tags = CommitTags {
                validation: v,
                ..CommitTags::default()
            };
            w.commit_with(e, &tags).unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn validate_fails_and_says_so_when_an_episode_fails() {
        let tmp = tempfile::tempdir().unwrap();
        let good = tmp.path().join("good");
        dataset(&good, &[episode("s1-e000", 10)]);
        let args = |path: &Path| ValidateArgs {
            path: path.to_owned(),
            json: true,
            replay: false,
            jobs: None,
        };
        validate(args(&good), &FileConfig::default()).unwrap();
        let bad = tmp.path().join("bad");
        dataset(&bad, &[episode("s1-e000", 10), episode("s1-e001", 2)]);
        let err = validate(args(&bad), &FileConfig::default()).unwrap_err();
        assert!(
            err.to_string()
                .contains("1 of 2 episodes fail the validation gate"),
            "{err}"
        );
        // A missing directory and a file that is not a dataset are clear errors.
        let err = validate(args(&tmp.path().join("nope")), &FileConfig::default()).unwrap_err();
        assert!(format!("{err:#}").contains("while opening"), "{err:#}");
        let text = tmp.path().join("notes.mcap");
        std::fs::write(&text, "not an mcap file").unwrap();
        let err = validate(args(&text), &FileConfig::default()).unwrap_err();
        assert!(
            format!("{err:#}").contains("not a corral dataset"),
            "{err:#}"
        );
    }

    #[test]
    fn stats_merge_filter_and_recover_run_end_to_end() {
        let tmp = tempfile::tempdir().unwrap();
        let a = tmp.path().join("a");
        dataset(&a, &[episode("s1-e000", 10), episode("s1-e001", 2)]);
        let b = tmp.path().join("b");
        dataset(&b, &[episode("s2-e000", 12)]);
        for by in [None, Some(ByArg::Operator), Some(ByArg::Task)] {
            for stored in [false, true] {
                stats(
                    StatsArgs {
                        path: a.clone(),
                        by,
                        json: by.is_some(),
                        stored,
                    },
                    &FileConfig::default(),
                )
                .unwrap();
            }
        }
        let merged = tmp.path().join("merged");
        merge_cmd(MergeArgs {
            inputs: vec![a.clone(), b.clone(), a.clone()],
            output: merged.clone(),
            json: true,
        })
        .unwrap();
        assert_eq!(DatasetReader::open(&merged).unwrap().episodes().len(), 3);
        let passed = tmp.path().join("passed");
        filter(FilterArgs {
            path: merged.clone(),
            output: passed.clone(),
            operator: vec!["alice".into()],
            embodiment: vec![],
            task: vec![],
            success: Some(false),
            since: Some("2025-01-01".into()),
            until: None,
            validation: Some(ValidationArg::Passed),
            json: false,
        })
        .unwrap();
        let ids: Vec<String> = DatasetReader::open(&passed)
            .unwrap()
            .episodes()
            .iter()
            .map(|m| m.episode_id.clone())
            .collect();
        assert_eq!(ids.len(), 2);
        assert!(!ids.contains(&"s1-e001".to_owned()));
        let bad_time = filter(FilterArgs {
            path: merged.clone(),
            output: tmp.path().join("x"),
            operator: vec![],
            embodiment: vec![],
            task: vec![],
            success: None,
            since: Some("last tuesday".into()),
            until: None,
            validation: None,
            json: false,
        })
        .unwrap_err();
        assert!(bad_time.to_string().contains("--since"), "{bad_time}");
        recover_cmd(RecoverArgs {
            path: merged.clone(),
            output: Some(tmp.path().join("recovered")),
            json: true,
        })
        .unwrap();
        assert_eq!(
            DatasetReader::open(&tmp.path().join("recovered"))
                .unwrap()
                .episodes()
                .len(),
            3
        );
    }
}

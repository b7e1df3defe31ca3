//! `corral bc compare`: the classic exercise end to end — which operators' data is worth
//! training on, does the audit's operator quality score say so in advance, and does
//! augmentation help?
//!
//! 1. **Collect.** Six scripted operators (`corral_sim::scripted`), one per style × proficiency
//!    (`gentle`/`aggressive` × `worse`/`okay`/`better`, no reaction delay, no recovery), each
//!    record `episodes` episodes of the task in the simulator (default randomisation on). Their
//!    operator ids are `<style>-<proficiency>` and their episodes carry the proficiency tag.
//!    Episodes are written through [`DatasetWriter`] to `<out>/dataset`: a real dataset, which
//!    `corral dataset info|audit` and `corral bc train` read like any other (it holds no camera
//!    frames: the policies see only low-dimensional state, and rendering would dominate the
//!    run).
//! 2. **Score.** The audit's operator quality score is read from an audit of the collected
//!    dataset ([`audit_dir`] with the default options: the figure `corral dataset audit` and
//!    `corral status --dataset` show), before any policy is trained.
//! 3. **Group.** One training set per proficiency (`proficiency=worse`, … : both styles) and per
//!    style (`operator=gentle-worse,gentle-okay,gentle-better`, …: every proficiency), each with
//!    the default selection rules (successful, non-quarantined originals); and, unless
//!    `per_operator` is off, one per operator (`operator=<id>`: its own successful episodes).
//! 4. **Train** one policy per group without augmentation and (groups of several operators
//!    only) with each augmentation (none by default on lift; on reach observation noise and
//!    action perturbation added to the originals as one extra copy each, and temporal
//!    subsampling replacing them), same options and seed for all. Policies are saved under `<out>/policies/<label>`.
//! 5. **Evaluate** each over the same `seeds` seeds (from `seed0`, away from the collection
//!    seeds) and tabulate episodes, steps, final training loss, success rate and its Wilson 95 %
//!    interval; then the Spearman rank correlation between each operator's quality score and
//!    the success of the policy trained on its own data, with its exact permutation p
//!    ([`crate::rank`]). Written to `<out>/compare.md`, `<out>/compare.html` (the tables and a
//!    bar chart with the intervals as error bars, inline SVG) and `<out>/compare.json`.
//!
//! The default is [`Preset::Lift`]: Franka lift from state with randomisation on, where cloned
//! behaviour really fails on poor data. [`Preset::Reach`] is the quick planar reach of earlier
//! releases (seconds, but every group's policy succeeds, so it separates nothing).

mod report;

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Instant;

use corral_dataset::audit::{AuditOptions, audit_dir};
use corral_dataset::{DatasetReader, DatasetWriter, WriterOptions};
use corral_sim::scripted::{OperatorProfile, Proficiency, ScriptedOperator, Style};
use corral_sim::{Env, EnvConfig};
use corral_wire::record::{EpisodeMeta, Step, StepTimes};
use corral_wire::worker_to_archiver::EpisodeRecord;
use serde::Serialize;

use crate::BcError;
use crate::eval::{EvalOptions, EvalReport, evaluate};
use crate::rank::RankCorrelation;
use crate::select::{Selection, TagFilter};
use crate::train::{AugmentMode, TrainOptions, train_episodes};

pub use report::write_report;

/// The styles compared.
pub const STYLES: [Style; 2] = [Style::Gentle, Style::Aggressive];
/// The proficiencies compared.
pub const PROFICIENCIES: [Proficiency; 3] =
    [Proficiency::Worse, Proficiency::Okay, Proficiency::Better];

/// One augmentation of the comparison.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Augmentation {
    /// Specification, e.g. `obs-noise:0.01`.
    pub spec: String,
    /// Whether the copy joins the originals or replaces them.
    pub mode: AugmentMode,
}

/// A ready-made comparison: task, robot, data and model sizes that are known to give a
/// meaningful result (see the [module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Preset {
    /// Franka lift from state, randomisation on: 50 episodes per operator, MLP 256×256×256, 30
    /// epochs, no augmentation. 156 s in a release build on 2 cores.
    #[default]
    Lift,
    /// Planar two-link reach: 12 episodes per operator, MLP 128×128, 30 epochs, the default
    /// augmentations. Seconds; every policy succeeds, so it shows the pipeline, not the thesis.
    Reach,
}

impl Preset {
    /// Every preset.
    pub const ALL: [Preset; 2] = [Preset::Lift, Preset::Reach];

    /// Its name on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Preset::Lift => "lift",
            Preset::Reach => "reach",
        }
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Preset {
    type Err = BcError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Preset::ALL
            .into_iter()
            .find(|p| p.as_str() == s)
            .ok_or_else(|| {
                BcError::InvalidOption(format!("unknown preset {s:?}; expected lift or reach"))
            })
    }
}

/// What to compare.
#[derive(Debug, Clone, PartialEq)]
pub struct CompareOptions {
    /// Task id.
    pub task: String,
    /// Embodiment.
    pub embodiment: String,
    /// Episodes each of the six operators records.
    pub episodes: u32,
    /// Evaluation episodes per policy.
    pub seeds: u64,
    /// First evaluation seed.
    pub seed0: u64,
    /// Training options (their augmentation fields are set per row).
    pub train: TrainOptions,
    /// Augmentations, each tried on every group of several operators.
    pub augmentations: Vec<Augmentation>,
    /// Also train and evaluate one policy per operator on its own data, and correlate its
    /// success with the operator's quality score.
    pub per_operator: bool,
    /// Report directory.
    pub out: PathBuf,
    /// Threads for evaluation.
    pub threads: usize,
}

impl Default for CompareOptions {
    fn default() -> Self {
        CompareOptions::preset(Preset::default())
    }
}

impl CompareOptions {
    /// The options of `preset`, with every other field at its default.
    pub fn preset(preset: Preset) -> CompareOptions {
        // The augmentations' defaults are sized for the planar arm's ±10 mm steps; on lift
        // they cost more than half the run and are a different question, so they are opt-in.
        let (task, embodiment, episodes, hidden, augmentations) = match preset {
            Preset::Lift => ("lift", "franka", 50, vec![256, 256, 256], Vec::new()),
            Preset::Reach => (
                "reach",
                "planar2",
                12,
                vec![128, 128],
                default_augmentations(),
            ),
        };
        CompareOptions {
            task: task.into(),
            embodiment: embodiment.into(),
            episodes,
            seeds: 100,
            seed0: crate::eval::DEFAULT_SEED0,
            train: TrainOptions {
                hidden,
                ..TrainOptions::default()
            },
            augmentations,
            per_operator: true,
            out: PathBuf::from("bc-compare"),
            threads: EvalOptions::default().threads,
        }
    }
}

/// Observation noise (σ 1 cm, 0.01 rad, 0.01 rad/s; added), action perturbation (σ 3 mm per
/// step for end-effector deltas, under a third of the planar arm's ±10 mm range; added) and
/// temporal subsampling by 2 (replacing).
pub fn default_augmentations() -> Vec<Augmentation> {
    vec![
        Augmentation {
            spec: "obs-noise:0.01".into(),
            mode: AugmentMode::Add,
        },
        Augmentation {
            spec: "action-noise:0.003".into(),
            mode: AugmentMode::Add,
        },
        Augmentation {
            spec: "subsample:2".into(),
            mode: AugmentMode::Replace,
        },
    ]
}

/// What one scripted operator collected, how the audit scores it and how a policy trained on
/// its data alone does.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OperatorRow {
    /// Operator id, `<style>-<proficiency>`.
    pub operator: String,
    /// Style.
    pub style: String,
    /// Proficiency.
    pub proficiency: String,
    /// Episodes recorded.
    pub episodes: u32,
    /// Of which successful.
    pub successes: u32,
    /// Steps recorded.
    pub steps: u64,
    /// The audit's quality score (0–100, 50 = on par with the other operators).
    pub quality_score: Option<f64>,
    /// Success rate of the policy trained on this operator's own data; `None` when it was not
    /// trained (per-operator policies off, or no successful episode to train on).
    pub own_policy_success: Option<f64>,
}

/// One trained and evaluated policy.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CompareRow {
    /// Row label, e.g. `better`, `better + obs-noise:0.01` or `gentle-worse`.
    pub label: String,
    /// The group (`worse`, …, `gentle`, `aggressive`, or an operator id).
    pub group: String,
    /// The filter that makes the group.
    pub filter: String,
    /// Whether the group is one operator's own data.
    pub per_operator: bool,
    /// Augmentation, if any.
    pub augmentation: Option<Augmentation>,
    /// Episodes trained on (before augmentation).
    pub episodes: usize,
    /// Their steps.
    pub steps: usize,
    /// Training samples (augmented copies included).
    pub samples: usize,
    /// Mean loss of the last epoch.
    pub train_loss: f64,
    /// Evaluation (without the per-seed rollouts).
    pub eval: EvalReport,
    /// Where the policy was saved.
    pub policy: PathBuf,
}

/// Everything `compare` measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CompareReport {
    /// Task.
    pub task: String,
    /// Embodiment.
    pub embodiment: String,
    /// The collected dataset.
    pub dataset: PathBuf,
    /// Episodes per operator.
    pub episodes_per_operator: u32,
    /// Evaluation seeds per policy.
    pub seeds: u64,
    /// First evaluation seed.
    pub seed0: u64,
    /// Epochs, batch size, hidden layers, learning rate, seed (as text).
    pub training: String,
    /// Per operator.
    pub operators: Vec<OperatorRow>,
    /// Per policy.
    pub rows: Vec<CompareRow>,
    /// Spearman's ρ between the operators' quality scores and their own-data policies'
    /// success, over the operators that have both; `None` when fewer than 3 do or either
    /// side is constant.
    pub correlation: Option<RankCorrelation>,
    /// Wall-clock time of the whole run, seconds.
    pub seconds: f64,
}

/// One training set.
struct Group {
    name: String,
    filter: TagFilter,
    per_operator: bool,
}

/// Runs the comparison (see the [module docs](self)); `progress` gets one line per stage.
pub fn compare(
    options: &CompareOptions,
    progress: &mut dyn FnMut(&str),
) -> Result<CompareReport, BcError> {
    let started = Instant::now();
    if options.episodes == 0 || options.seeds == 0 {
        return Err(BcError::InvalidOption(
            "compare needs at least one episode per operator and one evaluation seed".into(),
        ));
    }
    options.train.check()?;
    let mut config = EnvConfig::on(&options.task, &options.embodiment);
    if config.embodiment.is_empty() {
        config.embodiment = corral_sim::embodiments_for(&options.task)
            .and_then(|e| e.into_iter().next())
            .unwrap_or_default();
    }
    std::fs::create_dir_all(&options.out).map_err(|e| BcError::io(&options.out, e))?;
    let dataset = options.out.join("dataset");
    if dataset.exists() {
        return Err(BcError::InvalidOption(format!(
            "{} already exists; choose a new report directory or remove it",
            dataset.display()
        )));
    }

    // 1. Collect.
    let mut writer = DatasetWriter::create_or_open(&dataset, WriterOptions::default())?;
    let mut env = corral_sim::build_env(&config)?;
    let mut operators = Vec::new();
    let mut k = 0u64;
    for style in STYLES {
        for proficiency in PROFICIENCIES {
            k += 1;
            let operator = format!("{style}-{proficiency}");
            let profile = OperatorProfile {
                style,
                proficiency,
                reaction_delay: 0,
                recovery: false,
            };
            let mut bot = ScriptedOperator::new(&config, k, &profile)?;
            let mut row = OperatorRow {
                operator: operator.clone(),
                style: style.to_string(),
                proficiency: proficiency.to_string(),
                episodes: options.episodes,
                successes: 0,
                steps: 0,
                quality_score: None,
                own_policy_success: None,
            };
            for i in 0..options.episodes {
                let seed = k * 10_000 + u64::from(i);
                let record = record_episode(
                    &config,
                    env.as_mut(),
                    &mut bot,
                    seed,
                    &operator,
                    proficiency.as_str(),
                    i,
                )?;
                row.successes += u32::from(record.meta.success);
                row.steps += record.steps.len() as u64;
                writer.commit(&record)?;
            }
            progress(&format!(
                "collected {operator}: {}/{} successful, {} steps",
                row.successes, row.episodes, row.steps
            ));
            operators.push(row);
        }
    }
    writer.finish()?;

    // 2. Score, exactly as `corral dataset audit` does.
    let audit = audit_dir(&dataset, &AuditOptions::default(), None, |_, _| {})?;
    for q in &audit.operators {
        if let Some(row) = operators.iter_mut().find(|o| o.operator == q.operator_id) {
            row.quality_score = q.quality_score;
        }
    }

    // 3. Group.
    let reader = DatasetReader::open(&dataset)?;
    let mut groups: Vec<Group> = PROFICIENCIES
        .iter()
        .map(|p| Group {
            name: p.to_string(),
            filter: TagFilter {
                key: "proficiency".into(),
                values: vec![p.to_string()],
            },
            per_operator: false,
        })
        .collect();
    for style in STYLES {
        groups.push(Group {
            name: style.to_string(),
            filter: TagFilter {
                key: "operator".into(),
                values: PROFICIENCIES
                    .iter()
                    .map(|p| format!("{style}-{p}"))
                    .collect(),
            },
            per_operator: false,
        });
    }
    if options.per_operator {
        for o in &operators {
            groups.push(Group {
                name: o.operator.clone(),
                filter: TagFilter {
                    key: "operator".into(),
                    values: vec![o.operator.clone()],
                },
                per_operator: true,
            });
        }
    }
    let mut cache: HashMap<String, EpisodeRecord> = HashMap::new();

    // 4 + 5. Train and evaluate.
    let mut rows = Vec::new();
    let eval_options = EvalOptions {
        seeds: options.seeds,
        seed0: options.seed0,
        threads: options.threads,
    };
    for group in &groups {
        let selection = Selection {
            filters: vec![group.filter.clone()],
            ..Selection::default()
        };
        let picked = selection.select(&reader);
        let mut episodes = Vec::with_capacity(picked.selected.len());
        for id in &picked.selected {
            if !cache.contains_key(id) {
                cache.insert(id.clone(), reader.read_episode(id)?);
            }
            if let Some(e) = cache.get(id) {
                episodes.push(e.clone());
            }
        }
        let variants: Vec<Option<&Augmentation>> = std::iter::once(None)
            .chain(
                options
                    .augmentations
                    .iter()
                    .filter(|_| !group.per_operator)
                    .map(Some),
            )
            .collect();
        for augmentation in variants {
            let label = match augmentation {
                None => group.name.clone(),
                Some(a) => format!(
                    "{} {} {}",
                    group.name,
                    if a.mode == AugmentMode::Add {
                        "+"
                    } else {
                        "→"
                    },
                    a.spec
                ),
            };
            if episodes.is_empty() {
                progress(&format!(
                    "{label}: no successful episode to train on; skipped"
                ));
                continue;
            }
            let mut train = options.train.clone();
            match augmentation {
                None => train.augment.clear(),
                Some(a) => {
                    train.augment = vec![a.spec.clone()];
                    train.copies = 1;
                    train.mode = a.mode;
                }
            }
            let policy = train_episodes(
                &episodes,
                &dataset.display().to_string(),
                &selection,
                &train,
                &mut |_| {},
            )?;
            let kind = if group.per_operator {
                "operators"
            } else {
                "groups"
            };
            let policy_dir = options
                .out
                .join("policies")
                .join(kind)
                .join(file_label(&label));
            policy.save(&policy_dir)?;
            let mut eval = evaluate(&policy, &eval_options)?;
            eval.rollouts.clear();
            let t = &policy.meta().training;
            let row = CompareRow {
                label: label.clone(),
                group: group.name.clone(),
                filter: group.filter.to_string(),
                per_operator: group.per_operator,
                augmentation: augmentation.cloned(),
                episodes: t.episodes.len(),
                steps: t.steps,
                samples: t.samples,
                train_loss: t.final_loss().unwrap_or(f64::NAN),
                eval,
                policy: policy_dir,
            };
            progress(&format!(
                "{label}: {} episodes, loss {:.4}, success {:.1} % [{:.1}, {:.1}]",
                row.episodes,
                row.train_loss,
                100.0 * row.eval.success_rate,
                100.0 * row.eval.interval[0],
                100.0 * row.eval.interval[1]
            ));
            if group.per_operator
                && let Some(o) = operators.iter_mut().find(|o| o.operator == group.name)
            {
                o.own_policy_success = Some(row.eval.success_rate);
            }
            rows.push(row);
        }
    }
    let (scores, successes): (Vec<f64>, Vec<f64>) = operators
        .iter()
        .filter_map(|o| Some((o.quality_score?, o.own_policy_success?)))
        .unzip();
    let correlation = RankCorrelation::of(&scores, &successes);
    let t = &options.train;
    let report = CompareReport {
        task: config.task_id.clone(),
        embodiment: config.embodiment.clone(),
        dataset,
        episodes_per_operator: options.episodes,
        seeds: options.seeds,
        seed0: options.seed0,
        training: format!(
            "MLP {:?} ReLU, {} epochs, batch {}, AdamW lr {} (cosine), seed {}",
            t.hidden, t.epochs, t.batch_size, t.learning_rate, t.seed
        ),
        operators,
        rows,
        correlation,
        seconds: started.elapsed().as_secs_f64(),
    };
    write_report(&report, &options.out)?;
    Ok(report)
}

/// A label as a directory name.
fn file_label(label: &str) -> String {
    let mut out = String::new();
    for c in label.chars() {
        match c {
            'a'..='z' | 'A'..='Z' | '0'..='9' | '-' | '.' => out.push(c),
            '+' => out.push_str("plus"),
            '→' => out.push_str("only"),
            _ => out.push('_'),
        }
    }
    out
}

/// Records one episode of `bot` in `env` from `seed`, as a worker would (lockstep: one step
/// per action, every step carrying the commanded action).
pub fn record_episode(
    config: &EnvConfig,
    env: &mut dyn Env,
    bot: &mut ScriptedOperator,
    seed: u64,
    operator: &str,
    proficiency: &str,
    index: u32,
) -> Result<EpisodeRecord, BcError> {
    let spec = env.spec().clone();
    let session_id = format!("bc-{operator}");
    let episode_id = format!("{session_id}-e{index:03}");
    bot.reset(seed);
    let mut observed = env.reset(seed);
    let started_at_ns = corral_wire::unix_now_ns();
    let mut steps: Vec<Step> = Vec::new();
    loop {
        let action = bot.act(&observed);
        let sent = corral_wire::unix_now_ns();
        let result = env.step(Some(&action))?;
        let index = u32::try_from(steps.len()).unwrap_or(u32::MAX);
        steps.push(Step {
            episode_id: episode_id.clone(),
            task_id: spec.task_id.clone(),
            index,
            times: StepTimes {
                sim_time_s: result.observed.sim_time_s,
                worker_wall_ns: corral_wire::unix_now_ns(),
                operator_sent_ns: Some(sent),
                worker_received_ns: Some(sent),
            },
            state: observed.state,
            gripper: observed.gripper,
            action_commanded: Some(action),
            action_seq: Some(u64::from(index) + 1),
            action_executed: result.executed.clone(),
            reward: result.reward,
            success: result.success,
            images: Vec::new(),
            objects: observed.objects,
        });
        let done = result.done();
        let outcome = result.outcome();
        let success = result.success;
        observed = result.observed;
        if done {
            let meta = EpisodeMeta {
                episode_id,
                task_id: spec.task_id.clone(),
                operator_id: operator.to_owned(),
                proficiency: proficiency.to_owned(),
                embodiment: spec.embodiment.clone(),
                instruction: spec.instruction.clone(),
                control_rate_hz: spec.control_rate_hz,
                seed,
                success,
                outcome: outcome.unwrap_or(corral_wire::record::EpisodeOutcome::Truncated),
                length: u32::try_from(steps.len()).unwrap_or(u32::MAX),
                started_at_ns,
                ended_at_ns: corral_wire::unix_now_ns(),
                session_id,
                worker_id: "bc-compare".into(),
                software_version: corral_wire::SOFTWARE_VERSION.into(),
                joint_names: spec.joint_names.clone(),
                action_space: spec.action_space.clone(),
                env_config: config.to_json(),
                lockstep: true,
            };
            return Ok(EpisodeRecord { meta, steps });
        }
    }
}

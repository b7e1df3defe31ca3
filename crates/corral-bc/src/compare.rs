//! `corral bc compare`: the classic exercise end to end — which operators' data is worth
//! training on, and does augmentation help?
//!
//! 1. **Collect.** Six scripted operators (`corral_sim::scripted`), one per style × proficiency
//!    (`gentle`/`aggressive` × `worse`/`okay`/`better`, no reaction delay, no recovery), each
//!    record `episodes` episodes of the task in the simulator (default randomisation on). Their
//!    operator ids are `<style>-<proficiency>` and their episodes carry the proficiency tag.
//!    Episodes are written through [`DatasetWriter`] to `<out>/dataset`: a real dataset, which
//!    `corral dataset info|audit` and `corral bc train` read like any other (it holds no camera
//!    frames: the policies see only low-dimensional state, and rendering would dominate the
//!    run).
//! 2. **Group.** One training set per proficiency (`proficiency=worse`, … : both styles) and per
//!    style (`operator=gentle-worse,gentle-okay,gentle-better`, …: every proficiency), each with
//!    the default selection rules (successful, non-quarantined originals).
//! 3. **Train** one policy per group without augmentation and with each augmentation (by default
//!    observation noise and action perturbation added to the originals as one extra copy each,
//!    and temporal subsampling replacing them), same options and seed for all. Policies are
//!    saved under `<out>/policies/<label>`.
//! 4. **Evaluate** each over the same `seeds` seeds (from `seed0`, away from the collection
//!    seeds) and tabulate episodes, steps, final training loss, success rate and its Wilson 95 %
//!    interval: `<out>/compare.md`, `<out>/compare.html` (the table and a bar chart with the
//!    intervals as error bars, inline SVG), `<out>/compare.json`.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use corral_dataset::{DatasetReader, DatasetWriter, WriterOptions};
use corral_sim::scripted::{OperatorProfile, Proficiency, ScriptedOperator, Style};
use corral_sim::{Env, EnvConfig};
use corral_wire::record::{EpisodeMeta, Step, StepTimes};
use corral_wire::worker_to_archiver::EpisodeRecord;
use serde::Serialize;

use crate::BcError;
use crate::eval::{EvalOptions, EvalReport, evaluate};
use crate::select::{Selection, TagFilter};
use crate::train::{AugmentMode, TrainOptions, train_episodes};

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
    /// Augmentations, each tried on every group.
    pub augmentations: Vec<Augmentation>,
    /// Report directory.
    pub out: PathBuf,
    /// Threads for evaluation.
    pub threads: usize,
}

impl Default for CompareOptions {
    fn default() -> Self {
        CompareOptions {
            task: "reach".into(),
            embodiment: "planar2".into(),
            episodes: 12,
            seeds: 100,
            seed0: crate::eval::DEFAULT_SEED0,
            train: TrainOptions::default(),
            augmentations: default_augmentations(),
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

/// What one scripted operator collected.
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
}

/// One trained and evaluated policy.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CompareRow {
    /// Row label, e.g. `better` or `better + obs-noise:0.01`.
    pub label: String,
    /// The group (`worse`, …, `gentle`, `aggressive`).
    pub group: String,
    /// The filter that makes the group.
    pub filter: String,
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
    /// Wall-clock time of the whole run, seconds.
    pub seconds: f64,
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

    // 2. Group.
    let reader = DatasetReader::open(&dataset)?;
    let mut groups: Vec<(String, TagFilter)> = PROFICIENCIES
        .iter()
        .map(|p| {
            (
                p.to_string(),
                TagFilter {
                    key: "proficiency".into(),
                    values: vec![p.to_string()],
                },
            )
        })
        .collect();
    for style in STYLES {
        groups.push((
            style.to_string(),
            TagFilter {
                key: "operator".into(),
                values: PROFICIENCIES
                    .iter()
                    .map(|p| format!("{style}-{p}"))
                    .collect(),
            },
        ));
    }
    let mut cache: HashMap<String, EpisodeRecord> = HashMap::new();

    // 3 + 4. Train and evaluate.
    let mut rows = Vec::new();
    let eval_options = EvalOptions {
        seeds: options.seeds,
        seed0: options.seed0,
        threads: options.threads,
    };
    let variants: Vec<Option<&Augmentation>> = std::iter::once(None)
        .chain(options.augmentations.iter().map(Some))
        .collect();
    for (group, filter) in &groups {
        let selection = Selection {
            filters: vec![filter.clone()],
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
        for augmentation in &variants {
            let label = match augmentation {
                None => group.clone(),
                Some(a) => format!(
                    "{group} {} {}",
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
            let policy_dir = options.out.join("policies").join(file_label(&label));
            policy.save(&policy_dir)?;
            let mut eval = evaluate(&policy, &eval_options)?;
            eval.rollouts.clear();
            let t = &policy.meta().training;
            let row = CompareRow {
                label: label.clone(),
                group: group.clone(),
                filter: filter.to_string(),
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
            rows.push(row);
        }
    }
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

impl CompareReport {
    /// The results table in Markdown.
    pub fn table_markdown(&self) -> String {
        let mut out = String::from(
            "| dataset | episodes | steps | train loss | success rate | 95 % CI |\n\
             |---|---:|---:|---:|---:|---|\n",
        );
        for r in &self.rows {
            let _ = writeln!(
                out,
                "| {} | {} | {} | {:.4} | {:.1} % ({}/{}) | {:.1}–{:.1} % |",
                r.label,
                r.episodes,
                r.steps,
                r.train_loss,
                100.0 * r.eval.success_rate,
                r.eval.successes,
                r.eval.episodes,
                100.0 * r.eval.interval[0],
                100.0 * r.eval.interval[1]
            );
        }
        out
    }

    /// The operators table in Markdown.
    pub fn operators_markdown(&self) -> String {
        let mut out = String::from(
            "| operator | style | proficiency | episodes | successful | steps |\n\
             |---|---|---|---:|---:|---:|\n",
        );
        for o in &self.operators {
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {} |",
                o.operator, o.style, o.proficiency, o.episodes, o.successes, o.steps
            );
        }
        out
    }

    /// The un-augmented row of `group`.
    fn plain(&self, group: &str) -> Option<&CompareRow> {
        self.rows
            .iter()
            .find(|r| r.group == group && r.augmentation.is_none())
    }

    /// What the table says about the expected ordering (better operators' data at least as
    /// good as worse operators'), in one sentence.
    pub fn ordering(&self) -> String {
        match (self.plain("better"), self.plain("worse")) {
            (Some(b), Some(w)) => {
                let holds = b.eval.success_rate >= w.eval.success_rate;
                let separated = b.eval.interval[0] > w.eval.interval[1];
                format!(
                    "better {:.1} % vs worse {:.1} %: the expected ordering (better ≥ worse) {}{}",
                    100.0 * b.eval.success_rate,
                    100.0 * w.eval.success_rate,
                    if holds { "holds" } else { "does NOT hold" },
                    if separated {
                        ", and the 95 % intervals do not overlap"
                    } else {
                        "; the 95 % intervals overlap"
                    }
                )
            }
            _ => "better or worse could not be trained (no successful episodes)".into(),
        }
    }

    /// The whole report in Markdown.
    pub fn markdown(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "# Behaviour cloning: {} on {}\n\n{} episodes per scripted operator; each policy \
             evaluated on {} seeds from {} (randomisation on). Training: {}. Success rates with \
             Wilson 95 % intervals. `+ X`: originals plus one copy augmented with X; `→ X`: \
             trained on the copies alone. Run took {:.0} s.\n",
            self.task,
            self.embodiment,
            self.episodes_per_operator,
            self.seeds,
            self.seed0,
            self.training,
            self.seconds
        );
        let _ = writeln!(out, "## Collected data ({})\n", self.dataset.display());
        out.push_str(&self.operators_markdown());
        out.push_str("\n## Policies\n\n");
        out.push_str(&self.table_markdown());
        let _ = writeln!(out, "\n{}.", self.ordering());
        out
    }

    /// The whole report as one self-contained HTML page with an SVG bar chart.
    pub fn html(&self) -> Result<String, BcError> {
        let mut out = String::new();
        out.push_str(
            "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>corral bc compare</title>\
             <style>body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1000px;\
             padding:0 1em;color:#222}table{border-collapse:collapse;font-size:.85em}\
             th,td{border:1px solid #ddd;padding:.25em .5em}td.n{text-align:right}\
             th{background:#f4f4f4}.note{color:#555;font-size:.9em}</style></head><body>",
        );
        let _ = write!(
            out,
            "<h1>Behaviour cloning: {} on {}</h1><p class=\"note\">{} episodes per scripted \
             operator; each policy evaluated on {} seeds from {} (randomisation on). Training: \
             {}. <code>+ X</code>: originals plus one copy augmented with X; <code>→ X</code>: \
             trained on the copies alone.</p>",
            esc(&self.task),
            esc(&self.embodiment),
            self.episodes_per_operator,
            self.seeds,
            self.seed0,
            esc(&self.training)
        );
        out.push_str("<h2>Success rate per training set (95 % Wilson interval)</h2>");
        out.push_str(&self.chart()?);
        out.push_str(
            "<h2>Policies</h2><table><thead><tr><th>dataset</th><th>episodes</th><th>steps</th>\
             <th>train loss</th><th>success rate</th><th>95 % CI</th></tr></thead><tbody>",
        );
        for r in &self.rows {
            let _ = write!(
                out,
                "<tr><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">\
                 {:.4}</td><td class=\"n\">{:.1} % ({}/{})</td><td class=\"n\">{:.1}–{:.1} %\
                 </td></tr>",
                esc(&r.label),
                r.episodes,
                r.steps,
                r.train_loss,
                100.0 * r.eval.success_rate,
                r.eval.successes,
                r.eval.episodes,
                100.0 * r.eval.interval[0],
                100.0 * r.eval.interval[1]
            );
        }
        let _ = write!(
            out,
            "</tbody></table><p>{}.</p><h2>Collected data</h2><table><thead><tr>\
             <th>operator</th><th>style</th><th>proficiency</th><th>episodes</th>\
             <th>successful</th><th>steps</th></tr></thead><tbody>",
            esc(&self.ordering())
        );
        for o in &self.operators {
            let _ = write!(
                out,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{}\
                 </td><td class=\"n\">{}</td></tr>",
                esc(&o.operator),
                esc(&o.style),
                esc(&o.proficiency),
                o.episodes,
                o.successes,
                o.steps
            );
        }
        out.push_str("</tbody></table></body></html>\n");
        Ok(out)
    }

    /// Horizontal bars (success rate) with error bars (Wilson 95 %), one per row, coloured by
    /// augmentation.
    fn chart(&self) -> Result<String, BcError> {
        use plotters::prelude::*;
        let n = self.rows.len();
        let labels: Vec<String> = self.rows.iter().map(|r| r.label.clone()).collect();
        let height = 80 + 26 * u32::try_from(n).unwrap_or(100).max(1);
        let kinds: Vec<Option<String>> = std::iter::once(None)
            .chain(
                self.rows
                    .iter()
                    .filter_map(|r| r.augmentation.as_ref().map(|a| a.spec.clone()))
                    .map(Some),
            )
            .fold(Vec::new(), |mut v, k| {
                if !v.contains(&k) {
                    v.push(k);
                }
                v
            });
        let err = |e: &dyn std::fmt::Display| BcError::Report(e.to_string());
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, (900, height)).into_drawing_area();
            root.fill(&WHITE).map_err(|e| err(&e))?;
            #[allow(clippy::cast_precision_loss)]
            let y_range = -0.5..(n as f64 - 0.5).max(0.5);
            let mut chart = ChartBuilder::on(&root)
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(260)
                .build_cartesian_2d(0.0f64..1.0, y_range)
                .map_err(|e| err(&e))?;
            let label_of = |v: &f64| {
                if (v - v.round()).abs() > 1e-6 || *v < -0.1 {
                    return String::new();
                }
                // Rounded and non-negative: the cast is exact.
                #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                let i = v.round() as usize;
                // Row 0 at the top.
                labels
                    .get(n.saturating_sub(1).saturating_sub(i))
                    .cloned()
                    .unwrap_or_default()
            };
            chart
                .configure_mesh()
                .disable_y_mesh()
                .y_labels(n.max(1))
                .y_label_formatter(&label_of)
                .x_desc("success rate")
                .x_label_formatter(&|v| format!("{:.0} %", v * 100.0))
                .draw()
                .map_err(|e| err(&e))?;
            for (i, r) in self.rows.iter().enumerate() {
                #[allow(clippy::cast_precision_loss)]
                let y = (n - 1 - i) as f64;
                let kind = r.augmentation.as_ref().map(|a| a.spec.clone());
                let colour = Palette99::pick(kinds.iter().position(|k| *k == kind).unwrap_or(0));
                chart
                    .draw_series([Rectangle::new(
                        [(0.0, y - 0.35), (r.eval.success_rate, y + 0.35)],
                        colour.mix(0.7).filled(),
                    )])
                    .map_err(|e| err(&e))?;
                chart
                    .draw_series([ErrorBar::new_horizontal(
                        y,
                        r.eval.interval[0],
                        r.eval.success_rate,
                        r.eval.interval[1],
                        BLACK.stroke_width(2),
                        10,
                    )])
                    .map_err(|e| err(&e))?;
            }
            root.present().map_err(|e| err(&e))?;
        }
        Ok(svg)
    }
}

/// Writes `compare.md`, `compare.html` and `compare.json` into `dir`.
pub fn write_report(report: &CompareReport, dir: &Path) -> Result<(), BcError> {
    let write = |name: &str, text: String| -> Result<(), BcError> {
        let path = dir.join(name);
        std::fs::write(&path, text).map_err(|e| BcError::io(&path, e))
    };
    write("compare.md", report.markdown())?;
    write("compare.html", report.html()?)?;
    let json =
        serde_json::to_string_pretty(report).map_err(|e| BcError::Report(format!("JSON: {e}")))?;
    write("compare.json", json + "\n")
}

/// Escapes text for HTML.
fn esc(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

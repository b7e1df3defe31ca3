//! Training: episodes → (state, action) samples → a fitted network → a [`Policy`].
//!
//! Every step that carries a commanded action is one sample: the state observed before the
//! action (see [`crate::features`]) and the action the operator commanded (see
//! [`crate::action`]); steps before the operator's first action are skipped. States are
//! normalised with the mean and standard deviation of the training samples. The network is
//! fitted with AdamW (no weight decay) on shuffled minibatches, the learning rate decaying from
//! its peak to 0 along a cosine over the epochs; initialisation, minibatch order and
//! augmentation are all drawn from the training seed.
//!
//! With augmentation, each selected episode gets `copies` augmented copies
//! ([`corral_dataset::augment_episode`], seeded from the training seed); the training set is
//! the originals plus the copies ([`AugmentMode::Add`]) or the copies alone
//! ([`AugmentMode::Replace`]).

use std::path::Path;
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use corral_dataset::DatasetReader;
use corral_dataset::augment::{Transform, augment_episode};
use corral_sim::EnvConfig;
use corral_wire::worker_to_archiver::EpisodeRecord;
use serde::{Deserialize, Serialize};

use crate::BcError;
use crate::action::{ActionLayout, Target};
use crate::features::{FeatureLayout, Normalization};
use crate::model::{Architecture, Mlp, RELU};
use crate::policy::{POLICY_FORMAT, POLICY_VERSION, Policy, PolicyMeta, TrainingSummary};
use crate::select::{Selection, SelectionReport};

/// What augmented copies do to the training set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AugmentMode {
    /// Originals plus copies (more, varied data).
    #[default]
    Add,
    /// Copies only (train on the transformed data instead).
    Replace,
}

impl std::str::FromStr for AugmentMode {
    type Err = BcError;
    fn from_str(s: &str) -> Result<Self, BcError> {
        match s {
            "add" => Ok(AugmentMode::Add),
            "replace" => Ok(AugmentMode::Replace),
            _ => Err(BcError::InvalidOption(format!(
                "augment mode {s:?}: expected add or replace"
            ))),
        }
    }
}

/// How to train.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    /// Passes over the training set.
    pub epochs: usize,
    /// Samples per gradient step.
    pub batch_size: usize,
    /// Peak learning rate.
    pub learning_rate: f64,
    /// Seed of initialisation, minibatch order and augmentation.
    pub seed: u64,
    /// Augmentation specifications, applied together (in order) to each copy, e.g.
    /// `obs-noise:0.01`; empty for none.
    pub augment: Vec<String>,
    /// Augmented copies per episode (when `augment` is not empty).
    pub copies: usize,
    /// Whether the copies join the originals or replace them.
    pub mode: AugmentMode,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            hidden: vec![128, 128],
            epochs: 30,
            batch_size: 64,
            learning_rate: 1e-3,
            seed: 0,
            augment: Vec::new(),
            copies: 1,
            mode: AugmentMode::Add,
        }
    }
}

impl TrainOptions {
    /// Checks ranges and parses the augmentation specifications.
    pub fn check(&self) -> Result<Vec<Transform>, BcError> {
        if self.epochs == 0 || self.epochs > 100_000 {
            return Err(BcError::InvalidOption(format!(
                "epochs: {} (expected 1..=100000)",
                self.epochs
            )));
        }
        if self.batch_size == 0 || self.batch_size > 1 << 20 {
            return Err(BcError::InvalidOption(format!(
                "batch size: {} (expected 1..=1048576)",
                self.batch_size
            )));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0 && self.learning_rate < 1.0)
        {
            return Err(BcError::InvalidOption(format!(
                "learning rate: {} (expected in (0, 1))",
                self.learning_rate
            )));
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return Err(BcError::InvalidOption(format!(
                "hidden layers {:?}: at least one, none of width 0",
                self.hidden
            )));
        }
        let transforms = self
            .augment
            .iter()
            .map(|s| Transform::parse(s))
            .collect::<Result<Vec<_>, _>>()?;
        if !transforms.is_empty() && (self.copies == 0 || self.copies > 100) {
            return Err(BcError::InvalidOption(format!(
                "augmented copies: {} (expected 1..=100)",
                self.copies
            )));
        }
        Ok(transforms)
    }
}

/// Training progress, for a progress line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TrainProgress {
    /// The training set is built.
    Samples {
        /// Episodes, augmented copies included.
        episodes: usize,
        /// Samples.
        samples: usize,
    },
    /// An epoch finished.
    Epoch {
        /// Epoch, from 1.
        epoch: usize,
        /// Of how many.
        epochs: usize,
        /// Its mean loss.
        loss: f64,
    },
}

/// Samples ready for the network: normalised states and targets.
#[derive(Debug, Clone)]
pub struct TrainingData {
    /// State values per sample.
    pub inputs: usize,
    /// Row-major `[samples, inputs]`, normalised.
    pub x: Vec<f32>,
    /// One target per sample.
    pub targets: Targets,
}

/// The targets of a [`TrainingData`].
#[derive(Debug, Clone)]
pub enum Targets {
    /// Row-major `[samples, outputs]`, in `[-1, 1]`; mean squared error.
    Continuous {
        /// Outputs per sample.
        outputs: usize,
        /// The values.
        values: Vec<f32>,
    },
    /// A class per sample; cross-entropy over `classes` logits.
    Classes {
        /// Number of classes.
        classes: usize,
        /// The labels.
        labels: Vec<u32>,
    },
}

impl TrainingData {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.x.len().checked_div(self.inputs).unwrap_or(0)
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Network outputs the targets need.
    pub fn outputs(&self) -> usize {
        match &self.targets {
            Targets::Continuous { outputs, .. } => *outputs,
            Targets::Classes { classes, .. } => *classes,
        }
    }
}

/// How [`fit`] runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Passes over the data.
    pub epochs: usize,
    /// Samples per gradient step (the last step of an epoch may be smaller).
    pub batch_size: usize,
    /// Peak learning rate.
    pub learning_rate: f64,
    /// Seed of the minibatch order.
    pub seed: u64,
}

/// Fits `model` to `data`; returns the mean loss of each epoch. A non-finite loss is
/// [`BcError::Diverged`].
pub fn fit(
    model: &Mlp,
    data: &TrainingData,
    options: &FitOptions,
    progress: &mut dyn FnMut(TrainProgress),
) -> Result<Vec<f64>, BcError> {
    let n = data.len();
    if n == 0 {
        return Err(BcError::NoData("no samples".into()));
    }
    if model.architecture().inputs != data.inputs || model.architecture().outputs != data.outputs()
    {
        return Err(BcError::InvalidOption(format!(
            "the network maps {} → {} but the data {} → {}",
            model.architecture().inputs,
            model.architecture().outputs,
            data.inputs,
            data.outputs()
        )));
    }
    let device = Device::Cpu;
    let x_all = Tensor::from_slice(data.x.as_slice(), (n, data.inputs), &device)?;
    let y_all = match &data.targets {
        Targets::Continuous { outputs, values } => {
            Tensor::from_slice(values.as_slice(), (n, *outputs), &device)?
        }
        Targets::Classes { labels, .. } => Tensor::from_slice(labels.as_slice(), n, &device)?,
    };
    let mut optimizer = AdamW::new(
        model.vars(),
        ParamsAdamW {
            lr: options.learning_rate,
            weight_decay: 0.0,
            ..ParamsAdamW::default()
        },
    )?;
    let mut rng = crate::rng::stream(options.seed ^ 0x0b5e_55ed);
    // Sample indices fit in u32: datasets held in memory stay far below 4 billion steps.
    #[allow(clippy::cast_possible_truncation)]
    let mut order: Vec<u32> = (0..n as u32).collect();
    let batch = options.batch_size.max(1);
    let mut losses = Vec::with_capacity(options.epochs);
    for epoch in 1..=options.epochs {
        #[allow(clippy::cast_precision_loss)]
        let phase = (epoch - 1) as f64 / options.epochs as f64;
        optimizer.set_learning_rate(
            options.learning_rate * 0.5 * (1.0 + (std::f64::consts::PI * phase).cos()),
        );
        rng.shuffle(&mut order);
        let mut sum = 0.0;
        for chunk in order.chunks(batch) {
            let idx = Tensor::from_slice(chunk, chunk.len(), &device)?;
            let xb = x_all.index_select(&idx, 0)?;
            let yb = y_all.index_select(&idx, 0)?;
            let out = model.forward(&xb)?;
            let loss = match &data.targets {
                Targets::Continuous { .. } => candle_nn::loss::mse(&out, &yb)?,
                Targets::Classes { .. } => candle_nn::loss::cross_entropy(&out, &yb)?,
            };
            optimizer.backward_step(&loss)?;
            let value = f64::from(loss.to_dtype(DType::F32)?.to_scalar::<f32>()?);
            #[allow(clippy::cast_precision_loss)]
            let weight = chunk.len() as f64;
            sum += value * weight;
        }
        #[allow(clippy::cast_precision_loss)]
        let loss = sum / n as f64;
        if !loss.is_finite() {
            return Err(BcError::Diverged { loss, epoch });
        }
        losses.push(loss);
        progress(TrainProgress::Epoch {
            epoch,
            epochs: options.epochs,
            loss,
        });
    }
    Ok(losses)
}

/// Trains a policy on the episodes of `dataset` that `selection` keeps.
pub fn train(
    dataset: &Path,
    selection: &Selection,
    options: &TrainOptions,
    progress: &mut dyn FnMut(TrainProgress),
) -> Result<(Policy, SelectionReport), BcError> {
    let reader = DatasetReader::open(dataset)?;
    let report = selection.select(&reader);
    if report.selected.is_empty() {
        return Err(BcError::NoData(format!(
            "no episode of {} to train on: {report}",
            dataset.display()
        )));
    }
    let episodes = report
        .selected
        .iter()
        .map(|id| reader.read_episode(id))
        .collect::<Result<Vec<_>, _>>()?;
    let policy = train_episodes(
        &episodes,
        &dataset.display().to_string(),
        selection,
        options,
        progress,
    )?;
    Ok((policy, report))
}

/// Trains a policy on `episodes` (already selected); `dataset` and `selection` are recorded in
/// the policy's metadata.
pub fn train_episodes(
    episodes: &[EpisodeRecord],
    dataset: &str,
    selection: &Selection,
    options: &TrainOptions,
    progress: &mut dyn FnMut(TrainProgress),
) -> Result<Policy, BcError> {
    let started = Instant::now();
    let transforms = options.check()?;
    let first = episodes
        .first()
        .ok_or_else(|| BcError::NoData("no episode selected".into()))?;
    let (env_config, mut warnings) = common_env(episodes)?;
    let action =
        ActionLayout::new(&first.meta.action_space).map_err(|reason| BcError::Inconsistent {
            episode_id: first.meta.episode_id.clone(),
            reason: format!("action space: {reason}"),
        })?;
    let Some(first_step) = episodes.iter().flat_map(|e| e.steps.first()).next() else {
        return Err(BcError::NoData(
            "the selected episodes have no steps".into(),
        ));
    };
    let features = FeatureLayout::of_step(&first.meta.joint_names, first_step);
    if features.is_empty() {
        return Err(BcError::NoData("the episodes record no state".into()));
    }

    // The training episodes: originals and/or augmented copies.
    let mut training: Vec<std::borrow::Cow<'_, EpisodeRecord>> = Vec::new();
    if transforms.is_empty() || options.mode == AugmentMode::Add {
        training.extend(episodes.iter().map(std::borrow::Cow::Borrowed));
    }
    if !transforms.is_empty() {
        for (i, episode) in episodes.iter().enumerate() {
            for c in 0..options.copies {
                let seed = options
                    .seed
                    .wrapping_mul(1_000_003)
                    .wrapping_add((i * options.copies + c) as u64);
                training.push(std::borrow::Cow::Owned(augment_episode(
                    episode,
                    &transforms,
                    seed,
                )?));
            }
        }
    }

    // Samples.
    let mut rows: Vec<Vec<f64>> = Vec::new();
    let mut targets: Vec<Target> = Vec::new();
    for episode in &training {
        let id = &episode.meta.episode_id;
        if episode.meta.action_space != action.space {
            return Err(BcError::Inconsistent {
                episode_id: id.clone(),
                reason: "its action space differs from the first selected episode's".into(),
            });
        }
        for step in &episode.steps {
            let Some(commanded) = &step.action_commanded else {
                continue;
            };
            let row = features
                .extract_step(step)
                .map_err(|reason| BcError::Inconsistent {
                    episode_id: id.clone(),
                    reason: format!("step {}: {reason}", step.index),
                })?;
            let target = action
                .encode(commanded)
                .map_err(|reason| BcError::Inconsistent {
                    episode_id: id.clone(),
                    reason: format!("step {}: {reason}", step.index),
                })?;
            rows.push(row);
            targets.push(target);
        }
    }
    if rows.is_empty() {
        return Err(BcError::NoData(
            "the selected episodes hold no step with a commanded action".into(),
        ));
    }
    let normalization = Normalization::fit(&rows, features.len());
    let x: Vec<f32> = rows.iter().flat_map(|r| normalization.apply(r)).collect();
    let targets = if action.is_discrete() {
        Targets::Classes {
            classes: action.outputs(),
            labels: targets
                .iter()
                .map(|t| match t {
                    Target::Class(k) => *k,
                    Target::Continuous(_) => 0,
                })
                .collect(),
        }
    } else {
        Targets::Continuous {
            outputs: action.outputs(),
            values: targets
                .into_iter()
                .flat_map(|t| match t {
                    Target::Continuous(v) => v,
                    Target::Class(_) => Vec::new(),
                })
                .collect(),
        }
    };
    let data = TrainingData {
        inputs: features.len(),
        x,
        targets,
    };
    progress(TrainProgress::Samples {
        episodes: training.len(),
        samples: data.len(),
    });

    let architecture = Architecture {
        inputs: features.len(),
        hidden: options.hidden.clone(),
        outputs: action.outputs(),
        activation: RELU.into(),
    };
    let model = Mlp::new(&architecture, options.seed)?;
    let loss = fit(
        &model,
        &data,
        &FitOptions {
            epochs: options.epochs,
            batch_size: options.batch_size,
            learning_rate: options.learning_rate,
            seed: options.seed,
        },
        progress,
    )?;
    if transforms.is_empty() && !options.augment.is_empty() {
        warnings.push("no augmentation applied".into());
    }
    let meta = PolicyMeta {
        format: POLICY_FORMAT.into(),
        version: POLICY_VERSION,
        task_id: first.meta.task_id.clone(),
        embodiment: first.meta.embodiment.clone(),
        env_config,
        control_rate_hz: first.meta.control_rate_hz,
        features,
        normalization,
        action,
        architecture,
        training: TrainingSummary {
            dataset: dataset.to_owned(),
            selection: selection.clone(),
            episodes: episodes.iter().map(|e| e.meta.episode_id.clone()).collect(),
            augment: transforms.iter().map(Transform::name).collect(),
            augmented_copies: if transforms.is_empty() {
                0
            } else {
                options.copies
            },
            augment_mode: options.mode,
            steps: episodes.iter().map(|e| e.steps.len()).sum(),
            samples: data.len(),
            epochs: options.epochs,
            batch_size: options.batch_size,
            learning_rate: options.learning_rate,
            seed: options.seed,
            loss,
            seconds: started.elapsed().as_secs_f64(),
            software_version: corral_wire::SOFTWARE_VERSION.into(),
            warnings,
        },
    };
    Policy::new(meta, model)
}

/// The environment every episode ran in: one task on one embodiment (else an error naming the
/// first episode that differs), with the first episode's options (a warning when others
/// differ).
fn common_env(episodes: &[EpisodeRecord]) -> Result<(EnvConfig, Vec<String>), BcError> {
    let config_of = |e: &EpisodeRecord| -> Result<EnvConfig, BcError> {
        if e.meta.env_config.trim().is_empty() {
            Ok(EnvConfig::on(&e.meta.task_id, &e.meta.embodiment))
        } else {
            EnvConfig::from_json(&e.meta.env_config).map_err(|err| BcError::Inconsistent {
                episode_id: e.meta.episode_id.clone(),
                reason: format!("its env_config does not parse: {err}"),
            })
        }
    };
    let mut warnings = Vec::new();
    let Some(first) = episodes.first() else {
        return Err(BcError::NoData("no episode selected".into()));
    };
    let mut config = config_of(first)?;
    if config.embodiment.is_empty() {
        config.embodiment.clone_from(&first.meta.embodiment);
    }
    let mut differing = 0usize;
    for e in &episodes[1..] {
        if e.meta.task_id != first.meta.task_id || e.meta.embodiment != first.meta.embodiment {
            return Err(BcError::Inconsistent {
                episode_id: e.meta.episode_id.clone(),
                reason: format!(
                    "task {} on {}, where {} is {} on {}: a policy learns one task on one robot \
                     (narrow the selection with --filter task=… --filter embodiment=…)",
                    e.meta.task_id,
                    e.meta.embodiment,
                    first.meta.episode_id,
                    first.meta.task_id,
                    first.meta.embodiment
                ),
            });
        }
        if config_of(e)?.options != config.options {
            differing += 1;
        }
    }
    if differing > 0 {
        warnings.push(format!(
            "{differing} episodes ran with other environment options than {}; evaluation uses \
             {}'s",
            first.meta.episode_id, first.meta.episode_id
        ));
    }
    Ok((config, warnings))
}

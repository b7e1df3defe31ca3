//! A trained policy and its file: a directory holding `policy.json` (what the policy is for and
//! how it reads the state: task, embodiment, environment config, state layout, normalisation,
//! action layout, architecture, how it was trained) and `weights.safetensors` (the network).

use std::path::{Path, PathBuf};

use corral_sim::{EnvConfig, Observed};
use corral_wire::teleop_to_worker::ActionPayload;
use serde::{Deserialize, Serialize};

use crate::BcError;
use crate::action::ActionLayout;
use crate::features::{FeatureLayout, Normalization};
use crate::model::{Architecture, Mlp};
use crate::select::{Selection, TagFilter};

/// Value of `format` in `policy.json`.
pub const POLICY_FORMAT: &str = "corral-bc-policy";
/// Version of the policy format this crate writes and reads.
pub const POLICY_VERSION: u32 = 1;
/// The metadata file in a policy directory.
pub const META_FILE: &str = "policy.json";
/// The weights file in a policy directory.
pub const WEIGHTS_FILE: &str = "weights.safetensors";

/// How a policy was trained: enough to reproduce it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingSummary {
    /// The dataset directory, as given.
    pub dataset: String,
    /// The filters and inclusion flags.
    pub selection: Selection,
    /// Episodes trained on (before augmentation), in commit order.
    pub episodes: Vec<String>,
    /// Augmentation transforms applied to every episode's extra copies, e.g. `obs-noise:0.01`.
    pub augment: Vec<String>,
    /// Augmented copies made of each episode (0 without augmentation).
    pub augmented_copies: usize,
    /// Whether the copies joined the originals or replaced them.
    pub augment_mode: crate::train::AugmentMode,
    /// Steps of the training episodes (before augmentation).
    pub steps: usize,
    /// Samples (state, action) in the training set, augmented copies included.
    pub samples: usize,
    /// Passes over the training set.
    pub epochs: usize,
    /// Samples per gradient step.
    pub batch_size: usize,
    /// Peak learning rate (AdamW, cosine decay to 0 over the epochs).
    pub learning_rate: f64,
    /// Seed of initialisation, minibatch order and augmentation.
    pub seed: u64,
    /// Mean training loss of each epoch (MSE on `[-1, 1]`-scaled actions, or cross-entropy).
    pub loss: Vec<f64>,
    /// Wall-clock training time, seconds.
    pub seconds: f64,
    /// corral version that trained it.
    pub software_version: String,
    /// Things a user should know (e.g. episodes recorded with different environment options).
    pub warnings: Vec<String>,
}

impl TrainingSummary {
    /// The loss of the last epoch.
    pub fn final_loss(&self) -> Option<f64> {
        self.loss.last().copied()
    }

    /// The filters as given on the command line.
    pub fn filters(&self) -> &[TagFilter] {
        &self.selection.filters
    }
}

/// Everything in `policy.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyMeta {
    /// Always [`POLICY_FORMAT`].
    pub format: String,
    /// [`POLICY_VERSION`] when written.
    pub version: u32,
    /// Task id of the training episodes.
    pub task_id: String,
    /// Embodiment of the training episodes.
    pub embodiment: String,
    /// The environment the training episodes ran in (task, robot, randomisation, cameras):
    /// what `corral bc eval` rolls out in.
    pub env_config: EnvConfig,
    /// Control rate of the training episodes, Hz.
    pub control_rate_hz: f64,
    /// Which state values the network sees.
    pub features: FeatureLayout,
    /// Dataset statistics the state is normalised with.
    pub normalization: Normalization,
    /// How the network's outputs become actions.
    pub action: ActionLayout,
    /// The network's shape.
    pub architecture: Architecture,
    /// How it was trained.
    pub training: TrainingSummary,
}

impl PolicyMeta {
    /// Checks that the parts agree with each other.
    pub fn check(&self) -> Result<(), String> {
        if self.format != POLICY_FORMAT {
            return Err(format!(
                "format {:?} (expected {POLICY_FORMAT:?})",
                self.format
            ));
        }
        if self.version != POLICY_VERSION {
            return Err(format!(
                "format version {} (this corral reads version {POLICY_VERSION})",
                self.version
            ));
        }
        self.architecture.check()?;
        let inputs = self.features.len();
        if self.architecture.inputs != inputs {
            return Err(format!(
                "the network takes {} inputs but the state layout has {inputs}",
                self.architecture.inputs
            ));
        }
        self.normalization.check(inputs)?;
        let layout = ActionLayout::new(&self.action.space)?;
        if layout != self.action {
            return Err(format!(
                "action layout predicts dimensions {:?}, but the space's free dimensions are {:?}",
                self.action.free, layout.free
            ));
        }
        if self.architecture.outputs != layout.outputs() {
            return Err(format!(
                "the network has {} outputs but the action layout needs {}",
                self.architecture.outputs,
                layout.outputs()
            ));
        }
        self.env_config
            .options
            .validate()
            .map_err(|e| e.to_string())?;
        Ok(())
    }
}

/// A trained policy: metadata and network.
#[derive(Debug)]
pub struct Policy {
    meta: PolicyMeta,
    model: Mlp,
}

impl Policy {
    /// A policy from its parts (checked).
    pub fn new(meta: PolicyMeta, model: Mlp) -> Result<Self, BcError> {
        meta.check().map_err(BcError::InvalidOption)?;
        if model.architecture() != &meta.architecture {
            return Err(BcError::InvalidOption(
                "the network's architecture differs from the metadata's".into(),
            ));
        }
        Ok(Policy { meta, model })
    }

    /// Its metadata.
    pub fn meta(&self) -> &PolicyMeta {
        &self.meta
    }

    /// Its network.
    pub fn model(&self) -> &Mlp {
        &self.model
    }

    /// The action for what the simulator observes now.
    pub fn act(&self, observed: &Observed) -> Result<ActionPayload, BcError> {
        Ok(self
            .act_batch(std::slice::from_ref(observed))?
            .pop()
            .unwrap_or(ActionPayload::Discrete(0)))
    }

    /// The actions for several observations at once (one network call).
    pub fn act_batch(&self, observed: &[Observed]) -> Result<Vec<ActionPayload>, BcError> {
        let mut inputs = Vec::with_capacity(observed.len() * self.meta.features.len());
        for o in observed {
            let row = self
                .meta
                .features
                .extract_observed(o)
                .map_err(|reason| BcError::InvalidOption(format!("observation: {reason}")))?;
            inputs.extend(self.meta.normalization.apply(&row));
        }
        let outputs = self.model.predict(inputs, observed.len())?;
        Ok(outputs.iter().map(|o| self.meta.action.decode(o)).collect())
    }

    /// Writes the policy directory `dir` (created if needed; its two files are replaced
    /// atomically, each through a temporary file and a rename).
    pub fn save(&self, dir: &Path) -> Result<(), BcError> {
        if dir.is_file() {
            return Err(BcError::InvalidOption(format!(
                "{} is a file; a policy is a directory ({META_FILE} + {WEIGHTS_FILE})",
                dir.display()
            )));
        }
        std::fs::create_dir_all(dir).map_err(|e| BcError::io(dir, e))?;
        let weights = dir.join(WEIGHTS_FILE);
        let tmp = dir.join(format!(".{WEIGHTS_FILE}.tmp"));
        self.model.save(&tmp)?;
        std::fs::rename(&tmp, &weights).map_err(|e| BcError::io(&weights, e))?;
        let json = serde_json::to_string_pretty(&self.meta)
            .map_err(|e| BcError::InvalidOption(format!("policy metadata: {e}")))?;
        let meta = dir.join(META_FILE);
        let tmp = dir.join(format!(".{META_FILE}.tmp"));
        std::fs::write(&tmp, json + "\n").map_err(|e| BcError::io(&tmp, e))?;
        std::fs::rename(&tmp, &meta).map_err(|e| BcError::io(&meta, e))?;
        Ok(())
    }

    /// Reads a policy directory written by [`Policy::save`]; every error names the file and
    /// what is wrong with it.
    pub fn load(dir: &Path) -> Result<Self, BcError> {
        let meta_path = dir.join(META_FILE);
        match std::fs::metadata(dir) {
            Err(e) => return Err(BcError::io(dir, e)),
            Ok(m) if !m.is_dir() => {
                return Err(BcError::bad_policy(
                    dir,
                    format!(
                        "it is a file; a policy is a directory holding {META_FILE} and {WEIGHTS_FILE}"
                    ),
                ));
            }
            Ok(_) => {}
        }
        let text = match std::fs::read_to_string(&meta_path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(BcError::bad_policy(dir, format!("it has no {META_FILE}")));
            }
            Err(e) => return Err(BcError::io(&meta_path, e)),
        };
        let meta: PolicyMeta = serde_json::from_str(&text)
            .map_err(|e| BcError::bad_policy(&meta_path, format!("metadata: {e}")))?;
        meta.check()
            .map_err(|reason| BcError::bad_policy(&meta_path, reason))?;
        let weights: PathBuf = dir.join(WEIGHTS_FILE);
        if !weights.exists() {
            return Err(BcError::bad_policy(
                dir,
                format!("it has no {WEIGHTS_FILE}"),
            ));
        }
        let model = Mlp::load(&meta.architecture, &weights)?;
        Ok(Policy { meta, model })
    }
}

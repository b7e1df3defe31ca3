//! Behaviour cloning on corral datasets: which operators' data is worth training on, and does
//! augmentation help?
//!
//! [`train`] fits a multilayer perceptron (candle, on the CPU) from the low-dimensional state of
//! each step ([`features`]: joint positions and velocities, end-effector pose, gripper, task
//! object poses — normalised with the training data's statistics) to the action the operator
//! commanded, in the episode's own action space ([`action`]: regression for continuous spaces,
//! a classifier for discrete ones). What it trains on is a [`Selection`]: by default the
//! successful, non-quarantined, original (not augmented) episodes, narrowed by tag filters
//! (`operator=…`, `proficiency=…`). A [`Policy`] is saved as a directory of `policy.json` (task,
//! embodiment, environment config, state layout, normalisation, action layout, architecture,
//! training summary) and `weights.safetensors`.
//!
//! [`evaluate`] rolls a policy out in the simulator over N seeds and reports the success rate
//! with a Wilson 95 % interval. [`compare`] runs the whole exercise: datasets from scripted
//! operators of each style and proficiency, one policy per group with and without each
//! augmentation and one per operator on its own data, the rank correlation between the audit's
//! operator quality score and those policies' success ([`rank`]), tables and a bar chart.
//!
//! ```no_run
//! use corral_bc::{EvalOptions, Selection, TrainOptions, evaluate, train};
//!
//! let selection = Selection {
//!     filters: vec!["proficiency=better".parse()?],
//!     ..Selection::default()
//! };
//! let (policy, picked) = train(
//!     std::path::Path::new("data"),
//!     &selection,
//!     &TrainOptions::default(),
//!     &mut |_| {},
//! )?;
//! println!("{picked}");
//! policy.save(std::path::Path::new("policy.bc"))?;
//! let report = evaluate(&policy, &EvalOptions::default())?;
//! println!("{report}");
//! # Ok::<(), corral_bc::BcError>(())
//! ```
//!
//! Architecture invariant: no network, no async; the simulator is driven step by step and the
//! dataset read and written through `corral-dataset`.

pub mod action;
pub mod compare;
mod error;
pub mod eval;
pub mod features;
pub mod model;
pub mod policy;
pub mod rank;
mod rng;
pub mod select;
pub mod train;

pub use compare::{CompareOptions, CompareReport, Preset, compare};
pub use error::BcError;
pub use eval::{EvalOptions, EvalReport, evaluate};
pub use policy::{Policy, PolicyMeta};
pub use select::{Selection, SelectionReport, TagFilter};
pub use train::{AugmentMode, TrainOptions, TrainProgress, train, train_episodes};

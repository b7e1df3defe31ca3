//! `corral dataset augment`: seeded, parameterised copies of episodes for training (observation
//! noise, action perturbation, temporal subsampling, image noise and crops), written as a new
//! dataset in which every copy says where it came from.
//!
//! A [`Transform`] is written as a specification `NAME:VALUE` (`obs-noise:0.01`,
//! `action-noise:0.05`, `subsample:2`, `image-noise:4`, `crop:0.1`). [`augment_episode`] applies
//! a list of them, in order, to one episode; the result is a pure function of the episode, the
//! transforms and the seed, bit for bit on every platform (the noise comes from
//! [`corral_wire::rng`], SplitMix64 with normals on libm, not from the C library).
//! [`augment_dataset`] reads a dataset and writes a new one with the originals and `copies`
//! augmented copies of each episode.
//!
//! An augmented episode is never mistaken for a collected one:
//!
//! * its id is the source id, [`ID_MARKER`] (`~`), the transforms and the seed:
//!   `s1-e000~obs-noise:0.01+subsample:2~s7`; collected ids never contain `~`;
//! * its `source` tag (`docs/dataset-format.md` §10) names the source dataset, episode and content
//!   hash, the transforms and the seed ([`Provenance`]);
//! * [`is_augmented`] recognises it by either, and the audit leaves it out of every figure
//!   (it was not collected by anyone).
//!
//! ```
//! use corral_dataset::augment::{Transform, augmented_id};
//!
//! let t = Transform::parse("subsample:2")?;
//! assert_eq!(t, Transform::TemporalSubsample { every: 2 });
//! assert_eq!(Transform::parse(&t.name())?, t);
//! assert_eq!(augmented_id("s1-e000", &[t], 7), "s1-e000~subsample:2~s7");
//! assert!(Transform::parse("subsample:1").is_err());
//! # Ok::<(), corral_dataset::DatasetError>(())
//! ```

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use corral_wire::record::{ActionKind, ActionSpace, CameraImage, ImageEncoding, Pose, Unclippable};
use corral_wire::rng::SplitMix64;
use corral_wire::teleop_to_worker::ActionPayload;
use corral_wire::worker_to_archiver::EpisodeRecord;
use serde::Serialize;

use crate::DatasetError;
use crate::hash::content_hash;
use crate::layout::{png_to_raw_rgb8, raw_rgb8_to_png};
use crate::merge::{Progress, copy_episode, prepare_output};
use crate::reader::{DatasetReader, EpisodeEntry};
use crate::validate::{GateConfig, check_episode};
use crate::writer::{CommitOutcome, CommitTags, DatasetWriter, Validation, WriterOptions};

/// Separates the source id, the transforms and the seed in an augmented episode's id. Ids of
/// collected episodes (`<session>-e<index>`, merged `…-m<hash>`) never contain it.
pub const ID_MARKER: char = '~';

/// The accepted specifications, for error messages and `--help`.
pub const SPEC_FORMS: &str =
    "obs-noise:STD, action-noise:STD, subsample:K (K >= 2), image-noise:STD, crop:FRACTION";

/// One augmentation. Applied by [`augment_episode`]; every random draw comes from a stream
/// seeded by (source episode id, seed, position of the transform in the list, its spec).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Transform {
    /// Gaussian noise of standard deviation `std` (in each quantity's own unit: rad, rad/s, m,
    /// N) added to the low-dimensional observations of every step: joint positions and
    /// velocities, the end-effector position, gripper width and force (kept `>= 0`), object
    /// positions; orientations are turned by a random rotation whose axis-angle components are
    /// `N(0, std²)` rad. Actions, rewards, times and images are unchanged.
    ObservationNoise {
        /// Standard deviation, per unit.
        std: f64,
    },
    /// Gaussian noise of standard deviation `std` added to every continuous component of the
    /// commanded action (`action_commanded`), clipped to the episode's `action_space` bounds
    /// (gripper commands also to `[0, 1]`). The perturbed action replaces the commanded one;
    /// where the executed action is in the same coordinates (joint efforts, joint positions,
    /// gripper) the same noise is added to it and clipped the same way, so both stay one
    /// action. For end-effector deltas the executed joint targets (from inverse kinematics)
    /// are left as recorded; discrete choices and steps before the first action are unchanged.
    ActionPerturbation {
        /// Standard deviation, in the action's units.
        std: f64,
    },
    /// Keeps steps `0, k, 2k, …` verbatim (their times, rewards and success flags included) and
    /// divides `control_rate_hz` by `k`, so the data is visibly at `1/k` of the rate; the
    /// episode's outcome is unchanged. An episode shorter than `k` keeps its first step.
    TemporalSubsample {
        /// `k`, at least 2.
        every: u32,
    },
    /// Gaussian noise of standard deviation `std` (intensity levels, 0–255) added to every
    /// channel of every pixel of the RGB camera frames, rounded and clamped; frames keep their
    /// encoding (PNG frames are decoded and encoded again). Depth frames are unchanged.
    ImageNoise {
        /// Standard deviation, intensity levels.
        std: f64,
    },
    /// Per RGB frame, a window of `(1 − fraction)` of the width and height (at least one pixel)
    /// at a uniformly random position, resized back to the frame's size (bilinear). Depth
    /// frames are unchanged.
    ImageCrop {
        /// Part of each dimension cut away, in `[0, 1)`.
        fraction: f64,
    },
}

impl Transform {
    /// Parses a specification `NAME:VALUE`: `obs-noise:STD`, `action-noise:STD`,
    /// `subsample:K`, `image-noise:STD`, `crop:FRACTION`. Standard deviations are finite and
    /// `>= 0`, `K >= 2`, `FRACTION` in `[0, 1)`; the error says what is accepted.
    pub fn parse(spec: &str) -> Result<Transform, DatasetError> {
        let bad = |reason: String| DatasetError::Augmentation {
            spec: spec.to_owned(),
            reason,
        };
        let Some((name, value)) = spec.trim().split_once(':') else {
            return Err(bad(format!("expected NAME:VALUE, one of {SPEC_FORMS}")));
        };
        let value = value.trim();
        let number = |what: &str| -> Result<f64, DatasetError> {
            value
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v >= 0.0)
                .ok_or_else(|| {
                    bad(format!(
                        "{what} must be a finite number >= 0, not {value:?}"
                    ))
                })
        };
        match name.trim() {
            "obs-noise" => Ok(Transform::ObservationNoise {
                std: number("the standard deviation")?,
            }),
            "action-noise" => Ok(Transform::ActionPerturbation {
                std: number("the standard deviation")?,
            }),
            "image-noise" => Ok(Transform::ImageNoise {
                std: number("the standard deviation")?,
            }),
            "crop" => {
                let fraction = number("the crop fraction")?;
                if fraction >= 1.0 {
                    return Err(bad(format!(
                        "the crop fraction must be below 1, not {value:?}"
                    )));
                }
                Ok(Transform::ImageCrop { fraction })
            }
            "subsample" => match value.parse::<u32>() {
                Ok(every) if every >= 2 => Ok(Transform::TemporalSubsample { every }),
                _ => Err(bad(format!(
                    "the subsampling factor must be a whole number >= 2, not {value:?}"
                ))),
            },
            other => Err(bad(format!(
                "unknown transform {other:?}; expected one of {SPEC_FORMS}"
            ))),
        }
    }

    /// The canonical specification, which [`Transform::parse`] reads back to the same transform
    /// (floats in Rust's shortest round-trip form: `obs-noise:0.01`, `image-noise:4.0`).
    pub fn name(&self) -> String {
        match *self {
            Transform::ObservationNoise { std } => format!("obs-noise:{std:?}"),
            Transform::ActionPerturbation { std } => format!("action-noise:{std:?}"),
            Transform::TemporalSubsample { every } => format!("subsample:{every}"),
            Transform::ImageNoise { std } => format!("image-noise:{std:?}"),
            Transform::ImageCrop { fraction } => format!("crop:{fraction:?}"),
        }
    }
}

impl fmt::Display for Transform {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

impl FromStr for Transform {
    type Err = DatasetError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Transform::parse(s)
    }
}

/// The specifications of a list of transforms joined by `+`, as in ids and tags:
/// `obs-noise:0.01+subsample:2`.
pub fn spec_of(transforms: &[Transform]) -> String {
    transforms
        .iter()
        .map(Transform::name)
        .collect::<Vec<_>>()
        .join("+")
}

/// The id of the copy of `source_id` made with `transforms` and `seed`:
/// `<source_id>~<spec>~s<seed>`.
pub fn augmented_id(source_id: &str, transforms: &[Transform], seed: u64) -> String {
    format!(
        "{source_id}{ID_MARKER}{}{ID_MARKER}s{seed}",
        spec_of(transforms)
    )
}

/// Where an augmented episode came from: the content of its `source` tag.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Provenance {
    /// The dataset the source episode was read from, as given to `augment`.
    pub dataset: String,
    /// The source episode's id.
    pub episode_id: String,
    /// The source episode's content hash.
    pub content_hash: String,
    /// The transforms, `+`-joined canonical specifications ([`spec_of`]).
    pub augmentation: String,
    /// The seed of this copy.
    pub seed: u64,
}

impl Provenance {
    /// The `source` tag: JSON `{"dataset", "episode_id", "content_hash"}` as merge writes it,
    /// plus `"augmentation"` and `"augmentation_seed"` (a decimal string, as u64 tags are).
    pub fn to_tag(&self) -> String {
        serde_json::json!({
            "dataset": self.dataset,
            "episode_id": self.episode_id,
            "content_hash": self.content_hash,
            "augmentation": self.augmentation,
            "augmentation_seed": self.seed.to_string(),
        })
        .to_string()
    }

    /// Reads a `source` tag; `None` if it is not JSON or does not describe an augmentation
    /// (a merge rename's tag has no `augmentation` key).
    pub fn from_tag(tag: &str) -> Option<Provenance> {
        let v: serde_json::Value = serde_json::from_str(tag).ok()?;
        let text = |k: &str| {
            v.get(k)
                .and_then(serde_json::Value::as_str)
                .map(str::to_owned)
        };
        Some(Provenance {
            augmentation: text("augmentation")?,
            seed: text("augmentation_seed")?.parse().ok()?,
            dataset: text("dataset").unwrap_or_default(),
            episode_id: text("episode_id").unwrap_or_default(),
            content_hash: text("content_hash").unwrap_or_default(),
        })
    }
}

/// Whether an episode id is that of a derived (augmented) episode: it contains [`ID_MARKER`].
pub fn is_derived_id(episode_id: &str) -> bool {
    episode_id.contains(ID_MARKER)
}

/// Whether a dataset's episode was made by augmentation: its `source` tag is a [`Provenance`],
/// or its id is derived (which survives a merge that renamed it and replaced the tag).
pub fn is_augmented(entry: &EpisodeEntry<'_>) -> bool {
    entry.source.and_then(Provenance::from_tag).is_some() || is_derived_id(&entry.meta.episode_id)
}

/// One augmented copy of `episode`: `transforms` applied in order, under the id
/// [`augmented_id`]`(source, transforms, seed)` (every step renumbered and relabelled).
/// Deterministic: the same episode, transforms and seed give the same record, bit for bit.
///
/// The tags that mark the copy as augmented are not part of an [`EpisodeRecord`]: they are
/// written with it by [`augment_dataset`] (the `source` tag, [`Provenance::to_tag`]); in memory,
/// [`is_derived_id`] tells a copy from an original. Fails on an empty transform list and on a
/// camera frame that does not decode; never on empty episodes, episodes without images or a
/// subsampling factor larger than the episode.
pub fn augment_episode(
    episode: &EpisodeRecord,
    transforms: &[Transform],
    seed: u64,
) -> Result<EpisodeRecord, DatasetError> {
    if transforms.is_empty() {
        return Err(DatasetError::Augmentation {
            spec: String::new(),
            reason: "no transform given: a copy under another id would add nothing".into(),
        });
    }
    let source_id = episode.meta.episode_id.as_str();
    let mut out = episode.clone();
    for (position, transform) in transforms.iter().enumerate() {
        let mut rng = stream(source_id, seed, position, transform);
        apply(&mut out, *transform, &mut rng).map_err(|reason| DatasetError::Augmentation {
            spec: transform.name(),
            reason: format!("episode {source_id}: {reason}"),
        })?;
    }
    let id = augmented_id(source_id, transforms, seed);
    for (i, step) in out.steps.iter_mut().enumerate() {
        step.episode_id.clone_from(&id);
        // Fewer steps than the source, whose indexes were u32.
        step.index = u32::try_from(i).unwrap_or(u32::MAX);
    }
    out.meta.episode_id = id;
    Ok(out)
}

/// Applies one transform in place; the error names the step and camera.
fn apply(
    episode: &mut EpisodeRecord,
    transform: Transform,
    rng: &mut SplitMix64,
) -> Result<(), String> {
    match transform {
        Transform::ObservationNoise { std } => {
            for step in &mut episode.steps {
                let state = &mut step.state;
                for v in state
                    .joint_positions
                    .iter_mut()
                    .chain(state.joint_velocities.iter_mut())
                {
                    *v += std * rng.normal();
                }
                if let Some(pose) = &mut state.ee_pose {
                    perturb_pose(pose, std, rng);
                }
                if let Some(g) = &mut step.gripper {
                    g.width_m = noisy_non_negative(g.width_m, std, rng);
                    g.force_n = noisy_non_negative(g.force_n, std, rng);
                }
                for object in &mut step.objects {
                    perturb_pose(&mut object.pose, std, rng);
                }
            }
        }
        Transform::ActionPerturbation { std } => {
            let space = episode.meta.action_space.clone();
            for step in &mut episode.steps {
                let Some(action) = &mut step.action_commanded else {
                    continue;
                };
                let Some(noise) = perturb_action(action, &space, std, rng) else {
                    continue;
                };
                if executed_in_space_coordinates(space.kind)
                    && step.action_executed.len() == noise.len()
                {
                    // In the space's own coordinates: the same values, the same clip.
                    let noisy: Vec<f64> = (step.action_executed.iter().zip(&noise))
                        .map(|(v, n)| v + n)
                        .collect();
                    let bounds = clip_space(&space, space.kind, noisy.len(), false);
                    let noisy = ActionPayload::from_values(space.kind, &noisy);
                    step.action_executed = bounds.clip(&noisy, Unclippable::Keep).action.values();
                }
            }
        }
        Transform::TemporalSubsample { every } => {
            let k = usize::try_from(every.max(1)).unwrap_or(usize::MAX);
            let steps = std::mem::take(&mut episode.steps);
            episode.steps = steps.into_iter().step_by(k).collect();
            episode.meta.length = u32::try_from(episode.steps.len()).unwrap_or(u32::MAX);
            episode.meta.control_rate_hz /= f64::from(every.max(1));
        }
        Transform::ImageNoise { std } => {
            for_each_rgb_frame(episode, |raw, _, _| {
                for b in raw.iter_mut() {
                    *b = to_level(f64::from(*b) + std * rng.normal());
                }
                Ok(())
            })?;
        }
        Transform::ImageCrop { fraction } => {
            for_each_rgb_frame(episode, |raw, width, height| {
                let (w, h) = (width as usize, height as usize);
                let cw = window(w, fraction);
                let ch = window(h, fraction);
                let x0 = rng.below(w - cw + 1);
                let y0 = rng.below(h - ch + 1);
                *raw = crop_resize(raw, w, h, (x0, y0, cw, ch));
                Ok(())
            })?;
        }
    }
    Ok(())
}

/// Whether the executed action is in the action space's own coordinates (as the gate defines
/// it in `validate.rs`).
fn executed_in_space_coordinates(kind: ActionKind) -> bool {
    matches!(
        kind,
        ActionKind::JointEfforts | ActionKind::JointPositions | ActionKind::Gripper
    )
}

/// The space a perturbed `kind` payload of `dims` values is clipped against (by the one rule,
/// [`ActionSpace::clip`]): dimension `d` keeps the episode space's bounds where it has sound ones
/// and is unbounded where it has none (a payload that does not fit its space is still
/// perturbed, and clipped where bounds exist; the gate reports the misfit); with
/// `gripper_in_unit`, a gripper command is also kept in `[0, 1]`.
fn clip_space(
    space: &ActionSpace,
    kind: ActionKind,
    dims: usize,
    gripper_in_unit: bool,
) -> ActionSpace {
    let gripper_dim = match kind {
        ActionKind::Gripper => Some(0),
        ActionKind::EndEffectorDelta => Some(6),
        _ => None,
    };
    let (mut low, mut high) = (Vec::with_capacity(dims), Vec::with_capacity(dims));
    for d in 0..dims {
        let (mut lo, mut hi) = match (space.low.get(d), space.high.get(d)) {
            (Some(&lo), Some(&hi)) if lo <= hi => (lo, hi),
            _ => (f64::NEG_INFINITY, f64::INFINITY),
        };
        if gripper_in_unit && gripper_dim == Some(d) {
            (lo, hi) = (lo.max(0.0), hi.min(1.0));
            if lo > hi {
                (lo, hi) = (0.0, 1.0);
            }
        }
        low.push(lo);
        high.push(hi);
    }
    ActionSpace {
        kind,
        low,
        high,
        names: Vec::new(),
    }
}

/// Adds noise to the continuous components of `action` (in `ActionPayload::values` order) and
/// clips the result ([`clip_space`]; the values are finite, so keeping unclippable ones changes
/// nothing); returns the noise drawn, `None` for a discrete choice.
fn perturb_action(
    action: &mut ActionPayload,
    space: &ActionSpace,
    std: f64,
    rng: &mut SplitMix64,
) -> Option<Vec<f64>> {
    if let ActionPayload::Discrete(_) = action {
        return None;
    }
    let mut values = action.values();
    let noise: Vec<f64> = values.iter().map(|_| std * rng.normal()).collect();
    for (v, n) in values.iter_mut().zip(&noise) {
        *v += n;
    }
    let noisy = ActionPayload::from_values(action.kind(), &values);
    let bounds = clip_space(space, action.kind(), values.len(), true);
    *action = bounds.clip(&noisy, Unclippable::Keep).action;
    Some(noise)
}

/// `v + N(0, std²)`, kept `>= 0` when `v` was.
fn noisy_non_negative(v: f64, std: f64, rng: &mut SplitMix64) -> f64 {
    let noisy = v + std * rng.normal();
    if v >= 0.0 { noisy.max(0.0) } else { noisy }
}

/// Position noise per axis; the orientation turned by a rotation vector with `N(0, std²)`
/// components (left-multiplied, i.e. about the base frame's axes) and normalised again. A zero
/// or non-finite quaternion is left as it is.
fn perturb_pose(pose: &mut Pose, std: f64, rng: &mut SplitMix64) {
    for p in &mut pose.position {
        *p += std * rng.normal();
    }
    let r = [std * rng.normal(), std * rng.normal(), std * rng.normal()];
    let q = pose.orientation;
    let norm = libm::sqrt(q.iter().map(|v| v * v).sum::<f64>());
    if !(norm.is_finite() && norm > 0.0) {
        return;
    }
    let angle = libm::sqrt(r.iter().map(|v| v * v).sum::<f64>());
    let (s, w) = if angle > 0.0 {
        (libm::sin(angle / 2.0) / angle, libm::cos(angle / 2.0))
    } else {
        (0.5, 1.0)
    };
    let (dx, dy, dz, dw) = (r[0] * s, r[1] * s, r[2] * s, w);
    let [x, y, z, qw] = q.map(|v| v / norm);
    // d ⊗ q, Hamilton product, quaternions as [x, y, z, w].
    let out = [
        dw * x + dx * qw + dy * z - dz * y,
        dw * y - dx * z + dy * qw + dz * x,
        dw * z + dx * y - dy * x + dz * qw,
        dw * qw - dx * x - dy * y - dz * z,
    ];
    let n = libm::sqrt(out.iter().map(|v| v * v).sum::<f64>());
    if n.is_finite() && n > 0.0 {
        pose.orientation = out.map(|v| v / n);
    }
}

/// An intensity level: rounded to the nearest integer and clamped to `0..=255`.
fn to_level(v: f64) -> u8 {
    // Rounded and clamped to the u8 range first, so the cast is exact.
    libm::round(v).clamp(0.0, 255.0) as u8
}

/// Size of a crop window: `(1 − fraction)` of `size`, rounded, between 1 and `size`.
fn window(size: usize, fraction: f64) -> usize {
    // Frame sizes are u32, far below 2^53; the value is clamped before the cast.
    libm::round(size as f64 * (1.0 - fraction)).clamp(1.0, size.max(1) as f64) as usize
}

/// Bilinear resize of the window `(x0, y0, cw, ch)` of a `w × h` RGB8 frame back to `w × h`,
/// sampling at pixel centres.
fn crop_resize(
    raw: &[u8],
    w: usize,
    h: usize,
    (x0, y0, cw, ch): (usize, usize, usize, usize),
) -> Vec<u8> {
    let mut out = vec![0u8; w * h * 3];
    // Source coordinate of output pixel `i` of `n` in a window of `m` pixels starting at
    // `start`: lower sample, upper sample, weight of the upper one. Sizes are u32, exact in f64.
    let sample = |i: usize, n: usize, m: usize, start: usize| -> (usize, usize, f64) {
        let c = ((i as f64 + 0.5) * m as f64 / n as f64 - 0.5).clamp(0.0, (m - 1) as f64);
        let lo = c.floor() as usize;
        let hi = (lo + 1).min(m - 1);
        (start + lo, start + hi, c - lo as f64)
    };
    let xs: Vec<(usize, usize, f64)> = (0..w).map(|x| sample(x, w, cw, x0)).collect();
    for y in 0..h {
        let (ya, yb, fy) = sample(y, h, ch, y0);
        for (x, &(xa, xb, fx)) in xs.iter().enumerate() {
            for c in 0..3 {
                let px = |xx: usize, yy: usize| f64::from(raw[(yy * w + xx) * 3 + c]);
                let top = px(xa, ya) * (1.0 - fx) + px(xb, ya) * fx;
                let bottom = px(xa, yb) * (1.0 - fx) + px(xb, yb) * fx;
                out[(y * w + x) * 3 + c] = to_level(top * (1.0 - fy) + bottom * fy);
            }
        }
    }
    out
}

/// Calls `f(raw RGB8 bytes, width, height)` on every RGB frame of the episode (raw or PNG), in
/// step then camera order, and stores the result in the frame's own encoding. Depth frames and
/// zero-sized frames are skipped.
fn for_each_rgb_frame(
    episode: &mut EpisodeRecord,
    mut f: impl FnMut(&mut Vec<u8>, u32, u32) -> Result<(), String>,
) -> Result<(), String> {
    for (i, step) in episode.steps.iter_mut().enumerate() {
        for image in &mut step.images {
            let CameraImage {
                camera,
                width,
                height,
                encoding,
                data,
            } = image;
            let (w, h) = (*width, *height);
            if w == 0 || h == 0 {
                continue;
            }
            let at = |reason: String| format!("steps[{i}] camera {camera:?}: {reason}");
            match encoding {
                ImageEncoding::PngDepthMm16 => {}
                ImageEncoding::RawRgb8 => {
                    let expected = u64::from(w) * u64::from(h) * 3;
                    if data.len() as u64 != expected {
                        return Err(at(format!(
                            "raw RGB8 {w}x{h} frame has {} bytes, expected {expected}",
                            data.len()
                        )));
                    }
                    f(data, w, h).map_err(at)?;
                }
                ImageEncoding::PngRgb8 => {
                    let mut raw = png_to_raw_rgb8(w, h, data).map_err(at)?;
                    f(&mut raw, w, h).map_err(at)?;
                    *data = raw_rgb8_to_png(w, h, &raw).map_err(at)?;
                }
            }
        }
    }
    Ok(())
}

/// The stream of transform number `position` (with spec `transform`) of the copy of
/// `source_id` made with `seed`: the one seeded generator ([`SplitMix64`], normals on libm, so
/// every platform draws the same numbers) seeded by the first 8 bytes (little-endian) of the
/// BLAKE3 key derivation `"corral augment v2"` over the length-prefixed id, the seed, the
/// position and the spec.
fn stream(source_id: &str, seed: u64, position: usize, transform: &Transform) -> SplitMix64 {
    let mut h = blake3::Hasher::new_derive_key("corral augment v2");
    h.update(&(source_id.len() as u64).to_le_bytes());
    h.update(source_id.as_bytes());
    h.update(&seed.to_le_bytes());
    h.update(&(position as u64).to_le_bytes());
    h.update(transform.name().as_bytes());
    let mut first = [0u8; 8];
    first.copy_from_slice(&h.finalize().as_bytes()[..8]);
    SplitMix64::new(u64::from_le_bytes(first))
}

/// What [`augment_dataset`] is asked to do.
#[derive(Debug, Clone)]
pub struct AugmentRequest {
    /// Transforms applied to every copy, in order.
    pub transforms: Vec<Transform>,
    /// Augmented copies per source episode, at least 1. Copy `c` (from 0) uses seed
    /// `seed + c` (wrapping).
    pub copies: u32,
    /// Seed of the first copy.
    pub seed: u64,
    /// Copy the source episodes into the output too (unchanged, with their tags).
    pub keep_originals: bool,
    /// The site key that signs each copy's derivation record (the `derivation` tag,
    /// `docs/dataset-format.md` §11). `None`: copies carry no derivation record and
    /// `corral dataset verify` reports them unsigned.
    pub signer: Option<corral_wire::auth::SigningKey>,
}

/// One augmented episode written.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct AugmentedEpisode {
    /// Its id.
    pub episode_id: String,
    /// The source episode's id.
    pub source: String,
    /// The seed of this copy.
    pub seed: u64,
    /// Its steps.
    pub length: u32,
    /// Committed in quarantine (the gate failed it, or its source was quarantined).
    pub quarantined: bool,
}

/// What an augmentation run did.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct AugmentSummary {
    /// Input dataset.
    pub input: PathBuf,
    /// Output dataset.
    pub output: PathBuf,
    /// The transforms ([`spec_of`]).
    pub augmentation: String,
    /// Seed of the first copy.
    pub seed: u64,
    /// Copies per source episode.
    pub copies: u32,
    /// Episodes in the input.
    pub considered: u64,
    /// Input episodes copied unchanged (none without originals).
    pub originals: u64,
    /// Input episodes that are themselves augmented: copied through with the originals, never
    /// augmented again.
    pub already_augmented: Vec<String>,
    /// The augmented episodes written, in order.
    pub augmented: Vec<AugmentedEpisode>,
    /// Augmented episodes committed in quarantine.
    pub quarantined: u64,
    /// Episodes in the output.
    pub episodes: u64,
    /// Size of the output, bytes.
    pub bytes: u64,
}

/// Reads `src`, writes the new dataset `dst` (which must not exist or be empty) with the
/// originals (unless `keep_originals` is false) and `copies` augmented copies of each episode,
/// and returns a summary. Copy `c` of an episode is [`augment_episode`] with seed `seed + c`;
/// see [`augment_dataset_with`].
pub fn augment_dataset(
    src: &Path,
    dst: &Path,
    transforms: &[Transform],
    copies: u32,
    seed: u64,
    keep_originals: bool,
) -> Result<AugmentSummary, DatasetError> {
    let request = AugmentRequest {
        transforms: transforms.to_vec(),
        copies,
        seed,
        keep_originals,
        signer: None,
    };
    augment_dataset_with(src, dst, &request, WriterOptions::default(), &mut |_| {})
}

/// [`augment_dataset`] with writer options and a progress callback (bytes of input episodes
/// done).
///
/// Per input episode, in commit order: the original (with `keep_originals`, through the same
/// copy as `corral dataset filter`: verdict, statistics and tags kept), then its copies. Each
/// copy is committed through the writer's normal path (content hash, statistics computed from
/// its steps) with the `source` tag of its [`Provenance`], and with the gate's verdict: the
/// validation gate (default thresholds) runs on the copy, and a copy of a quarantined episode is
/// quarantined too (reason `source_quarantined: …`). Input episodes that are already augmented
/// are not augmented again.
pub fn augment_dataset_with(
    src: &Path,
    dst: &Path,
    request: &AugmentRequest,
    options: WriterOptions,
    progress: &mut dyn FnMut(Progress),
) -> Result<AugmentSummary, DatasetError> {
    let augmentation = spec_of(&request.transforms);
    if request.transforms.is_empty() {
        return Err(DatasetError::Augmentation {
            spec: augmentation,
            reason: format!("no transform given; give at least one of {SPEC_FORMS}"),
        });
    }
    if request.copies == 0 {
        return Err(DatasetError::Augmentation {
            spec: augmentation,
            reason: "copies must be at least 1".into(),
        });
    }
    let reader = DatasetReader::open(src)?;
    let entries = reader.entries();
    prepare_output(dst)?;
    let mut writer = DatasetWriter::create_or_open(dst, options)?;
    let gate = GateConfig::default();
    let mut summary = AugmentSummary {
        input: src.to_owned(),
        output: dst.to_owned(),
        augmentation: augmentation.clone(),
        seed: request.seed,
        copies: request.copies,
        considered: entries.len() as u64,
        originals: 0,
        already_augmented: Vec::new(),
        augmented: Vec::new(),
        quarantined: 0,
        episodes: 0,
        bytes: 0,
    };
    let total = entries.iter().map(|e| e.data_bytes).sum();
    let mut done = 0;
    progress(Progress { done, total });
    for entry in &entries {
        let id = entry.meta.episode_id.as_str();
        if request.keep_originals {
            copy_episode(&reader, id, &mut writer, None)?;
            summary.originals += 1;
        }
        if is_augmented(entry) {
            summary.already_augmented.push(id.to_owned());
        } else {
            let record = reader.read_episode(id)?;
            for c in 0..request.copies {
                let seed = request.seed.wrapping_add(u64::from(c));
                let copy = augment_episode(&record, &request.transforms, seed)?;
                let mut reasons = check_episode(&copy, &gate).reasons();
                if let Validation::Quarantined(source_reasons) = &entry.validation {
                    reasons.push(format!(
                        "source_quarantined: the source episode {id} is quarantined ({})",
                        source_reasons.join("; ")
                    ));
                }
                let validation = if reasons.is_empty() {
                    Validation::Passed
                } else {
                    Validation::Quarantined(reasons)
                };
                let provenance = Provenance {
                    dataset: src.display().to_string(),
                    episode_id: id.to_owned(),
                    content_hash: entry.content_hash.to_owned(),
                    augmentation: augmentation.clone(),
                    seed,
                };
                let derivation = match &request.signer {
                    Some(key) => Some(derivation_tag(
                        key,
                        &copy,
                        entry,
                        reader.raw_tags(id),
                        &augmentation,
                        seed,
                    )?),
                    None => None,
                };
                let tags = CommitTags {
                    validation: validation.clone(),
                    source: Some(provenance.to_tag()),
                    stats: None,
                    provenance: None,
                    derivation,
                    gate_version: Some(crate::verdicts::GATE_VERSION),
                    fingerprint: None,
                };
                if writer.commit_with(&copy, &tags)? == CommitOutcome::Written {
                    summary.quarantined += u64::from(validation.is_quarantined());
                    summary.augmented.push(AugmentedEpisode {
                        episode_id: copy.meta.episode_id.clone(),
                        source: id.to_owned(),
                        seed,
                        length: copy.meta.length,
                        quarantined: validation.is_quarantined(),
                    });
                }
            }
        }
        done += entry.data_bytes;
        progress(Progress { done, total });
    }
    let written = writer.finish()?;
    summary.episodes = written.episodes;
    summary.bytes = written.bytes;
    Ok(summary)
}

/// The signed derivation record of `copy`, made from `parent` by `augmentation` with `seed`,
/// carrying the parent's own provenance tag.
fn derivation_tag(
    key: &corral_wire::auth::SigningKey,
    copy: &EpisodeRecord,
    parent: &EpisodeEntry<'_>,
    parent_tags: Option<&std::collections::BTreeMap<String, String>>,
    augmentation: &str,
    seed: u64,
) -> Result<String, DatasetError> {
    use crate::provenance::{DerivationRecord, PROVENANCE_TAG};
    let key32 = |hex: &str| corral_wire::auth::parse_key(hex).unwrap_or([0; 32]);
    let record = key
        .sign_statement(corral_wire::provenance::Derivation {
            episode_id: copy.meta.episode_id.clone(),
            content_hash: key32(&content_hash(copy)),
            parent_episode_id: parent.meta.episode_id.clone(),
            parent_content_hash: key32(parent.content_hash),
            transform: augmentation.to_owned(),
            seed,
            tool: format!("corral augment {}", corral_wire::SOFTWARE_VERSION),
            at_ns: corral_wire::unix_now_ns(),
        })
        .map_err(|e| DatasetError::Augmentation {
            spec: augmentation.to_owned(),
            reason: format!("cannot sign the derivation record: {e}"),
        })?;
    Ok(DerivationRecord {
        record,
        parent_provenance: parent_tags.and_then(|t| t.get(PROVENANCE_TAG)).cloned(),
    }
    .to_tag())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_and_print_back() {
        for (spec, t) in [
            ("obs-noise:0.01", Transform::ObservationNoise { std: 0.01 }),
            (
                " action-noise : 0.05 ",
                Transform::ActionPerturbation { std: 0.05 },
            ),
            ("subsample:3", Transform::TemporalSubsample { every: 3 }),
            ("image-noise:4", Transform::ImageNoise { std: 4.0 }),
            ("crop:0.1", Transform::ImageCrop { fraction: 0.1 }),
            ("crop:0", Transform::ImageCrop { fraction: 0.0 }),
            (
                "obs-noise:1e-300",
                Transform::ObservationNoise { std: 1e-300 },
            ),
        ] {
            let parsed = Transform::parse(spec).unwrap();
            assert_eq!(parsed, t, "{spec}");
            assert_eq!(Transform::parse(&parsed.name()).unwrap(), t, "{spec}");
        }
        assert_eq!(Transform::ImageNoise { std: 4.0 }.name(), "image-noise:4.0");
        assert_eq!(
            spec_of(&[
                Transform::ObservationNoise { std: 0.01 },
                Transform::TemporalSubsample { every: 2 }
            ]),
            "obs-noise:0.01+subsample:2"
        );
    }

    #[test]
    fn bad_specs_say_what_is_accepted() {
        for (spec, needle) in [
            ("obs-noise", "NAME:VALUE"),
            ("blur:2", "unknown transform"),
            ("obs-noise:-1", ">= 0"),
            ("obs-noise:nan", ">= 0"),
            ("action-noise:inf", ">= 0"),
            ("image-noise:x", ">= 0"),
            ("crop:1", "below 1"),
            ("subsample:1", ">= 2"),
            ("subsample:0", ">= 2"),
            ("subsample:2.5", ">= 2"),
            ("subsample:-3", ">= 2"),
        ] {
            let err = Transform::parse(spec).unwrap_err().to_string();
            assert!(err.contains(needle), "{spec}: {err}");
            assert!(err.contains(spec.trim()), "{spec}: {err}");
        }
    }

    #[test]
    fn normals_have_unit_variance_and_streams_differ() {
        let t = Transform::ObservationNoise { std: 1.0 };
        let mut a = stream("s1-e000", 7, 0, &t);
        let n = 20_000;
        let draws: Vec<f64> = (0..n).map(|_| a.normal()).collect();
        let mean = draws.iter().sum::<f64>() / f64::from(n);
        let var = draws.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / f64::from(n);
        // 4 sigma bounds: sd(mean) = 1/sqrt(n) = 0.007, sd(var) = sqrt(2/n) = 0.01.
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.04, "variance {var}");
        let first = |id: &str, seed: u64, pos: usize| stream(id, seed, pos, &t).next_u64();
        assert_eq!(first("s1-e000", 7, 0), first("s1-e000", 7, 0));
        assert_ne!(first("s1-e000", 7, 0), first("s1-e000", 8, 0));
        assert_ne!(first("s1-e000", 7, 0), first("s1-e001", 7, 0));
        assert_ne!(first("s1-e000", 7, 0), first("s1-e000", 7, 1));
    }

    #[test]
    fn crop_of_nothing_is_the_identity_and_a_crop_magnifies() {
        let (w, h) = (6usize, 4usize);
        let raw: Vec<u8> = (0..w * h * 3).map(|i| (i * 5 % 256) as u8).collect();
        assert_eq!(crop_resize(&raw, w, h, (0, 0, w, h)), raw);
        // A 3×2 window at (3, 2) scaled ×2: every output pixel comes from inside the window.
        let out = crop_resize(&raw, w, h, (3, 2, 3, 2));
        let inside = |v: u8, c: usize| {
            let values: Vec<u8> = (2..4)
                .flat_map(|y| (3..6).map(move |x| (y, x)))
                .map(|(y, x)| raw[(y * w + x) * 3 + c])
                .collect();
            let (lo, hi) = (*values.iter().min().unwrap(), *values.iter().max().unwrap());
            (lo..=hi).contains(&v)
        };
        for (i, v) in out.iter().enumerate() {
            assert!(inside(*v, i % 3), "pixel byte {i} = {v}");
        }
        // The window's corner pixel lands in the output's corner.
        assert_eq!(out[0..3], raw[(2 * w + 3) * 3..(2 * w + 3) * 3 + 3]);
        assert_eq!(window(100, 0.1), 90);
        assert_eq!(window(1, 0.9), 1);
    }

    #[test]
    fn clipping_never_panics_on_odd_spaces() {
        let space = ActionSpace {
            kind: ActionKind::JointEfforts,
            low: vec![-1.0, 1.0, f64::NAN],
            high: vec![1.0, -1.0, 0.0],
            names: vec![],
        };
        let mut action = ActionPayload::JointEfforts(vec![5.0; 3]);
        let mut rng = SplitMix64::new(1);
        assert!(perturb_action(&mut action, &space, 0.0, &mut rng).is_some());
        // Malformed dimensions are left unbounded (the gate reports them); sound ones clip.
        assert_eq!(action, ActionPayload::JointEfforts(vec![1.0, 5.0, 5.0]));
        let mut gripper = ActionPayload::Gripper(5.0);
        perturb_action(&mut gripper, &space, 0.0, &mut rng);
        assert_eq!(gripper, ActionPayload::Gripper(1.0));
        let sound = ActionSpace {
            low: vec![-1.0; 3],
            high: vec![1.0; 3],
            ..space
        };
        perturb_action(&mut action, &sound, 0.0, &mut rng);
        assert_eq!(action, ActionPayload::JointEfforts(vec![1.0; 3]));
    }
}

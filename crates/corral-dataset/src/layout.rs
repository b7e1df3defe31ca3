//! The on-disk layout: topic and record names, the JSON step record, the episode tags and the
//! image conversions. `docs/dataset-format.md` is the same contract written for people outside
//! Rust; change both together.

use std::collections::BTreeMap;
use std::fmt;

use corral_wire::record::{
    ActionKind, ActionSpace, CameraImage, EpisodeMeta, EpisodeOutcome, GripperState, ImageEncoding,
    ObjectState, Pose, RobotState, Step, StepTimes,
};
use corral_wire::teleop_to_worker::ActionPayload;
use corral_wire::worker_to_archiver::EpisodeRecord;
use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::DatasetError;

/// Version of the dataset layout this build writes and reads (manifest `format_version`, shard
/// `dataset` record `format_version`).
pub const FORMAT_VERSION: u32 = 1;
/// Value of `format` in the manifest and in every shard's `dataset` metadata record.
pub const FORMAT_NAME: &str = "corral-dataset";
/// Name of the manifest file inside a dataset directory.
pub const MANIFEST_FILE: &str = "manifest.json";

/// Topic of the per-step JSON record.
pub const STEP_TOPIC: &str = "/corral/step";
/// Prefix of the camera topics; the camera name follows (`/camera/front`).
pub const CAMERA_TOPIC_PREFIX: &str = "/camera/";
/// Topic of the end-effector pose, present for steps whose state has one.
pub const EE_POSE_TOPIC: &str = "/robot/ee_pose";
/// `frame_id` of the end-effector pose: the robot's base frame.
pub const EE_POSE_FRAME: &str = "base";
/// Schema name of the step record.
pub const STEP_SCHEMA_NAME: &str = "corral.Step";
/// Name of the per-shard metadata record.
pub const DATASET_METADATA_NAME: &str = "dataset";
/// Prefix of the per-episode metadata records; the episode id follows.
pub const EPISODE_METADATA_PREFIX: &str = "episode/";
/// `format` of every camera frame (a `foxglove.CompressedImage`).
pub const IMAGE_FORMAT: &str = "png";

/// JSON Schema of the step record, as stored in the shard's `corral.Step` schema record.
pub const STEP_JSON_SCHEMA: &str = r##"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "corral.Step",
  "description": "One control tick of a corral episode (format version 1). Floats are JSON numbers; the only non-finite values allowed, +/-infinity, are the strings \"inf\" and \"-inf\". Integers are exact (u64 fields may exceed 2^53). Fields described as nullable are null when absent; each is declared with its non-null type only, because Foxglove accepts no type unions.",
  "type": "object",
  "properties": {
    "episode_id": { "type": "string" },
    "task_id": { "type": "string" },
    "instruction": { "type": "string", "description": "Language instruction of the episode" },
    "index": { "type": "integer", "minimum": 0, "description": "Step index from 0; equals the MCAP message sequence" },
    "times": {
      "type": "object",
      "properties": {
        "sim_time_s": { "type": "number", "description": "Simulation time after this step, s since episode start" },
        "worker_wall_ns": { "type": "integer", "description": "Worker wall clock at the step, ns since the Unix epoch; equals log_time" },
        "operator_sent_ns": { "type": "integer", "description": "Nullable. Operator wall clock when the applied action was sent, ns" },
        "worker_received_ns": { "type": "integer", "description": "Nullable. Worker wall clock when the applied action arrived, ns" }
      },
      "required": ["sim_time_s", "worker_wall_ns", "operator_sent_ns", "worker_received_ns"]
    },
    "state": {
      "type": "object",
      "properties": {
        "joint_positions": { "type": "array", "items": { "type": "number" }, "description": "rad or m, in joint_names order" },
        "joint_velocities": { "type": "array", "items": { "type": "number" }, "description": "rad/s or m/s" },
        "ee_pose": {
          "type": "object",
          "description": "Nullable. End-effector pose in the base frame",
          "properties": {
            "position": { "type": "array", "items": { "type": "number" }, "minItems": 3, "maxItems": 3, "description": "m, [x, y, z]" },
            "orientation": { "type": "array", "items": { "type": "number" }, "minItems": 4, "maxItems": 4, "description": "unit quaternion [x, y, z, w]" }
          }
        }
      },
      "required": ["joint_positions", "joint_velocities", "ee_pose"]
    },
    "gripper": {
      "type": "object",
      "description": "Nullable. Present for embodiments with a gripper",
      "properties": {
        "width_m": { "type": "number", "description": "Finger opening, m" },
        "force_n": { "type": "number", "description": "Grip force, N" }
      }
    },
    "action_commanded": {
      "type": "object",
      "description": "Nullable: null before the first action arrived. The operator's latest action. kind is one of joint_positions, end_effector_delta, gripper, discrete, joint_efforts.",
      "properties": {
        "kind": { "type": "string", "enum": ["joint_positions", "end_effector_delta", "gripper", "discrete", "joint_efforts"] },
        "values": { "type": "array", "items": { "type": "number" }, "description": "joint_positions: rad or m; joint_efforts: N·m or N" },
        "translation": { "type": "array", "items": { "type": "number" }, "description": "end_effector_delta: m, [x, y, z]" },
        "rotation": { "type": "array", "items": { "type": "number" }, "description": "end_effector_delta: axis-angle, rad" },
        "gripper": { "type": "number", "description": "Nullable. end_effector_delta: gripper command in [0, 1]" },
        "value": { "type": "number", "description": "gripper: command in [0, 1]; discrete: the choice (integer)" }
      },
      "required": ["kind"]
    },
    "action_seq": { "type": "integer", "description": "Nullable. Sequence number of the commanded action" },
    "action_executed": { "type": "array", "items": { "type": "number" }, "description": "Per actuator: N·m, N, rad or m" },
    "reward": { "type": "number" },
    "success": { "type": "boolean" },
    "images": {
      "type": "array",
      "description": "Camera frames of this step, in order; the frames follow this message on /camera/<camera>",
      "items": {
        "type": "object",
        "properties": {
          "camera": { "type": "string" },
          "width": { "type": "integer" },
          "height": { "type": "integer" },
          "encoding": { "type": "string", "enum": ["png_rgb8", "png_depth_mm16", "raw_rgb8"] }
        },
        "required": ["camera", "width", "height", "encoding"]
      }
    },
    "objects": {
      "type": "array",
      "description": "Poses of the task's objects before the action, in the base frame; empty for tasks without objects",
      "items": {
        "type": "object",
        "properties": {
          "name": { "type": "string", "description": "e.g. cube, goal, distractor-0" },
          "pose": {
            "type": "object",
            "properties": {
              "position": { "type": "array", "items": { "type": "number" }, "minItems": 3, "maxItems": 3, "description": "m, [x, y, z]" },
              "orientation": { "type": "array", "items": { "type": "number" }, "minItems": 4, "maxItems": 4, "description": "unit quaternion [x, y, z, w]" }
            }
          }
        },
        "required": ["name", "pose"]
      }
    },
    "action_std": {
      "type": "object",
      "description": "Standardized cross-embodiment action view (dataset-format.md 3.1.1): values [dx, dy, dz, rx, ry, rz, gripper] in m, rad and 0..1 in the base frame, and mask saying which are known (unknown values are 0)",
      "properties": {
        "values": { "type": "array", "items": { "type": "number" }, "minItems": 7, "maxItems": 7 },
        "mask": { "type": "array", "items": { "type": "boolean" }, "minItems": 7, "maxItems": 7 }
      },
      "required": ["values", "mask"]
    }
  },
  "required": ["episode_id", "task_id", "instruction", "index", "times", "state", "gripper", "action_commanded", "action_seq", "action_executed", "reward", "success", "images"]
}
"##;

/// The topic of a camera.
pub fn camera_topic(camera: &str) -> String {
    format!("{CAMERA_TOPIC_PREFIX}{camera}")
}

/// The metadata record name of an episode.
pub fn episode_metadata_name(episode_id: &str) -> String {
    format!("{EPISODE_METADATA_PREFIX}{episode_id}")
}

// ---------------------------------------------------------------------------------------------
// Floats.

/// An `f64` in JSON: a number when finite, `"inf"` / `"-inf"` otherwise (JSON has no infinity).
/// NaN is never stored: the writer refuses episodes with NaN, and the reader refuses `"nan"`
/// (or any other spelling of NaN) as a corrupt value (`docs/dataset-format.md` §3.1).
#[derive(Debug, Clone, Copy)]
pub(crate) struct J64(pub(crate) f64);

impl Serialize for J64 {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let v = self.0;
        if v.is_finite() {
            s.serialize_f64(v)
        } else {
            s.serialize_str(&format_f64(v))
        }
    }
}

impl<'de> Deserialize<'de> for J64 {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = J64;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a number, \"inf\" or \"-inf\"")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<J64, E> {
                Ok(J64(v))
            }
            // Integers only appear in files not written by this crate (it writes `1.0`, not
            // `1`); the conversion is exact up to 2^53, like any JSON reader's.
            #[allow(clippy::cast_precision_loss)]
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<J64, E> {
                Ok(J64(v as f64))
            }
            #[allow(clippy::cast_precision_loss)]
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<J64, E> {
                Ok(J64(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<J64, E> {
                parse_f64(v)
                    .map(J64)
                    .ok_or_else(|| E::custom(format!("bad float {v:?}")))
            }
        }
        d.deserialize_any(V)
    }
}

/// Text form of an `f64` in metadata tags and for non-finite JSON values: Rust's shortest
/// round-trip representation (`30.0`, `0.1`, `1e-7`), `inf`, `-inf`.
pub(crate) fn format_f64(v: f64) -> String {
    if v.is_nan() {
        "nan".to_owned()
    } else {
        format!("{v:?}")
    }
}

/// Inverse of [`format_f64`] for the values the format stores: also accepts whatever Rust's
/// `f64` parser accepts (`1e3`, `infinity`), except NaN, which is never stored.
pub(crate) fn parse_f64(s: &str) -> Option<f64> {
    s.parse::<f64>().ok().filter(|v| !v.is_nan())
}

fn j64s(v: &[f64]) -> Vec<J64> {
    v.iter().copied().map(J64).collect()
}

fn f64s(v: Vec<J64>) -> Vec<f64> {
    v.into_iter().map(|x| x.0).collect()
}

fn j64_array<const N: usize>(v: &[f64; N]) -> [J64; N] {
    v.map(J64)
}

fn f64_array<const N: usize>(v: [J64; N]) -> [f64; N] {
    v.map(|x| x.0)
}

// ---------------------------------------------------------------------------------------------
// The step record.

/// The JSON message on [`STEP_TOPIC`]: every field of a [`Step`] except the image bytes, plus
/// the episode's instruction.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct StepMessage {
    pub(crate) episode_id: String,
    pub(crate) task_id: String,
    pub(crate) instruction: String,
    pub(crate) index: u32,
    pub(crate) times: TimesJson,
    pub(crate) state: StateJson,
    pub(crate) gripper: Option<GripperJson>,
    pub(crate) action_commanded: Option<ActionJson>,
    pub(crate) action_seq: Option<u64>,
    pub(crate) action_executed: Vec<J64>,
    pub(crate) reward: J64,
    pub(crate) success: bool,
    pub(crate) images: Vec<ImageRef>,
    /// Absent in files written before objects were recorded.
    #[serde(default)]
    pub(crate) objects: Vec<ObjectJson>,
    /// The standardized cross-embodiment action view ([`StandardAction`]); absent in files
    /// written before it existed. Derived data: not part of the wire `Step` or the content hash.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) action_std: Option<ActionStdJson>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct ObjectJson {
    name: String,
    pose: PoseJson,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct TimesJson {
    sim_time_s: J64,
    worker_wall_ns: u64,
    operator_sent_ns: Option<u64>,
    worker_received_ns: Option<u64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct StateJson {
    joint_positions: Vec<J64>,
    joint_velocities: Vec<J64>,
    ee_pose: Option<PoseJson>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct PoseJson {
    position: [J64; 3],
    orientation: [J64; 4],
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct GripperJson {
    width_m: J64,
    force_n: J64,
}

/// An action payload, tagged by `kind`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub(crate) enum ActionJson {
    JointPositions {
        values: Vec<J64>,
    },
    EndEffectorDelta {
        translation: [J64; 3],
        rotation: [J64; 3],
        gripper: Option<J64>,
    },
    Gripper {
        value: J64,
    },
    Discrete {
        value: u32,
    },
    JointEfforts {
        values: Vec<J64>,
    },
}

/// Describes one camera frame of the step; the frame itself is on `/camera/<camera>`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub(crate) struct ImageRef {
    pub(crate) camera: String,
    pub(crate) width: u32,
    pub(crate) height: u32,
    pub(crate) encoding: EncodingJson,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum EncodingJson {
    PngRgb8,
    PngDepthMm16,
    RawRgb8,
}

impl From<ImageEncoding> for EncodingJson {
    fn from(e: ImageEncoding) -> Self {
        match e {
            ImageEncoding::PngRgb8 => EncodingJson::PngRgb8,
            ImageEncoding::PngDepthMm16 => EncodingJson::PngDepthMm16,
            ImageEncoding::RawRgb8 => EncodingJson::RawRgb8,
        }
    }
}

impl From<EncodingJson> for ImageEncoding {
    fn from(e: EncodingJson) -> Self {
        match e {
            EncodingJson::PngRgb8 => ImageEncoding::PngRgb8,
            EncodingJson::PngDepthMm16 => ImageEncoding::PngDepthMm16,
            EncodingJson::RawRgb8 => ImageEncoding::RawRgb8,
        }
    }
}

impl From<&ActionPayload> for ActionJson {
    fn from(a: &ActionPayload) -> Self {
        match a {
            ActionPayload::JointPositions(v) => ActionJson::JointPositions { values: j64s(v) },
            ActionPayload::EndEffectorDelta {
                translation,
                rotation,
                gripper,
            } => ActionJson::EndEffectorDelta {
                translation: j64_array(translation),
                rotation: j64_array(rotation),
                gripper: gripper.map(J64),
            },
            ActionPayload::Gripper(g) => ActionJson::Gripper { value: J64(*g) },
            ActionPayload::Discrete(c) => ActionJson::Discrete { value: *c },
            ActionPayload::JointEfforts(v) => ActionJson::JointEfforts { values: j64s(v) },
        }
    }
}

impl From<ActionJson> for ActionPayload {
    fn from(a: ActionJson) -> Self {
        match a {
            ActionJson::JointPositions { values } => ActionPayload::JointPositions(f64s(values)),
            ActionJson::EndEffectorDelta {
                translation,
                rotation,
                gripper,
            } => ActionPayload::EndEffectorDelta {
                translation: f64_array(translation),
                rotation: f64_array(rotation),
                gripper: gripper.map(|g| g.0),
            },
            ActionJson::Gripper { value } => ActionPayload::Gripper(value.0),
            ActionJson::Discrete { value } => ActionPayload::Discrete(value),
            ActionJson::JointEfforts { values } => ActionPayload::JointEfforts(f64s(values)),
        }
    }
}

impl StepMessage {
    /// The record of `step`. Copies every field but the image bytes.
    pub(crate) fn from_step(step: &Step, instruction: &str) -> Self {
        let Step {
            episode_id,
            task_id,
            index,
            times,
            state,
            gripper,
            action_commanded,
            action_seq,
            action_executed,
            reward,
            success,
            images,
            objects,
        } = step;
        let StepTimes {
            sim_time_s,
            worker_wall_ns,
            operator_sent_ns,
            worker_received_ns,
        } = *times;
        let RobotState {
            joint_positions,
            joint_velocities,
            ee_pose,
        } = state;
        StepMessage {
            episode_id: episode_id.clone(),
            task_id: task_id.clone(),
            instruction: instruction.to_owned(),
            index: *index,
            times: TimesJson {
                sim_time_s: J64(sim_time_s),
                worker_wall_ns,
                operator_sent_ns,
                worker_received_ns,
            },
            state: StateJson {
                joint_positions: j64s(joint_positions),
                joint_velocities: j64s(joint_velocities),
                ee_pose: ee_pose.as_ref().map(|p| PoseJson {
                    position: j64_array(&p.position),
                    orientation: j64_array(&p.orientation),
                }),
            },
            gripper: gripper.map(|g| GripperJson {
                width_m: J64(g.width_m),
                force_n: J64(g.force_n),
            }),
            action_commanded: action_commanded.as_ref().map(ActionJson::from),
            action_seq: *action_seq,
            action_executed: j64s(action_executed),
            reward: J64(*reward),
            success: *success,
            images: images
                .iter()
                .map(|i| ImageRef {
                    camera: i.camera.clone(),
                    width: i.width,
                    height: i.height,
                    encoding: i.encoding.into(),
                })
                .collect(),
            objects: objects
                .iter()
                .map(|o| ObjectJson {
                    name: o.name.clone(),
                    pose: PoseJson {
                        position: j64_array(&o.pose.position),
                        orientation: j64_array(&o.pose.orientation),
                    },
                })
                .collect(),
            action_std: None,
        }
    }

    /// Log time of the step: the worker's wall clock.
    pub(crate) fn worker_wall_ns(&self) -> u64 {
        self.times.worker_wall_ns
    }

    /// The step, given its camera frames (already matched to [`StepMessage::images`]).
    pub(crate) fn into_step(self, images: Vec<CameraImage>) -> Step {
        let StepMessage {
            episode_id,
            task_id,
            instruction: _,
            index,
            times,
            state,
            gripper,
            action_commanded,
            action_seq,
            action_executed,
            reward,
            success,
            images: _,
            objects,
            action_std: _,
        } = self;
        Step {
            episode_id,
            task_id,
            index,
            times: StepTimes {
                sim_time_s: times.sim_time_s.0,
                worker_wall_ns: times.worker_wall_ns,
                operator_sent_ns: times.operator_sent_ns,
                worker_received_ns: times.worker_received_ns,
            },
            state: RobotState {
                joint_positions: f64s(state.joint_positions),
                joint_velocities: f64s(state.joint_velocities),
                ee_pose: state.ee_pose.map(|p| Pose {
                    position: f64_array(p.position),
                    orientation: f64_array(p.orientation),
                }),
            },
            gripper: gripper.map(|g| GripperState {
                width_m: g.width_m.0,
                force_n: g.force_n.0,
            }),
            action_commanded: action_commanded.map(ActionPayload::from),
            action_seq,
            action_executed: f64s(action_executed),
            reward: reward.0,
            success,
            images,
            objects: objects
                .into_iter()
                .map(|o| ObjectState {
                    name: o.name,
                    pose: Pose {
                        position: f64_array(o.pose.position),
                        orientation: f64_array(o.pose.orientation),
                    },
                })
                .collect(),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Episode tags.

/// The `action_space` tag.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct ActionSpaceJson {
    kind: KindJson,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    n: Option<u32>,
    low: Vec<J64>,
    high: Vec<J64>,
    names: Vec<String>,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum KindJson {
    JointPositions,
    EndEffectorDelta,
    Gripper,
    Discrete,
    JointEfforts,
}

fn outcome_name(o: EpisodeOutcome) -> &'static str {
    match o {
        EpisodeOutcome::Success => "success",
        EpisodeOutcome::Failure => "failure",
        EpisodeOutcome::Truncated => "truncated",
        EpisodeOutcome::Aborted => "aborted",
    }
}

fn parse_outcome(s: &str) -> Option<EpisodeOutcome> {
    Some(match s {
        "success" => EpisodeOutcome::Success,
        "failure" => EpisodeOutcome::Failure,
        "truncated" => EpisodeOutcome::Truncated,
        "aborted" => EpisodeOutcome::Aborted,
        _ => return None,
    })
}

/// Value of the `validation` tag of an episode that passed the validation gate (`validate.rs`).
/// The writer replaces it with [`VALIDATION_QUARANTINED`] for a quarantined commit.
pub(crate) const VALIDATION_PASSED: &str = "passed";
/// Value of the `validation` tag of an episode kept in quarantine; its reasons are in the
/// `validation_reasons` tag (a JSON array of strings).
pub(crate) const VALIDATION_QUARANTINED: &str = "quarantined";

/// The key/value map of an episode's metadata record.
pub(crate) fn episode_tags(meta: &EpisodeMeta, content_hash: &str) -> BTreeMap<String, String> {
    let EpisodeMeta {
        episode_id,
        task_id,
        operator_id,
        proficiency,
        embodiment,
        instruction,
        control_rate_hz,
        seed,
        success,
        outcome,
        length,
        started_at_ns,
        ended_at_ns,
        session_id,
        worker_id,
        software_version,
        joint_names,
        action_space,
        env_config,
        lockstep,
    } = meta;
    let mut t = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        t.insert(k.to_owned(), v);
    };
    put("episode_id", episode_id.clone());
    put("task_id", task_id.clone());
    put("operator_id", operator_id.clone());
    put("proficiency", proficiency.clone());
    put("embodiment", embodiment.clone());
    put("instruction", instruction.clone());
    put("control_rate_hz", format_f64(*control_rate_hz));
    put("seed", seed.to_string());
    put("success", success.to_string());
    put("outcome", outcome_name(*outcome).to_owned());
    put("length", length.to_string());
    put("started_at_ns", started_at_ns.to_string());
    put("ended_at_ns", ended_at_ns.to_string());
    put("session_id", session_id.clone());
    put("worker_id", worker_id.clone());
    put("software_version", software_version.clone());
    // Serialising a Vec<String> and a struct of plain fields cannot fail; the fallback keeps the
    // function total without a panic.
    put(
        "joint_names",
        serde_json::to_string(joint_names).unwrap_or_default(),
    );
    put("action_space", action_space_json(action_space));
    put("env_config", env_config.clone());
    put("lockstep", lockstep.to_string());
    put("content_hash", content_hash.to_owned());
    put("validation", VALIDATION_PASSED.to_owned());
    t
}

/// An episode's metadata record, parsed.
#[derive(Debug, Clone)]
pub(crate) struct EpisodeTags {
    pub(crate) meta: EpisodeMeta,
    pub(crate) content_hash: String,
}

/// Parses an episode's metadata record. The error is a human-readable reason.
pub(crate) fn parse_episode_tags(
    name: &str,
    tags: &BTreeMap<String, String>,
) -> Result<EpisodeTags, String> {
    let get = |k: &str| {
        tags.get(k)
            .map(String::as_str)
            .ok_or_else(|| format!("metadata record {name:?} has no {k:?} tag"))
    };
    let bad = |k: &str, v: &str| format!("metadata record {name:?}: tag {k:?} has bad value {v:?}");
    let int = |k: &str| -> Result<u64, String> {
        let v = get(k)?;
        v.parse::<u64>().map_err(|_| bad(k, v))
    };
    let int32 = |k: &str| -> Result<u32, String> {
        let v = get(k)?;
        v.parse::<u32>().map_err(|_| bad(k, v))
    };

    let episode_id = get("episode_id")?.to_owned();
    if name.strip_prefix(EPISODE_METADATA_PREFIX) != Some(episode_id.as_str()) {
        return Err(format!(
            "metadata record {name:?} carries episode_id {episode_id:?}"
        ));
    }
    let success = match get("success")? {
        "true" => true,
        "false" => false,
        v => return Err(bad("success", v)),
    };
    let outcome = {
        let v = get("outcome")?;
        parse_outcome(v).ok_or_else(|| bad("outcome", v))?
    };
    let control_rate_hz = {
        let v = get("control_rate_hz")?;
        parse_f64(v).ok_or_else(|| bad("control_rate_hz", v))?
    };
    let joint_names: Vec<String> = {
        let v = get("joint_names")?;
        serde_json::from_str(v).map_err(|_| bad("joint_names", v))?
    };
    let space: ActionSpaceJson = {
        let v = get("action_space")?;
        serde_json::from_str(v).map_err(|_| bad("action_space", v))?
    };
    let kind = match (space.kind, space.n) {
        (KindJson::JointPositions, _) => ActionKind::JointPositions,
        (KindJson::EndEffectorDelta, _) => ActionKind::EndEffectorDelta,
        (KindJson::Gripper, _) => ActionKind::Gripper,
        (KindJson::JointEfforts, _) => ActionKind::JointEfforts,
        (KindJson::Discrete, Some(n)) => ActionKind::Discrete { n },
        (KindJson::Discrete, None) => {
            return Err(format!(
                "metadata record {name:?}: discrete action_space without n"
            ));
        }
    };
    let meta = EpisodeMeta {
        episode_id,
        task_id: get("task_id")?.to_owned(),
        operator_id: get("operator_id")?.to_owned(),
        proficiency: get("proficiency")?.to_owned(),
        embodiment: get("embodiment")?.to_owned(),
        instruction: get("instruction")?.to_owned(),
        control_rate_hz,
        seed: int("seed")?,
        success,
        outcome,
        length: int32("length")?,
        started_at_ns: int("started_at_ns")?,
        ended_at_ns: int("ended_at_ns")?,
        session_id: get("session_id")?.to_owned(),
        worker_id: get("worker_id")?.to_owned(),
        software_version: get("software_version")?.to_owned(),
        joint_names,
        action_space: ActionSpace {
            kind,
            low: f64s(space.low),
            high: f64s(space.high),
            names: space.names,
        },
        // Both absent in files written before they were recorded.
        env_config: tags.get("env_config").cloned().unwrap_or_default(),
        lockstep: match tags.get("lockstep").map(String::as_str) {
            None | Some("false") => false,
            Some("true") => true,
            Some(v) => return Err(bad("lockstep", v)),
        },
    };
    let content_hash = get("content_hash")?.to_owned();
    Ok(EpisodeTags { meta, content_hash })
}

// ---------------------------------------------------------------------------------------------
// Validation.

/// Checks what the layout relies on: step `i` has index `i` and the episode's id, `length`
/// counts the steps, no float is NaN, raw frames have `width × height × 3` bytes, and every
/// timestamp fits a `foxglove.Timestamp`.
pub(crate) fn validate(episode: &EpisodeRecord) -> Result<(), DatasetError> {
    let meta = &episode.meta;
    let id = meta.episode_id.as_str();
    let invalid = |reason: String| DatasetError::invalid(id, reason);
    if id.is_empty() {
        return Err(invalid("the episode id is empty".into()));
    }
    if usize::try_from(meta.length).ok() != Some(episode.steps.len()) {
        return Err(invalid(format!(
            "meta.length is {} but the episode has {} steps",
            meta.length,
            episode.steps.len()
        )));
    }
    check_not_nan("meta.control_rate_hz", &[meta.control_rate_hz]).map_err(&invalid)?;
    check_not_nan("meta.action_space.low", &meta.action_space.low).map_err(&invalid)?;
    check_not_nan("meta.action_space.high", &meta.action_space.high).map_err(&invalid)?;
    for (i, step) in episode.steps.iter().enumerate() {
        if step.episode_id != meta.episode_id {
            return Err(invalid(format!(
                "steps[{i}] belongs to episode {:?}",
                step.episode_id
            )));
        }
        if usize::try_from(step.index).ok() != Some(i) {
            return Err(invalid(format!("steps[{i}] has index {}", step.index)));
        }
        if timestamp(step.times.worker_wall_ns).is_none() {
            return Err(invalid(format!(
                "steps[{i}].times.worker_wall_ns {} is past 2106",
                step.times.worker_wall_ns
            )));
        }
        let p = |field: &str| format!("steps[{i}].{field}");
        check_not_nan(&p("times.sim_time_s"), &[step.times.sim_time_s]).map_err(&invalid)?;
        check_not_nan(&p("state.joint_positions"), &step.state.joint_positions)
            .map_err(&invalid)?;
        check_not_nan(&p("state.joint_velocities"), &step.state.joint_velocities)
            .map_err(&invalid)?;
        if let Some(pose) = &step.state.ee_pose {
            check_not_nan(&p("state.ee_pose.position"), &pose.position).map_err(&invalid)?;
            check_not_nan(&p("state.ee_pose.orientation"), &pose.orientation).map_err(&invalid)?;
        }
        if let Some(g) = &step.gripper {
            check_not_nan(&p("gripper"), &[g.width_m, g.force_n]).map_err(&invalid)?;
        }
        if let Some(a) = &step.action_commanded {
            check_not_nan(&p("action_commanded"), &a.values()).map_err(&invalid)?;
        }
        check_not_nan(&p("action_executed"), &step.action_executed).map_err(&invalid)?;
        check_not_nan(&p("reward"), &[step.reward]).map_err(&invalid)?;
        for (j, image) in step.images.iter().enumerate() {
            if image.encoding == ImageEncoding::RawRgb8 {
                let expected = raw_rgb8_len(image.width, image.height);
                if image.width == 0 || image.height == 0 || image.data.len() as u64 != expected {
                    return Err(invalid(format!(
                        "steps[{i}].images[{j}] ({}) is raw RGB8 {}x{} but has {} bytes",
                        image.camera,
                        image.width,
                        image.height,
                        image.data.len()
                    )));
                }
            }
        }
    }
    Ok(())
}

fn check_not_nan(field: &str, values: &[f64]) -> Result<(), String> {
    match values.iter().position(|v| v.is_nan()) {
        None => Ok(()),
        Some(k) => Err(format!(
            "{field} [{k}] is NaN (NaN cannot be stored losslessly; fix the producer)"
        )),
    }
}

/// A `foxglove.Timestamp` for a wall-clock time, or `None` past the year 2106.
pub(crate) fn timestamp(ns: u64) -> Option<foxglove::messages::Timestamp> {
    let sec = u32::try_from(ns / 1_000_000_000).ok()?;
    // The remainder is below 10^9 and fits a u32.
    let nsec = u32::try_from(ns % 1_000_000_000).ok()?;
    foxglove::messages::Timestamp::new_checked(sec, nsec)
}

// ---------------------------------------------------------------------------------------------
// Images.

/// Bytes of a raw RGB8 frame (saturating; a saturated value never matches a real length).
fn raw_rgb8_len(width: u32, height: u32) -> u64 {
    u64::from(width)
        .saturating_mul(u64::from(height))
        .saturating_mul(3)
}

/// Raw RGB8 → PNG (lossless). The caller has validated the size.
pub(crate) fn raw_rgb8_to_png(width: u32, height: u32, data: &[u8]) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder
        .write_header()
        .map_err(|e| format!("PNG encoding failed: {e}"))?;
    writer
        .write_image_data(data)
        .map_err(|e| format!("PNG encoding failed: {e}"))?;
    writer
        .finish()
        .map_err(|e| format!("PNG encoding failed: {e}"))?;
    Ok(out)
}

/// PNG written by [`raw_rgb8_to_png`] → the raw RGB8 bytes, checking the size.
pub(crate) fn png_to_raw_rgb8(
    width: u32,
    height: u32,
    png_bytes: &[u8],
) -> Result<Vec<u8>, String> {
    let decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
    let mut reader = decoder
        .read_info()
        .map_err(|e| format!("PNG decoding failed: {e}"))?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| "PNG too large to decode".to_owned())?;
    let expected = raw_rgb8_len(width, height);
    // A raw frame travelled inside one wire message, so it is smaller than that; a bigger claim
    // comes from a damaged file and must not become a huge allocation.
    if expected > corral_wire::MAX_MESSAGE_BYTES as u64 || size as u64 != expected {
        return Err(format!(
            "PNG decodes to {size} bytes, expected {width}x{height} RGB8 ({expected} bytes)"
        ));
    }
    let mut buf = vec![0; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("PNG decoding failed: {e}"))?;
    if info.width != width
        || info.height != height
        || info.color_type != png::ColorType::Rgb
        || info.bit_depth != png::BitDepth::Eight
    {
        return Err(format!(
            "PNG is {}x{} {:?}/{:?}, expected {width}x{height} RGB8",
            info.width, info.height, info.color_type, info.bit_depth
        ));
    }
    buf.truncate(info.buffer_size());
    Ok(buf)
}

// ---------------------------------------------------------------------------------------------
// Joint states, the end-effector transform, embodiment definitions and the standardized action
// view (docs/dataset-format.md §3.4–3.6 and §4.1).

/// Topic of the joint states: one `corral.JointState` JSON message per step.
pub const JOINT_STATES_TOPIC: &str = "/robot/joint_states";
/// Schema name of the joint-state message. Foxglove's schemas have no joint state, so this one
/// follows ROS `sensor_msgs/JointState` field for field.
pub const JOINT_STATE_SCHEMA_NAME: &str = "corral.JointState";
/// Topic of the base → end-effector transform (`foxglove.FrameTransforms`), present for steps
/// whose state has an end-effector pose.
pub const TF_TOPIC: &str = "/tf";
/// `child_frame_id` of the end-effector transform (its parent is [`EE_POSE_FRAME`]).
pub const EE_FRAME: &str = "ee";
/// Prefix of the per-shard embodiment metadata records and URDF attachments.
pub const EMBODIMENT_PREFIX: &str = "embodiment/";
/// Media type of a URDF attachment.
pub const URDF_MEDIA_TYPE: &str = "application/xml";
/// Dimensions of the standardized action view: `[dx, dy, dz, rx, ry, rz, gripper]`.
pub const STANDARD_ACTION_DIMS: usize = 7;

/// JSON Schema of the joint-state message, as stored in the shard's `corral.JointState` schema
/// record.
pub const JOINT_STATE_JSON_SCHEMA: &str = r##"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "corral.JointState",
  "description": "Joint states of one step, field for field like ROS sensor_msgs/JointState (Foxglove's schemas have none). Floats as in corral.Step: +/-infinity are the strings \"inf\" and \"-inf\".",
  "type": "object",
  "properties": {
    "timestamp": {
      "type": "object",
      "description": "The step's worker_wall_ns (= log_time) as seconds and nanoseconds",
      "properties": {
        "sec": { "type": "integer", "minimum": 0 },
        "nsec": { "type": "integer", "minimum": 0, "maximum": 999999999 }
      },
      "required": ["sec", "nsec"]
    },
    "frame_id": { "type": "string", "description": "Always base" },
    "name": { "type": "array", "items": { "type": "string" }, "description": "Joint names, in the episode's joint_names order" },
    "position": { "type": "array", "items": { "type": "number" }, "description": "rad or m, same order as name" },
    "velocity": { "type": "array", "items": { "type": "number" }, "description": "rad/s or m/s, same order as name" },
    "effort": { "type": "array", "items": { "type": "number" }, "description": "N·m or N per joint: the executed efforts when the embodiment is effort-driven with one actuator per joint, else empty" }
  },
  "required": ["timestamp", "frame_id", "name", "position", "velocity", "effort"]
}
"##;

/// What the dataset stores about an embodiment, once per shard that uses it: its URDF (as an
/// MCAP attachment `embodiment/<name>.urdf`) and its declaration (in the metadata record
/// `embodiment/<name>`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EmbodimentDefinition {
    /// Embodiment name, as in `EpisodeMeta::embodiment`.
    pub name: String,
    /// The URDF text.
    pub urdf: String,
    /// The embodiment's declaration as JSON (joints, actuators, cameras, …), stored verbatim.
    pub declaration_json: String,
}

/// Looks up the definition of an embodiment by name; `None` if unknown (the writer then stores
/// what the episode itself says: joint names and action space).
pub type EmbodimentResolver = Box<dyn Fn(&str) -> Option<EmbodimentDefinition> + Send>;

/// The metadata record name of an embodiment.
pub fn embodiment_metadata_name(name: &str) -> String {
    format!("{EMBODIMENT_PREFIX}{name}")
}

/// The attachment name of an embodiment's URDF.
pub fn embodiment_attachment_name(name: &str) -> String {
    format!("{EMBODIMENT_PREFIX}{name}.urdf")
}

/// The `action_space` JSON of episode tags and embodiment records.
fn action_space_json(space: &ActionSpace) -> String {
    let (kind, n) = match space.kind {
        ActionKind::JointPositions => (KindJson::JointPositions, None),
        ActionKind::EndEffectorDelta => (KindJson::EndEffectorDelta, None),
        ActionKind::Gripper => (KindJson::Gripper, None),
        ActionKind::Discrete { n } => (KindJson::Discrete, Some(n)),
        ActionKind::JointEfforts => (KindJson::JointEfforts, None),
    };
    let json = ActionSpaceJson {
        kind,
        n,
        low: j64s(&space.low),
        high: j64s(&space.high),
        names: space.names.clone(),
    };
    // A struct of plain fields cannot fail to serialise; the fallback keeps this total.
    serde_json::to_string(&json).unwrap_or_default()
}

/// The key/value map of an embodiment's metadata record: from its definition when one is
/// known, and always the joint names and action space the episode was recorded with.
pub(crate) fn embodiment_tags(
    meta: &EpisodeMeta,
    definition: Option<&EmbodimentDefinition>,
) -> BTreeMap<String, String> {
    let mut t = BTreeMap::new();
    t.insert("name".to_owned(), meta.embodiment.clone());
    t.insert(
        "joint_names".to_owned(),
        serde_json::to_string(&meta.joint_names).unwrap_or_default(),
    );
    t.insert(
        "action_space".to_owned(),
        action_space_json(&meta.action_space),
    );
    match definition {
        Some(d) => {
            t.insert("source".to_owned(), "definition".to_owned());
            t.insert("declaration".to_owned(), d.declaration_json.clone());
            t.insert(
                "urdf_attachment".to_owned(),
                embodiment_attachment_name(&meta.embodiment),
            );
        }
        None => {
            t.insert("source".to_owned(), "episode".to_owned());
        }
    }
    t
}

/// `{sec, nsec}` of a wall-clock time.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub(crate) struct TimeJson {
    sec: u64,
    nsec: u32,
}

/// The JSON message on [`JOINT_STATES_TOPIC`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct JointStateMessage {
    timestamp: TimeJson,
    frame_id: String,
    name: Vec<String>,
    position: Vec<J64>,
    velocity: Vec<J64>,
    effort: Vec<J64>,
}

/// The joint-state message of a step: positions and velocities from its state; efforts are the
/// executed action when the embodiment is effort-driven with one actuator per joint (its action
/// names are its joint names), else empty.
pub(crate) fn joint_state(step: &Step, meta: &EpisodeMeta) -> JointStateMessage {
    let wall = step.times.worker_wall_ns;
    let per_joint_efforts = meta.action_space.kind == ActionKind::JointEfforts
        && meta.action_space.names == meta.joint_names
        && step.action_executed.len() == meta.joint_names.len();
    JointStateMessage {
        timestamp: TimeJson {
            sec: wall / 1_000_000_000,
            nsec: (wall % 1_000_000_000) as u32,
        },
        frame_id: EE_POSE_FRAME.to_owned(),
        name: meta.joint_names.clone(),
        position: j64s(&step.state.joint_positions),
        velocity: j64s(&step.state.joint_velocities),
        effort: if per_joint_efforts {
            j64s(&step.action_executed)
        } else {
            Vec::new()
        },
    }
}

/// The base → end-effector transform of a step whose state has an end-effector pose.
pub(crate) fn frame_transforms(step: &Step) -> Option<foxglove::messages::FrameTransforms> {
    let pose = step.state.ee_pose.as_ref()?;
    let [x, y, z] = pose.position;
    let [qx, qy, qz, qw] = pose.orientation;
    Some(foxglove::messages::FrameTransforms {
        transforms: vec![foxglove::messages::FrameTransform {
            timestamp: timestamp(step.times.worker_wall_ns),
            parent_frame_id: EE_POSE_FRAME.to_owned(),
            child_frame_id: EE_FRAME.to_owned(),
            translation: Some(foxglove::messages::Vector3 { x, y, z }),
            rotation: Some(foxglove::messages::Quaternion {
                x: qx,
                y: qy,
                z: qz,
                w: qw,
            }),
        }],
    })
}

/// The standardized cross-embodiment action view of one step: `values` =
/// `[dx, dy, dz, rx, ry, rz, gripper]` (m, m, m, rad, rad, rad, 0 open … 1 closed) in the base
/// frame, and `mask[k]` saying whether `values[k]` is known (a masked-out value is `0.0`).
///
/// * For an `EndEffectorDelta` action: the commanded translation and rotation (axis-angle).
/// * For any other action, or none yet: the realized end-effector motion from this step's
///   `ee_pose` to the next step's: `d = p(i+1) − p(i)`, and `r` the axis-angle vector of
///   `q(i+1) · q(i)⁻¹` (the rotation that, applied in the base frame, takes this orientation to
///   the next), with the angle in [0, π]. Masked out on the last step, and where either pose is
///   missing or not finite.
/// * `gripper`: the command's gripper value (an `EndEffectorDelta`'s `gripper`, or a `Gripper`
///   action's value) when the step's state has a gripper; masked out otherwise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StandardAction {
    /// `[dx, dy, dz, rx, ry, rz, gripper]`.
    pub values: [f64; STANDARD_ACTION_DIMS],
    /// Which values are known.
    pub mask: [bool; STANDARD_ACTION_DIMS],
}

impl StandardAction {
    /// Every dimension unknown.
    pub const UNKNOWN: StandardAction = StandardAction {
        values: [0.0; STANDARD_ACTION_DIMS],
        mask: [false; STANDARD_ACTION_DIMS],
    };
}

/// The [`StandardAction`] of `steps[i]` (all unknown if `i` is out of range).
pub fn standard_action(steps: &[Step], i: usize) -> StandardAction {
    let mut out = StandardAction::UNKNOWN;
    let Some(step) = steps.get(i) else {
        return out;
    };
    let has_gripper = step.gripper.is_some();
    let mut set_motion = |d: [f64; 3], r: [f64; 3]| {
        if d.iter().chain(r.iter()).all(|v| v.is_finite()) {
            out.values[..3].copy_from_slice(&d);
            out.values[3..6].copy_from_slice(&r);
            out.mask[..6].fill(true);
        }
    };
    let gripper = match &step.action_commanded {
        Some(ActionPayload::EndEffectorDelta {
            translation,
            rotation,
            gripper,
        }) => {
            set_motion(*translation, *rotation);
            *gripper
        }
        other => {
            let next = steps.get(i + 1).and_then(|n| n.state.ee_pose.as_ref());
            if let (Some(a), Some(b)) = (step.state.ee_pose.as_ref(), next)
                && let Some(r) = rotation_between(a.orientation, b.orientation)
            {
                let d = [
                    b.position[0] - a.position[0],
                    b.position[1] - a.position[1],
                    b.position[2] - a.position[2],
                ];
                set_motion(d, r);
            }
            match other {
                Some(ActionPayload::Gripper(g)) => Some(*g),
                _ => None,
            }
        }
    };
    if let Some(g) = gripper
        && has_gripper
        && g.is_finite()
    {
        out.values[6] = g;
        out.mask[6] = true;
    }
    out
}

/// The axis-angle vector (rad) of `b · a⁻¹` for unit quaternions `[x, y, z, w]`, or `None` if
/// either is zero or not finite. Both are normalised first.
fn rotation_between(a: [f64; 4], b: [f64; 4]) -> Option<[f64; 3]> {
    let unit = |q: [f64; 4]| {
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        (n.is_finite() && n > 0.0).then(|| q.map(|v| v / n))
    };
    let [ax, ay, az, aw] = unit(a)?;
    let [bx, by, bz, bw] = unit(b)?;
    // b ⊗ conj(a), Hamilton product.
    let (cx, cy, cz, cw) = (-ax, -ay, -az, aw);
    let mut w = bw * cw - bx * cx - by * cy - bz * cz;
    let mut x = bw * cx + bx * cw + by * cz - bz * cy;
    let mut y = bw * cy - bx * cz + by * cw + bz * cx;
    let mut z = bw * cz + bx * cy - by * cx + bz * cw;
    if w < 0.0 {
        // The same rotation; this sign gives the angle in [0, π].
        (w, x, y, z) = (-w, -x, -y, -z);
    }
    let s = (x * x + y * y + z * z).sqrt();
    if s < 1e-12 {
        // sin(θ/2) ≈ θ/2: the vector part is half the rotation vector.
        return Some([2.0 * x, 2.0 * y, 2.0 * z]);
    }
    let angle = 2.0 * s.atan2(w);
    Some([x / s * angle, y / s * angle, z / s * angle])
}

/// [`StandardAction`] in the step record (`action_std`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct ActionStdJson {
    values: [J64; STANDARD_ACTION_DIMS],
    mask: [bool; STANDARD_ACTION_DIMS],
}

impl From<StandardAction> for ActionStdJson {
    fn from(a: StandardAction) -> Self {
        ActionStdJson {
            values: a.values.map(J64),
            mask: a.mask,
        }
    }
}

impl StepMessage {
    /// Sets the standardized action view of the record.
    pub(crate) fn with_action_std(mut self, action: StandardAction) -> Self {
        self.action_std = Some(action.into());
        self
    }
}

#[cfg(test)]
mod format_pieces_tests {
    use super::*;
    use crate::fixtures;

    fn pose(p: [f64; 3], q: [f64; 4]) -> Option<Pose> {
        Some(Pose {
            position: p,
            orientation: q,
        })
    }

    fn steps_with(actions: Vec<Option<ActionPayload>>, poses: Vec<Option<Pose>>) -> Vec<Step> {
        let mut steps = fixtures::full_episode("s1-e000", actions.len() as u32).steps;
        for ((step, action), pose) in steps.iter_mut().zip(actions).zip(poses) {
            step.action_commanded = action;
            step.state.ee_pose = pose;
        }
        steps
    }

    fn close(a: &[f64], b: &[f64]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn end_effector_delta_is_the_command_itself() {
        let cmd = |g| {
            Some(ActionPayload::EndEffectorDelta {
                translation: [0.01, -0.02, 0.03],
                rotation: [0.1, 0.0, -0.2],
                gripper: g,
            })
        };
        let p = pose([0.3, 0.0, 0.2], [0.0, 0.0, 0.0, 1.0]);
        let mut steps = steps_with(vec![cmd(Some(0.75)), cmd(None)], vec![p, p]);
        steps[0].gripper = Some(corral_wire::record::GripperState {
            width_m: 0.04,
            force_n: 0.0,
        });
        steps[1].gripper = steps[0].gripper;
        let a = standard_action(&steps, 0);
        assert_eq!(a.values, [0.01, -0.02, 0.03, 0.1, 0.0, -0.2, 0.75]);
        assert_eq!(a.mask, [true; 7]);
        // The last step still has its command; a command without gripper masks the gripper.
        let b = standard_action(&steps, 1);
        assert_eq!(b.mask, [true, true, true, true, true, true, false]);
        assert_eq!(b.values[6], 0.0);
        // Without a gripper in the state, a gripper command is masked out.
        steps[0].gripper = None;
        assert!(!standard_action(&steps, 0).mask[6]);
    }

    #[test]
    fn other_kinds_use_the_realized_end_effector_motion() {
        let half = std::f64::consts::FRAC_1_SQRT_2;
        // From identity to 90° about z, moving +0.1 in x and −0.05 in z.
        let poses = vec![
            pose([0.3, 0.0, 0.2], [0.0, 0.0, 0.0, 1.0]),
            pose([0.4, 0.0, 0.15], [0.0, 0.0, half, half]),
            pose([0.4, 0.0, 0.15], [0.0, 0.0, half, half]),
        ];
        for action in [
            Some(ActionPayload::JointEfforts(vec![0.5])),
            Some(ActionPayload::JointPositions(vec![0.1, 0.2])),
            Some(ActionPayload::Discrete(2)),
            None,
        ] {
            let steps = steps_with(vec![action.clone(); 3], poses.clone());
            let a = standard_action(&steps, 0);
            assert!(
                close(
                    &a.values,
                    &[0.1, 0.0, -0.05, 0.0, 0.0, std::f64::consts::FRAC_PI_2, 0.0]
                ),
                "{action:?}: {a:?}"
            );
            assert_eq!(a.mask, [true, true, true, true, true, true, false]);
            // No motion between equal poses; the last step has no next pose.
            let b = standard_action(&steps, 1);
            assert!(close(&b.values, &[0.0; 7]) && b.mask[..6] == [true; 6]);
            assert_eq!(standard_action(&steps, 2), StandardAction::UNKNOWN);
        }
    }

    #[test]
    fn the_rotation_takes_the_short_way_and_ignores_quaternion_sign() {
        // q and −q are the same orientation: no rotation.
        let r = rotation_between([0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, -1.0]).unwrap();
        assert!(close(&r, &[0.0; 3]), "{r:?}");
        // 270° about +x is 90° about −x.
        let a = 3.0 * std::f64::consts::FRAC_PI_4;
        let r = rotation_between([0.0, 0.0, 0.0, 1.0], [a.sin(), 0.0, 0.0, a.cos()]).unwrap();
        assert!(
            close(&r, &[-std::f64::consts::FRAC_PI_2, 0.0, 0.0]),
            "{r:?}"
        );
        // Composition is in the base frame: from 90° about z, a further 90° about x.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let qa = [0.0, 0.0, h, h];
        let qx = [h, 0.0, 0.0, h];
        // qb = qx ⊗ qa
        let qb = [
            qx[3] * qa[0] + qx[0] * qa[3] + qx[1] * qa[2] - qx[2] * qa[1],
            qx[3] * qa[1] - qx[0] * qa[2] + qx[1] * qa[3] + qx[2] * qa[0],
            qx[3] * qa[2] + qx[0] * qa[1] - qx[1] * qa[0] + qx[2] * qa[3],
            qx[3] * qa[3] - qx[0] * qa[0] - qx[1] * qa[1] - qx[2] * qa[2],
        ];
        let r = rotation_between(qa, qb).unwrap();
        assert!(close(&r, &[std::f64::consts::FRAC_PI_2, 0.0, 0.0]), "{r:?}");
        assert!(rotation_between([0.0; 4], qa).is_none());
    }

    #[test]
    fn no_pose_masks_the_motion_and_a_gripper_action_sets_the_gripper() {
        let g = Some(ActionPayload::Gripper(0.25));
        let mut steps = steps_with(vec![g.clone(), g], vec![None, None]);
        for s in &mut steps {
            s.gripper = Some(corral_wire::record::GripperState {
                width_m: 0.02,
                force_n: 1.0,
            });
        }
        let a = standard_action(&steps, 0);
        assert_eq!(a.mask, [false, false, false, false, false, false, true]);
        assert_eq!(a.values, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.25]);
        // No gripper in the state: nothing known at all.
        let steps = steps_with(vec![Some(ActionPayload::Gripper(0.25))], vec![None]);
        let mut steps = steps;
        steps[0].gripper = None;
        assert_eq!(standard_action(&steps, 0), StandardAction::UNKNOWN);
    }

    #[test]
    fn joint_state_schema_is_valid_json_and_declares_every_field() {
        let schema: serde_json::Value = serde_json::from_str(JOINT_STATE_JSON_SCHEMA).unwrap();
        let episode = fixtures::full_episode("s1-e000", 3);
        let message = joint_state(&episode.steps[0], &episode.meta);
        let value = serde_json::to_value(&message).unwrap();
        for (k, _) in value.as_object().unwrap() {
            assert!(
                schema["properties"][k].is_object(),
                "{k} is not in the schema"
            );
        }
        for k in schema["required"].as_array().unwrap() {
            assert!(value.get(k.as_str().unwrap()).is_some(), "{k} missing");
        }
        assert_eq!(
            value["name"],
            serde_json::to_value(&episode.meta.joint_names).unwrap()
        );
        let wall = episode.steps[0].times.worker_wall_ns;
        assert_eq!(value["timestamp"]["sec"], wall / 1_000_000_000);
        assert_eq!(value["timestamp"]["nsec"], wall % 1_000_000_000);
    }

    /// Each shard holds one `embodiment/<name>` record per embodiment (before its first
    /// episode), with the URDF attached when the resolver knows it; a new shard repeats them.
    #[test]
    fn shards_carry_each_embodiment_once_with_its_urdf_when_known() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("ds");
        let resolver = |name: &str| {
            (name == "panda").then(|| EmbodimentDefinition {
                name: name.to_owned(),
                urdf: "<robot name=\"panda\"><link name=\"base\"/></robot>".into(),
                declaration_json: "{\"joints\":[\"shoulder\"]}".into(),
            })
        };
        let open = || {
            let mut w = crate::DatasetWriter::create_or_open(&dir, crate::WriterOptions::default())
                .unwrap();
            w.set_embodiment_resolver(resolver);
            w
        };
        // Shard 0: two panda episodes and a cart-pole one; shard 1 (a new writer): panda again.
        let mut writer = open();
        writer
            .commit(&fixtures::full_episode("s1-e000", 2))
            .unwrap();
        writer
            .commit(&fixtures::full_episode("s1-e001", 3))
            .unwrap();
        writer
            .commit(&fixtures::minimal_episode("s1-e002"))
            .unwrap();
        writer.finish().unwrap();
        let mut writer = open();
        writer
            .commit(&fixtures::full_episode("s2-e000", 2))
            .unwrap();
        writer.finish().unwrap();
        for (index, name, urdf) in [
            (0, "panda", true),
            (0, "cartpole", false),
            (1, "panda", true),
        ] {
            let path = dir.join(crate::manifest::shard_file_name(index));
            let bytes = std::fs::read(&path).unwrap();
            let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
            let attachments: Vec<String> = summary
                .attachment_indexes
                .iter()
                .map(|a| a.name.clone())
                .collect();
            let metadata: Vec<String> = summary
                .metadata_indexes
                .iter()
                .map(|m| m.name.clone())
                .collect();
            let embodiment = embodiment_metadata_name(name);
            assert_eq!(
                metadata.iter().filter(|m| **m == embodiment).count(),
                1,
                "{metadata:?}"
            );
            // The embodiment record comes right before the episode's data.
            let at = metadata.iter().position(|m| *m == embodiment).unwrap();
            assert!(metadata[at + 1].starts_with(EPISODE_METADATA_PREFIX));
            let index = summary
                .metadata_indexes
                .iter()
                .find(|m| m.name == embodiment)
                .unwrap();
            let tags = mcap::read::metadata(&bytes, index).unwrap().metadata;
            // Only panda has a URDF: one attachment per shard.
            assert_eq!(attachments, [embodiment_attachment_name("panda")]);
            if urdf {
                let a = mcap::read::attachment(&bytes, &summary.attachment_indexes[0]).unwrap();
                assert_eq!(a.media_type, URDF_MEDIA_TYPE);
                assert!(a.data.starts_with(b"<robot name=\"panda\">"));
                assert_eq!(tags["source"], "definition");
                assert_eq!(tags["declaration"], "{\"joints\":[\"shoulder\"]}");
            } else {
                assert_eq!(tags["source"], "episode");
                assert!(!tags.contains_key("urdf_attachment"));
            }
        }
        // The records do not disturb reading the episodes back.
        let reader = crate::DatasetReader::open(&dir).unwrap();
        assert_eq!(
            reader.read_episode("s1-e000").unwrap(),
            fixtures::full_episode("s1-e000", 2)
        );
        assert_eq!(
            reader.read_episode("s1-e002").unwrap(),
            fixtures::minimal_episode("s1-e002")
        );
        assert_eq!(reader.episodes().len(), 4);
    }

    #[test]
    fn embodiment_tags_with_and_without_a_definition() {
        let episode = fixtures::full_episode("s1-e000", 2);
        let bare = embodiment_tags(&episode.meta, None);
        assert_eq!(bare["name"], episode.meta.embodiment);
        assert_eq!(bare["source"], "episode");
        assert!(!bare.contains_key("urdf_attachment"));
        let names: Vec<String> = serde_json::from_str(&bare["joint_names"]).unwrap();
        assert_eq!(names, episode.meta.joint_names);
        let space: serde_json::Value = serde_json::from_str(&bare["action_space"]).unwrap();
        assert!(space["low"].is_array() && space["high"].is_array());
        let def = EmbodimentDefinition {
            name: episode.meta.embodiment.clone(),
            urdf: "<robot name=\"x\"/>".into(),
            declaration_json: "{\"joints\":[]}".into(),
        };
        let full = embodiment_tags(&episode.meta, Some(&def));
        assert_eq!(full["source"], "definition");
        assert_eq!(full["declaration"], "{\"joints\":[]}");
        assert_eq!(
            full["urdf_attachment"],
            format!("embodiment/{}.urdf", episode.meta.embodiment)
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Foxglove's JSON Schema reader (`parseJsonSchema` in foxglove/studio's mcap-support)
    /// accepts only a single string `type` per field (no unions, no `null`), requires
    /// `properties` on every object and a typed `items` on every array; anything else makes the
    /// whole topic unreadable there.
    fn check_foxglove(schema: &serde_json::Value, path: &str) {
        let ty = schema["type"]
            .as_str()
            .unwrap_or_else(|| panic!("{path}: type must be a string"));
        match ty {
            "object" => {
                let props = schema["properties"]
                    .as_object()
                    .unwrap_or_else(|| panic!("{path}: object without properties"));
                for (name, field) in props {
                    check_foxglove(field, &format!("{path}.{name}"));
                }
            }
            "array" => check_foxglove(&schema["items"], &format!("{path}[]")),
            "boolean" | "string" | "number" | "integer" => {}
            other => panic!("{path}: type {other:?} is not readable by Foxglove"),
        }
    }

    #[test]
    fn step_schema_is_valid_json_that_foxglove_reads() {
        let schema: serde_json::Value = serde_json::from_str(STEP_JSON_SCHEMA).unwrap();
        check_foxglove(&schema, "corral.Step");
    }

    /// Every key a step record can contain is declared in the schema, at every level.
    #[test]
    fn step_schema_declares_every_field() {
        fn walk(value: &serde_json::Value, schema: &serde_json::Value, path: &str) {
            match value {
                serde_json::Value::Object(map) => {
                    for (k, v) in map {
                        let field = &schema["properties"][k];
                        assert!(field.is_object(), "{path}.{k} is not in the schema");
                        walk(v, field, &format!("{path}.{k}"));
                    }
                }
                serde_json::Value::Array(items) => {
                    for v in items {
                        walk(v, &schema["items"], &format!("{path}[]"));
                    }
                }
                _ => {}
            }
        }
        let schema: serde_json::Value = serde_json::from_str(STEP_JSON_SCHEMA).unwrap();
        let episode = crate::fixtures::full_episode("s1-e000", 6);
        for step in &episode.steps {
            let message = StepMessage::from_step(step, &episode.meta.instruction);
            let value = serde_json::to_value(&message).unwrap();
            walk(&value, &schema, "corral.Step");
        }
    }

    #[test]
    fn tag_floats_round_trip() {
        for v in [
            0.1 + 0.2,
            -0.0,
            5e-324,
            1e300,
            30.0,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ] {
            let text = format_f64(v);
            assert_eq!(
                parse_f64(&text).map(f64::to_bits),
                Some(v.to_bits()),
                "{text}"
            );
        }
        assert_eq!(format_f64(50.0), "50.0");
        assert_eq!(format_f64(f64::INFINITY), "inf");
        // NaN is never stored, so never read: every spelling is refused.
        for text in ["nan", "NaN", "-nan", "+NaN"] {
            assert_eq!(parse_f64(text).map(f64::to_bits), None, "{text}");
            let err = serde_json::from_str::<J64>(&format!("\"{text}\"")).unwrap_err();
            assert!(err.to_string().contains("bad float"), "{err}");
        }
    }
}

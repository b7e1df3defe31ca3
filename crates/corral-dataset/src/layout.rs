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
/// NaN never reaches the writer (commits with NaN are refused); `"nan"` is still read, so a
/// hand-made file does not fail to parse.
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

/// Inverse of [`format_f64`]; also accepts whatever Rust's `f64` parser accepts.
pub(crate) fn parse_f64(s: &str) -> Option<f64> {
    s.parse::<f64>().ok()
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

/// Value of the `validation` tag. Quality validation does not exist yet; every committed episode
/// is stored as `passed`.
pub(crate) const VALIDATION_PASSED: &str = "passed";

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
    let ActionSpace {
        kind,
        low,
        high,
        names,
    } = action_space;
    let (kind, n) = match kind {
        ActionKind::JointPositions => (KindJson::JointPositions, None),
        ActionKind::EndEffectorDelta => (KindJson::EndEffectorDelta, None),
        ActionKind::Gripper => (KindJson::Gripper, None),
        ActionKind::Discrete { n } => (KindJson::Discrete, Some(*n)),
        ActionKind::JointEfforts => (KindJson::JointEfforts, None),
    };
    let space = ActionSpaceJson {
        kind,
        n,
        low: j64s(low),
        high: j64s(high),
        names: names.clone(),
    };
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
    put(
        "action_space",
        serde_json::to_string(&space).unwrap_or_default(),
    );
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
    }
}

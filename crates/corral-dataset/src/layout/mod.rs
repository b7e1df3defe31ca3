//! The on-disk layout: topic and record names, the JSON step record, the episode tags and the
//! image conversions. `docs/dataset-format.md` is the same contract written for people outside
//! Rust; change both together.

mod check;
mod floats;
#[cfg(test)]
mod format_pieces_tests;
mod images;
mod robot;
mod step;
mod tags;
#[cfg(test)]
mod tests;

pub use check::validate;
pub(crate) use check::*;
pub(crate) use floats::*;
pub(crate) use images::*;
pub use robot::*;
pub(crate) use step::*;
pub(crate) use tags::*;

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

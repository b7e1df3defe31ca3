//! The step record: `StepMessage`, the JSON of one `/corral/step` message, to and from `Step`.

#[allow(clippy::wildcard_imports)]
use super::*;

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

impl StepMessage {
    /// Sets the standardized action view of the record.
    pub(crate) fn with_action_std(mut self, action: StandardAction) -> Self {
        self.action_std = Some(action.into());
        self
    }
}

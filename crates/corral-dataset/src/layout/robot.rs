//! Joint states, the end-effector transform, embodiment definitions and the standardized action
//! view (docs/dataset-format.md §3.4–3.6 and §4.1).

#[allow(clippy::wildcard_imports)]
use super::*;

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
pub(super) fn action_space_json(space: &ActionSpace) -> String {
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
pub(super) fn rotation_between(a: [f64; 4], b: [f64; 4]) -> Option<[f64; 3]> {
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

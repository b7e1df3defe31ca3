//! What both formats share: choosing the episodes to export, the layout of a frame (which
//! values make up the state, the action and the scene, which cameras) and turning one episode
//! into flat per-frame arrays in that layout.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::Path;

use corral_dataset::{DatasetReader, standard_action};
use corral_wire::record::{ActionKind, CameraImage, EpisodeMeta, ImageEncoding, Step};
use corral_wire::teleop_to_worker::ActionPayload;
use corral_wire::worker_to_archiver::EpisodeRecord;

use crate::ExportError;

/// Which action the exported `action` holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ActionView {
    /// The operator's command in the embodiment's native action space (`action_space.names`).
    /// Before the first command arrived the worker held still: joint-position spaces export
    /// the current joint positions, every other space zeros; a gripper dimension holds the
    /// last gripper command (0, open, before any) where a command leaves the gripper alone.
    #[default]
    Commanded,
    /// The standardized cross-embodiment view `[dx, dy, dz, rx, ry, rz, gripper]`
    /// ([`corral_dataset::StandardAction`]); unknown (masked) values are 0.
    Standard,
    /// What the actuators received after clipping and inverse kinematics, per actuator.
    Executed,
}

impl ActionView {
    /// Its name on the command line and in exported metadata.
    pub fn name(self) -> &'static str {
        match self {
            ActionView::Commanded => "commanded",
            ActionView::Standard => "standard",
            ActionView::Executed => "executed",
        }
    }
}

/// Options every export takes.
#[derive(Debug, Clone, Default)]
pub struct SourceOptions {
    /// Export only this embodiment (required by LeRobot when the dataset mixes several).
    pub embodiment: Option<String>,
    /// Which action to export.
    pub action: ActionView,
    /// Also export episodes the validation gate quarantined (left out by default).
    pub include_quarantined: bool,
}

/// One RGB camera of the layout.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CameraSpec {
    /// Camera name, e.g. `front`.
    pub name: String,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
}

/// The shape of every exported frame, taken from the first episode and checked on every other.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// Embodiment name.
    pub embodiment: String,
    /// Joint names, in state order.
    pub joint_names: Vec<String>,
    /// Whether the state carries an end-effector pose.
    pub has_ee: bool,
    /// Whether the state carries a gripper.
    pub has_gripper: bool,
    /// Names of the state values: joint positions, joint velocities, end-effector pose
    /// (position, quaternion), gripper width and force.
    pub state_names: Vec<String>,
    /// Names of the scene values: per object its position and quaternion; empty without
    /// objects.
    pub object_names: Vec<String>,
    /// Object names, in scene order.
    pub objects: Vec<String>,
    /// Which action is exported.
    pub action_view: ActionView,
    /// Names of the action values.
    pub action_names: Vec<String>,
    /// The native action space kind (for [`ActionView::Commanded`]).
    pub action_kind: ActionKind,
    /// RGB cameras (depth cameras are not exported).
    pub cameras: Vec<CameraSpec>,
}

/// One episode as flat per-frame arrays in a [`Layout`].
#[derive(Debug, Clone)]
pub struct Frames {
    /// Number of frames.
    pub len: usize,
    /// `len × state_names.len()`, row-major.
    pub state: Vec<f64>,
    /// `len × object_names.len()`, row-major.
    pub objects: Vec<f64>,
    /// `len × action_names.len()`, row-major.
    pub action: Vec<f64>,
    /// Reward per frame.
    pub reward: Vec<f64>,
    /// Success condition per frame.
    pub success: Vec<bool>,
}

/// The episodes an export covers: the reader and the chosen episodes, in commit order.
#[derive(Debug)]
pub struct Source {
    /// The opened dataset.
    pub reader: DatasetReader,
    /// Metadata of the chosen episodes, in commit order.
    pub episodes: Vec<EpisodeMeta>,
}

/// Opens `dataset` and picks the non-empty episodes `options` select. With `single_embodiment`
/// a dataset mixing embodiments needs `options.embodiment`.
pub fn select(
    dataset: &Path,
    options: &SourceOptions,
    single_embodiment: bool,
) -> Result<Source, ExportError> {
    let reader = DatasetReader::open(dataset)?;
    let empty = |reason: &str| ExportError::Empty {
        path: dataset.to_owned(),
        reason: reason.to_owned(),
    };
    if reader.episodes().is_empty() {
        return Err(empty("it holds no episodes"));
    }
    let available: Vec<String> = reader
        .episodes()
        .iter()
        .map(|m| m.embodiment.clone())
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    match &options.embodiment {
        Some(wanted) if !available.contains(wanted) => {
            return Err(ExportError::UnknownEmbodiment {
                wanted: wanted.clone(),
                available,
            });
        }
        None if single_embodiment && available.len() > 1 => {
            return Err(ExportError::MixedEmbodiments {
                embodiments: available,
            });
        }
        _ => {}
    }
    let episodes: Vec<EpisodeMeta> = reader
        .entries()
        .into_iter()
        .filter(|e| {
            options
                .embodiment
                .as_ref()
                .is_none_or(|w| *w == e.meta.embodiment)
        })
        .filter(|e| options.include_quarantined || !e.validation.is_quarantined())
        .filter(|e| e.meta.length > 0)
        .map(|e| e.meta.clone())
        .collect();
    if episodes.is_empty() {
        return Err(empty(
            "every selected episode is quarantined or has no steps (--include-quarantined \
             exports quarantined ones)",
        ));
    }
    Ok(Source { reader, episodes })
}

/// Fails unless `out` is missing or an empty directory; then creates it.
pub fn prepare_output(out: &Path) -> Result<(), ExportError> {
    if out.exists() {
        let mut entries = fs::read_dir(out).map_err(|e| ExportError::io(out, e))?;
        if entries.next().is_some() {
            return Err(ExportError::OutputNotEmpty {
                path: out.to_owned(),
            });
        }
    }
    fs::create_dir_all(out).map_err(|e| ExportError::io(out, e))
}

/// The RGB frame of `camera` in `images`.
pub fn camera_image<'a>(images: &'a [CameraImage], camera: &str) -> Option<&'a CameraImage> {
    images.iter().find(|i| i.camera == camera)
}

fn is_rgb(image: &CameraImage) -> bool {
    matches!(
        image.encoding,
        ImageEncoding::PngRgb8 | ImageEncoding::RawRgb8
    )
}

impl Layout {
    /// The layout of `episode` (its first step decides the optional parts).
    pub fn of(episode: &EpisodeRecord, action_view: ActionView) -> Result<Layout, ExportError> {
        let meta = &episode.meta;
        let Some(first) = episode.steps.first() else {
            return Err(ExportError::episode(&meta.episode_id, "it has no steps"));
        };
        let joints = &meta.joint_names;
        let mut state_names: Vec<String> = joints.iter().map(|j| format!("{j}.pos")).collect();
        state_names.extend(joints.iter().map(|j| format!("{j}.vel")));
        let has_ee = first.state.ee_pose.is_some();
        if has_ee {
            state_names.extend(
                ["ee.x", "ee.y", "ee.z", "ee.qx", "ee.qy", "ee.qz", "ee.qw"].map(String::from),
            );
        }
        let has_gripper = first.gripper.is_some();
        if has_gripper {
            state_names.extend(["gripper.width_m", "gripper.force_n"].map(String::from));
        }
        // Task objects only: distractors (`distractor-<i>`) vary in number from episode to
        // episode (randomisation), and a LeRobot feature has one fixed shape.
        let objects: Vec<String> = first
            .objects
            .iter()
            .filter(|o| !is_distractor(&o.name))
            .map(|o| o.name.clone())
            .collect();
        let object_names = objects
            .iter()
            .flat_map(|o| ["x", "y", "z", "qx", "qy", "qz", "qw"].map(|c| format!("{o}.{c}")))
            .collect();
        let space = &meta.action_space;
        let action_names = match action_view {
            ActionView::Commanded => match space.kind {
                ActionKind::Discrete { .. } => vec!["choice".to_owned()],
                _ => space.names.clone(),
            },
            ActionView::Standard => ["dx", "dy", "dz", "rx", "ry", "rz", "gripper"]
                .map(String::from)
                .to_vec(),
            ActionView::Executed => {
                let n = first.action_executed.len();
                if space.names.len() == n {
                    space.names.clone()
                } else {
                    (0..n).map(|k| format!("actuator_{k}")).collect()
                }
            }
        };
        let cameras = first
            .images
            .iter()
            .filter(|i| is_rgb(i))
            .map(|i| CameraSpec {
                name: i.camera.clone(),
                width: i.width,
                height: i.height,
            })
            .collect();
        Ok(Layout {
            embodiment: meta.embodiment.clone(),
            joint_names: joints.clone(),
            has_ee,
            has_gripper,
            state_names,
            object_names,
            objects,
            action_view,
            action_names,
            action_kind: space.kind,
            cameras,
        })
    }

    /// Checks that `episode` fits this layout and flattens it.
    pub fn frames(&self, episode: &EpisodeRecord) -> Result<Frames, ExportError> {
        let id = episode.meta.episode_id.as_str();
        let bad = |reason: String| ExportError::episode(id, reason);
        if episode.meta.embodiment != self.embodiment {
            return Err(bad(format!(
                "embodiment {} differs from the export's {}",
                episode.meta.embodiment, self.embodiment
            )));
        }
        if episode.meta.joint_names != self.joint_names {
            return Err(bad(format!(
                "joints {:?} differ from the first episode's {:?}",
                episode.meta.joint_names, self.joint_names
            )));
        }
        if self.action_view == ActionView::Commanded
            && (episode.meta.action_space.kind != self.action_kind
                || (!matches!(self.action_kind, ActionKind::Discrete { .. })
                    && episode.meta.action_space.names != self.action_names))
        {
            return Err(bad(
                "its action space differs from the first episode's (export the standardized \
                 view with --action standard to mix them)"
                    .into(),
            ));
        }
        let steps = &episode.steps;
        let n = steps.len();
        let mut frames = Frames {
            len: n,
            state: Vec::with_capacity(n * self.state_names.len()),
            objects: Vec::with_capacity(n * self.object_names.len()),
            action: Vec::with_capacity(n * self.action_names.len()),
            reward: Vec::with_capacity(n),
            success: Vec::with_capacity(n),
        };
        // Gripper command in force: open until the operator commands otherwise.
        let mut gripper = 0.0;
        for (i, step) in steps.iter().enumerate() {
            let at = |what: &str| bad(format!("step {i}: {what}"));
            let before = frames.state.len();
            frames.state.extend(&step.state.joint_positions);
            frames.state.extend(&step.state.joint_velocities);
            match (&step.state.ee_pose, self.has_ee) {
                (Some(p), true) => {
                    frames.state.extend(p.position);
                    frames.state.extend(p.orientation);
                }
                (None, false) => {}
                _ => return Err(at("end-effector pose present in some steps only")),
            }
            match (&step.gripper, self.has_gripper) {
                (Some(g), true) => frames.state.extend([g.width_m, g.force_n]),
                (None, false) => {}
                _ => return Err(at("gripper state present in some steps only")),
            }
            if frames.state.len() - before != self.state_names.len() {
                return Err(at(&format!(
                    "state has {} values, the layout {}",
                    frames.state.len() - before,
                    self.state_names.len()
                )));
            }
            let task_objects: Vec<_> = step
                .objects
                .iter()
                .filter(|o| !is_distractor(&o.name))
                .collect();
            if task_objects.len() != self.objects.len()
                || task_objects
                    .iter()
                    .zip(&self.objects)
                    .any(|(o, n)| o.name != *n)
            {
                return Err(at("its task objects differ from the first episode's"));
            }
            for o in task_objects {
                frames.objects.extend(o.pose.position);
                frames.objects.extend(o.pose.orientation);
            }
            let action = self.action(steps, i, step, &mut gripper);
            if action.len() != self.action_names.len() {
                return Err(at(&format!(
                    "action has {} values, the action space {}",
                    action.len(),
                    self.action_names.len()
                )));
            }
            frames.action.extend(action);
            for camera in &self.cameras {
                match camera_image(&step.images, &camera.name) {
                    Some(img)
                        if is_rgb(img)
                            && img.width == camera.width
                            && img.height == camera.height => {}
                    Some(_) => {
                        return Err(at(&format!(
                            "camera {} changes size or encoding",
                            camera.name
                        )));
                    }
                    None => return Err(at(&format!("no frame from camera {}", camera.name))),
                }
            }
            frames.reward.push(step.reward);
            frames.success.push(step.success);
        }
        Ok(frames)
    }

    /// The exported action of `steps[i]`; `gripper` is the gripper command in force (commands
    /// that leave the gripper alone hold it), updated here.
    fn action(&self, steps: &[Step], i: usize, step: &Step, gripper: &mut f64) -> Vec<f64> {
        let names = self.action_names.len();
        match self.action_view {
            ActionView::Standard => standard_action(steps, i).values.to_vec(),
            ActionView::Executed => step.action_executed.clone(),
            ActionView::Commanded => match &step.action_commanded {
                Some(ActionPayload::Discrete(k)) => vec![f64::from(*k)],
                Some(ActionPayload::EndEffectorDelta {
                    translation,
                    rotation,
                    gripper: g,
                }) => {
                    if let Some(g) = g {
                        *gripper = *g;
                    }
                    let mut v: Vec<f64> = translation.iter().chain(rotation).copied().collect();
                    if names > v.len() {
                        v.push(*gripper);
                    }
                    v
                }
                Some(payload) => {
                    let v = payload.values();
                    if self.action_kind == ActionKind::JointPositions
                        && v.len() > self.joint_names.len()
                        && let Some(g) = v.last()
                    {
                        *gripper = *g;
                    }
                    v
                }
                None => {
                    let mut v = match self.action_kind {
                        ActionKind::JointPositions => step.state.joint_positions.clone(),
                        _ => vec![0.0; names.saturating_sub(1)],
                    };
                    // The gripper dimension, if the space has one, holds its command.
                    if names > v.len() {
                        v.push(*gripper);
                    }
                    v.truncate(names);
                    v
                }
            },
        }
    }
}

/// Decodes an RGB camera frame to `height × width × 3` bytes.
pub fn rgb8(image: &CameraImage) -> Result<Vec<u8>, String> {
    let expected = u64::from(image.width) * u64::from(image.height) * 3;
    match image.encoding {
        ImageEncoding::RawRgb8 => {
            if image.data.len() as u64 != expected {
                return Err(format!(
                    "raw frame of {} bytes, expected {expected}",
                    image.data.len()
                ));
            }
            Ok(image.data.clone())
        }
        ImageEncoding::PngRgb8 => {
            let decoder = png::Decoder::new(std::io::Cursor::new(&image.data));
            let mut reader = decoder.read_info().map_err(|e| format!("bad PNG: {e}"))?;
            let size = reader
                .output_buffer_size()
                .ok_or_else(|| "PNG too large".to_owned())?;
            if size as u64 != expected {
                return Err(format!(
                    "PNG decodes to {size} bytes, expected {}x{} RGB8",
                    image.width, image.height
                ));
            }
            let mut buf = vec![0; size];
            let info = reader
                .next_frame(&mut buf)
                .map_err(|e| format!("bad PNG: {e}"))?;
            if info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Eight {
                return Err(format!(
                    "PNG is {:?}/{:?}, expected RGB8",
                    info.color_type, info.bit_depth
                ));
            }
            Ok(buf)
        }
        ImageEncoding::PngDepthMm16 => Err("depth frames are not RGB".into()),
    }
}

/// PNG bytes of an RGB camera frame (the stored bytes when it already is PNG).
pub fn png_bytes(image: &CameraImage) -> Result<Vec<u8>, String> {
    if image.encoding == ImageEncoding::PngRgb8 {
        return Ok(image.data.clone());
    }
    let raw = rgb8(image)?;
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, image.width, image.height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder
        .write_header()
        .map_err(|e| format!("PNG encoding: {e}"))?;
    writer
        .write_image_data(&raw)
        .map_err(|e| format!("PNG encoding: {e}"))?;
    writer.finish().map_err(|e| format!("PNG encoding: {e}"))?;
    Ok(out)
}

/// The LeRobot task string of an episode: its language instruction, or its task id when it has
/// none.
pub fn task_string(meta: &EpisodeMeta) -> &str {
    if meta.instruction.trim().is_empty() {
        &meta.task_id
    } else {
        &meta.instruction
    }
}

/// Episodes grouped by `(embodiment, task_id)`, each group in commit order.
pub fn by_embodiment_and_task(
    episodes: &[EpisodeMeta],
) -> BTreeMap<(String, String), Vec<EpisodeMeta>> {
    let mut groups: BTreeMap<(String, String), Vec<EpisodeMeta>> = BTreeMap::new();
    for m in episodes {
        groups
            .entry((m.embodiment.clone(), m.task_id.clone()))
            .or_default()
            .push(m.clone());
    }
    groups
}

/// Distractor objects of the randomised scene (`distractor-<i>`): left out of the export.
fn is_distractor(name: &str) -> bool {
    name.starts_with("distractor-")
}

#[cfg(test)]
mod tests {
    use super::*;
    use corral_wire::record::{ActionSpace, EpisodeOutcome, RobotState, StepTimes};

    fn step(i: u32, action: Option<ActionPayload>) -> Step {
        Step {
            episode_id: "e".into(),
            task_id: "t".into(),
            index: i,
            times: StepTimes {
                sim_time_s: 0.0,
                worker_wall_ns: 0,
                operator_sent_ns: None,
                worker_received_ns: None,
            },
            state: RobotState {
                joint_positions: vec![0.5],
                joint_velocities: vec![0.0],
                ee_pose: None,
            },
            gripper: None,
            action_commanded: action,
            action_seq: None,
            action_executed: vec![0.0],
            reward: 0.0,
            success: false,
            images: vec![],
            objects: vec![],
        }
    }

    fn ee(g: Option<f64>) -> Option<ActionPayload> {
        Some(ActionPayload::EndEffectorDelta {
            translation: [0.1, 0.2, 0.3],
            rotation: [0.0; 3],
            gripper: g,
        })
    }

    /// A command that leaves the gripper alone exports the gripper command in force.
    #[test]
    fn gripper_dimension_holds_the_last_command() {
        let steps = vec![step(0, None), step(1, ee(Some(1.0))), step(2, ee(None))];
        let names = ["dx", "dy", "dz", "rx", "ry", "rz", "gripper"].map(String::from);
        let episode = EpisodeRecord {
            meta: EpisodeMeta {
                episode_id: "e".into(),
                task_id: "t".into(),
                operator_id: "o".into(),
                proficiency: String::new(),
                embodiment: "arm".into(),
                instruction: String::new(),
                control_rate_hz: 10.0,
                seed: 0,
                success: false,
                outcome: EpisodeOutcome::Truncated,
                length: 3,
                started_at_ns: 0,
                ended_at_ns: 0,
                session_id: "s".into(),
                worker_id: "w".into(),
                software_version: String::new(),
                joint_names: vec!["j".into()],
                action_space: ActionSpace {
                    kind: ActionKind::EndEffectorDelta,
                    low: vec![0.0; 7],
                    high: vec![0.0; 7],
                    names: names.to_vec(),
                },
                env_config: String::new(),
                lockstep: false,
            },
            steps,
        };
        let layout = Layout::of(&episode, ActionView::Commanded).unwrap();
        let frames = layout.frames(&episode).unwrap();
        assert_eq!(frames.action[..7], [0.0; 7]);
        assert_eq!(frames.action[7..14], [0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0]);
        assert_eq!(frames.action[14..], [0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0]);
        assert_eq!(
            task_string(&episode.meta),
            "t",
            "no instruction: the task id"
        );
    }
}

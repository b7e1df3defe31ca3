//! The content hash that makes commits idempotent, and the content fingerprint that finds the
//! same demonstration under another id.
//!
//! `content_hash = hex(blake3(canonical(EpisodeRecord)))`, where the canonical encoding is the
//! wire protocol's bincode layout of the record (little-endian, fixed-width integers, `u64`
//! lengths before strings and vectors, none before fixed arrays, `u8` 0/1 before an option's
//! value, `u32` variant index before an enum's fields, `f64` as its IEEE-754 bits). It is the
//! body `corral_wire::encode` produces for `Message::EpisodeRecord`, without the version header
//! and message tag.
//!
//! The encoder is written out by hand rather than calling bincode so that it cannot fail and
//! never copies the camera frames; a test checks it byte for byte against bincode. Every struct
//! is destructured without `..`, so adding a field to a wire type is a compile error here until
//! the hash covers it.

use corral_wire::record::{
    ActionKind, ActionSpace, CameraImage, EpisodeMeta, EpisodeOutcome, GripperState, ImageEncoding,
    ObjectState, Pose, RobotState, Step, StepTimes,
};
use corral_wire::teleop_to_worker::ActionPayload;
use corral_wire::worker_to_archiver::EpisodeRecord;

/// Hex blake3 of the canonical encoding of `episode` (64 lowercase hex digits).
///
/// Deterministic: the same record always hashes the same, on any host, with any build of this
/// crate that reads the same format version.
pub fn content_hash(episode: &EpisodeRecord) -> String {
    let mut out = Canonical(blake3::Hasher::new());
    out.episode(episode);
    out.0.finalize().to_hex().to_string()
}

/// Prefix of the fingerprint's hash input, so that it can never equal a content hash.
const FINGERPRINT_DOMAIN: &[u8] = b"corral-fingerprint-v1\0";

/// Hex blake3 of what the episode *did*, independent of who, where and under which id: the
/// seed, the simulator configuration and, per step, the index, sim time, robot and object
/// state, gripper, commanded and executed action, reward and success flag
/// (`docs/dataset-format.md` §5.1). Ids, operator, session, worker, instruction, wall-clock
/// times, action sequence numbers and camera frames are left out: a copy of an episode under a
/// new id, re-tagged, re-encoded or re-timed, has the same fingerprint; two real
/// demonstrations never do.
pub fn content_fingerprint(episode: &EpisodeRecord) -> String {
    let mut out = Canonical(blake3::Hasher::new());
    out.0.put(FINGERPRINT_DOMAIN);
    out.fingerprint(episode);
    out.0.finalize().to_hex().to_string()
}

/// Writes the canonical encoding into a hasher (or, in tests, anything else).
pub(crate) struct Canonical<S: Sink>(pub(crate) S);

pub(crate) trait Sink {
    fn put(&mut self, bytes: &[u8]);
}

impl Sink for blake3::Hasher {
    fn put(&mut self, bytes: &[u8]) {
        self.update(bytes);
    }
}

impl Sink for Vec<u8> {
    fn put(&mut self, bytes: &[u8]) {
        self.extend_from_slice(bytes);
    }
}

impl<S: Sink> Canonical<S> {
    fn u8(&mut self, v: u8) {
        self.0.put(&[v]);
    }
    fn u32(&mut self, v: u32) {
        self.0.put(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.put(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.put(&v.to_bits().to_le_bytes());
    }
    fn bool(&mut self, v: bool) {
        self.u8(u8::from(v));
    }
    fn len(&mut self, n: usize) {
        // usize → u64 is lossless on every platform Rust supports.
        self.u64(n as u64);
    }
    fn bytes(&mut self, v: &[u8]) {
        self.len(v.len());
        self.0.put(v);
    }
    fn str(&mut self, v: &str) {
        self.bytes(v.as_bytes());
    }
    fn f64s(&mut self, v: &[f64]) {
        self.len(v.len());
        for x in v {
            self.f64(*x);
        }
    }
    fn f64_array(&mut self, v: &[f64]) {
        for x in v {
            self.f64(*x);
        }
    }
    fn strs(&mut self, v: &[String]) {
        self.len(v.len());
        for s in v {
            self.str(s);
        }
    }
    fn opt_u64(&mut self, v: Option<u64>) {
        match v {
            None => self.u8(0),
            Some(x) => {
                self.u8(1);
                self.u64(x);
            }
        }
    }

    pub(crate) fn episode(&mut self, episode: &EpisodeRecord) {
        let EpisodeRecord { meta, steps } = episode;
        self.meta(meta);
        self.len(steps.len());
        for step in steps {
            self.step(step);
        }
    }

    /// The fingerprint's input after its domain prefix (see [`content_fingerprint`]). Every
    /// field is named, so a new one is a compile error until it is decided here.
    pub(crate) fn fingerprint(&mut self, episode: &EpisodeRecord) {
        let EpisodeRecord { meta, steps } = episode;
        let EpisodeMeta {
            episode_id: _,
            task_id: _,
            operator_id: _,
            proficiency: _,
            embodiment: _,
            instruction: _,
            control_rate_hz: _,
            seed,
            success: _,
            outcome: _,
            length: _,
            started_at_ns: _,
            ended_at_ns: _,
            session_id: _,
            worker_id: _,
            software_version: _,
            joint_names: _,
            action_space: _,
            env_config,
            lockstep: _,
        } = meta;
        self.u64(*seed);
        self.str(env_config);
        self.len(steps.len());
        for step in steps {
            let Step {
                episode_id: _,
                task_id: _,
                index,
                times,
                state,
                gripper,
                action_commanded,
                action_seq: _,
                action_executed,
                reward,
                success,
                images: _,
                objects,
            } = step;
            self.u32(*index);
            self.f64(times.sim_time_s);
            self.robot_state(state);
            self.gripper(gripper.as_ref());
            self.opt_action(action_commanded.as_ref());
            self.f64s(action_executed);
            self.f64(*reward);
            self.bool(*success);
            self.objects(objects);
        }
    }

    fn robot_state(&mut self, state: &RobotState) {
        let RobotState {
            joint_positions,
            joint_velocities,
            ee_pose,
        } = state;
        self.f64s(joint_positions);
        self.f64s(joint_velocities);
        match ee_pose {
            None => self.u8(0),
            Some(Pose {
                position,
                orientation,
            }) => {
                self.u8(1);
                self.f64_array(position);
                self.f64_array(orientation);
            }
        }
    }

    fn gripper(&mut self, gripper: Option<&GripperState>) {
        match gripper {
            None => self.u8(0),
            Some(GripperState { width_m, force_n }) => {
                self.u8(1);
                self.f64(*width_m);
                self.f64(*force_n);
            }
        }
    }

    fn opt_action(&mut self, action: Option<&ActionPayload>) {
        match action {
            None => self.u8(0),
            Some(action) => {
                self.u8(1);
                self.action(action);
            }
        }
    }

    fn objects(&mut self, objects: &[ObjectState]) {
        self.len(objects.len());
        for ObjectState { name, pose } in objects {
            self.str(name);
            self.f64_array(&pose.position);
            self.f64_array(&pose.orientation);
        }
    }

    fn meta(&mut self, meta: &EpisodeMeta) {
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
        self.str(episode_id);
        self.str(task_id);
        self.str(operator_id);
        self.str(proficiency);
        self.str(embodiment);
        self.str(instruction);
        self.f64(*control_rate_hz);
        self.u64(*seed);
        self.bool(*success);
        self.u32(match outcome {
            EpisodeOutcome::Success => 0,
            EpisodeOutcome::Failure => 1,
            EpisodeOutcome::Truncated => 2,
            EpisodeOutcome::Aborted => 3,
        });
        self.u32(*length);
        self.u64(*started_at_ns);
        self.u64(*ended_at_ns);
        self.str(session_id);
        self.str(worker_id);
        self.str(software_version);
        self.strs(joint_names);
        self.action_space(action_space);
        self.str(env_config);
        self.bool(*lockstep);
    }

    fn action_space(&mut self, space: &ActionSpace) {
        let ActionSpace {
            kind,
            low,
            high,
            names,
        } = space;
        match kind {
            ActionKind::JointEfforts => self.u32(0),
            ActionKind::JointPositions => self.u32(1),
            ActionKind::EndEffectorDelta => self.u32(2),
            ActionKind::Gripper => self.u32(3),
            ActionKind::Discrete { n } => {
                self.u32(4);
                self.u32(*n);
            }
        }
        self.f64s(low);
        self.f64s(high);
        self.strs(names);
    }

    fn step(&mut self, step: &Step) {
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
        self.str(episode_id);
        self.str(task_id);
        self.u32(*index);
        let StepTimes {
            sim_time_s,
            worker_wall_ns,
            operator_sent_ns,
            worker_received_ns,
        } = times;
        self.f64(*sim_time_s);
        self.u64(*worker_wall_ns);
        self.opt_u64(*operator_sent_ns);
        self.opt_u64(*worker_received_ns);
        self.robot_state(state);
        self.gripper(gripper.as_ref());
        self.opt_action(action_commanded.as_ref());
        self.opt_u64(*action_seq);
        self.f64s(action_executed);
        self.f64(*reward);
        self.bool(*success);
        self.len(images.len());
        for image in images {
            self.image(image);
        }
        self.objects(objects);
    }

    fn action(&mut self, action: &ActionPayload) {
        match action {
            ActionPayload::JointPositions(v) => {
                self.u32(0);
                self.f64s(v);
            }
            ActionPayload::EndEffectorDelta {
                translation,
                rotation,
                gripper,
            } => {
                self.u32(1);
                self.f64_array(translation);
                self.f64_array(rotation);
                match gripper {
                    None => self.u8(0),
                    Some(g) => {
                        self.u8(1);
                        self.f64(*g);
                    }
                }
            }
            ActionPayload::Gripper(g) => {
                self.u32(2);
                self.f64(*g);
            }
            ActionPayload::Discrete(choice) => {
                self.u32(3);
                self.u32(*choice);
            }
            ActionPayload::JointEfforts(v) => {
                self.u32(4);
                self.f64s(v);
            }
        }
    }

    fn image(&mut self, image: &CameraImage) {
        let CameraImage {
            camera,
            width,
            height,
            encoding,
            data,
        } = image;
        self.str(camera);
        self.u32(*width);
        self.u32(*height);
        self.u32(match encoding {
            ImageEncoding::PngRgb8 => 0,
            ImageEncoding::PngDepthMm16 => 1,
            ImageEncoding::RawRgb8 => 2,
        });
        self.bytes(data);
    }
}

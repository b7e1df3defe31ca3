//! proptest strategies for every type of the protocol, and one sample value of every `Message`
//! variant for the tests that want full coverage without randomness.
//!
//! Floats never include NaN here, so that `decode(encode(m)) == m` can use `PartialEq`; NaN
//! payloads are covered separately (`roundtrip::nan_round_trips_bit_exact`).

use corral_wire::Message;
use corral_wire::auth::{CommitReceipt, SessionGrant, SignedGrant, SignedReceipt};
use corral_wire::coordinator_to_client::{OperatorStatus, PlanRowStatus, Status, WorkerStatus};
use corral_wire::coordinator_to_worker::{
    CloseSession, OpenSession, OpenSessionReply, SessionLimits,
};
use corral_wire::provenance::{EpisodeStatement, KeyRotation, Signed, WorkerKey, WorkerKeyList};
use corral_wire::record::{
    ActionKind, ActionSpace, CameraImage, EpisodeMeta, EpisodeOutcome, GripperState, ImageEncoding,
    ObjectState, Pose, RobotState, Step, StepTimes,
};
use corral_wire::teleop_to_coordinator::{Assignment, Join, JoinReply};
use corral_wire::teleop_to_worker::{Action, ActionPayload, ControlCommand, SessionControl};
use corral_wire::worker_to_archiver::{CommitReply, EpisodeRecord, SignedEpisode};
use corral_wire::worker_to_coordinator::{ArchiverHello, EpisodeReport, WorkerHello};
use corral_wire::worker_to_teleop::{Observation, SessionEvent, SessionEventKind};
use proptest::collection::vec;
use proptest::option;
use proptest::prelude::*;

/// Any string, including non-ASCII and empty.
pub fn text() -> impl Strategy<Value = String> {
    ".{0,12}"
}

/// Any f64 but NaN: zeros of both signs, subnormals, infinities, normals.
pub fn real() -> impl Strategy<Value = f64> {
    any::<f64>().prop_filter("NaN != NaN", |x| !x.is_nan())
}

fn reals(max: usize) -> impl Strategy<Value = Vec<f64>> {
    vec(real(), 0..max)
}

fn texts(max: usize) -> impl Strategy<Value = Vec<String>> {
    vec(text(), 0..max)
}

pub fn pose() -> impl Strategy<Value = Pose> {
    ([real(), real(), real()], [real(), real(), real(), real()]).prop_map(
        |(position, orientation)| Pose {
            position,
            orientation,
        },
    )
}

pub fn robot_state() -> impl Strategy<Value = RobotState> {
    (reals(6), reals(6), option::of(pose())).prop_map(
        |(joint_positions, joint_velocities, ee_pose)| RobotState {
            joint_positions,
            joint_velocities,
            ee_pose,
        },
    )
}

pub fn gripper_state() -> impl Strategy<Value = GripperState> {
    (real(), real()).prop_map(|(width_m, force_n)| GripperState { width_m, force_n })
}

pub fn image_encoding() -> impl Strategy<Value = ImageEncoding> {
    prop_oneof![
        Just(ImageEncoding::PngRgb8),
        Just(ImageEncoding::PngDepthMm16),
        Just(ImageEncoding::RawRgb8),
    ]
}

pub fn camera_image() -> impl Strategy<Value = CameraImage> {
    (
        text(),
        any::<u32>(),
        any::<u32>(),
        image_encoding(),
        vec(any::<u8>(), 0..48),
    )
        .prop_map(|(camera, width, height, encoding, data)| CameraImage {
            camera,
            width,
            height,
            encoding,
            data,
        })
}

pub fn step_times() -> impl Strategy<Value = StepTimes> {
    (
        real(),
        any::<u64>(),
        option::of(any::<u64>()),
        option::of(any::<u64>()),
    )
        .prop_map(
            |(sim_time_s, worker_wall_ns, operator_sent_ns, worker_received_ns)| StepTimes {
                sim_time_s,
                worker_wall_ns,
                operator_sent_ns,
                worker_received_ns,
            },
        )
}

pub fn action_payload() -> impl Strategy<Value = ActionPayload> {
    prop_oneof![
        reals(8).prop_map(ActionPayload::JointPositions),
        (
            [real(), real(), real()],
            [real(), real(), real()],
            option::of(real())
        )
            .prop_map(|(translation, rotation, gripper)| {
                ActionPayload::EndEffectorDelta {
                    translation,
                    rotation,
                    gripper,
                }
            }),
        real().prop_map(ActionPayload::Gripper),
        any::<u32>().prop_map(ActionPayload::Discrete),
        reals(8).prop_map(ActionPayload::JointEfforts),
    ]
}

pub fn action_kind() -> impl Strategy<Value = ActionKind> {
    prop_oneof![
        Just(ActionKind::JointEfforts),
        Just(ActionKind::JointPositions),
        Just(ActionKind::EndEffectorDelta),
        Just(ActionKind::Gripper),
        any::<u32>().prop_map(|n| ActionKind::Discrete { n }),
    ]
}

pub fn action_space() -> impl Strategy<Value = ActionSpace> {
    (action_kind(), reals(4), reals(4), texts(4)).prop_map(|(kind, low, high, names)| ActionSpace {
        kind,
        low,
        high,
        names,
    })
}

pub fn episode_outcome() -> impl Strategy<Value = EpisodeOutcome> {
    prop_oneof![
        Just(EpisodeOutcome::Success),
        Just(EpisodeOutcome::Failure),
        Just(EpisodeOutcome::Truncated),
        Just(EpisodeOutcome::Aborted),
    ]
}

pub fn step() -> impl Strategy<Value = Step> {
    (
        (text(), text(), any::<u32>(), step_times(), robot_state()),
        (
            option::of(gripper_state()),
            option::of(action_payload()),
            option::of(any::<u64>()),
            reals(6),
            real(),
            any::<bool>(),
            vec(camera_image(), 0..3),
        ),
        vec(object_state(), 0..3),
    )
        .prop_map(
            |(
                (episode_id, task_id, index, times, state),
                (gripper, action_commanded, action_seq, action_executed, reward, success, images),
                objects,
            )| Step {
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
            },
        )
}

pub fn object_state() -> impl Strategy<Value = ObjectState> {
    (text(), pose()).prop_map(|(name, pose)| ObjectState { name, pose })
}

pub fn episode_meta() -> impl Strategy<Value = EpisodeMeta> {
    (
        (text(), text(), text(), text(), text(), text()),
        (
            real(),
            any::<u64>(),
            any::<bool>(),
            episode_outcome(),
            any::<u32>(),
            any::<u64>(),
        ),
        (
            any::<u64>(),
            text(),
            text(),
            text(),
            texts(6),
            action_space(),
        ),
        (text(), any::<bool>()),
    )
        .prop_map(
            |(
                (episode_id, task_id, operator_id, proficiency, embodiment, instruction),
                (control_rate_hz, seed, success, outcome, length, started_at_ns),
                (ended_at_ns, session_id, worker_id, software_version, joint_names, action_space),
                (env_config, lockstep),
            )| EpisodeMeta {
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
            },
        )
}

pub fn action() -> impl Strategy<Value = Action> {
    (
        text(),
        text(),
        text(),
        any::<u64>(),
        any::<u64>(),
        action_payload(),
        key32(),
    )
        .prop_map(
            |(session_id, episode_id, operator_id, seq, sent_at_ns, payload, mac)| Action {
                session_id,
                episode_id,
                operator_id,
                seq,
                sent_at_ns,
                payload,
                mac,
            },
        )
}

pub fn control_command() -> impl Strategy<Value = ControlCommand> {
    prop_oneof![
        Just(ControlCommand::StartEpisode),
        Just(ControlCommand::Discard),
        Just(ControlCommand::EndSession),
        Just(ControlCommand::EndEpisode),
    ]
}

pub fn session_control() -> impl Strategy<Value = SessionControl> {
    (text(), text(), control_command(), any::<u64>(), key32()).prop_map(
        |(session_id, operator_id, command, seq, mac)| SessionControl {
            session_id,
            operator_id,
            command,
            seq,
            mac,
        },
    )
}

pub fn observation() -> impl Strategy<Value = Observation> {
    (
        (
            text(),
            text(),
            any::<u32>(),
            option::of(any::<u64>()),
            real(),
            any::<u64>(),
        ),
        (
            robot_state(),
            option::of(gripper_state()),
            option::of(camera_image()),
            real(),
            any::<bool>(),
            any::<bool>(),
        ),
        vec(object_state(), 0..3),
    )
        .prop_map(
            |(
                (session_id, episode_id, step, last_action_seq, episode_time_s, worker_wall_ns),
                (state, gripper, image, reward, success, done),
                objects,
            )| Observation {
                session_id,
                episode_id,
                step,
                last_action_seq,
                episode_time_s,
                worker_wall_ns,
                state,
                gripper,
                image,
                reward,
                success,
                done,
                objects,
            },
        )
}

pub fn session_event_kind() -> impl Strategy<Value = SessionEventKind> {
    prop_oneof![
        (text(), text(), any::<u64>(), any::<u32>()).prop_map(
            |(episode_id, instruction, seed, index)| SessionEventKind::EpisodeStarted {
                episode_id,
                instruction,
                seed,
                index,
            }
        ),
        (text(), episode_outcome(), any::<u32>()).prop_map(|(episode_id, outcome, steps)| {
            SessionEventKind::EpisodeEnded {
                episode_id,
                outcome,
                steps,
            }
        }),
        text().prop_map(|message| SessionEventKind::Warning { message }),
        (text(), any::<u32>()).prop_map(|(reason, episodes_recorded)| {
            SessionEventKind::SessionClosed {
                reason,
                episodes_recorded,
            }
        }),
        assignment().prop_map(|assignment| SessionEventKind::Reassigned { assignment }),
        (any::<u64>(), real()).prop_map(|(ends_at_ns, grace_s)| SessionEventKind::Limits {
            ends_at_ns,
            grace_s
        }),
    ]
}

pub fn session_event() -> impl Strategy<Value = SessionEvent> {
    (text(), any::<u64>(), session_event_kind(), key32()).prop_map(
        |(session_id, at_ns, kind, mac)| SessionEvent {
            session_id,
            at_ns,
            kind,
            mac,
        },
    )
}

pub fn join() -> impl Strategy<Value = Join> {
    (text(), text(), text(), text()).prop_map(|(operator_id, token, client, software_version)| {
        Join {
            operator_id,
            token,
            client,
            software_version,
        }
    })
}

pub fn assignment() -> impl Strategy<Value = Assignment> {
    (
        (text(), text(), text(), text(), text(), text()),
        (real(), any::<u32>(), action_space(), any::<bool>(), key32()),
    )
        .prop_map(
            |(
                (session_id, operator_id, worker_id, task_id, embodiment, instruction),
                (control_rate_hz, max_episodes, action_space, lockstep, capability),
            )| Assignment {
                session_id,
                operator_id,
                worker_id,
                task_id,
                embodiment,
                instruction,
                control_rate_hz,
                max_episodes,
                action_space,
                lockstep,
                capability,
            },
        )
}

pub fn key32() -> impl Strategy<Value = [u8; 32]> {
    any::<[u8; 32]>()
}

pub fn signature() -> impl Strategy<Value = Vec<u8>> {
    vec(any::<u8>(), 0..70)
}

pub fn session_grant() -> impl Strategy<Value = SessionGrant> {
    (
        (text(), text(), text(), text(), text(), text()),
        (
            any::<u64>(),
            any::<u32>(),
            any::<bool>(),
            real(),
            session_limits(),
        ),
        (
            key32(),
            key32(),
            key32(),
            key32(),
            key32(),
            any::<u64>(),
            any::<u64>(),
        ),
    )
        .prop_map(
            |(
                (operator_id, proficiency, session_id, worker_id, task_id, embodiment),
                (seed_base, max_episodes, lockstep, control_rate_hz, limits),
                (
                    env_options_hash,
                    capability_hash,
                    event_key_hash,
                    archiver_key,
                    worker_key,
                    issued_at_ns,
                    expires_at_ns,
                ),
            )| SessionGrant {
                operator_id,
                proficiency,
                session_id,
                worker_id,
                task_id,
                embodiment,
                seed_base,
                max_episodes,
                lockstep,
                control_rate_hz,
                limits,
                env_options_hash,
                capability_hash,
                event_key_hash,
                archiver_key,
                worker_key,
                issued_at_ns,
                expires_at_ns,
            },
        )
}

pub fn signed_grant() -> impl Strategy<Value = SignedGrant> {
    (session_grant(), key32(), signature()).prop_map(|(grant, signer, signature)| SignedGrant {
        grant,
        signer,
        signature,
    })
}

pub fn signed_receipt() -> impl Strategy<Value = SignedReceipt> {
    (
        (text(), text(), text(), text(), text()),
        (
            episode_outcome(),
            any::<bool>(),
            any::<u32>(),
            any::<bool>(),
            any::<u64>(),
        ),
        key32(),
        signature(),
        key32(),
    )
        .prop_map(
            |(
                (episode_id, session_id, operator_id, task_id, embodiment),
                (outcome, success, length, quarantined, at_ns),
                signer,
                signature,
                content_hash,
            )| SignedReceipt {
                receipt: CommitReceipt {
                    episode_id,
                    session_id,
                    operator_id,
                    task_id,
                    embodiment,
                    outcome,
                    success,
                    length,
                    content_hash,
                    quarantined,
                    at_ns,
                },
                signer,
                signature,
            },
        )
}

pub fn archiver_hello() -> impl Strategy<Value = ArchiverHello> {
    (key32(), text()).prop_map(|(archiver_key, software_version)| ArchiverHello {
        archiver_key,
        software_version,
    })
}

pub fn join_reply() -> impl Strategy<Value = JoinReply> {
    prop_oneof![
        assignment().prop_map(JoinReply::Assigned),
        text().prop_map(|reason| JoinReply::Refused { reason }),
        (text(), any::<bool>()).prop_map(|(reason, retry)| JoinReply::NoWork { reason, retry }),
    ]
}

pub fn worker_hello() -> impl Strategy<Value = WorkerHello> {
    (
        (text(), any::<u32>(), texts(4), texts(4), text()),
        key32(),
        option::of(signed(key_rotation())),
    )
        .prop_map(
            |(
                (worker_id, capacity, embodiments, active_sessions, software_version),
                worker_key,
                key_rotation,
            )| WorkerHello {
                worker_id,
                capacity,
                embodiments,
                active_sessions,
                software_version,
                worker_key,
                key_rotation,
            },
        )
}

pub fn signed<T: std::fmt::Debug + Clone>(
    value: impl Strategy<Value = T>,
) -> impl Strategy<Value = Signed<T>> {
    (value, key32(), signature()).prop_map(|(value, signer, signature)| Signed {
        value,
        signer,
        signature,
    })
}

pub fn key_rotation() -> impl Strategy<Value = KeyRotation> {
    (key32(), key32(), any::<u64>()).prop_map(|(old, new, at_ns)| KeyRotation { old, new, at_ns })
}

pub fn worker_key_list() -> impl Strategy<Value = WorkerKeyList> {
    (
        any::<u64>(),
        vec(
            (
                text(),
                key32(),
                any::<u64>(),
                option::of(any::<u64>()),
                text(),
            ),
            0..3,
        ),
    )
        .prop_map(|(issued_at_ns, keys)| WorkerKeyList {
            issued_at_ns,
            keys: keys
                .into_iter()
                .map(
                    |(worker_id, key, valid_from_ns, valid_until_ns, bound_by)| WorkerKey {
                        worker_id,
                        key,
                        valid_from_ns,
                        valid_until_ns,
                        bound_by,
                    },
                )
                .collect(),
        })
}

pub fn signed_episode() -> impl Strategy<Value = SignedEpisode> {
    (
        episode_record(),
        (
            text(),
            any::<u32>(),
            text(),
            key32(),
            signed_grant(),
            any::<u64>(),
        ),
        signature(),
        key32(),
        signed(worker_key_list()),
        vec(signed(key_rotation()), 0..2),
    )
        .prop_map(
            |(
                record,
                (episode_id, episode_index, worker_id, content_hash, grant, signed_at_ns),
                signature,
                signer,
                worker_keys,
                coordinator_rotations,
            )| SignedEpisode {
                record,
                statement: Signed {
                    value: EpisodeStatement {
                        episode_id,
                        episode_index,
                        worker_id,
                        content_hash,
                        grant,
                        signed_at_ns,
                    },
                    signer,
                    signature,
                },
                worker_keys,
                coordinator_rotations,
            },
        )
}

pub fn session_limits() -> impl Strategy<Value = SessionLimits> {
    prop_oneof![
        Just(SessionLimits::NONE),
        (any::<u64>(), real(), any::<u64>()).prop_map(|(ends_at_ns, grace_s, warn_at_ns)| {
            SessionLimits {
                ends_at_ns,
                grace_s,
                warn_at_ns,
            }
        }),
    ]
}

pub fn open_session() -> impl Strategy<Value = OpenSession> {
    (
        assignment(),
        text(),
        any::<u64>(),
        session_limits(),
        text(),
        signed_grant(),
        key32(),
        (signed(worker_key_list()), vec(signed(key_rotation()), 0..2)),
    )
        .prop_map(
            |(
                assignment,
                proficiency,
                seed_base,
                limits,
                env_options,
                grant,
                event_key,
                (worker_keys, coordinator_rotations),
            )| {
                OpenSession {
                    assignment,
                    proficiency,
                    seed_base,
                    limits,
                    env_options,
                    grant,
                    event_key,
                    worker_keys,
                    coordinator_rotations,
                }
            },
        )
}

pub fn open_session_reply() -> impl Strategy<Value = OpenSessionReply> {
    prop_oneof![
        (text(), action_space()).prop_map(|(instruction, action_space)| OpenSessionReply::Opened {
            instruction,
            action_space
        }),
        text().prop_map(|reason| OpenSessionReply::Refused { reason }),
    ]
}

pub fn close_session() -> impl Strategy<Value = CloseSession> {
    (text(), text(), any::<bool>()).prop_map(|(session_id, reason, after_episode)| CloseSession {
        session_id,
        reason,
        after_episode,
    })
}

pub fn episode_record() -> impl Strategy<Value = EpisodeRecord> {
    (episode_meta(), vec(step(), 0..3)).prop_map(|(meta, steps)| EpisodeRecord { meta, steps })
}

pub fn commit_reply() -> impl Strategy<Value = CommitReply> {
    prop_oneof![
        (text(), signed_receipt()).prop_map(|(episode_id, receipt)| CommitReply::Committed {
            episode_id,
            receipt
        }),
        (text(), signed_receipt()).prop_map(|(episode_id, receipt)| {
            CommitReply::AlreadyCommitted {
                episode_id,
                receipt,
            }
        }),
        (text(), text())
            .prop_map(|(episode_id, reason)| CommitReply::Failed { episode_id, reason }),
    ]
}

pub fn episode_report() -> impl Strategy<Value = EpisodeReport> {
    (episode_meta(), any::<bool>(), option::of(signed_receipt())).prop_map(
        |(meta, committed, receipt)| EpisodeReport {
            meta,
            committed,
            receipt,
        },
    )
}

pub fn operator_status() -> impl Strategy<Value = OperatorStatus> {
    (
        (text(), text(), text(), option::of(text())),
        (option::of(real()), option::of(real()), real(), any::<u32>()),
    )
        .prop_map(
            |(
                (operator_id, proficiency, state, session_id),
                (session_left_s, break_left_s, today_s, committed),
            )| OperatorStatus {
                operator_id,
                proficiency,
                state,
                session_id,
                session_left_s,
                break_left_s,
                today_s,
                committed,
            },
        )
}

pub fn plan_row_status() -> impl Strategy<Value = PlanRowStatus> {
    (
        (text(), text(), any::<u32>(), any::<u32>()),
        (any::<u32>(), any::<u32>(), any::<u32>(), real()),
    )
        .prop_map(
            |(
                (task_id, embodiment, target, successes),
                (committed, operators, min_operators, top_share),
            )| PlanRowStatus {
                task_id,
                embodiment,
                target,
                successes,
                committed,
                operators,
                min_operators,
                top_share,
            },
        )
}

pub fn worker_status() -> impl Strategy<Value = WorkerStatus> {
    (text(), any::<u32>(), any::<u32>()).prop_map(|(worker_id, capacity, sessions)| WorkerStatus {
        worker_id,
        capacity,
        sessions,
    })
}

pub fn status() -> impl Strategy<Value = Status> {
    (
        any::<u64>(),
        vec(operator_status(), 0..4),
        vec(plan_row_status(), 0..4),
        vec(worker_status(), 0..4),
        any::<bool>(),
    )
        .prop_map(|(at_ns, operators, plan, workers, plan_complete)| Status {
            at_ns,
            operators,
            plan,
            workers,
            plan_complete,
        })
}

/// Any message, every variant equally likely.
pub fn message() -> impl Strategy<Value = Message> {
    prop_oneof![
        action().prop_map(Message::Action),
        observation().prop_map(Message::Observation),
        session_control().prop_map(Message::SessionControl),
        session_event().prop_map(Message::SessionEvent),
        join().prop_map(Message::Join),
        join_reply().prop_map(Message::JoinReply),
        worker_hello().prop_map(Message::WorkerHello),
        open_session().prop_map(|o| Message::OpenSession(Box::new(o))),
        open_session_reply().prop_map(Message::OpenSessionReply),
        close_session().prop_map(Message::CloseSession),
        episode_record().prop_map(|r| Message::EpisodeRecord(Box::new(r))),
        commit_reply().prop_map(Message::CommitReply),
        episode_report().prop_map(|r| Message::EpisodeReport(Box::new(r))),
        Just(Message::Ack),
        text().prop_map(|reason| Message::Refused { reason }),
        Just(Message::StatusRequest),
        status().prop_map(|s| Message::Status(Box::new(s))),
        archiver_hello().prop_map(Message::ArchiverHello),
        signed_episode().prop_map(|e| Message::SignedEpisode(Box::new(e))),
    ]
}

/// Every `Message` variant name, in tag order (the `u32` after the version header).
pub const MESSAGE_KINDS: [&str; 19] = [
    "Action",
    "Observation",
    "SessionControl",
    "SessionEvent",
    "Join",
    "JoinReply",
    "WorkerHello",
    "OpenSession",
    "OpenSessionReply",
    "CloseSession",
    "EpisodeRecord",
    "CommitReply",
    "EpisodeReport",
    "Ack",
    "Refused",
    "StatusRequest",
    "Status",
    "ArchiverHello",
    "SignedEpisode",
];

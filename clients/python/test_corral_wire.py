"""Checks corral_wire.py against the hex test vectors of docs/protocol.md.

The same vectors are checked against the Rust codec by `cargo test -p corral-wire`
(`doc_test_vectors_match_the_codec` in crates/corral-wire/src/codec.rs), so passing both means
Python and Rust agree byte for byte. Run with `python3 clients/python/test_corral_wire.py` or
`python3 -m pytest clients/python`.
"""

import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

import corral_wire as cw  # noqa: E402

PROTOCOL_MD = pathlib.Path(__file__).resolve().parents[2] / "docs" / "protocol.md"

S1 = dict(session_id="s1", episode_id="s1-e000", operator_id="alice", sent_at_ns=1_700_000_000_000_000_000)
AT_NS = 1_700_000_000_000_000_000


def doc_vectors():
    """Every ```hex NAME block: whitespace and `#` comments are not part of the bytes."""
    vectors = {}
    lines = iter(PROTOCOL_MD.read_text(encoding="utf-8").splitlines())
    for line in lines:
        line = line.strip()
        if not line.startswith("```hex "):
            continue
        name = line[len("```hex ") :].strip()
        digits = []
        for body in lines:
            if body.lstrip().startswith("```"):
                break
            digits.append("".join(body.split("#", 1)[0].split()))
        assert name not in vectors, f"vector {name} twice"
        vectors[name] = bytes.fromhex("".join(digits))
    return vectors


VECTORS = doc_vectors()

# The values here are the ones in `vector_values` of crates/corral-wire/src/codec.rs.
ENCODED = {
    "action-joint-efforts": lambda: cw.encode_action(seq=7, payload=cw.joint_efforts([0.5]), **S1),
    "action-discrete": lambda: cw.encode_action(seq=8, payload=cw.discrete(1), **S1),
    "action-end-effector-delta": lambda: cw.encode_action(
        seq=9, payload=cw.end_effector_delta([0.25, 0.0, -0.125], [0.0, 0.0, 0.5], 1.0), **S1
    ),
    "action-end-effector-delta-no-gripper": lambda: cw.encode_action(
        seq=10, payload=cw.end_effector_delta([0.25, 0.0, -0.125], [0.0, 0.0, 0.5]), **S1
    ),
    "action-joint-positions": lambda: cw.encode_action(
        seq=11, payload=cw.joint_positions([0.0, -1.5]), **S1
    ),
    "action-gripper": lambda: cw.encode_action(seq=12, payload=cw.gripper(0.75), **S1),
    "session-control-start-episode": lambda: cw.encode_session_control("s1", "alice", "StartEpisode"),
    "session-control-discard": lambda: cw.encode_session_control("s1", "alice", "Discard"),
    "session-control-end-session": lambda: cw.encode_session_control("s1", "alice", "EndSession"),
    "session-control-end-episode": lambda: cw.encode_session_control("s1", "alice", "EndEpisode"),
    "join": lambda: cw.encode_join("alice", "secret", "python", "0.1.0"),
}


def _event(kind):
    return {"session_id": "s1", "at_ns": AT_NS, "kind": kind}


PENDULUM = {
    "session_id": "s1",
    "operator_id": "alice",
    "worker_id": "w1",
    "task_id": "pendulum-swingup",
    "embodiment": "pendulum",
    "instruction": "swing the pendulum up",
    "control_rate_hz": 50.0,
    "max_episodes": 10,
    "action_space": {
        "kind": {"type": "JointEfforts"},
        "low": [-2.0],
        "high": [2.0],
        "names": ["hinge"],
    },
    "lockstep": False,
}

CARTPOLE = {
    "session_id": "s2",
    "operator_id": "bob",
    "worker_id": "w2",
    "task_id": "cartpole-balance",
    "embodiment": "cartpole",
    "instruction": "keep the pole up",
    "control_rate_hz": 20.0,
    "max_episodes": 3,
    "action_space": {"kind": {"type": "Discrete", "n": 2}, "low": [], "high": [], "names": ["push"]},
    "lockstep": True,
}

DECODED = {
    "observation": (
        "Observation",
        {
            "session_id": "s1",
            "episode_id": "s1-e000",
            "step": 3,
            "last_action_seq": 7,
            "episode_time_s": 0.125,
            "worker_wall_ns": 1_700_000_000_050_000_000,
            "state": {
                "joint_positions": [0.5],
                "joint_velocities": [-0.25],
                "ee_pose": {"position": [0.5, 0.0, 1.0], "orientation": [0.0, 0.0, 0.0, 1.0]},
            },
            "gripper": {"width_m": 0.0625, "force_n": 2.5},
            "image": {
                "camera": "front",
                "width": 2,
                "height": 1,
                "encoding": "RawRgb8",
                "data": bytes([255, 0, 0, 0, 255, 0]),
            },
            "reward": 1.0,
            "success": True,
            "done": False,
            "objects": [
                {"name": "cube", "pose": {"position": [0.5, 0.0, 0.02], "orientation": [0.0, 0.0, 0.0, 1.0]}}
            ],
        },
    ),
    "observation-minimal": (
        "Observation",
        {
            "session_id": "s1",
            "episode_id": "s1-e000",
            "step": 0,
            "last_action_seq": None,
            "episode_time_s": 0.0,
            "worker_wall_ns": AT_NS,
            "state": {"joint_positions": [0.0, 0.0], "joint_velocities": [0.0, 0.0], "ee_pose": None},
            "gripper": None,
            "image": None,
            "reward": 0.0,
            "success": False,
            "done": True,
            "objects": [],
        },
    ),
    "session-event-episode-started": (
        "SessionEvent",
        _event(
            {
                "type": "EpisodeStarted",
                "episode_id": "s1-e000",
                "instruction": "swing the pendulum up",
                "seed": 42,
                "index": 0,
            }
        ),
    ),
    "session-event-episode-ended": (
        "SessionEvent",
        _event({"type": "EpisodeEnded", "episode_id": "s1-e000", "outcome": "Success", "steps": 200}),
    ),
    "session-event-warning": (
        "SessionEvent",
        _event({"type": "Warning", "message": "session ends in 60 s"}),
    ),
    "session-event-session-closed": (
        "SessionEvent",
        _event({"type": "SessionClosed", "reason": "operator ended the session", "episodes_recorded": 2}),
    ),
    "session-event-reassigned": (
        "SessionEvent",
        _event({"type": "Reassigned", "assignment": {**PENDULUM, "session_id": "s3", "worker_id": "w2"}}),
    ),
    "session-event-limits": (
        "SessionEvent",
        _event({"type": "Limits", "ends_at_ns": 1_700_003_600_000_000_000, "grace_s": 30.0}),
    ),
    "join-reply-assigned": ("JoinReply", {"type": "Assigned", "value": PENDULUM}),
    "join-reply-assigned-discrete": ("JoinReply", {"type": "Assigned", "value": CARTPOLE}),
    "join-reply-refused": ("JoinReply", {"type": "Refused", "reason": "unknown operator"}),
    "join-reply-no-work": ("JoinReply", {"type": "NoWork", "reason": "no worker free", "retry": True}),
    "ack": ("Ack", None),
    "refused": ("Refused", {"reason": "no episode running"}),
}


def test_every_vector_of_the_document_is_checked():
    assert set(VECTORS) == set(ENCODED) | set(DECODED), sorted(set(VECTORS) ^ (set(ENCODED) | set(DECODED)))


def test_encoders_produce_the_document_vectors():
    for name, build in ENCODED.items():
        got = build()
        assert got == VECTORS[name], f"{name}:\n got  {got.hex(' ')}\n want {VECTORS[name].hex(' ')}"


def test_decoders_read_the_document_vectors():
    for name, (kind, value) in DECODED.items():
        assert cw.decode_message(VECTORS[name]) == (kind, value), name


def test_typed_decoders():
    assert cw.decode_observation(VECTORS["observation"])["step"] == 3
    assert cw.decode_session_event(VECTORS["session-event-episode-ended"])["kind"]["outcome"] == "Success"
    assert cw.decode_join_reply(VECTORS["join-reply-assigned"])["value"]["worker_id"] == "w1"
    try:
        cw.decode_observation(VECTORS["ack"])
    except cw.WireError as e:
        assert e.kind == "Malformed"
    else:
        raise AssertionError("an Ack is not an Observation")


def test_own_encodings_decode_back():
    for name, build in ENCODED.items():
        kind, value = cw.decode_message(build())
        assert cw.MESSAGE_TAGS[kind] == build()[2], name
    kind, action = cw.decode_message(ENCODED["action-end-effector-delta"]())
    assert kind == "Action"
    assert action["seq"] == 9
    assert action["payload"] == cw.end_effector_delta([0.25, 0.0, -0.125], [0.0, 0.0, 0.5], 1.0)


def _kind_of(data):
    try:
        cw.decode_message(data)
    except cw.WireError as e:
        return e.kind
    return None


def test_every_strict_prefix_is_truncated():
    for name, data in VECTORS.items():
        for cut in range(len(data)):
            want = "MissingHeader" if cut < 2 else "Truncated"
            assert _kind_of(data[:cut]) == want, (name, cut)


def test_rejections():
    ack = VECTORS["ack"]
    assert _kind_of(ack + b"\x00") == "TrailingBytes"
    assert _kind_of(b"\x02\x00" + ack[2:]) == "UnknownVersion"
    assert _kind_of(b"\x01\x00" + (17).to_bytes(4, "little")) == "Malformed"
    assert _kind_of(b"\x01\x00" + (6).to_bytes(4, "little")) == "Unsupported"
    assert _kind_of(b"\x01\x00" + (16).to_bytes(4, "little")) == "Unsupported"  # Status
    # SessionEventKind tag 6 does not exist (5, Limits, is the last).
    event = bytearray(VECTORS["session-event-limits"][:28])
    event[24:28] = (6).to_bytes(4, "little")
    assert _kind_of(bytes(event)) == "Malformed"
    # NoWork { retry } with a bool of 2.
    no_work = bytearray(VECTORS["join-reply-no-work"])
    no_work[-1] = 2
    assert _kind_of(bytes(no_work)) == "Malformed"
    # Refused { reason } with invalid UTF-8.
    bad = b"\x01\x00" + (14).to_bytes(4, "little") + (2).to_bytes(8, "little") + b"\xff\xfe"
    assert _kind_of(bad) == "Malformed"
    # A forged length prefix is truncation, without allocating what it claims.
    forged = b"\x01\x00" + (14).to_bytes(4, "little") + (1 << 60).to_bytes(8, "little") + b"short"
    assert _kind_of(forged) == "Truncated"


def test_encoders_refuse_what_does_not_fit():
    for bad in (
        lambda: cw.encode_action(seq=-1, payload=cw.discrete(1), **S1),
        lambda: cw.encode_action(seq=1, payload=cw.discrete(1 << 32), **S1),
        lambda: cw.encode_action(seq=1, payload=cw.end_effector_delta([0.0], [0.0, 0.0, 0.0]), **S1),
        lambda: cw.encode_session_control("s1", "alice", "Pause"),
    ):
        try:
            bad()
        except ValueError:
            continue
        raise AssertionError("accepted a value that does not fit")


if __name__ == "__main__":
    tests = [(name, fn) for name, fn in sorted(globals().items()) if name.startswith("test_")]
    for name, fn in tests:
        fn()
        print(f"ok  {name}")
    print(f"{len(tests)} tests passed, {len(VECTORS)} vectors")

"""Checks corral_wire.py against the hex test vectors of docs/protocol.md.

The same vectors are checked against the Rust codec by `cargo test -p corral-wire`
(`doc_test_vectors_match_the_codec` in crates/corral-wire/src/codec.rs), so passing both means
Python and Rust agree byte for byte. The cryptography of the vectors is checked here with
software nobody on the project wrote: the MACs with the PyPI package `blake3`, the Ed25519
keys and signatures (grant, worker keys, episode statement, receipt, key rotation) with the
PyPI package `cryptography`, never with corral's own code. The `*-signed-bytes` vectors are
rebuilt from the values the document states in prose, with the signatures they embed made here
from the documented seeds (Ed25519 is deterministic, so they must equal the document's).

Needs `pip install blake3 cryptography`. Run with `python3 clients/python/test_corral_wire.py`
or `python3 -m pytest clients/python`.
"""

import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

try:
    import blake3
    from cryptography.exceptions import InvalidSignature
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
    from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat
except ImportError as e:  # pragma: no cover - a missing test dependency
    raise SystemExit(f"test_corral_wire.py needs the PyPI packages blake3 and cryptography ({e}): pip install blake3 cryptography")

import corral_wire as cw  # noqa: E402

PROTOCOL_MD = pathlib.Path(__file__).resolve().parents[2] / "docs" / "protocol.md"

S1 = dict(session_id="s1", episode_id="s1-e000", operator_id="alice", sent_at_ns=1_700_000_000_000_000_000)
AT_NS = 1_700_000_000_000_000_000

# The keys of the document's vectors (docs/protocol.md section 7).
CAPABILITY = bytes(range(0x00, 0x20))
EVENT_KEY = bytes(range(0x20, 0x40))
REASSIGNED_CAPABILITY = b"\xaa" * 32
COORDINATOR_SEED = b"\x01" * 32
ARCHIVER_SEED = b"\x02" * 32
WORKER_SEED = b"\x03" * 32  # the worker key of w1
SUCCESSOR_SEED = b"\x04" * 32  # the coordinator key's successor, in rotation-*
#: The content hash the provenance vectors take for episode s1-e000.
CONTENT_HASH = b"\x5a" * 32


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


def public_key(seed):
    """The Ed25519 public key of a 32-byte seed, by `cryptography`."""
    key = Ed25519PrivateKey.from_private_bytes(seed).public_key()
    return key.public_bytes(Encoding.Raw, PublicFormat.Raw)


def sign(seed, data):
    """The Ed25519 signature of `data` by the key of `seed`, by `cryptography`."""
    return Ed25519PrivateKey.from_private_bytes(seed).sign(data)


def b3(data, key=None):
    """BLAKE3 by the `blake3` package: plain, or keyed."""
    return (blake3.blake3(data) if key is None else blake3.blake3(data, key=key)).digest()


# The values here are the ones in `vector_values` of crates/corral-wire/src/codec.rs.
ENCODED = {
    "action-joint-efforts": lambda: cw.encode_action(seq=7, payload=cw.joint_efforts([0.5]), capability=CAPABILITY, **S1),
    "action-discrete": lambda: cw.encode_action(seq=8, payload=cw.discrete(1), capability=CAPABILITY, **S1),
    "action-end-effector-delta": lambda: cw.encode_action(
        seq=9,
        payload=cw.end_effector_delta([0.25, 0.0, -0.125], [0.0, 0.0, 0.5], 1.0),
        capability=CAPABILITY,
        **S1,
    ),
    "action-end-effector-delta-no-gripper": lambda: cw.encode_action(
        seq=10, payload=cw.end_effector_delta([0.25, 0.0, -0.125], [0.0, 0.0, 0.5]), capability=CAPABILITY, **S1
    ),
    "action-joint-positions": lambda: cw.encode_action(
        seq=11, payload=cw.joint_positions([0.0, -1.5]), capability=CAPABILITY, **S1
    ),
    "action-gripper": lambda: cw.encode_action(seq=12, payload=cw.gripper(0.75), capability=CAPABILITY, **S1),
    "session-control-start-episode": lambda: cw.encode_session_control("s1", "alice", "StartEpisode", 1, CAPABILITY),
    "session-control-discard": lambda: cw.encode_session_control("s1", "alice", "Discard", 2, CAPABILITY),
    "session-control-end-session": lambda: cw.encode_session_control("s1", "alice", "EndSession", 4, CAPABILITY),
    "session-control-end-episode": lambda: cw.encode_session_control("s1", "alice", "EndEpisode", 3, CAPABILITY),
    "join": lambda: cw.encode_join("alice", "secret", "python", "0.1.0"),
}

# Vectors whose last 32 bytes are a MAC, and the key of that MAC.
MAC_KEYS = {
    **{name: CAPABILITY for name in VECTORS if name.startswith(("action-", "session-control-"))},
    **{name: EVENT_KEY for name in VECTORS if name.startswith("session-event-")},
}


def _mac_of(name):
    """The MAC the document lists at the end of vector `name`."""
    return VECTORS[name][-32:]


def _event(name, kind):
    return {"session_id": "s1", "at_ns": AT_NS, "kind": kind, "mac": _mac_of(name)}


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
    "capability": CAPABILITY,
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
    "capability": b"\x55" * 32,
}

LIMITS = {"ends_at_ns": 1_700_001_800_000_000_000, "grace_s": 30.0, "warn_at_ns": 1_700_001_740_000_000_000}

# The grant of session s1 (docs/protocol.md section 7, "Grants"), its hashes and keys computed
# here with `blake3` and `cryptography`.
GRANT = {
    "operator_id": "alice",
    "proficiency": "better",
    "session_id": "s1",
    "worker_id": "w1",
    "task_id": "pendulum-swingup",
    "embodiment": "pendulum",
    "seed_base": 1000,
    "max_episodes": 10,
    "lockstep": False,
    "control_rate_hz": 50.0,
    "limits": LIMITS,
    "env_options_hash": b3(b""),
    "capability_hash": b3(CAPABILITY),
    "event_key_hash": b3(EVENT_KEY),
    "archiver_key": public_key(ARCHIVER_SEED),
    "worker_key": public_key(WORKER_SEED),
    "issued_at_ns": 1_700_000_000_000_000_000,
    "expires_at_ns": 1_700_000_060_000_000_000,
}

# The signed statements of section 7, "Grants" and "Provenance", with the values of the prose.
# Every signature is made here by `cryptography` from the documented seed, over bytes built by
# corral_wire; test_signed_bytes_* and test_signatures_* check both against the document.
SIGNED_GRANT = {
    "grant": GRANT,
    "signer": public_key(COORDINATOR_SEED),
    "signature": sign(COORDINATOR_SEED, cw.grant_signed_bytes(GRANT)),
}

WORKER_KEY_LIST = {
    "issued_at_ns": 1_700_000_000_000_000_000,
    "keys": [
        {
            "worker_id": "w1",
            "key": public_key(WORKER_SEED),
            "valid_from_ns": 1_690_000_000_000_000_000,
            "valid_until_ns": None,
            "bound_by": "first-use",
        }
    ],
}

SIGNED_WORKER_KEYS = {
    "value": WORKER_KEY_LIST,
    "signer": public_key(COORDINATOR_SEED),
    "signature": sign(COORDINATOR_SEED, cw.worker_keys_signed_bytes(WORKER_KEY_LIST)),
}

STATEMENT = {
    "episode_id": "s1-e000",
    "episode_index": 0,
    "worker_id": "w1",
    "content_hash": CONTENT_HASH,
    "grant": SIGNED_GRANT,
    "signed_at_ns": 1_700_000_100_000_000_000,
}

RECEIPT = {
    "episode_id": "s1-e000",
    "session_id": "s1",
    "operator_id": "alice",
    "task_id": "pendulum-swingup",
    "embodiment": "pendulum",
    "outcome": "Success",
    "success": True,
    "length": 120,
    "content_hash": CONTENT_HASH,
    "quarantined": False,
    "at_ns": 1_700_000_100_500_000_000,
}

ROTATION = {
    "old": public_key(COORDINATOR_SEED),
    "new": public_key(SUCCESSOR_SEED),
    "at_ns": 1_710_000_000_000_000_000,
}

OPEN_SESSION = {
    "assignment": PENDULUM,
    "proficiency": "better",
    "seed_base": 1000,
    "limits": LIMITS,
    "env_options": "",
    "grant": SIGNED_GRANT,
    "event_key": EVENT_KEY,
    "worker_keys": SIGNED_WORKER_KEYS,
    "coordinator_rotations": [],
}

# Signed-bytes vector -> (its builder, the value of the prose, its signature vector, the seed
# of the key that signs it).
SIGNED = {
    "grant-signed-bytes": (cw.grant_signed_bytes, GRANT, "grant-signature", COORDINATOR_SEED),
    "worker-keys-signed-bytes": (
        cw.worker_keys_signed_bytes,
        WORKER_KEY_LIST,
        "worker-keys-signature",
        COORDINATOR_SEED,
    ),
    "statement-signed-bytes": (cw.statement_signed_bytes, STATEMENT, "statement-signature", WORKER_SEED),
    "receipt-signed-bytes": (cw.receipt_signed_bytes, RECEIPT, "receipt-signature", ARCHIVER_SEED),
    "rotation-signed-bytes": (cw.rotation_signed_bytes, ROTATION, "rotation-signature", COORDINATOR_SEED),
}

# Public-key vector -> the seed of its key.
PUBLIC_KEYS = {
    "coordinator-public-key": COORDINATOR_SEED,
    "archiver-public-key": ARCHIVER_SEED,
    "worker-public-key": WORKER_SEED,
}


def _reassigned_assignment():
    """The assignment inside session-event-reassigned, its capability sealed here with
    `blake3` (not with corral_wire): the new 32 × 0xaa XOR BLAKE3-keyed(s1's, domain ‖ "s3")."""
    pad = b3(cw.REASSIGN_DOMAIN + b"s3", key=CAPABILITY)
    sealed = bytes(a ^ b for a, b in zip(REASSIGNED_CAPABILITY, pad))
    return {**PENDULUM, "session_id": "s3", "worker_id": "w2", "capability": sealed}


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
            "session-event-episode-started",
            {
                "type": "EpisodeStarted",
                "episode_id": "s1-e000",
                "instruction": "swing the pendulum up",
                "seed": 42,
                "index": 0,
            },
        ),
    ),
    "session-event-episode-ended": (
        "SessionEvent",
        _event(
            "session-event-episode-ended",
            {"type": "EpisodeEnded", "episode_id": "s1-e000", "outcome": "Success", "steps": 200},
        ),
    ),
    "session-event-warning": (
        "SessionEvent",
        _event("session-event-warning", {"type": "Warning", "message": "session ends in 60 s"}),
    ),
    "session-event-session-closed": (
        "SessionEvent",
        _event(
            "session-event-session-closed",
            {"type": "SessionClosed", "reason": "operator ended the session", "episodes_recorded": 2},
        ),
    ),
    "session-event-reassigned": (
        "SessionEvent",
        _event("session-event-reassigned", {"type": "Reassigned", "assignment": _reassigned_assignment()}),
    ),
    "session-event-limits": (
        "SessionEvent",
        _event("session-event-limits", {"type": "Limits", "ends_at_ns": 1_700_003_600_000_000_000, "grace_s": 30.0}),
    ),
    "join-reply-assigned": ("JoinReply", {"type": "Assigned", "value": PENDULUM}),
    "join-reply-assigned-discrete": ("JoinReply", {"type": "Assigned", "value": CARTPOLE}),
    "join-reply-refused": ("JoinReply", {"type": "Refused", "reason": "unknown operator"}),
    "join-reply-no-work": ("JoinReply", {"type": "NoWork", "reason": "no worker free", "retry": True}),
    "open-session": ("OpenSession", OPEN_SESSION),
    "archiver-hello": ("ArchiverHello", {"archiver_key": public_key(ARCHIVER_SEED), "software_version": "0.1.0"}),
    "ack": ("Ack", None),
    "refused": ("Refused", {"reason": "no episode running"}),
}

# Vectors that are bytes of their own, not framed messages: the signed bytes and their
# signatures (test_signed_bytes_*, test_signatures_*) and the public keys (test_public_keys_*).
BYTES = set(SIGNED) | {signature for _, _, signature, _ in SIGNED.values()} | set(PUBLIC_KEYS)


def test_every_vector_of_the_document_is_checked():
    checked = set(ENCODED) | set(DECODED) | BYTES
    assert set(VECTORS) == checked, sorted(set(VECTORS) ^ checked)


def test_encoders_produce_the_document_vectors():
    for name, build in ENCODED.items():
        got = build()
        assert got == VECTORS[name], f"{name}:\n got  {got.hex(' ')}\n want {VECTORS[name].hex(' ')}"


def test_decoders_read_the_document_vectors():
    for name, (kind, value) in DECODED.items():
        assert cw.decode_message(VECTORS[name]) == (kind, value), name


def test_macs_are_blake3_keyed_over_all_but_the_last_32_bytes():
    assert len(MAC_KEYS) == 16, sorted(MAC_KEYS)
    for name, key in MAC_KEYS.items():
        data = VECTORS[name]
        assert b3(data[:-32], key=key) == data[-32:], name
        assert cw.verify(data, key), name
        other = CAPABILITY if key == EVENT_KEY else EVENT_KEY
        assert not cw.verify(data, other), name
        # Any changed byte breaks it.
        for i in (0, 2, len(data) // 2, len(data) - 33, len(data) - 1):
            changed = bytearray(data)
            changed[i] ^= 0x01
            assert not cw.verify(bytes(changed), key), (name, i)


def test_the_mac_is_the_last_field_of_authenticated_messages():
    for name in MAC_KEYS:
        if name.startswith("session-event-"):
            continue
        _, value = cw.decode_message(VECTORS[name])
        assert value["mac"] == VECTORS[name][-32:], name
    _, control = cw.decode_message(VECTORS["session-control-end-session"])
    assert (control["command"], control["seq"]) == ("EndSession", 4)


def test_reassigned_capability_unseals_to_the_new_one():
    _, event = cw.decode_message(VECTORS["session-event-reassigned"])
    assignment = event["kind"]["assignment"]
    assert assignment["session_id"] == "s3"
    sealed = assignment["capability"]
    assert sealed != REASSIGNED_CAPABILITY
    assert cw.unseal_capability(CAPABILITY, "s3", sealed) == REASSIGNED_CAPABILITY
    # Sealing is its own inverse; another old capability or session id opens nothing.
    assert cw.unseal_capability(CAPABILITY, "s3", REASSIGNED_CAPABILITY) == sealed
    assert cw.unseal_capability(EVENT_KEY, "s3", sealed) != REASSIGNED_CAPABILITY
    assert cw.unseal_capability(CAPABILITY, "s4", sealed) != REASSIGNED_CAPABILITY


def test_public_keys_are_ed25519_of_their_seeds():
    for name, seed in PUBLIC_KEYS.items():
        assert VECTORS[name] == public_key(seed), name
    # Four different keys: a vector copied from another key's would not pass above.
    assert len({public_key(seed) for seed in (COORDINATOR_SEED, ARCHIVER_SEED, WORKER_SEED, SUCCESSOR_SEED)}) == 4


def test_signed_bytes_are_the_domain_and_the_value_of_the_prose():
    domains = {
        "grant-signed-bytes": b"corral/v3 session grant\n",
        "worker-keys-signed-bytes": b"corral/v3 worker keys\n",
        "statement-signed-bytes": b"corral/v3 episode statement\n",
        "receipt-signed-bytes": b"corral/v3 commit receipt\n",
        "rotation-signed-bytes": b"corral/v3 key rotation\n",
    }
    assert set(domains) == set(SIGNED)
    # The lengths section 5 states for the domain strings.
    assert [len(cw.GRANT_DOMAIN), len(cw.RECEIPT_DOMAIN), len(cw.REASSIGN_DOMAIN)] == [24, 25, 32]
    assert [len(cw.STATEMENT_DOMAIN), len(cw.WORKER_KEYS_DOMAIN), len(cw.ROTATION_DOMAIN)] == [28, 22, 23]
    assert cw.DERIVATION_DOMAIN == b"corral/v3 derivation\n" and len(cw.DERIVATION_DOMAIN) == 21
    for name, (build, value, _, _) in SIGNED.items():
        signed = VECTORS[name]
        assert signed.startswith(domains[name]), name
        got = build(value)
        assert got == signed, f"{name}:\n got  {got.hex(' ')}\n want {signed.hex(' ')}"


def test_signed_bytes_spot_checks():
    # A few fields read straight out of the vectors, apart from any builder.
    grant = VECTORS["grant-signed-bytes"][len(cw.GRANT_DOMAIN) :]
    # archiver_key, worker_key, issued_at_ns and expires_at_ns end the grant.
    assert grant[-80:-48] == public_key(ARCHIVER_SEED)
    assert grant[-48:-16] == public_key(WORKER_SEED)
    assert grant[-16:] == (1_700_000_000_000_000_000).to_bytes(8, "little") + (1_700_000_060_000_000_000).to_bytes(8, "little")
    rotation = VECTORS["rotation-signed-bytes"][len(cw.ROTATION_DOMAIN) :]
    assert rotation == public_key(COORDINATOR_SEED) + public_key(SUCCESSOR_SEED) + (1_710_000_000_000_000_000).to_bytes(8, "little")
    receipt = VECTORS["receipt-signed-bytes"]
    # ... length 120, content_hash, quarantined false, at_ns.
    assert receipt[-45:] == (120).to_bytes(4, "little") + CONTENT_HASH + b"\x00" + (1_700_000_100_500_000_000).to_bytes(8, "little")
    # The statement holds the whole SignedGrant (grant, signer, 64-byte signature), then
    # signed_at_ns.
    statement = VECTORS["statement-signed-bytes"]
    signed_grant = grant + VECTORS["coordinator-public-key"] + (64).to_bytes(8, "little") + VECTORS["grant-signature"]
    assert statement.endswith(signed_grant + (1_700_000_100_000_000_000).to_bytes(8, "little"))
    assert statement.count(CONTENT_HASH) == 1


def _rejects(key, signature, data):
    try:
        key.verify(signature, data)
    except InvalidSignature:
        return True
    return False


def test_signatures_verify_with_cryptography():
    for name, (_, _, signature_name, seed) in SIGNED.items():
        signed = VECTORS[name]
        signature = VECTORS[signature_name]
        assert len(signature) == 64, signature_name
        key = Ed25519PublicKey.from_public_bytes(public_key(seed))
        key.verify(signature, signed)  # raises InvalidSignature if not
        # Ed25519 is deterministic: the key of the seed makes exactly this signature.
        assert sign(seed, signed) == signature, signature_name
        domain_len = signed.index(b"\n") + 1
        for bad_data, bad_signature in (
            (signed[:-1] + bytes([signed[-1] ^ 1]), signature),
            (signed, signature[:-1] + bytes([signature[-1] ^ 1])),
            (signed, bytes([signature[0] ^ 1]) + signature[1:]),
            (signed[domain_len:], signature),  # without the domain
        ):
            assert _rejects(key, bad_signature, bad_data), signature_name
        # Under any other of the vectors' keys it does not verify.
        for other in (COORDINATOR_SEED, ARCHIVER_SEED, WORKER_SEED, SUCCESSOR_SEED):
            if other != seed:
                assert _rejects(Ed25519PublicKey.from_public_bytes(public_key(other)), signature, signed), (signature_name, other)
    # Each domain separates: a signature over one statement is no signature over the same
    # value under another statement's domain.
    grant = VECTORS["grant-signed-bytes"]
    coordinator = Ed25519PublicKey.from_public_bytes(public_key(COORDINATOR_SEED))
    assert _rejects(coordinator, VECTORS["grant-signature"], cw.WORKER_KEYS_DOMAIN + grant[len(cw.GRANT_DOMAIN) :])


def test_grant_signed_bytes_sit_inside_open_session():
    # The same grant bytes sit inside open-session, after the assignment and the fields before
    # the grant, and before signer and signature; then come the event key, the SignedWorkerKeys
    # and the (empty) coordinator rotations.
    grant_bytes = VECTORS["grant-signed-bytes"][len(cw.GRANT_DOMAIN) :]
    open_session = VECTORS["open-session"]
    at = open_session.find(grant_bytes)
    assert at > 0 and open_session.count(grant_bytes) == 1
    tail = open_session[at + len(grant_bytes) :]
    assert tail[:32] == public_key(COORDINATOR_SEED)
    assert tail[32:40] == (64).to_bytes(8, "little")
    assert tail[40:104] == VECTORS["grant-signature"]
    assert tail[104:136] == EVENT_KEY
    worker_keys = VECTORS["worker-keys-signed-bytes"][len(cw.WORKER_KEYS_DOMAIN) :]
    signed_worker_keys = worker_keys + public_key(COORDINATOR_SEED) + (64).to_bytes(8, "little") + VECTORS["worker-keys-signature"]
    assert tail[136:] == signed_worker_keys + (0).to_bytes(8, "little")


def _signed_vector(name):
    """The `Signed…` struct of vector `name` as it travels (and as a dataset stores it): the
    value (the signed bytes without their domain), the signer's key, the signature as Vec<u8>."""
    build, _, signature_name, seed = SIGNED[name]
    signed = VECTORS[name]
    domain_len = signed.index(b"\n") + 1
    return signed[domain_len:] + public_key(seed) + (64).to_bytes(8, "little") + VECTORS[signature_name]


def test_signed_statement_decoders():
    cases = (
        (cw.decode_signed_grant, "grant-signed-bytes", "grant", GRANT),
        (cw.decode_signed_worker_keys, "worker-keys-signed-bytes", "value", WORKER_KEY_LIST),
        (cw.decode_signed_statement, "statement-signed-bytes", "value", STATEMENT),
        (cw.decode_signed_receipt, "receipt-signed-bytes", "receipt", RECEIPT),
        (cw.decode_signed_rotation, "rotation-signed-bytes", "value", ROTATION),
    )
    for decode, name, field, value in cases:
        build, _, signature_name, seed = SIGNED[name]
        data = _signed_vector(name)
        decoded = decode(data)
        assert decoded == {field: value, "signer": public_key(seed), "signature": VECTORS[signature_name]}, name
        # What a verifier does with it: rebuild the signed bytes from the decoded value.
        assert build(decoded[field]) == VECTORS[name], name
        for cut in range(len(data)):
            try:
                decode(data[:cut])
            except cw.WireError as e:
                assert e.kind == "Truncated", (name, cut, e.kind)
            else:
                raise AssertionError(f"{name}: a prefix of {cut} bytes decoded")
        try:
            decode(data + b"\x00")
        except cw.WireError as e:
            assert e.kind == "TrailingBytes", name
        else:
            raise AssertionError(f"{name}: trailing bytes accepted")
    # WorkerKey.valid_until_ns: an Option tag of 2 is malformed.
    data = bytearray(_signed_vector("worker-keys-signed-bytes"))
    at = 8 + 8 + 8 + 2 + 32 + 8  # issued_at_ns, count, "w1", key, valid_from_ns
    assert data[at] == 0
    data[at] = 2
    try:
        cw.decode_signed_worker_keys(bytes(data))
    except cw.WireError as e:
        assert e.kind == "Malformed"
    else:
        raise AssertionError("an option tag of 2 decoded")


def _worker_hello_frame(rotation):
    """A WorkerHello built here by hand from the encoding rules (section 3), with or without
    a key_rotation (the bytes of the rotation-* vectors)."""
    def string(text):
        return len(text.encode()).to_bytes(8, "little") + text.encode()

    frame = (3).to_bytes(2, "little") + (6).to_bytes(4, "little")
    frame += string("w1") + (4).to_bytes(4, "little")
    frame += (1).to_bytes(8, "little") + string("pendulum")  # embodiments
    frame += (0).to_bytes(8, "little")  # active_sessions
    frame += string("0.1.0") + public_key(WORKER_SEED)
    return frame + (b"\x01" + _signed_vector("rotation-signed-bytes") if rotation else b"\x00")


def test_worker_hello_decodes_with_its_key_and_rotation():
    hello = {
        "worker_id": "w1",
        "capacity": 4,
        "embodiments": ["pendulum"],
        "active_sessions": [],
        "software_version": "0.1.0",
        "worker_key": public_key(WORKER_SEED),
        "key_rotation": None,
    }
    assert cw.decode_message(_worker_hello_frame(False)) == ("WorkerHello", hello)
    rotated = {
        **hello,
        "key_rotation": {"value": ROTATION, "signer": public_key(COORDINATOR_SEED), "signature": VECTORS["rotation-signature"]},
    }
    assert cw.decode_message(_worker_hello_frame(True)) == ("WorkerHello", rotated)
    frame = _worker_hello_frame(True)
    for cut in range(len(frame)):
        assert _kind_of(frame[:cut]) == ("MissingHeader" if cut < 2 else "Truncated"), cut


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
        if name in BYTES:
            continue
        for cut in range(len(data)):
            want = "MissingHeader" if cut < 2 else "Truncated"
            assert _kind_of(data[:cut]) == want, (name, cut)


def test_rejections():
    ack = VECTORS["ack"]
    assert ack[:2] == b"\x03\x00"
    assert _kind_of(ack) is None
    assert _kind_of(ack + b"\x00") == "TrailingBytes"
    # Older peers' frames (versions 1 and 2), and a future version's.
    assert _kind_of(b"\x01\x00" + ack[2:]) == "UnknownVersion"
    assert _kind_of(b"\x02\x00" + ack[2:]) == "UnknownVersion"
    assert _kind_of(b"\x04\x00" + ack[2:]) == "UnknownVersion"
    # SignedEpisode (18) is the last variant.
    assert _kind_of(b"\x03\x00" + (19).to_bytes(4, "little")) == "Malformed"
    assert _kind_of(b"\x03\x00" + (18).to_bytes(4, "little")) == "Unsupported"
    assert _kind_of(b"\x03\x00" + (10).to_bytes(4, "little")) == "Unsupported"  # EpisodeRecord
    assert _kind_of(b"\x03\x00" + (16).to_bytes(4, "little")) == "Unsupported"  # Status
    assert _kind_of(b"\x03\x00" + (6).to_bytes(4, "little")) == "Truncated"  # WorkerHello
    # SessionEventKind tag 6 does not exist (5, Limits, is the last).
    event = bytearray(VECTORS["session-event-limits"][:28])
    event[24:28] = (6).to_bytes(4, "little")
    assert _kind_of(bytes(event)) == "Malformed"
    # NoWork { retry } with a bool of 2.
    no_work = bytearray(VECTORS["join-reply-no-work"])
    no_work[-1] = 2
    assert _kind_of(bytes(no_work)) == "Malformed"
    # Refused { reason } with invalid UTF-8.
    bad = b"\x03\x00" + (14).to_bytes(4, "little") + (2).to_bytes(8, "little") + b"\xff\xfe"
    assert _kind_of(bad) == "Malformed"
    # A forged length prefix is truncation, without allocating what it claims.
    forged = b"\x03\x00" + (14).to_bytes(4, "little") + (1 << 60).to_bytes(8, "little") + b"short"
    assert _kind_of(forged) == "Truncated"


def test_encoders_refuse_what_does_not_fit():
    for bad in (
        lambda: cw.encode_action(seq=-1, payload=cw.discrete(1), capability=CAPABILITY, **S1),
        lambda: cw.encode_action(seq=1, payload=cw.discrete(1 << 32), capability=CAPABILITY, **S1),
        lambda: cw.encode_action(
            seq=1, payload=cw.end_effector_delta([0.0], [0.0, 0.0, 0.0]), capability=CAPABILITY, **S1
        ),
        lambda: cw.encode_action(seq=1, payload=cw.discrete(1), capability=CAPABILITY[:31], **S1),
        lambda: cw.encode_action(seq=1, payload=cw.discrete(1), capability=None, **S1),
        lambda: cw.encode_session_control("s1", "alice", "Pause", 1, CAPABILITY),
        lambda: cw.encode_session_control("s1", "alice", "StartEpisode", 1 << 64, CAPABILITY),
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

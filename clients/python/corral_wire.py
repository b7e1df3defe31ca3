"""The corral wire protocol (version 3) for Python operator clients.

The contract is docs/protocol.md; this module implements the operator's side of it:

- encoders: `encode_action` and `encode_session_control` (both sealed with the session's
  capability: the MAC of section 5.3 is their last 32 bytes), `encode_join`;
- decoders: `decode_observation`, `decode_session_event`, `decode_join_reply`, and
  `decode_message` for any message an operator sends or receives (Action, Observation,
  SessionControl, SessionEvent, Join, JoinReply, Ack, Refused), plus OpenSession, WorkerHello
  and ArchiverHello for tools that inspect grants and keys;
- signed statements on their own (no version header, no tag; section 4, "Signed statements",
  and section 5.9): `decode_signed_grant`, `decode_signed_statement`,
  `decode_signed_worker_keys`, `decode_signed_rotation`, `decode_signed_receipt`, as stored
  in a dataset's `provenance` tag (docs/dataset-format.md §11);
- authentication: `mac`, `seal`, `verify` (BLAKE3 keyed MACs), `unseal_capability` (the new
  capability inside `Reassigned`), and what each Ed25519 signature covers:
  `grant_signed_bytes`, `statement_signed_bytes`, `worker_keys_signed_bytes`,
  `receipt_signed_bytes`, `rotation_signed_bytes`.

The byte layout needs nothing but `struct`. The MACs need BLAKE3, which the standard library
lacks: the PyPI package `blake3` (`pip install blake3`), imported only when a MAC is made or
checked. Ed25519 (checking a signature) is left to the caller, e.g. the PyPI package
`cryptography`; an operator never needs it.

Decoded values are plain Python values with the Rust field names:

- structs are dicts;
- `Option` is `None` or the value;
- `Vec<f64>` and fixed arrays of floats are lists of floats; `Vec<u8>` (image data, signatures)
  and `[u8; 32]` (keys, hashes, MACs) are `bytes`;
- enums whose variants carry no data (`EpisodeOutcome`, `ImageEncoding`, `ControlCommand`) are
  the variant name as a string, e.g. "Success";
- other enums are dicts with the variant name under "type" plus the variant's fields. A variant
  with one unnamed value (`JointEfforts(Vec<f64>)`) keeps it under "value".

Action payloads for `encode_action` use the same shape. Build them with `joint_positions`,
`end_effector_delta`, `gripper`, `discrete` and `joint_efforts`.

Malformed input raises `WireError`, whose `kind` names the failure as the Rust decoder does:
MissingHeader, UnknownVersion, Oversize, Truncated, TrailingBytes or Malformed (plus
Unsupported, for valid messages this module does not decode, e.g. worker ↔ archiver traffic).

    >>> capability = bytes(range(32))         # from the JoinReply's Assignment
    >>> data = encode_action("s1", "s1-e000", "alice", 8, 1700000000000000000, discrete(1),
    ...                      capability)
    >>> decode_message(data)[0], verify(data, capability)
    ('Action', True)
"""

import struct

PROTOCOL_VERSION = 3
MAX_MESSAGE_BYTES = 256 * 1024 * 1024
#: Version of this client, sent in `Join` by default.
SOFTWARE_VERSION = "0.1.0"

# Tags of `Message` (the u32 after the version header), docs/protocol.md section 4.
MESSAGE_TAGS = {
    "Action": 0,
    "Observation": 1,
    "SessionControl": 2,
    "SessionEvent": 3,
    "Join": 4,
    "JoinReply": 5,
    "WorkerHello": 6,
    "OpenSession": 7,
    "OpenSessionReply": 8,
    "CloseSession": 9,
    "EpisodeRecord": 10,
    "CommitReply": 11,
    "EpisodeReport": 12,
    "Ack": 13,
    "Refused": 14,
    "StatusRequest": 15,
    "Status": 16,
    "ArchiverHello": 17,
    "SignedEpisode": 18,
}
MESSAGE_NAMES = {tag: name for name, tag in MESSAGE_TAGS.items()}

# Variant names in tag order (the tag is the index).
ACTION_PAYLOADS = ["JointPositions", "EndEffectorDelta", "Gripper", "Discrete", "JointEfforts"]
# Careful: not the order of ACTION_PAYLOADS.
ACTION_KINDS = ["JointEfforts", "JointPositions", "EndEffectorDelta", "Gripper", "Discrete"]
CONTROL_COMMANDS = ["StartEpisode", "Discard", "EndSession", "EndEpisode"]
EPISODE_OUTCOMES = ["Success", "Failure", "Truncated", "Aborted"]
IMAGE_ENCODINGS = ["PngRgb8", "PngDepthMm16", "RawRgb8"]
SESSION_EVENT_KINDS = [
    "EpisodeStarted",
    "EpisodeEnded",
    "Warning",
    "SessionClosed",
    "Reassigned",
    "Limits",
]
JOIN_REPLIES = ["Assigned", "Refused", "NoWork"]
OPEN_SESSION_REPLIES = ["Opened", "Refused"]

#: Length of keys, hashes and MACs, bytes.
KEY_LEN = MAC_LEN = 32
#: Largest step from the last accepted `seq` to the next (0 before the first), section 5.4.
MAX_SEQ_JUMP = 1 << 20
#: Prefix of the bytes a grant's signature covers (section 5.2).
GRANT_DOMAIN = b"corral/v3 session grant\n"
#: Prefix of the bytes a commit receipt's signature covers (section 5.6).
RECEIPT_DOMAIN = b"corral/v3 commit receipt\n"
#: Prefix of the keyed hash that seals a reassigned session's capability (section 5.5).
REASSIGN_DOMAIN = b"corral/v3 reassigned capability\n"
#: Prefixes of the bytes the provenance statements' signatures cover (section 5.9): a worker's
#: episode statement, the coordinator's list of a worker's keys, a key's hand-over to its
#: successor, and a site's record of a derived (augmented) episode (dataset-format.md §11).
STATEMENT_DOMAIN = b"corral/v3 episode statement\n"
WORKER_KEYS_DOMAIN = b"corral/v3 worker keys\n"
ROTATION_DOMAIN = b"corral/v3 key rotation\n"
DERIVATION_DOMAIN = b"corral/v3 derivation\n"

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_F64 = struct.Struct("<d")


class WireError(ValueError):
    """Bytes that are not a valid message; `kind` says why (see the module doc)."""

    def __init__(self, kind, detail):
        super().__init__(f"{kind}: {detail}")
        self.kind = kind
        self.detail = detail


# ---------------------------------------------------------------------------------------------
# Action payloads.


def joint_positions(values):
    """Joint position targets in the embodiment's joint order: rad or m."""
    return {"type": "JointPositions", "value": [float(v) for v in values]}


def end_effector_delta(translation, rotation, gripper=None):
    """End-effector delta in the base frame: translation (m), axis-angle rotation (rad), and
    optionally a gripper command in [0, 1] (0 = open, 1 = closed)."""
    return {
        "type": "EndEffectorDelta",
        "translation": [float(v) for v in translation],
        "rotation": [float(v) for v in rotation],
        "gripper": None if gripper is None else float(gripper),
    }


def gripper(value):
    """Gripper command alone, [0, 1] (0 = open, 1 = closed)."""
    return {"type": "Gripper", "value": float(value)}


def discrete(choice):
    """One of n discrete choices, 0..n."""
    return {"type": "Discrete", "value": int(choice)}


def joint_efforts(values):
    """Joint efforts in actuator order: N·m or N."""
    return {"type": "JointEfforts", "value": [float(v) for v in values]}


# ---------------------------------------------------------------------------------------------
# Encoding.


class _Writer:
    def __init__(self, header=True):
        self.parts = [_U16.pack(PROTOCOL_VERSION)] if header else []

    def _pack(self, packer, value, what):
        try:
            self.parts.append(packer.pack(value))
        except struct.error as e:
            raise ValueError(f"{what}: {value!r} does not fit ({e})") from None

    def bool(self, value, what):
        if not isinstance(value, bool):
            raise ValueError(f"{what}: expected bool, got {type(value).__name__}")
        self.parts.append(b"\x01" if value else b"\x00")

    def u32(self, value, what):
        self._pack(_U32, value, what)

    def u64(self, value, what):
        self._pack(_U64, value, what)

    def f64(self, value, what):
        self._pack(_F64, float(value), what)

    def string(self, value, what):
        if not isinstance(value, str):
            raise ValueError(f"{what}: expected str, got {type(value).__name__}")
        raw = value.encode("utf-8")  # raises on lone surrogates, which UTF-8 cannot carry
        self.u64(len(raw), what)
        self.parts.append(raw)

    def f64_array(self, values, length, what):
        values = list(values)
        if len(values) != length:
            raise ValueError(f"{what}: expected {length} values, got {len(values)}")
        for v in values:
            self.f64(v, what)

    def f64_vec(self, values, what):
        values = list(values)
        self.u64(len(values), what)
        for v in values:
            self.f64(v, what)

    def key(self, value, what):
        self.parts.append(_key(value, what))

    def byte_vec(self, value, what):
        if not isinstance(value, (bytes, bytearray, memoryview)):
            raise ValueError(f"{what}: expected bytes, got {type(value).__name__}")
        value = bytes(value)
        self.u64(len(value), what)
        self.parts.append(value)

    def option(self, value, write):
        """`None` as the byte 0; anything else as the byte 1 followed by `write(value)`."""
        if value is None:
            self.parts.append(b"\x00")
        else:
            self.parts.append(b"\x01")
            write(value)

    def tag(self, names, name, what):
        if name not in names:
            raise ValueError(f"{what}: {name!r} is not one of {names}")
        self.u32(names.index(name), what)

    def finish(self):
        data = b"".join(self.parts)
        if len(data) > MAX_MESSAGE_BYTES:
            raise ValueError(f"message of {len(data)} bytes exceeds {MAX_MESSAGE_BYTES}")
        return data


def encode_action(session_id, episode_id, operator_id, seq, sent_at_ns, payload, capability):
    """`Message::Action`, sealed with the session's `capability` (32 bytes, from the
    Assignment): publish on corral/v1/session/{operator_id}/{session_id}/action.

    `seq` counts 1, 2, 3, ... over the session's actions (each at most `MAX_SEQ_JUMP` above the
    last); `sent_at_ns` is the wall clock in ns since the Unix epoch; `payload` comes from one
    of the payload constructors above."""
    w = _Writer()
    w.u32(MESSAGE_TAGS["Action"], "message tag")
    w.string(session_id, "session_id")
    w.string(episode_id, "episode_id")
    w.string(operator_id, "operator_id")
    w.u64(seq, "seq")
    w.u64(sent_at_ns, "sent_at_ns")
    kind = payload["type"]
    w.tag(ACTION_PAYLOADS, kind, "payload")
    if kind in ("JointPositions", "JointEfforts"):
        w.f64_vec(payload["value"], kind)
    elif kind == "EndEffectorDelta":
        w.f64_array(payload["translation"], 3, "translation")
        w.f64_array(payload["rotation"], 3, "rotation")
        grip = payload.get("gripper")
        if grip is None:
            w.parts.append(b"\x00")
        else:
            w.parts.append(b"\x01")
            w.f64(grip, "gripper")
    elif kind == "Gripper":
        w.f64(payload["value"], kind)
    else:  # Discrete
        w.u32(payload["value"], kind)
    return _sealed(w, capability)


def encode_session_control(session_id, operator_id, command, seq, capability):
    """`Message::SessionControl`, sealed with the session's `capability`: query
    corral/v1/session/{operator_id}/{session_id}/control.

    `command` is "StartEpisode", "Discard", "EndSession" or "EndEpisode" (end the running
    episode now and record it). `seq` counts 1, 2, 3, ... over the session's controls, apart
    from the actions' count; never re-send one. The reply is Ack or Refused."""
    w = _Writer()
    w.u32(MESSAGE_TAGS["SessionControl"], "message tag")
    w.string(session_id, "session_id")
    w.string(operator_id, "operator_id")
    w.tag(CONTROL_COMMANDS, command, "command")
    w.u64(seq, "seq")
    return _sealed(w, capability)


def _sealed(writer, capability):
    """The writer's message with its MAC appended (the MAC is the last field)."""
    key = _key(capability, "capability")
    unsealed = b"".join(writer.parts)
    if len(unsealed) + MAC_LEN > MAX_MESSAGE_BYTES:
        raise ValueError(f"message of {len(unsealed) + MAC_LEN} bytes exceeds {MAX_MESSAGE_BYTES}")
    return seal(unsealed, key)


def encode_join(operator_id, token, client="python", software_version=SOFTWARE_VERSION):
    """`Message::Join`: query corral/v1/coordinator/join/{operator_id}; the reply is a JoinReply."""
    w = _Writer()
    w.u32(MESSAGE_TAGS["Join"], "message tag")
    w.string(operator_id, "operator_id")
    w.string(token, "token")
    w.string(client, "client")
    w.string(software_version, "software_version")
    return w.finish()


def _limits_into(w, limits):
    w.u64(limits["ends_at_ns"], "limits.ends_at_ns")
    w.f64(limits["grace_s"], "limits.grace_s")
    w.u64(limits["warn_at_ns"], "limits.warn_at_ns")


def _grant_into(w, grant):
    for field in ("operator_id", "proficiency", "session_id", "worker_id", "task_id", "embodiment"):
        w.string(grant[field], field)
    w.u64(grant["seed_base"], "seed_base")
    w.u32(grant["max_episodes"], "max_episodes")
    w.bool(grant["lockstep"], "lockstep")
    w.f64(grant["control_rate_hz"], "control_rate_hz")
    _limits_into(w, grant["limits"])
    for field in ("env_options_hash", "capability_hash", "event_key_hash", "archiver_key", "worker_key"):
        w.key(grant[field], field)
    w.u64(grant["issued_at_ns"], "issued_at_ns")
    w.u64(grant["expires_at_ns"], "expires_at_ns")


def _signed_into(w, signed, value_field, write_value):
    """A `Signed…` struct: the value (under `value_field`: "grant", "receipt" or "value"), the
    signer's public key, and the signature as a `Vec<u8>`."""
    write_value(w, signed[value_field])
    w.key(signed["signer"], "signer")
    w.byte_vec(signed["signature"], "signature")


def _statement_into(w, statement):
    w.string(statement["episode_id"], "episode_id")
    w.u32(statement["episode_index"], "episode_index")
    w.string(statement["worker_id"], "worker_id")
    w.key(statement["content_hash"], "content_hash")
    _signed_into(w, statement["grant"], "grant", _grant_into)
    w.u64(statement["signed_at_ns"], "signed_at_ns")


def _worker_keys_into(w, key_list):
    w.u64(key_list["issued_at_ns"], "issued_at_ns")
    keys = list(key_list["keys"])
    w.u64(len(keys), "keys")
    for key in keys:
        w.string(key["worker_id"], "keys.worker_id")
        w.key(key["key"], "keys.key")
        w.u64(key["valid_from_ns"], "keys.valid_from_ns")
        w.option(key["valid_until_ns"], lambda v: w.u64(v, "keys.valid_until_ns"))
        w.string(key["bound_by"], "keys.bound_by")


def _receipt_into(w, receipt):
    for field in ("episode_id", "session_id", "operator_id", "task_id", "embodiment"):
        w.string(receipt[field], field)
    w.tag(EPISODE_OUTCOMES, receipt["outcome"], "outcome")
    w.bool(receipt["success"], "success")
    w.u32(receipt["length"], "length")
    w.key(receipt["content_hash"], "content_hash")
    w.bool(receipt["quarantined"], "quarantined")
    w.u64(receipt["at_ns"], "at_ns")


def _rotation_into(w, rotation):
    w.key(rotation["old"], "old")
    w.key(rotation["new"], "new")
    w.u64(rotation["at_ns"], "at_ns")


def _signed_bytes(domain, write_value, value):
    w = _Writer(header=False)
    write_value(w, value)
    return domain + b"".join(w.parts)


def grant_signed_bytes(grant):
    """The bytes a grant's Ed25519 signature covers: `GRANT_DOMAIN` followed by the
    `SessionGrant` (a dict with the fields of docs/protocol.md section 4) in the encoding of
    section 3, without version header or tag (section 5.2). Check a signature with any Ed25519
    library, e.g. `cryptography`'s `Ed25519PublicKey.from_public_bytes(signer).verify(
    signature, grant_signed_bytes(grant))`."""
    return _signed_bytes(GRANT_DOMAIN, _grant_into, grant)


def statement_signed_bytes(statement):
    """The bytes a worker's episode statement signature covers: `STATEMENT_DOMAIN` followed by
    the `EpisodeStatement` (a dict: "episode_id", "episode_index", "worker_id",
    "content_hash", "grant" (a SignedGrant dict: "grant", "signer", "signature") and
    "signed_at_ns"), section 5.9. The signer is the grant's `worker_key`."""
    return _signed_bytes(STATEMENT_DOMAIN, _statement_into, statement)


def worker_keys_signed_bytes(key_list):
    """The bytes the coordinator's signature over a worker's keys covers: `WORKER_KEYS_DOMAIN`
    followed by the `WorkerKeyList` (a dict: "issued_at_ns" and "keys", a list of dicts with
    "worker_id", "key", "valid_from_ns", "valid_until_ns" (None: current) and "bound_by"),
    section 5.9."""
    return _signed_bytes(WORKER_KEYS_DOMAIN, _worker_keys_into, key_list)


def receipt_signed_bytes(receipt):
    """The bytes an archiver's commit receipt signature covers: `RECEIPT_DOMAIN` followed by
    the `CommitReceipt` (a dict with its fields; "outcome" is the variant name, e.g.
    "Success"), section 5.6."""
    return _signed_bytes(RECEIPT_DOMAIN, _receipt_into, receipt)


def rotation_signed_bytes(rotation):
    """The bytes a key rotation's signature covers (by the retired key, `rotation["old"]`):
    `ROTATION_DOMAIN` followed by the `KeyRotation` ("old", "new", "at_ns"), section 5.9."""
    return _signed_bytes(ROTATION_DOMAIN, _rotation_into, rotation)


# ---------------------------------------------------------------------------------------------
# Authentication (docs/protocol.md section 5).


def _key(value, what):
    if not isinstance(value, (bytes, bytearray, memoryview)) or len(value) != KEY_LEN:
        raise ValueError(f"{what}: expected {KEY_LEN} bytes")
    return bytes(value)


def _blake3():
    try:
        import blake3
    except ImportError as e:
        raise ImportError(
            "corral MACs are BLAKE3 keyed hashes, and Python's hashlib has no BLAKE3: "
            "pip install blake3"
        ) from e
    return blake3.blake3


def keyed_hash(key, data):
    """BLAKE3 in keyed mode: 32 bytes."""
    return _blake3()(bytes(data), key=_key(key, "key")).digest()


def mac(unsealed, key):
    """The MAC of a message whose bytes up to its MAC field are `unsealed` (the framed message
    without its last 32 bytes): BLAKE3 keyed with `key` (the capability for Action and
    SessionControl, the event key for SessionEvent)."""
    return keyed_hash(key, unsealed)


def seal(unsealed, key):
    """`unsealed` (a message framed up to its MAC field) followed by its MAC: ready to send."""
    unsealed = bytes(unsealed)
    return unsealed + mac(unsealed, key)


def verify(frame, key):
    """Whether the last 32 bytes of an authenticated message (Action, SessionControl,
    SessionEvent) are the MAC of the rest under `key`; compared in constant time."""
    import hmac

    frame = bytes(frame)
    if len(frame) < 2 + MAC_LEN:
        return False
    return hmac.compare_digest(mac(frame[:-MAC_LEN], key), frame[-MAC_LEN:])


def unseal_capability(old_capability, new_session_id, sealed):
    """The capability of the new session in `Reassigned { assignment }`: `sealed` (the
    assignment's `capability`) XOR BLAKE3 keyed with the old session's capability over
    `REASSIGN_DOMAIN` and the new session id (section 5.5). The same operation seals."""
    pad = keyed_hash(old_capability, REASSIGN_DOMAIN + new_session_id.encode("utf-8"))
    return bytes(a ^ b for a, b in zip(_key(sealed, "sealed capability"), pad))


# ---------------------------------------------------------------------------------------------
# Decoding.


class _Reader:
    def __init__(self, data, start):
        self.data = data
        self.at = start

    def take(self, n):
        # Check the length before slicing: a forged length prefix never allocates.
        end = self.at + n
        if end > len(self.data):
            raise WireError("Truncated", f"need {end - len(self.data)} more bytes")
        chunk = self.data[self.at : end]
        self.at = end
        return chunk

    def _unpack(self, packer):
        if self.at + packer.size > len(self.data):
            raise WireError("Truncated", f"need {self.at + packer.size - len(self.data)} more bytes")
        (value,) = packer.unpack_from(self.data, self.at)
        self.at += packer.size
        return value

    def u8(self):
        return self.take(1)[0]

    def u32(self):
        return self._unpack(_U32)

    def u64(self):
        return self._unpack(_U64)

    def f64(self):
        return self._unpack(_F64)

    def bool(self):
        value = self.u8()
        if value > 1:
            raise WireError("Malformed", f"bool {value}")
        return value == 1

    def option(self, read):
        tag = self.u8()
        if tag > 1:
            raise WireError("Malformed", f"option tag {tag}")
        return read() if tag == 1 else None

    def string(self):
        raw = self.take(self.u64())
        try:
            return bytes(raw).decode("utf-8")
        except UnicodeDecodeError as e:
            raise WireError("Malformed", f"invalid UTF-8: {e}") from None

    def f64s(self, n):
        if self.at + 8 * n > len(self.data):
            raise WireError("Truncated", f"need {self.at + 8 * n - len(self.data)} more bytes")
        values = list(struct.unpack_from(f"<{n}d", self.data, self.at))
        self.at += 8 * n
        return values

    def f64_vec(self):
        return self.f64s(self.u64())

    def byte_vec(self):
        return bytes(self.take(self.u64()))

    def key(self):
        return bytes(self.take(KEY_LEN))

    def object_vec(self):
        # Each ObjectState is at least 64 bytes (empty name + 7 floats).
        n = self.u64()
        if n > (len(self.data) - self.at) // 64:
            raise WireError("Truncated", f"{n} objects cannot fit in what remains")
        return [{"name": self.string(), "pose": _pose(self)} for _ in range(n)]

    def string_vec(self):
        # Each string is at least 8 bytes: refuse a forged count before looping over it.
        return self.vec(self.string, 8, "strings")

    def vec(self, read, min_size, what):
        """A `Vec` of items read by `read`, each at least `min_size` bytes: a count that cannot
        fit in what remains is refused before looping over it."""
        n = self.u64()
        if n > (len(self.data) - self.at) // min_size:
            raise WireError("Truncated", f"{n} {what} cannot fit in what remains")
        return [read() for _ in range(n)]

    def variant(self, names, what):
        tag = self.u32()
        if tag >= len(names):
            raise WireError("Malformed", f"{what}: no variant {tag}")
        return names[tag]


def _pose(r):
    return {"position": r.f64s(3), "orientation": r.f64s(4)}


def _robot_state(r):
    return {
        "joint_positions": r.f64_vec(),
        "joint_velocities": r.f64_vec(),
        "ee_pose": r.option(lambda: _pose(r)),
    }


def _gripper_state(r):
    return {"width_m": r.f64(), "force_n": r.f64()}


def _camera_image(r):
    return {
        "camera": r.string(),
        "width": r.u32(),
        "height": r.u32(),
        "encoding": r.variant(IMAGE_ENCODINGS, "ImageEncoding"),
        "data": r.byte_vec(),
    }


def _observation(r):
    return {
        "session_id": r.string(),
        "episode_id": r.string(),
        "step": r.u32(),
        "last_action_seq": r.option(r.u64),
        "episode_time_s": r.f64(),
        "worker_wall_ns": r.u64(),
        "state": _robot_state(r),
        "gripper": r.option(lambda: _gripper_state(r)),
        "image": r.option(lambda: _camera_image(r)),
        "reward": r.f64(),
        "success": r.bool(),
        "done": r.bool(),
        "objects": r.object_vec(),
    }


def _session_event(r):
    session_id = r.string()
    at_ns = r.u64()
    kind = r.variant(SESSION_EVENT_KINDS, "SessionEventKind")
    if kind == "EpisodeStarted":
        content = {
            "episode_id": r.string(),
            "instruction": r.string(),
            "seed": r.u64(),
            "index": r.u32(),
        }
    elif kind == "EpisodeEnded":
        content = {
            "episode_id": r.string(),
            "outcome": r.variant(EPISODE_OUTCOMES, "EpisodeOutcome"),
            "steps": r.u32(),
        }
    elif kind == "Warning":
        content = {"message": r.string()}
    elif kind == "SessionClosed":
        content = {"reason": r.string(), "episodes_recorded": r.u32()}
    elif kind == "Reassigned":
        # The worker died; continue in this new session (new session_id, new keys).
        content = {"assignment": _assignment(r)}
    else:  # Limits
        content = {"ends_at_ns": r.u64(), "grace_s": r.f64()}
    # The MAC is keyed with the session's event key, which operators do not hold.
    mac_ = r.key()
    return {"session_id": session_id, "at_ns": at_ns, "kind": {"type": kind, **content}, "mac": mac_}


def _action_space(r):
    kind = r.variant(ACTION_KINDS, "ActionKind")
    kind = {"type": kind, "n": r.u32()} if kind == "Discrete" else {"type": kind}
    return {"kind": kind, "low": r.f64_vec(), "high": r.f64_vec(), "names": r.string_vec()}


def _assignment(r):
    return {
        "session_id": r.string(),
        "operator_id": r.string(),
        "worker_id": r.string(),
        "task_id": r.string(),
        "embodiment": r.string(),
        "instruction": r.string(),
        "control_rate_hz": r.f64(),
        "max_episodes": r.u32(),
        "action_space": _action_space(r),
        "lockstep": r.bool(),
        # Secret. Inside `Reassigned` it is sealed: see `unseal_capability`.
        "capability": r.key(),
    }


def _join_reply(r):
    kind = r.variant(JOIN_REPLIES, "JoinReply")
    if kind == "Assigned":
        return {"type": kind, "value": _assignment(r)}
    if kind == "Refused":
        return {"type": kind, "reason": r.string()}
    return {"type": kind, "reason": r.string(), "retry": r.bool()}


def _action_payload(r):
    kind = r.variant(ACTION_PAYLOADS, "ActionPayload")
    if kind in ("JointPositions", "JointEfforts"):
        return {"type": kind, "value": r.f64_vec()}
    if kind == "EndEffectorDelta":
        return {
            "type": kind,
            "translation": r.f64s(3),
            "rotation": r.f64s(3),
            "gripper": r.option(r.f64),
        }
    if kind == "Gripper":
        return {"type": kind, "value": r.f64()}
    return {"type": kind, "value": r.u32()}


def _action(r):
    return {
        "session_id": r.string(),
        "episode_id": r.string(),
        "operator_id": r.string(),
        "seq": r.u64(),
        "sent_at_ns": r.u64(),
        "payload": _action_payload(r),
        "mac": r.key(),
    }


def _session_control(r):
    return {
        "session_id": r.string(),
        "operator_id": r.string(),
        "command": r.variant(CONTROL_COMMANDS, "ControlCommand"),
        "seq": r.u64(),
        "mac": r.key(),
    }


def _limits(r):
    return {"ends_at_ns": r.u64(), "grace_s": r.f64(), "warn_at_ns": r.u64()}


def _session_grant(r):
    grant = {
        field: r.string()
        for field in ("operator_id", "proficiency", "session_id", "worker_id", "task_id", "embodiment")
    }
    grant["seed_base"] = r.u64()
    grant["max_episodes"] = r.u32()
    grant["lockstep"] = r.bool()
    grant["control_rate_hz"] = r.f64()
    grant["limits"] = _limits(r)
    for field in ("env_options_hash", "capability_hash", "event_key_hash", "archiver_key", "worker_key"):
        grant[field] = r.key()
    grant["issued_at_ns"] = r.u64()
    grant["expires_at_ns"] = r.u64()
    return grant


def _signed(r, value_field, read_value):
    """A `Signed…` struct: the value, the signer's public key, the signature (`Vec<u8>`)."""
    return {value_field: read_value(r), "signer": r.key(), "signature": r.byte_vec()}


def _signed_grant(r):
    return _signed(r, "grant", _session_grant)


def _episode_statement(r):
    return {
        "episode_id": r.string(),
        "episode_index": r.u32(),
        "worker_id": r.string(),
        "content_hash": r.key(),
        "grant": _signed_grant(r),
        "signed_at_ns": r.u64(),
    }


def _worker_key(r):
    return {
        "worker_id": r.string(),
        "key": r.key(),
        "valid_from_ns": r.u64(),
        "valid_until_ns": r.option(r.u64),
        "bound_by": r.string(),
    }


def _worker_key_list(r):
    # A WorkerKey is at least 57 bytes (empty strings, no valid_until_ns).
    return {"issued_at_ns": r.u64(), "keys": r.vec(lambda: _worker_key(r), 57, "worker keys")}


def _key_rotation(r):
    return {"old": r.key(), "new": r.key(), "at_ns": r.u64()}


def _signed_rotation(r):
    return _signed(r, "value", _key_rotation)


def _signed_rotations(r):
    # A SignedRotation is at least 112 bytes (72 of rotation, the signer, an empty signature).
    return r.vec(lambda: _signed_rotation(r), 112, "rotations")


def _commit_receipt(r):
    receipt = {field: r.string() for field in ("episode_id", "session_id", "operator_id", "task_id", "embodiment")}
    receipt["outcome"] = r.variant(EPISODE_OUTCOMES, "EpisodeOutcome")
    receipt["success"] = r.bool()
    receipt["length"] = r.u32()
    receipt["content_hash"] = r.key()
    receipt["quarantined"] = r.bool()
    receipt["at_ns"] = r.u64()
    return receipt


def _open_session(r):
    return {
        "assignment": _assignment(r),
        "proficiency": r.string(),
        "seed_base": r.u64(),
        "limits": _limits(r),
        "env_options": r.string(),
        "grant": _signed_grant(r),
        "event_key": r.key(),
        "worker_keys": _signed(r, "value", _worker_key_list),
        "coordinator_rotations": _signed_rotations(r),
    }


def _worker_hello(r):
    return {
        "worker_id": r.string(),
        "capacity": r.u32(),
        "embodiments": r.string_vec(),
        "active_sessions": r.string_vec(),
        "software_version": r.string(),
        "worker_key": r.key(),
        "key_rotation": r.option(lambda: _signed_rotation(r)),
    }


def _archiver_hello(r):
    return {"archiver_key": r.key(), "software_version": r.string()}


def _join(r):
    return {
        "operator_id": r.string(),
        "token": r.string(),
        "client": r.string(),
        "software_version": r.string(),
    }


_BODIES = {
    "Action": _action,
    "Observation": _observation,
    "SessionControl": _session_control,
    "SessionEvent": _session_event,
    "Join": _join,
    "JoinReply": _join_reply,
    "WorkerHello": _worker_hello,
    "OpenSession": _open_session,
    "ArchiverHello": _archiver_hello,
    "Ack": lambda r: None,
    "Refused": lambda r: {"reason": r.string()},
}


def decode_message(data):
    """Decodes one framed message into `(name, value)`, e.g. `("Ack", None)` or
    `("Observation", {...})`. Rejects what the Rust decoder rejects, with the same `kind`."""
    data = memoryview(data)
    if len(data) > MAX_MESSAGE_BYTES:
        raise WireError("Oversize", f"{len(data)} bytes exceed {MAX_MESSAGE_BYTES}")
    if len(data) < 2:
        raise WireError("MissingHeader", f"{len(data)} bytes, need 2 for the version header")
    (version,) = _U16.unpack_from(data, 0)
    if version != PROTOCOL_VERSION:
        raise WireError("UnknownVersion", f"version {version}, this client speaks {PROTOCOL_VERSION}")
    r = _Reader(data, 2)
    tag = r.u32()
    name = MESSAGE_NAMES.get(tag)
    if name is None:
        raise WireError("Malformed", f"no message variant {tag}")
    body = _BODIES.get(name)
    if body is None:
        raise WireError("Unsupported", f"{name} messages are not decoded by this client")
    value = body(r)
    if r.at != len(data):
        raise WireError("TrailingBytes", f"{len(data) - r.at} bytes after a message of {r.at}")
    return name, value


def _expect(data, want):
    name, value = decode_message(data)
    if name != want:
        raise WireError("Malformed", f"expected {want}, got {name}")
    return value


def decode_observation(data):
    """An `Observation` from corral/v1/session/{operator_id}/{session_id}/obs, as a dict."""
    return _expect(data, "Observation")


def decode_session_event(data):
    """A `SessionEvent` from corral/v1/session/{operator_id}/{session_id}/event, as a dict whose "kind" is
    `{"type": "EpisodeStarted" | "EpisodeEnded" | "Warning" | "SessionClosed" | "Reassigned" |
    "Limits", ...fields}` and whose "mac" (keyed with the event key) an operator ignores.
    "Reassigned" carries the new session's "assignment" (the shape of `decode_join_reply`'s
    "value", its "capability" sealed: see `unseal_capability`); "Limits" carries "ends_at_ns"
    and "grace_s"."""
    return _expect(data, "SessionEvent")


def decode_join_reply(data):
    """The reply to `encode_join`: `{"type": "Assigned", "value": assignment}`,
    `{"type": "Refused", "reason": ...}` or `{"type": "NoWork", "reason": ..., "retry": ...}`."""
    return _expect(data, "JoinReply")


# ---------------------------------------------------------------------------------------------
# Signed statements on their own: the bytes of a `Signed…` struct without version header or
# tag, as a dataset's `provenance` tag stores them in hex (docs/dataset-format.md §11.1). Each
# decodes to {value_field: value, "signer": 32 bytes, "signature": bytes}; check the signature
# over the matching `*_signed_bytes(decoded[value_field])`.


def _decode_bare(data, read, what):
    r = _Reader(memoryview(data), 0)
    value = read(r)
    if r.at != len(r.data):
        raise WireError("TrailingBytes", f"{len(r.data) - r.at} bytes after a {what} of {r.at}")
    return value


def decode_signed_grant(data):
    """A `SignedGrant`: {"grant": SessionGrant dict, "signer", "signature"}."""
    return _decode_bare(data, _signed_grant, "SignedGrant")


def decode_signed_statement(data):
    """A `SignedStatement`: {"value": EpisodeStatement dict, "signer" (the worker key),
    "signature"}. The statement's "grant" is a SignedGrant dict."""
    return _decode_bare(data, lambda r: _signed(r, "value", _episode_statement), "SignedStatement")


def decode_signed_worker_keys(data):
    """A `SignedWorkerKeys`: {"value": {"issued_at_ns", "keys": [WorkerKey dict, ...]},
    "signer" (the coordinator key), "signature"}."""
    return _decode_bare(data, lambda r: _signed(r, "value", _worker_key_list), "SignedWorkerKeys")


def decode_signed_rotation(data):
    """A `SignedRotation`: {"value": {"old", "new", "at_ns"}, "signer" (the retired key),
    "signature"}."""
    return _decode_bare(data, _signed_rotation, "SignedRotation")


def decode_signed_receipt(data):
    """A `SignedReceipt`: {"receipt": CommitReceipt dict, "signer" (the archiver key),
    "signature"}."""
    return _decode_bare(data, lambda r: _signed(r, "receipt", _commit_receipt), "SignedReceipt")

#!/usr/bin/env python3
"""Independent corrupted-dataset generator and scorer for corral datasets, written from
docs/dataset-format.md (the contract) and docs/protocol.md §3-4 (the byte layout the content
hash covers), with the PyPI packages `mcap` (reader and writer), `blake3` and, to re-encode the
protobuf messages whose timestamps or bytes change, `mcap-protobuf-support`
(`pip install 'mcap>=1.2,<2' 'blake3==1.0.11' mcap-protobuf-support`). It shares no code with the
Rust crates and was not designed from the validation gate's or the audit's code: each defect is
what the format document says a clean episode does not do, and the scorer measures which of
them `corral dataset validate` / `corral dataset audit` report.

Usage:
    python3 tests/corrupt_dataset.py SRC OUT --seed N [--classes a,b,...|all] [--fraction 0.5]
                                     [--truth OUT/truth.json]
    python3 tests/corrupt_dataset.py score OUT --truth OUT/truth.json --validate validate.json
                                     [--audit audit.json] [--clean-audit clean-audit.json]
                                     [--min-recall 1.0]
    python3 tests/corrupt_dataset.py --list-classes

Generate: copies the clean dataset SRC (a directory `corral up` wrote) to OUT, picks (seeded)
about `--fraction` of its episodes and gives each exactly one content defect, the class chosen
among the enabled classes that apply to that episode (end-effector classes only on end-effector
action spaces, camera classes only where cameras exist, low_control_rate only off lockstep, …):
the least used so far, ties broken by the class order rotated by the seed, so that consecutive
seeds inject different classes.
Every touched episode is written again through the format: its steps' JSON records and the
messages that repeat them (`/robot/joint_states`, `/robot/ee_pose`, `/tf`, camera frames) are
regenerated from the changed step, `action_std` (§3.1.1) is recomputed where its inputs changed,
and the `length`, `started_at_ns`, `ended_at_ns`, `content_hash` (§5) and `stats` (§4.2) tags,
the shard's MCAP summary (written by the `mcap` writer) and the manifest entry (§1: bytes,
episode and step counts, id, hash and length) are recomputed, so each defect is a *content*
defect, not a format error. Records keep the order of §2: `dataset` first, each embodiment's
attachment and record before its first episode, an episode's chunks (the writer's chunk is
finished before every metadata record and attachment) right before its `episode/<id>` record.

Untouched episodes keep their bytes: shards without a touched episode are copied byte for
byte; in a rewritten shard the messages and tags of untouched episodes are written unchanged
(only the chunking and compression of the file around them are new), so their content hash and
every tag stay the same. Before rewriting a shard the generator recomputes the content hash and
the stats of every episode in it from the steps and stops if one differs from its tag (a check
of this script against the document).

What is deliberately not recomputed:
  * `validation` / `validation_reasons` (§4.1) keep the verdict recorded at commit (`passed`):
    the point is whether `corral dataset validate` finds the defect again.
  * `provenance` / `derivation` (§11) are signed statements about the old content hash. They are
    left as they are, so they no longer match a touched episode (or a duplicate's new id):
    `corral dataset validate` does not check signatures; `corral dataset verify` (and
    tests/verify_provenance.py) would flag those episodes, which is correct.
  * NaN is never stored (§3.1 "Numbers", §7: the writer refuses it), so the non-finite class
    writes +inf (JSON `"inf"`), which the format can hold.

Ground truth (`--truth`, default OUT/truth.json):
    {"seed": N, "source": SRC, "classes": [...],
     "episodes": {"<id>": null | {"class": ..., "detail": ..., "step": <first step> | null}},
     "operators": {"<operator>": {"class": "jerky_operator", "detail": ..., "episodes": [...]}}}
`null` marks an untouched episode. A `content_duplicate` entry is keyed by the new episode
(its detail names the copied one, which stays untouched and `null`).

Score: reads the JSON of `corral dataset validate --json OUT` (and of `corral dataset audit
--json OUT`), prints per class how many defects were injected, flagged and missed, and the
findings on untouched episodes (false positives). A jerky operator counts as caught when the
audit's `operator_flags` list (docs/audit.md) holds a flag on that operator with metric `jerk`;
any other operator flag, and any operator flag in `--clean-audit` (the audit of the untouched
source), is a false alarm. Exits 0 only when every injected defect is flagged (or at least
`--min-recall` of them), no untouched episode has a finding and there is no false alarm.

Classes (`--list-classes` prints them; `--classes all` enables every one, the default is every
episode-level class, i.e. all but `jerky_operator`):
"""

import argparse
import copy
import io
import json
import math
import os
import random
import shutil
import struct
import sys
import time
import zlib
from collections import Counter, OrderedDict
from fractions import Fraction

try:
    import blake3
    from mcap.records import Attachment, Channel, DataEnd, Footer, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, Writer
except ImportError as e:  # pragma: no cover - a setup problem, not a dataset problem
    sys.exit(f"corrupt_dataset: {e}; pip install 'mcap>=1.2,<2' 'blake3==1.0.11' mcap-protobuf-support")

STEP_TOPIC = "/corral/step"
CAMERA_PREFIX = "/camera/"
POSE_TOPIC = "/robot/ee_pose"
JOINT_STATES_TOPIC = "/robot/joint_states"
TF_TOPIC = "/tf"
EPISODE_PREFIX = "episode/"
EMBODIMENT_PREFIX = "embodiment/"
MCAP_MAGIC = b"\x89MCAP0\r\n"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class Failure(Exception):
    pass


def fail(message):
    raise Failure(message)


# --- numbers and JSON (§3.1 "Numbers") ---------------------------------------------------------

def num(v):
    """A JSON number of the format as a Python float ("inf" / "-inf" are strings)."""
    if isinstance(v, str):
        if v in ("inf", "-inf"):
            return float(v)
        fail(f"not a number: {v!r}")
    return float(v)


def _json_ready(o):
    if isinstance(o, float):
        if math.isnan(o):
            fail("NaN cannot be stored (docs/dataset-format.md §7)")
        if math.isinf(o):
            return "inf" if o > 0 else "-inf"
        return o
    if isinstance(o, dict):
        return {k: _json_ready(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_json_ready(v) for v in o]
    return o


def jdump(o):
    """Compact JSON; floats as Python's shortest round-trip repr, ±inf as "inf" / "-inf"."""
    return json.dumps(_json_ready(o), separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False).encode()


# --- content hash: bincode of EpisodeRecord (docs/protocol.md §3, §4; dataset-format §5) ------

OUTCOMES = ["success", "failure", "truncated", "aborted"]
SPACE_KINDS = ["joint_efforts", "joint_positions", "end_effector_delta", "gripper", "discrete"]
PAYLOAD_KINDS = ["joint_positions", "end_effector_delta", "gripper", "discrete", "joint_efforts"]
IMAGE_ENCODINGS = ["png_rgb8", "png_depth_mm16", "raw_rgb8"]


class Enc:
    def __init__(self):
        self.b = bytearray()

    def u8(self, v):
        self.b += struct.pack("<B", v)

    def u32(self, v):
        self.b += struct.pack("<I", v)

    def u64(self, v):
        self.b += struct.pack("<Q", v)

    def f64(self, v):
        self.b += struct.pack("<d", num(v))

    def boolean(self, v):
        if not isinstance(v, bool):
            fail(f"not a bool: {v!r}")
        self.u8(1 if v else 0)

    def bytes_(self, v):
        self.u64(len(v))
        self.b += v

    def string(self, v):
        self.bytes_(v.encode("utf-8"))

    def f64s(self, vs):
        self.u64(len(vs))
        for v in vs:
            self.f64(v)

    def option(self, v, put):
        if v is None:
            self.u8(0)
        else:
            self.u8(1)
            put(v)

    def pose(self, p):
        if len(p["position"]) != 3 or len(p["orientation"]) != 4:
            fail(f"pose with {len(p['position'])} / {len(p['orientation'])} components")
        for v in p["position"]:
            self.f64(v)
        for v in p["orientation"]:
            self.f64(v)


def tag_bool(v):
    if v not in ("true", "false"):
        fail(f"boolean tag {v!r}")
    return v == "true"


def encode_meta(e, tags):
    space = json.loads(tags["action_space"])
    e.string(tags["episode_id"])
    e.string(tags["task_id"])
    e.string(tags["operator_id"])
    e.string(tags["proficiency"])
    e.string(tags["embodiment"])
    e.string(tags["instruction"])
    e.f64(float(tags["control_rate_hz"]))
    e.u64(int(tags["seed"]))
    e.boolean(tag_bool(tags["success"]))
    e.u32(OUTCOMES.index(tags["outcome"]))
    e.u32(int(tags["length"]))
    e.u64(int(tags["started_at_ns"]))
    e.u64(int(tags["ended_at_ns"]))
    e.string(tags["session_id"])
    e.string(tags["worker_id"])
    e.string(tags["software_version"])
    names = json.loads(tags["joint_names"])
    e.u64(len(names))
    for n in names:
        e.string(n)
    e.u32(SPACE_KINDS.index(space["kind"]))
    if space["kind"] == "discrete":
        e.u32(int(space["n"]))
    e.f64s(space.get("low", []))
    e.f64s(space.get("high", []))
    e.u64(len(space.get("names", [])))
    for n in space.get("names", []):
        e.string(n)
    e.string(tags["env_config"])
    e.boolean(tag_bool(tags["lockstep"]))


def encode_payload(e, a):
    kind = a["kind"]
    e.u32(PAYLOAD_KINDS.index(kind))
    if kind in ("joint_positions", "joint_efforts"):
        e.f64s(a["values"])
    elif kind == "end_effector_delta":
        if len(a["translation"]) != 3 or len(a["rotation"]) != 3:
            fail("end-effector delta without 3 + 3 components")
        for v in a["translation"] + a["rotation"]:
            e.f64(v)
        e.option(a.get("gripper"), e.f64)
    elif kind == "gripper":
        e.f64(a["value"])
    elif kind == "discrete":
        e.u32(int(a["value"]))


def encode_step(e, s, frames):
    """`frames`: the original image bytes of the step's `images`, in order."""
    e.string(s["episode_id"])
    e.string(s["task_id"])
    e.u32(s["index"])
    t = s["times"]
    e.f64(t["sim_time_s"])
    e.u64(t["worker_wall_ns"])
    e.option(t["operator_sent_ns"], e.u64)
    e.option(t["worker_received_ns"], e.u64)
    st = s["state"]
    e.f64s(st["joint_positions"])
    e.f64s(st["joint_velocities"])
    e.option(st["ee_pose"], e.pose)
    e.option(s["gripper"], lambda g: (e.f64(g["width_m"]), e.f64(g["force_n"])))
    e.option(s["action_commanded"], lambda a: encode_payload(e, a))
    e.option(s["action_seq"], e.u64)
    e.f64s(s["action_executed"])
    e.f64(s["reward"])
    e.boolean(s["success"])
    if len(frames) != len(s["images"]):
        fail(f"step {s['index']}: {len(s['images'])} images listed, {len(frames)} frames")
    e.u64(len(s["images"]))
    for ref, data in zip(s["images"], frames):
        e.string(ref["camera"])
        e.u32(ref["width"])
        e.u32(ref["height"])
        e.u32(IMAGE_ENCODINGS.index(ref["encoding"]))
        e.bytes_(data)
    e.u64(len(s["objects"]))
    for o in s["objects"]:
        e.string(o["name"])
        e.pose(o["pose"])


def content_hash(tags, steps_with_frames):
    e = Enc()
    encode_meta(e, tags)
    e.u64(len(steps_with_frames))
    for s, frames in steps_with_frames:
        encode_step(e, s, frames)
    return blake3.blake3(bytes(e.b)).hexdigest()


def fingerprint(tags, steps):
    """The content fingerprint (§5.1 of the newer format document; the tag is absent in files
    written before it existed): ids, tags, wall times, sequence numbers and frames left out."""
    e = Enc()
    e.b += b"corral-fingerprint-v1\0"
    e.u64(int(tags["seed"]))
    e.string(tags["env_config"])
    e.u64(len(steps))
    for s in steps:
        e.u32(s["index"])
        e.f64(s["times"]["sim_time_s"])
        st = s["state"]
        e.f64s(st["joint_positions"])
        e.f64s(st["joint_velocities"])
        e.option(st["ee_pose"], e.pose)
        e.option(s["gripper"], lambda g: (e.f64(g["width_m"]), e.f64(g["force_n"])))
        e.option(s["action_commanded"], lambda a: encode_payload(e, a))
        e.f64s(s["action_executed"])
        e.f64(s["reward"])
        e.boolean(s["success"])
        e.u64(len(s["objects"]))
        for o in s["objects"]:
            e.string(o["name"])
            e.pose(o["pose"])
    return blake3.blake3(bytes(e.b)).hexdigest()


def png_to_raw_rgb8(data):
    """Decodes an 8-bit RGB, non-interlaced PNG (§3.2: how a raw_rgb8 frame is stored) to its
    row-major RGB bytes, which is what the content hash covers."""
    if not data.startswith(PNG_SIGNATURE):
        fail("raw_rgb8 frame is not a PNG")
    pos, idat, width = 8, bytearray(), None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        kind = data[pos + 4:pos + 8]
        body = data[pos + 8:pos + 8 + length]
        if kind == b"IHDR":
            width, height, depth, colour, _c, _f, interlace = struct.unpack(">IIBBBBB", body)
            if (depth, colour, interlace) != (8, 2, 0):
                fail(f"raw_rgb8 frame is a PNG of depth {depth}, colour type {colour}, interlace {interlace}")
        elif kind == b"IDAT":
            idat += body
        elif kind == b"IEND":
            break
        pos += 12 + length
    raw = zlib.decompress(bytes(idat))
    stride, bpp = width * 3, 3
    out, prev = bytearray(), bytearray(stride)
    for row in range(height):
        f = raw[row * (stride + 1)]
        line = bytearray(raw[row * (stride + 1) + 1:(row + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - bpp] if i >= bpp else 0
            b = prev[i]
            c = prev[i - bpp] if i >= bpp else 0
            if f == 1:
                line[i] = (line[i] + a) & 255
            elif f == 2:
                line[i] = (line[i] + b) & 255
            elif f == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                line[i] = (line[i] + pred) & 255
            elif f != 0:
                fail(f"PNG filter type {f}")
        out += line
        prev = line
    return bytes(out)


# --- the stats tag (§4.2) ----------------------------------------------------------------------

def partials_add(partials, x):
    """Shewchuk's exact summation step, as Python's math.fsum keeps its partials."""
    i = 0
    for y in partials:
        if abs(x) < abs(y):
            x, y = y, x
        hi = x + y
        lo = y - (hi - x)
        if lo:
            partials[i] = lo
            i += 1
        x = hi
    partials[i:] = [x]


def square_lo(x, hi):
    """fma(x, x, -hi), exactly (Python 3.11 has no math.fma)."""
    return float(Fraction(x) * Fraction(x) - Fraction(hi))


def hist_bin(x):
    a = abs(x)
    if a < 2.0 ** -32:
        return 0
    if a >= 2.0 ** 32:
        b = 2049
    else:
        m, e2 = math.frexp(a)  # a = m * 2^e2, m in [0.5, 1)
        e, f = e2 - 1, 2 * m - 1
        b = 1 + (e + 32) * 32 + int(math.floor(32 * f))
    return -b if x < 0 else b


def dim_stats(values):
    n = excluded = 0
    s, sq, lo_v, hi_v, hist = [], [], None, None, Counter()
    for v in values:
        x = num(v)
        if not math.isfinite(x) or abs(x) > 1e100:
            excluded += 1
            continue
        n += 1
        partials_add(s, x)
        h = x * x
        partials_add(sq, h)
        partials_add(sq, square_lo(x, h))
        lo_v = x if lo_v is None or x < lo_v else lo_v
        hi_v = x if hi_v is None or x > hi_v else hi_v
        hist[hist_bin(x)] += 1
    return {"n": n, "excluded": excluded, "sum": s, "sum_sq": sq, "min": lo_v, "max": hi_v,
            "hist": {str(k): c for k, c in sorted(hist.items())}}


def per_index(rows, width):
    return [dim_stats([r[j] for r in rows if j < len(r)]) for j in range(width)]


def episode_stats(tags, steps):
    joints = len(json.loads(tags["joint_names"]))
    poses = [s["state"]["ee_pose"]["position"] for s in steps if s["state"]["ee_pose"] is not None]
    executed = [s["action_executed"] for s in steps]
    return {"steps": len(steps), "groups": {
        "state.joint_positions": per_index([s["state"]["joint_positions"] for s in steps], joints),
        "state.joint_velocities": per_index([s["state"]["joint_velocities"] for s in steps], joints),
        "state.ee_position": per_index(poses, 3),
        "action_executed": per_index(executed, max((len(r) for r in executed), default=0)),
        "reward": [dim_stats([s["reward"] for s in steps])],
    }}


def same_stats(a, b):
    """Equality of two stats objects, by value (floats bit for bit), key order ignored."""
    if isinstance(a, dict) and isinstance(b, dict):
        return set(a) == set(b) and all(same_stats(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same_stats(x, y) for x, y in zip(a, b))
    if isinstance(a, (int, float, str)) and isinstance(b, (int, float, str)) \
            and not isinstance(a, bool) and not isinstance(b, bool) and not (isinstance(a, str) and isinstance(b, str)):
        try:
            return struct.pack("<d", num(a)) == struct.pack("<d", num(b))
        except Failure:
            return False
    return a == b


def stats_diff(a, b, path="stats"):
    """The first place where two stats objects differ (for the error message)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            if k not in a or k not in b:
                return f"{path}.{k} only in one"
            if not same_stats(a[k], b[k]):
                return stats_diff(a[k], b[k], f"{path}.{k}")
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            if not same_stats(x, y):
                return stats_diff(x, y, f"{path}[{i}]")
    return f"{path}: stored {a!r}, recomputed {b!r}"


# --- action_std (§3.1.1) -----------------------------------------------------------------------

def quat_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return [aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz]


def rotation_vector(q0, q1):
    n0, n1 = math.sqrt(sum(v * v for v in q0)), math.sqrt(sum(v * v for v in q1))
    q0, q1 = [v / n0 for v in q0], [v / n1 for v in q1]
    x, y, z, w = quat_mul(q1, [-q0[0], -q0[1], -q0[2], q0[3]])
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return [2 * x, 2 * y, 2 * z]
    angle = 2 * math.atan2(s, w)
    return [x / s * angle, y / s * angle, z / s * angle]


def action_std_inputs(step, next_step):
    return [step["action_commanded"], step["gripper"] is None, step["state"]["ee_pose"],
            next_step["state"]["ee_pose"] if next_step is not None else None]


def compute_action_std(step, next_step):
    a = step["action_commanded"]
    kind = a["kind"] if a else None
    values, mask = [0.0] * 7, [False] * 7
    if kind == "end_effector_delta":
        values[:6] = list(a["translation"]) + list(a["rotation"])
        mask[:6] = [True] * 6
    else:
        p0 = step["state"]["ee_pose"]
        p1 = next_step["state"]["ee_pose"] if next_step is not None else None
        if p0 is not None and p1 is not None:
            try:
                d = [num(b) - num(c) for b, c in zip(p1["position"], p0["position"])]
                r = rotation_vector([num(v) for v in p0["orientation"]], [num(v) for v in p1["orientation"]])
                if all(math.isfinite(v) for v in d + r):
                    values[:6], mask[:6] = d + r, [True] * 6
            except (ZeroDivisionError, ValueError):
                pass
    g = a.get("gripper") if kind == "end_effector_delta" else (a["value"] if kind == "gripper" else None)
    if g is not None and step["gripper"] is not None:
        values[6], mask[6] = g, True
    return {"values": values, "mask": mask}


# --- shards: linear reading and writing -------------------------------------------------------

class Msg:
    def __init__(self, topic, channel_key, log_time, publish_time, sequence, data):
        self.topic = topic
        self.channel_key = channel_key  # (topic, message encoding, schema name, encoding, data)
        self.log_time = log_time
        self.publish_time = publish_time
        self.sequence = sequence
        self.data = data
        self.new_png = None  # replacement PNG bytes for a camera frame


class StepRec:
    def __init__(self, step_msg, step):
        self.step_msg = step_msg
        self.step = step
        self.orig = copy.deepcopy(step)
        self.others = []  # camera frames, pose, joint states, transform, in file order
        self.orig_index = step["index"]

    def cameras(self):
        return [m for m in self.others if m.topic.startswith(CAMERA_PREFIX)]


class Episode:
    def __init__(self, shard, tags, steps):
        self.shard = shard
        self.tags = OrderedDict(tags)
        self.orig_tags = dict(tags)
        self.steps = steps
        self.orig_steps = [r.orig for r in steps]
        self.touched = False
        self.length_override = None
        self.keep_ended = False  # ended_at_ns set by the injection itself
        self.urdf = None

    @property
    def id(self):
        return self.tags["episode_id"]

    def space(self):
        return json.loads(self.tags["action_space"])

    def joint_names(self):
        return json.loads(self.tags["joint_names"])


class Shard:
    def __init__(self, path):
        self.path = path
        self.name = os.path.basename(path)
        self.header = None
        self.items = []  # ("metadata", Metadata) | ("attachment", Attachment) | ("episode", Episode)
        self.finished = False
        self.protobuf = None
        self.schemas = {}  # channel key -> mcap Schema (for protobuf decoding)

    def episodes(self):
        return [it for kind, it in self.items if kind == "episode"]


def read_shard(path):
    """Reads a shard linearly (§2, §6), grouping messages into episodes: the messages after the
    previous metadata record belong to the next `episode/<id>` record; frames and per-step
    messages belong to the step record before them."""
    shard = Shard(path)
    schemas, channels, pending = {}, {}, []
    with open(path, "rb") as f:
        data = f.read()
    shard.finished = data.endswith(MCAP_MAGIC)
    try:
        for record in StreamReader(io.BytesIO(data), validate_crcs=True).records:
            if isinstance(record, Header):
                shard.header = record
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                s = schemas.get(record.schema_id)
                key = (record.topic, record.message_encoding, s.name if s else "",
                       s.encoding if s else "", bytes(s.data) if s else b"")
                channels[record.id] = key
                if s is not None:
                    shard.schemas[key] = s
            elif isinstance(record, Message):
                key = channels[record.channel_id]
                pending.append(Msg(key[0], key, record.log_time, record.publish_time,
                                   record.sequence, bytes(record.data)))
            elif isinstance(record, Attachment):
                shard.items.append(("attachment", record))
            elif isinstance(record, Metadata):
                if record.name.startswith(EPISODE_PREFIX):
                    shard.items.append(("episode", build_episode(shard, record, pending)))
                else:
                    if pending:
                        fail(f"{path}: {len(pending)} messages before {record.name}")
                    shard.items.append(("metadata", record))
                pending = []
            elif isinstance(record, (DataEnd, Footer)):
                break
    except Failure:
        raise
    except Exception as e:  # noqa: BLE001 - a torn tail (§6)
        if shard.finished:
            fail(f"{path}: finished shard does not read: {type(e).__name__}: {e}")
    return shard


def build_episode(shard, record, msgs):
    steps = []
    for m in msgs:
        if m.topic == STEP_TOPIC:
            steps.append(StepRec(m, json.loads(m.data)))
        else:
            if not steps:
                fail(f"{shard.path}: {m.topic} message before any step of {record.name}")
            steps[-1].others.append(m)
    ep = Episode(shard, record.metadata, steps)
    if record.name != EPISODE_PREFIX + ep.id:
        fail(f"{shard.path}: {record.name} carries episode_id {ep.id!r}")
    return ep


def proto_decode(shard, msg):
    if shard.protobuf is None:
        try:
            from mcap_protobuf.decoder import DecoderFactory
        except ImportError as e:
            sys.exit(f"corrupt_dataset: {e}; pip install mcap-protobuf-support")
        shard.protobuf = (DecoderFactory(), {})
    factory, cache = shard.protobuf
    key = msg.channel_key
    if key not in cache:
        cache[key] = factory.decoder_for(key[1], shard.schemas[key])
    return cache[key](msg.data)


def frame_bytes(shard, msg, ref):
    """The original image bytes of one frame (what the content hash covers, §3.2, §5)."""
    png = msg.new_png if msg.new_png is not None else proto_decode(shard, msg).data
    return png_to_raw_rgb8(png) if ref["encoding"] == "raw_rgb8" else bytes(png)


def episode_hash(ep):
    rows = []
    for r in ep.steps:
        cams = r.cameras()
        if len(cams) != len(r.step["images"]):
            fail(f"{ep.id} step {r.step['index']}: {len(r.step['images'])} images, {len(cams)} frames")
        rows.append((r.step, [frame_bytes(ep.shard, m, ref) for m, ref in zip(cams, r.step["images"])]))
    return content_hash(ep.tags, rows)


def set_stamp(ts, wall):
    ts.seconds, ts.nanos = wall // 10**9, wall % 10**9


def regenerate(ep):
    """After an injection: rebuilds the messages that repeat a changed step, action_std, and the
    derived tags (length, times, content hash, stats)."""
    space = ep.space()
    names = ep.joint_names()
    steps = [r.step for r in ep.steps]
    for i, r in enumerate(ep.steps):
        s = r.step
        # action_std (§3.1.1), only where its inputs changed
        if "action_std" in s:
            nxt = steps[i + 1] if i + 1 < len(steps) else None
            oi = r.orig_index
            onext = ep.orig_steps[oi + 1] if oi + 1 < len(ep.orig_steps) else None
            if jdump(action_std_inputs(s, nxt)) != jdump(action_std_inputs(ep.orig_steps[oi], onext)):
                s["action_std"] = compute_action_std(s, nxt)
        wall = s["times"]["worker_wall_ns"]
        wall_changed = wall != r.orig["times"]["worker_wall_ns"]
        if jdump(s) != jdump(r.orig):
            r.step_msg.data = jdump(s)
        for m in [r.step_msg] + r.others:
            m.log_time = m.publish_time = wall
            m.sequence = s["index"]
        pose = s["state"]["ee_pose"]
        pose_changed = jdump(pose) != jdump(r.orig["state"]["ee_pose"])
        for m in r.others:
            if m.topic.startswith(CAMERA_PREFIX):
                if wall_changed or m.new_png is not None:
                    p = proto_decode(ep.shard, m)
                    set_stamp(p.timestamp, wall)
                    if m.new_png is not None:
                        p.data = m.new_png
                    m.data = p.SerializeToString()
            elif m.topic == POSE_TOPIC and (wall_changed or pose_changed):
                p = proto_decode(ep.shard, m)
                set_stamp(p.timestamp, wall)
                p.pose.position.x, p.pose.position.y, p.pose.position.z = [num(v) for v in pose["position"]]
                (p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
                 p.pose.orientation.w) = [num(v) for v in pose["orientation"]]
                m.data = p.SerializeToString()
            elif m.topic == TF_TOPIC and (wall_changed or pose_changed):
                p = proto_decode(ep.shard, m)
                t = p.transforms[0]
                set_stamp(t.timestamp, wall)
                t.translation.x, t.translation.y, t.translation.z = [num(v) for v in pose["position"]]
                t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w = [num(v) for v in pose["orientation"]]
                m.data = p.SerializeToString()
            elif m.topic == JOINT_STATES_TOPIC:
                j = json.loads(m.data)
                uses_effort = bool(j["effort"]) or (space["kind"] == "joint_efforts" and space.get("names") == names)
                new = dict(j)
                new["timestamp"] = {"sec": wall // 10**9, "nsec": wall % 10**9}
                new["position"] = s["state"]["joint_positions"]
                new["velocity"] = s["state"]["joint_velocities"]
                new["effort"] = list(s["action_executed"]) if uses_effort else []
                if jdump(new) != jdump(j):
                    m.data = jdump(new)
    t = ep.tags
    t["length"] = str(ep.length_override if ep.length_override is not None else len(steps))
    if steps:
        o_first = ep.orig_steps[0]["times"]["worker_wall_ns"]
        o_last = ep.orig_steps[-1]["times"]["worker_wall_ns"]
        t["started_at_ns"] = str(int(ep.orig_tags["started_at_ns"]) - o_first + steps[0]["times"]["worker_wall_ns"])
        if not ep.keep_ended:
            t["ended_at_ns"] = str(int(ep.orig_tags["ended_at_ns"]) - o_last + steps[-1]["times"]["worker_wall_ns"])
    t["content_hash"] = episode_hash(ep)
    if "fingerprint" in t:
        t["fingerprint"] = fingerprint(t, steps)
    if "stats" in t:
        new = episode_stats(t, steps)
        if not same_stats(json.loads(ep.orig_tags["stats"]), json.loads(jdump(new))):
            t["stats"] = jdump(new).decode()


def self_check(ep):
    """The document's derived tags, recomputed from the untouched episode, must equal the stored
    ones: otherwise this script (or the document) is wrong and nothing it writes can be trusted."""
    h = episode_hash(ep)
    if h != ep.tags["content_hash"]:
        fail(f"{ep.shard.name}: {ep.id}: content hash recomputed from the steps is {h}, "
             f"the tag says {ep.tags['content_hash']} (this script disagrees with §5)")
    if "fingerprint" in ep.tags and fingerprint(ep.tags, [r.step for r in ep.steps]) != ep.tags["fingerprint"]:
        fail(f"{ep.shard.name}: {ep.id}: fingerprint recomputed from the steps differs from the tag "
             f"(this script disagrees with §5.1)")
    if "stats" in ep.tags:
        stored = json.loads(ep.tags["stats"])
        mine = json.loads(jdump(episode_stats(ep.tags, [r.step for r in ep.steps])))
        if not same_stats(stored, mine):
            fail(f"{ep.shard.name}: {ep.id}: stats tag differs from §4.2 recomputed: {stats_diff(stored, mine)}")


def write_shard(shard, path):
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, chunk_size=4 * 1024 * 1024)
        w.start(profile=shard.header.profile, library=shard.header.library)
        schema_ids, channel_ids = {}, {}

        def channel(key):
            if key not in channel_ids:
                topic, encoding, sname, sencoding, sdata = key
                skey = (sname, sencoding, sdata)
                if skey not in schema_ids:
                    schema_ids[skey] = w.register_schema(sname, sencoding, sdata) if sname else 0
                channel_ids[key] = w.register_channel(topic, encoding, schema_ids[skey])
            return channel_ids[key]

        for kind, item in shard.items:
            w.flush()  # finish the chunk before every metadata record and attachment (§2)
            if kind == "metadata":
                w.add_metadata(item.name, dict(item.metadata))
            elif kind == "attachment":
                w.add_attachment(item.create_time, item.log_time, item.name, item.media_type, bytes(item.data))
            else:
                for r in item.steps:
                    for m in [r.step_msg] + r.others:
                        w.add_message(channel(m.channel_key), m.log_time, m.data, m.publish_time, m.sequence)
                w.flush()
                w.add_metadata(EPISODE_PREFIX + item.id, dict(item.tags))
        w.finish()
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


# --- defect classes ----------------------------------------------------------------------------

def commanded_steps(ep):
    return [i for i, r in enumerate(ep.steps) if r.step["action_commanded"] is not None]


def bounded_dims(space):
    """(index, low, high) of every action-space dimension with finite bounds and a range."""
    out = []
    for i, (lo, hi) in enumerate(zip(space.get("low", []), space.get("high", []))):
        lo, hi = num(lo), num(hi)
        if math.isfinite(lo) and math.isfinite(hi) and hi > lo:
            out.append((i, lo, hi))
    return out


def ee_slot(space, dim):
    """Where action-space dimension `dim` of an end-effector delta lives in the command:
    dimensions are [dx, dy, dz, rx, ry, rz] (+ gripper), in the order of §3.1.1."""
    if dim < 3:
        return "translation", dim
    if dim < 6:
        return "rotation", dim - 3
    return "gripper", None


def set_command(cmd, space, dim, value):
    kind = cmd["kind"]
    if kind == "end_effector_delta":
        field, k = ee_slot(space, dim)
        if field == "gripper":
            cmd["gripper"] = value
        else:
            cmd[field][k] = value
    elif kind in ("joint_positions", "joint_efforts"):
        cmd["values"][dim] = value
    elif kind == "gripper":
        cmd["value"] = value
    elif kind == "discrete":
        cmd["value"] = value


def get_command(cmd, space, dim):
    kind = cmd["kind"]
    if kind == "end_effector_delta":
        field, k = ee_slot(space, dim)
        return cmd.get("gripper") if field == "gripper" else num(cmd[field][k])
    if kind in ("joint_positions", "joint_efforts"):
        return num(cmd["values"][dim]) if dim < len(cmd["values"]) else None
    return num(cmd["value"]) if kind == "gripper" else cmd["value"]


def command_dims(ep):
    """Bounded dimensions that the episode's commands actually carry (an end-effector delta's
    gripper may be null)."""
    space = ep.space()
    cmds = [ep.steps[i].step["action_commanded"] for i in commanded_steps(ep)]
    return [(d, lo, hi) for d, lo, hi in bounded_dims(space)
            if cmds and all(c["kind"] == space["kind"] and get_command(c, space, d) is not None for c in cmds)]


def joint_limits(ep):
    """Per joint name (lower, upper) from the `<limit>` of the embodiment's URDF attachment (§2:
    `embodiment/<name>.urdf`, the robot's definition), when the shard holds one."""
    import xml.etree.ElementTree as ET
    urdf = ep.urdf
    limits = {}
    if urdf:
        try:
            root = ET.fromstring(urdf)
        except ET.ParseError:
            return limits
        for j in root.iter("joint"):
            lim = j.find("limit")
            if j.get("type") in ("revolute", "prismatic") and lim is not None \
                    and lim.get("lower") is not None and lim.get("upper") is not None:
                limits[j.get("name")] = (float(lim.get("lower")), float(lim.get("upper")))
    return limits


def app_commanded_oob(ep):
    # not discrete: a choice >= n is an action_out_of_bounds the format already names (§4.1)
    return len(commanded_steps(ep)) >= 5 and bool(command_dims(ep))


def inj_commanded_oob(ep, rng):
    space = ep.space()
    steps = commanded_steps(ep)
    count = max(2, math.ceil(0.3 * len(steps)))
    chosen = sorted(rng.sample(steps, count))
    dims = command_dims(ep)
    # prefer a translation dimension of an end-effector delta, as dx in the brief
    d, lo, hi = dims[0] if space["kind"] != "end_effector_delta" else min(dims, key=lambda x: x[0])
    name = (space.get("names") or [])[d] if d < len(space.get("names") or []) else f"dim {d}"
    if space["kind"] == "end_effector_delta" and d < 6:
        bound = max(abs(lo), abs(hi))
        value = 12 * bound
    else:
        value = hi + (hi - lo)
    for i in chosen:
        set_command(ep.steps[i].step["action_commanded"], space, d, value)
    return (f"commanded {name} = {value!r} (bounds [{lo!r}, {hi!r}]) on {count} of {len(steps)} commanded steps "
            f"({100 * count / len(ep.steps):.0f}% of steps); executed actions unchanged"), chosen[0]


def app_absurd(ep):
    return bool(commanded_steps(ep)) and bool(command_dims(ep))


def inj_absurd(ep, rng):
    space = ep.space()
    i = rng.choice(commanded_steps(ep))
    cmd = ep.steps[i].step["action_commanded"]
    d, lo, hi = rng.choice(command_dims(ep))
    name = (space.get("names") or [])[d] if d < len(space.get("names") or []) else f"dim {d}"
    set_command(cmd, space, d, -1e300)
    return f"commanded {name} = -1e300 at step {i} (bounds [{lo!r}, {hi!r}], > 1e290 x the range)", i


def app_executed_oob_ee(ep):
    return ep.space()["kind"] == "end_effector_delta" and any(r.step["action_executed"] for r in ep.steps)


def inj_executed_oob_ee(ep, rng):
    steps = [i for i, r in enumerate(ep.steps) if r.step["action_executed"]]
    i = rng.choice(steps[len(steps) // 4:] or steps)
    ex = ep.steps[i].step["action_executed"]
    names = ep.joint_names()
    limits = joint_limits(ep)
    # an arm joint's target (the executed action starts with one per joint, §3.1: after IK)
    joints = [j for j in range(min(len(ex), len(names))) if names[j] in limits] or list(range(min(len(ex), len(names)) or 1))
    j = rng.choice(joints)
    lim = limits.get(names[j]) if j < len(names) else None
    value = (lim[1] + 10 * (lim[1] - lim[0])) if lim else 100.0
    ex[j] = value
    where = (f"URDF limit of {names[j]} [{lim[0]!r}, {lim[1]!r}]" if lim
             else "no URDF limit known; far beyond any joint's range")
    return (f"executed (IK joint target) actuator {j} = {value!r} rad or m at step {i} ({where}); "
            f"end-effector command unchanged"), i


def period(ep):
    rate = float(ep.tags["control_rate_hz"])
    return 1.0 / rate if math.isfinite(rate) and rate > 0 else None


def app_sim_time_gap(ep):
    return len(ep.steps) >= 3 and period(ep) is not None


def inj_sim_time_gap(ep, rng):
    p = period(ep)
    k = rng.randrange(1, len(ep.steps))
    for r in ep.steps[k:]:
        r.step["times"]["sim_time_s"] = num(r.step["times"]["sim_time_s"]) + 2 * p
    inc = num(ep.steps[k].step["times"]["sim_time_s"]) - num(ep.steps[k - 1].step["times"]["sim_time_s"])
    return (f"sim_time_s of steps {k}.. shifted by 2 periods: increment {inc!r} s at step {k}, "
            f"1/control_rate_hz = {p!r} s; still strictly increasing"), k


def app_success_flag(ep):
    return ep.tags["success"] in ("true", "false")


def inj_success_flag(ep, rng):
    old = ep.tags["success"]
    ep.tags["success"] = "false" if old == "true" else "true"
    flags = sum(1 for r in ep.steps if r.step["success"])
    return (f"success tag {old} -> {ep.tags['success']}; outcome stays {ep.tags['outcome']!r}, "
            f"{flags} of {len(ep.steps)} steps say success (last step: {ep.steps[-1].step['success']})"), None


OBJECT_TASKS = {  # task (without -joints) -> (object whose pose decides success, what to do)
    "lift": "cube",
    "pick-place": "cube",
    "push": "block",
}


def base_task(ep):
    t = ep.tags["task_id"]
    return t[:-len("-joints")] if t.endswith("-joints") else t


def find_object(step, name):
    for o in step["objects"]:
        if o["name"] == name:
            return o
    return None


def app_never_reached(ep):
    if ep.tags["success"] != "true" or ep.tags["outcome"] != "success" or not ep.steps \
            or not ep.steps[-1].step["success"] or len(ep.steps) < 3:
        return False
    task = base_task(ep)
    if task in OBJECT_TASKS:
        return all(find_object(r.step, OBJECT_TASKS[task]) is not None for r in ep.steps)
    if task == "reach":
        return all(r.step["state"]["ee_pose"] is not None and find_target(r.step) is not None for r in ep.steps)
    return task in ("pendulum-swingup", "cartpole-balance")


def find_target(step):
    for o in step["objects"]:
        if o["name"] in ("target", "goal"):
            return o
    return None


def first_success(ep):
    return next(i for i, r in enumerate(ep.steps) if r.step["success"])


def inj_never_reached(ep, rng):
    task = base_task(ep)
    k = max(0, first_success(ep) - 5)
    tail = ep.steps[k:]
    if task in ("lift", "pick-place", "push"):
        name = OBJECT_TASKS[task]
        rest = copy.deepcopy(find_object(ep.steps[0].step, name)["pose"])
        for r in tail:
            find_object(r.step, name)["pose"] = copy.deepcopy(rest)
        what = {"lift": "at its resting height (4 cm lift never reached)",
                "pick-place": "where it started (never on the coaster)",
                "push": "where it started (never within 5 cm of the goal)"}[task]
        return (f"{name} pose of steps {k}..{len(ep.steps) - 1} set to its step-0 pose: {what}; "
                f"success tag, outcome and step flags unchanged"), k
    if task == "reach":
        for r in tail:
            ee = [num(v) for v in r.step["state"]["ee_pose"]["position"]]
            find_target(r.step)["pose"]["position"] = [ee[0] + 0.25, ee[1], ee[2]]
        return (f"{find_target(ep.steps[-1].step)['name']} moved to 25 cm from the end effector on steps "
                f"{k}..{len(ep.steps) - 1} (success needs 5 cm); success flags unchanged"), k
    if task == "pendulum-swingup":
        n = max(1, math.ceil(float(ep.tags["control_rate_hz"]) * 1.0)) + 5
        k = max(0, len(ep.steps) - n)
        for r in ep.steps[k:]:
            r.step["state"]["joint_positions"][0] = num(r.step["state"]["joint_positions"][0]) + 1.0
        return (f"hinge angle + 1.0 rad on steps {k}..{len(ep.steps) - 1} (upright needs |theta| < 0.1 for 1 s); "
                f"success flags unchanged"), k
    # cartpole-balance: the pole falls (|angle| > 12 deg) before the end
    k = max(0, len(ep.steps) - 10)
    for r in ep.steps[k:]:
        r.step["state"]["joint_positions"][1] = 0.5
    return (f"pole angle 0.5 rad (> 12 deg: fallen) on steps {k}..{len(ep.steps) - 1}; success flags unchanged"), k


def app_duplicate(ep):
    return True


def inj_duplicate(ep, rng):
    """Handled by generate(): it adds a new episode (the chosen one's content under a new id, in
    a new shard) and leaves the chosen one untouched."""
    raise AssertionError("content_duplicate is injected by generate()")


def app_non_finite(ep):
    return any(r.step["state"]["joint_velocities"] for r in ep.steps)


def inj_non_finite(ep, rng):
    steps = [i for i, r in enumerate(ep.steps) if r.step["state"]["joint_velocities"]]
    i = rng.choice(steps)
    v = ep.steps[i].step["state"]["joint_velocities"]
    j = rng.randrange(len(v))
    v[j] = float("inf")
    return f"state.joint_velocities[{j}] = +inf at step {i} (NaN cannot be stored, §7)", i


def app_action_dimension(ep):
    return any(r.step["action_executed"] for r in ep.steps) and len(ep.steps) >= 2


def inj_action_dimension(ep, rng):
    steps = [i for i, r in enumerate(ep.steps) if r.step["action_executed"]]
    i = rng.choice(steps)
    ex = ep.steps[i].step["action_executed"]
    dims = len(ep.space().get("low", []))
    ex.append(ex[-1])
    return (f"action_executed at step {i} has {len(ex)} values (others {len(ex) - 1}; action space has "
            f"{dims} dimensions): its last value repeated"), i


def app_state_dimension(ep):
    return bool(ep.joint_names())


def inj_state_dimension(ep, rng):
    i = rng.randrange(len(ep.steps))
    p = ep.steps[i].step["state"]["joint_positions"]
    p.pop()
    return f"state.joint_positions at step {i} has {len(p)} values, joint_names has {len(ep.joint_names())}", i


def app_length_mismatch(ep):
    return True


def inj_length_mismatch(ep, rng):
    ep.length_override = len(ep.steps) + 1
    return f"length tag {len(ep.steps) + 1}, {len(ep.steps)} steps stored", None


def app_too_short(ep):
    return len(ep.steps) > 5


def inj_too_short(ep, rng):
    n = len(ep.steps)
    ep.steps = ep.steps[:3]
    last = ep.steps[-1].step
    ep.tags["success"] = "true" if last["success"] else "false"
    ep.tags["outcome"] = "success" if last["success"] else "aborted"
    return (f"truncated from {n} to 3 steps (outcome -> {ep.tags['outcome']}, success -> {ep.tags['success']}, "
            f"as the last kept step says)"), 3


def app_non_monotonic(ep):
    return len(ep.steps) >= 3


def inj_non_monotonic(ep, rng):
    k = rng.randrange(1, len(ep.steps))
    prev = num(ep.steps[k - 1].step["times"]["sim_time_s"])
    p = period(ep) or 0.01
    ep.steps[k].step["times"]["sim_time_s"] = prev - p / 2
    return f"sim_time_s at step {k} = {prev - p / 2!r}, below step {k - 1}'s {prev!r}", k


FROZEN_WINDOW = 45


def frozen_window(ep):
    """(camera, start, range) of a FROZEN_WINDOW-step window where a camera is on every step and a
    joint position ranges over the most, or None."""
    n = len(ep.steps)
    if n < FROZEN_WINDOW:
        return None
    cams = [m.topic for m in ep.steps[0].cameras()]
    best = None
    for cam in cams:
        for start in range(0, n - FROZEN_WINDOW + 1):
            window = ep.steps[start:start + FROZEN_WINDOW]
            if not all(any(m.topic == cam for m in r.cameras()) for r in window):
                continue
            rows = [[num(v) for v in r.step["state"]["joint_positions"]] for r in window]
            width = min(len(x) for x in rows)
            span = max((max(x[j] for x in rows) - min(x[j] for x in rows) for j in range(width)), default=0.0)
            if best is None or span > best[2]:
                best = (cam, start, span)
    return best if best and best[2] > 0.2 else None


def app_frozen(ep):
    return frozen_window(ep) is not None


def inj_frozen(ep, rng):
    cam, start, span = frozen_window(ep)
    window = ep.steps[start:start + FROZEN_WINDOW]
    first = next(m for m in window[0].cameras() if m.topic == cam)
    png = bytes(proto_decode(ep.shard, first).data)
    for r in window[1:]:
        for m in r.cameras():
            if m.topic == cam:
                m.new_png = png
    return (f"{cam} frame bytes of step {start} repeated on steps {start}..{start + FROZEN_WINDOW - 1} "
            f"({FROZEN_WINDOW} identical frames) while a joint position ranges over {span:.3f}"), start + 1


def app_missing_frames(ep):
    return len(ep.steps) >= 10 and bool(ep.steps[0].cameras())


def inj_missing_frames(ep, rng):
    cam = rng.choice([m.topic for m in ep.steps[0].cameras()])
    k = rng.randrange(1, len(ep.steps) - 5)
    for r in ep.steps[k:k + 5]:
        refs = {id(m): ref for m, ref in zip(r.cameras(), r.step["images"])}
        r.others = [m for m in r.others if m.topic != cam]
        r.step["images"] = [refs[id(m)] for m in r.cameras()]
    return f"{cam} frames dropped on steps {k}..{k + 4} (present on the others)", k


def app_missing_instruction(ep):
    return ep.tags["instruction"] != ""


def inj_missing_instruction(ep, rng):
    old = ep.tags["instruction"]
    ep.tags["instruction"] = ""
    for r in ep.steps:
        r.step["instruction"] = ""
    return f"instruction {old!r} -> '' (tag and every step record)", None


def app_missing_operator(ep):
    return ep.tags["operator_id"] != ""


def inj_missing_operator(ep, rng):
    old = ep.tags["operator_id"]
    ep.tags["operator_id"] = ""
    return f"operator_id tag {old!r} -> ''", None


def app_executed_oob_joint(ep):
    space = ep.space()
    return space["kind"] in ("joint_efforts", "joint_positions", "gripper") and bool(bounded_dims(space)) \
        and any(len(r.step["action_executed"]) == len(space["low"]) for r in ep.steps)


def inj_executed_oob_joint(ep, rng):
    space = ep.space()
    steps = [i for i, r in enumerate(ep.steps) if len(r.step["action_executed"]) == len(space["low"])]
    i = rng.choice(steps)
    d, lo, hi = rng.choice(bounded_dims(space))
    value = hi + (hi - lo)
    ep.steps[i].step["action_executed"][d] = value
    name = (space.get("names") or [])[d] if d < len(space.get("names") or []) else f"dim {d}"
    return f"action_executed[{d}] ({name}) = {value!r} at step {i}, bounds [{lo!r}, {hi!r}]", i


def app_low_rate(ep):
    rate = float(ep.tags["control_rate_hz"])
    return ep.tags["lockstep"] == "false" and len(ep.steps) >= 3 and math.isfinite(rate) and rate > 0 \
        and ep.steps[-1].step["times"]["worker_wall_ns"] > ep.steps[0].step["times"]["worker_wall_ns"]


def inj_low_rate(ep, rng):
    rate = float(ep.tags["control_rate_hz"])
    w0 = ep.steps[0].step["times"]["worker_wall_ns"]
    wn = ep.steps[-1].step["times"]["worker_wall_ns"]
    achieved = (len(ep.steps) - 1) / ((wn - w0) / 1e9)
    factor = Fraction(3 * achieved / rate).limit_denominator(1000)
    factor = max(factor, Fraction(3))  # at least 3x slower: achieved < nominal / 3 <= 0.5 nominal

    def stretch(t):
        return None if t is None else w0 + (t - w0) * factor.numerator // factor.denominator

    for r in ep.steps:
        t = r.step["times"]
        for k in ("worker_wall_ns", "operator_sent_ns", "worker_received_ns"):
            t[k] = stretch(t[k])
    ep.tags["ended_at_ns"] = str(stretch(int(ep.orig_tags["ended_at_ns"])))
    ep.keep_ended = True
    wn2 = ep.steps[-1].step["times"]["worker_wall_ns"]
    new_rate = (len(ep.steps) - 1) / ((wn2 - w0) / 1e9)
    return (f"wall-clock times stretched x{float(factor):.2f} from step 0: achieved rate {new_rate:.2f} Hz "
            f"(was {achieved:.2f}), control_rate_hz {rate!r}"), 1


# --- jerky_operator (operator-level) -----------------------------------------------------------

# The audit's metrics of jerkiness (docs/audit.md §1): a flag on any of them catches a jerky
# operator.
JERK_METRICS = ("jerk", "relative_jerk", "chatter")

def jerk(series):
    """Mean |second difference| (per control step²), the README's jerk (before dividing by the
    range, which is a constant per dimension)."""
    if len(series) < 3:
        return 0.0
    return sum(abs(series[i + 1] - 2 * series[i] + series[i - 1]) for i in range(1, len(series) - 1)) / (len(series) - 2)


def jerkier(series, rng, lo=None, hi=None, factor=3.0):
    """Adds seeded alternating (high-frequency) noise, clipped to [lo, hi], scaled by bisection so
    that the mean |second difference| becomes `factor` times the original. Returns the new
    series and the noise actually added."""
    base = jerk(series)
    if base == 0.0 or len(series) < 3:
        return list(series), [0.0] * len(series)
    shape = [(-1) ** t * rng.uniform(0.5, 1.0) for t in range(len(series))]

    def apply(a):
        out = [x + a * s for x, s in zip(series, shape)]
        if lo is not None:
            out = [min(max(v, lo), hi) for v in out]
        return out

    a_lo, a_hi = 0.0, base
    while jerk(apply(a_hi)) < factor * base and a_hi < 1e6 * (base + 1e-12):
        a_hi *= 2
    for _ in range(60):
        mid = (a_lo + a_hi) / 2
        if jerk(apply(mid)) < factor * base:
            a_lo = mid
        else:
            a_hi = mid
    out = apply(a_hi)
    return out, [b - a for a, b in zip(series, out)]


def command_jerk(ep):
    """The episode's commanded jerk: mean over its bounded command dimensions of the mean
    |second difference| divided by the dimension's range (0 when it has none)."""
    cs = commanded_steps(ep)
    space = ep.space()
    dims = command_dims(ep) if space["kind"] != "discrete" else []
    vals = [jerk([get_command(ep.steps[i].step["action_commanded"], space, d) for i in cs]) / (hi - lo)
            for d, lo, hi in dims]
    return sum(vals) / len(vals) if vals else 0.0


def median(xs):
    xs = sorted(xs)
    n = len(xs)
    return 0.0 if n == 0 else (xs[n // 2] if n % 2 else (xs[n // 2 - 1] + xs[n // 2]) / 2)


def jerky_factors(by_id, candidates, jerky_op, jerky_eps, factor=3.0):
    """Per jerky episode, how much jerkier it must become so that the jerky operator's median
    commanded jerk in its task x embodiment is `factor` times the median of the other operators'
    medians there (the issue's "3x jerkier than the others"), and at least `factor` times its own."""
    def group(i):
        return (by_id[i].tags["task_id"], by_id[i].tags["embodiment"])
    out = {}
    for g in sorted({group(i) for i in jerky_eps}):
        mine = [command_jerk(by_id[i]) for i in jerky_eps if group(i) == g]
        per_op = {}
        for i in candidates:
            op = by_id[i].tags["operator_id"]
            if group(i) == g and op and op != jerky_op:
                per_op.setdefault(op, []).append(command_jerk(by_id[i]))
        others = median([median(v) for v in per_op.values()])
        own = median(mine)
        f = factor * max(1.0, others / own) if own > 0 else factor
        for i in jerky_eps:
            if group(i) == g:
                out[i] = f
    return out


def make_jerky(ep, rng, factor=3.0):
    """`factor`x the jerk of the commanded actions (per bounded dimension, within bounds), of the executed
    actions (per actuator; within bounds where the action space bounds them) and of the joint
    positions, with joint velocities moved by the derivative of the position noise."""
    space = ep.space()
    kind = space["kind"]
    cs = commanded_steps(ep)
    report = []
    if kind == "discrete":
        choices = [ep.steps[i].step["action_commanded"]["value"] for i in cs]
        executed_for = {}
        for i in cs:
            executed_for.setdefault(ep.steps[i].step["action_commanded"]["value"], list(ep.steps[i].step["action_executed"]))
        base = jerk([float(c) for c in choices])
        order = list(range(len(cs)))
        rng.shuffle(order)
        flipped = 0
        for k in order:
            if base == 0.0 or jerk([float(c) for c in choices]) >= factor * base:
                break
            new = (choices[k] + 1) % int(space["n"])
            if new in executed_for:
                choices[k] = new
                flipped += 1
        for k, i in enumerate(cs):
            s = ep.steps[i].step
            if s["action_commanded"]["value"] != choices[k]:
                s["action_commanded"]["value"] = choices[k]
                s["action_executed"] = list(executed_for[choices[k]])
        report.append(f"{flipped} discrete choices flipped (jerk {base:.3g} -> {jerk([float(c) for c in choices]):.3g})")
    else:
        for d, lo, hi in command_dims(ep):
            series = [get_command(ep.steps[i].step["action_commanded"], space, d) for i in cs]
            new, noise = jerkier(series, rng, lo, hi, factor)
            for i, v in zip(cs, new):
                set_command(ep.steps[i].step["action_commanded"], space, d, v)
            if kind in ("joint_positions", "joint_efforts", "gripper"):
                for i, n in zip(cs, noise):
                    ex = ep.steps[i].step["action_executed"]
                    if d < len(ex):
                        ex[d] = min(max(num(ex[d]) + n, lo), hi)
            report.append(f"commanded dim {d}: jerk {jerk(series):.3g} -> {jerk(new):.3g}")
        if kind == "end_effector_delta":
            # Executed: one joint target per joint within its URDF limit, then the gripper
            # command in [0, 1] (§3.1, §4.1): the jerkier targets stay inside both.
            width = min((len(r.step["action_executed"]) for r in ep.steps), default=0)
            names, limits = ep.joint_names(), joint_limits(ep)
            for j in range(width):
                series = [num(r.step["action_executed"][j]) for r in ep.steps]
                if j < len(names) and names[j] in limits:
                    lo_j, hi_j = limits[names[j]]
                elif j == len(names):
                    lo_j, hi_j = 0.0, 1.0
                else:
                    lo_j, hi_j = None, None
                new, _ = jerkier(series, rng, lo_j, hi_j, factor)
                for r, v in zip(ep.steps, new):
                    r.step["action_executed"][j] = v
    rate = float(ep.tags["control_rate_hz"])
    width = min((len(r.step["state"]["joint_positions"]) for r in ep.steps), default=0)
    for j in range(width):
        series = [num(r.step["state"]["joint_positions"][j]) for r in ep.steps]
        new, noise = jerkier(series, rng, factor=factor)
        for t, r in enumerate(ep.steps):
            r.step["state"]["joint_positions"][j] = new[t]
            if math.isfinite(rate) and t > 0 and j < len(r.step["state"]["joint_velocities"]):
                r.step["state"]["joint_velocities"][j] = num(r.step["state"]["joint_velocities"][j]) + (noise[t] - noise[t - 1]) * rate
    return "; ".join(report) or "no bounded command dimension with jerk"


# name -> (applies?, inject, group, description)
CLASSES = OrderedDict([
    ("commanded_out_of_bounds", (app_commanded_oob, inj_commanded_oob, "new",
                                 "commanded value 12x the end-effector bound / a range beyond a joint bound, on 30% of commanded steps")),
    ("absurd_command", (app_absurd, inj_absurd, "new", "one commanded value -1e300 (not on discrete spaces)")),
    ("executed_out_of_bounds_ee", (app_executed_oob_ee, inj_executed_oob_ee, "new",
                                   "end-effector space: one executed joint target far outside its joint range")),
    ("sim_time_gap", (app_sim_time_gap, inj_sim_time_gap, "new", "one sim_time increment of 3 periods")),
    ("success_flag_contradicted", (app_success_flag, inj_success_flag, "new",
                                   "success tag flipped against outcome and step flags")),
    ("success_never_reached", (app_never_reached, inj_never_reached, "new",
                               "successful episode whose recorded task state never meets the task's success")),
    ("content_duplicate", (app_duplicate, inj_duplicate, "new", "another episode's content under a new id, new shard")),
    ("non_finite_state", (app_non_finite, inj_non_finite, "caught", "+inf in a joint velocity")),
    ("action_dimension", (app_action_dimension, inj_action_dimension, "caught", "one executed action with an extra value")),
    ("state_dimension", (app_state_dimension, inj_state_dimension, "caught", "one step's joint positions one short")),
    ("length_mismatch", (app_length_mismatch, inj_length_mismatch, "caught", "length tag = steps + 1")),
    ("too_short", (app_too_short, inj_too_short, "caught", "truncated to 3 steps")),
    ("non_monotonic_time", (app_non_monotonic, inj_non_monotonic, "caught", "one sim_time below its predecessor's")),
    ("frozen_camera", (app_frozen, inj_frozen, "caught", "one camera's bytes repeated over 45 steps while joints move")),
    ("missing_frames", (app_missing_frames, inj_missing_frames, "caught", "one camera dropped on 5 steps")),
    ("missing_instruction", (app_missing_instruction, inj_missing_instruction, "caught", "empty instruction")),
    ("missing_operator", (app_missing_operator, inj_missing_operator, "caught", "empty operator_id tag")),
    ("executed_out_of_bounds_joint", (app_executed_oob_joint, inj_executed_oob_joint, "caught",
                                      "joint space: one executed value a range beyond its bound")),
    ("low_control_rate", (app_low_rate, inj_low_rate, "caught", "wall clock stretched 3x (non-lockstep only)")),
    ("jerky_operator", (None, None, "operator", "one operator's episodes 3x jerkier, within bounds (audit)")),
])
DEFAULT_CLASSES = [c for c in CLASSES if c != "jerky_operator"]

# The defect code (dataset-format.md §4.1) each episode-level class must be reported with.
EXPECTED_CODE = {
    "commanded_out_of_bounds": "commands_clipped",
    "absurd_command": "absurd_command",
    "executed_out_of_bounds_ee": "action_out_of_bounds",
    "sim_time_gap": "sim_time_gap",
    "success_flag_contradicted": "success_contradicted",
    "success_never_reached": "success_contradicted",
    "content_duplicate": "content_duplicate",
    "non_finite_state": "non_finite",
    "action_dimension": "action_dimension",
    "state_dimension": "state_dimension",
    "length_mismatch": "length_mismatch",
    "too_short": "too_short",
    "non_monotonic_time": "non_monotonic_time",
    "frozen_camera": "frozen_camera",
    "missing_frames": "missing_frames",
    "missing_instruction": "missing_instruction",
    "missing_operator": "missing_tag",
    "executed_out_of_bounds_joint": "action_out_of_bounds",
    "low_control_rate": "low_control_rate",
}
assert set(EXPECTED_CODE) == set(DEFAULT_CLASSES), sorted(set(EXPECTED_CODE) ^ set(DEFAULT_CLASSES))
__doc__ += "".join(f"    {name:30} [{g}] {d}\n" for name, (_a, _i, g, d) in CLASSES.items())


# --- generate ----------------------------------------------------------------------------------

def shard_files(directory):
    with open(os.path.join(directory, "manifest.json")) as f:
        manifest = json.load(f)
    listed = [s["file"] for s in manifest["shards"]]
    extra = sorted(n for n in os.listdir(directory)
                   if n.startswith("episodes-") and n.endswith(".mcap") and n not in listed)
    return manifest, listed + extra


def next_episode_id(ep, taken):
    session = ep.tags["session_id"]
    i = 0
    while f"{session}-e{i:03}" in taken:
        i += 1
    return f"{session}-e{i:03}"


def generate(args):
    src, out = args.src, args.out
    classes = list(CLASSES) if args.classes == "all" else (
        DEFAULT_CLASSES if not args.classes else [c.strip() for c in args.classes.split(",") if c.strip()])
    for c in classes:
        if c not in CLASSES:
            fail(f"unknown class {c!r} (--list-classes)")
    if os.path.exists(out) and os.listdir(out):
        fail(f"{out} exists and is not empty")
    if os.path.exists(out):
        os.rmdir(out)
    shutil.copytree(src, out)
    manifest, files = shard_files(out)

    shards, episodes = {}, []
    for name in files:
        path = os.path.join(out, name)
        if os.path.getsize(path) < len(MCAP_MAGIC):
            continue  # a shard whose writer died while creating it (§6)
        sh = shards[name] = read_shard(path)
        attachments, urdfs = {}, {}
        for kind, item in sh.items:
            if kind == "attachment":
                attachments[item.name] = bytes(item.data)
            elif kind == "metadata" and item.name.startswith(EMBODIMENT_PREFIX):
                name = item.metadata.get("urdf_attachment")
                if name in attachments:
                    urdfs[item.name[len(EMBODIMENT_PREFIX):]] = attachments[name]
            elif kind == "episode":
                item.urdf = urdfs.get(item.tags["embodiment"])
                episodes.append(item)
    by_id = {}
    for e in episodes:
        if e.id in by_id:
            fail(f"episode {e.id} appears twice (in {by_id[e.id].shard.name} and {e.shard.name})")
        by_id[e.id] = e
    ids = sorted(by_id)
    # Only episodes of finished shards are rewritten (an unfinished one is copied as it is).
    candidates = [i for i in ids if by_id[i].shard.finished]
    rng = random.Random(f"corral-corrupt/{args.seed}")

    # 1. choose, without changing anything yet
    plan = []  # (episode id, class)
    jerky_op, jerky_eps = None, []
    if "jerky_operator" in classes:
        ops = sorted({by_id[i].tags["operator_id"] for i in candidates if by_id[i].tags["operator_id"]})
        if ops:
            jerky_op = rng.choice(ops)
            jerky_eps = [i for i in candidates if by_id[i].tags["operator_id"] == jerky_op]
            candidates = [i for i in candidates if i not in jerky_eps]
    episode_classes = [c for c in classes if c != "jerky_operator"]
    count = min(len(candidates), max(1, round(args.fraction * len(candidates)))) if episode_classes else 0
    # Class per chosen episode: among the classes that apply to it, the least used so far; ties
    # go to the first in the class order rotated by seed x count, so that consecutive seeds
    # favour different classes and a few seeds cover them all.
    used = Counter()
    offset = (args.seed * count) % len(episode_classes) if episode_classes else 0
    rank = {c: (k - offset) % len(episode_classes) for k, c in enumerate(episode_classes)}
    for i in sorted(rng.sample(candidates, count)):
        applicable = [c for c in episode_classes if CLASSES[c][0](by_id[i])]
        if not applicable:
            continue
        least = min(used[c] for c in applicable)
        cls = min((c for c in applicable if used[c] == least), key=rank.get)
        used[cls] += 1
        plan.append((i, cls))

    # 2. check this script against the document on every episode it will rewrite or copy
    rewritten = {by_id[i].shard.name for i, c in plan if c != "content_duplicate"} | {by_id[i].shard.name for i in jerky_eps}
    for name in sorted(rewritten):
        for ep in shards[name].episodes():
            self_check(ep)
    for i, c in plan:
        if c == "content_duplicate" and by_id[i].shard.name not in rewritten:
            self_check(by_id[i])

    # 3. inject
    truth_eps = {i: None for i in ids}
    truth_ops = {}
    factors = jerky_factors(by_id, candidates + jerky_eps, jerky_op, jerky_eps)
    for i in jerky_eps:
        ep = by_id[i]
        detail = make_jerky(ep, random.Random(f"corral-corrupt/{args.seed}/jerky/{i}"), factors[i])
        detail = f"{factors[i]:.2f}x its own jerk: {detail}"
        ep.touched = True
        truth_eps[i] = {"class": "jerky_operator", "detail": f"operator {jerky_op}: {detail}", "step": None}
    if jerky_op is not None:
        truth_ops[jerky_op] = {
            "class": "jerky_operator", "episodes": jerky_eps,
            "detail": "commanded, executed and joint-position series made jerkier (seeded alternating "
                      "noise, within action-space bounds) until the operator's median commanded jerk "
                      "in each task x embodiment is 3x the median of the other operators' there (and "
                      "at least 3x its own); joint velocities follow the position noise"}
    duplicates = []
    for i, cls in plan:
        ep = by_id[i]
        if cls == "content_duplicate":
            duplicates.append(ep)
            continue
        detail, step = CLASSES[cls][1](ep, random.Random(f"corral-corrupt/{args.seed}/{i}/{cls}"))
        ep.touched = True
        truth_eps[i] = {"class": cls, "detail": detail, "step": step}

    # 4. rewrite every shard holding a touched episode
    for name in sorted(rewritten):
        for ep in shards[name].episodes():
            if ep.touched:
                regenerate(ep)
        write_shard(shards[name], shards[name].path)

    # 5. content duplicates, each in a new shard after the last one
    taken = set(ids)
    new_shards = []
    last_index = max([int(n[len("episodes-"):-len(".mcap")]) for n in files] + [-1])
    for src_ep in duplicates:
        new_id = next_episode_id(src_ep, taken)
        taken.add(new_id)
        last_index += 1
        sh = duplicate_shard(src_ep, new_id, os.path.join(out, f"episodes-{last_index:05}.mcap"), last_index)
        new_shards.append(sh)
        truth_eps[new_id] = {"class": "content_duplicate", "step": None, "copy_of": src_ep.id,
                             "detail": f"copy of {src_ep.id} (content hash {src_ep.tags['content_hash'][:16]}...) "
                                       f"under the new id {new_id}, in the new shard {sh.name}"}

    # 6. manifest (§1)
    def entry_of(sh, entry):
        eps = sh.episodes()
        entry["bytes"] = os.path.getsize(sh.path)
        entry["episode_count"] = len(eps)
        entry["step_count"] = sum(int(e.tags["length"]) for e in eps)
        old = {x["episode_id"]: x for x in entry.get("episodes", [])}
        entry["episodes"] = []
        for e in eps:
            item = dict(old.get(e.id, {}))
            item.update({"episode_id": e.id, "content_hash": e.tags["content_hash"], "length": int(e.tags["length"])})
            if "fingerprint" in e.tags:
                item["fingerprint"] = e.tags["fingerprint"]
            entry["episodes"].append(item)
        return entry

    for entry in manifest["shards"]:
        if entry["file"] in rewritten:
            entry_of(shards[entry["file"]], entry)
    for sh in new_shards:
        manifest["shards"].append(entry_of(sh, {"file": sh.name, "finished": True}))
    if rewritten or new_shards:
        manifest["updated_at_ns"] = time.time_ns()
        tmp = os.path.join(out, "manifest.json.tmp")
        with open(tmp, "w") as f:
            json.dump(manifest, f, indent=2)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, os.path.join(out, "manifest.json"))

    truth = {"seed": args.seed, "source": src, "classes": classes, "fraction": args.fraction,
             "episodes": dict(sorted(truth_eps.items())), "operators": truth_ops}
    truth_path = args.truth or os.path.join(out, "truth.json")
    with open(truth_path, "w") as f:
        json.dump(truth, f, indent=2)
        f.write("\n")
    injected = Counter(v["class"] for v in truth_eps.values() if v)
    print(f"corrupt_dataset: {out}: {sum(injected.values())} defective of {len(truth_eps)} episodes "
          f"({', '.join(f'{c}={n}' for c, n in sorted(injected.items()))}); "
          f"rewrote {len(rewritten)} shard(s), added {len(new_shards)}; truth in {truth_path}")
    return 0


def duplicate_shard(src_ep, new_id, path, index):
    """A new finished shard holding src_ep's content under new_id, with its own `dataset` record
    and the embodiment's attachment and record before the episode (§2: shards are self-contained)."""
    sh = Shard(path)
    sh.header = src_ep.shard.header
    sh.finished = True
    sh.schemas = src_ep.shard.schemas
    sh.protobuf = src_ep.shard.protobuf
    items = src_ep.shard.items
    dataset = next(it for kind, it in items if kind == "metadata" and it.name == "dataset")
    meta = dict(dataset.metadata)
    meta["shard_index"] = str(index)
    meta["created_at_ns"] = str(time.time_ns())
    sh.items.append(("metadata", Metadata(name="dataset", metadata=meta)))
    emb = EMBODIMENT_PREFIX + src_ep.tags["embodiment"]
    record = next(it for kind, it in items if kind == "metadata" and it.name == emb)
    urdf = record.metadata.get("urdf_attachment")
    for kind, it in items:
        if kind == "attachment" and it.name == urdf:
            sh.items.append((kind, it))
            break
    sh.items.append(("metadata", record))
    dup = Episode(sh, src_ep.orig_tags, [])
    for r in src_ep.steps:
        step = copy.deepcopy(r.orig)
        step["episode_id"] = new_id
        m = r.step_msg
        # the original record with only its id replaced (JSON strings of ids need no escaping
        # here: ids are <session>-e<index>); re-serialised only if the id is not found verbatim
        old_key = b'"episode_id":' + json.dumps(src_ep.id).encode()
        data = m.data.replace(old_key, b'"episode_id":' + json.dumps(new_id).encode(), 1) \
            if m.data.count(old_key) == 1 else jdump(step)
        if json.loads(data) != step:
            data = jdump(step)
        rec = StepRec(Msg(m.topic, m.channel_key, m.log_time, m.publish_time, m.sequence, data), step)
        rec.others = [Msg(o.topic, o.channel_key, o.log_time, o.publish_time, o.sequence, o.data) for o in r.others]
        dup.steps.append(rec)
    dup.orig_steps = [r.orig for r in dup.steps]
    dup.tags["episode_id"] = new_id
    dup.tags["content_hash"] = episode_hash(dup)
    sh.items.append(("episode", dup))
    write_shard(sh, sh.path)
    return sh


# --- score -------------------------------------------------------------------------------------

def validate_findings(report):
    """{episode id: [(code, detail)]} and [read problems] from `corral dataset validate --json`:
    {"results": [{"episode_id", "passed", "report": {"findings": [{"defect", "detail"}], …}}]}."""
    findings, problems = {}, []
    for r in report.get("results", []):
        eid = r.get("episode_id")
        rep = r.get("report")
        if eid is None or not isinstance(rep, dict) or "error" in r:
            problems.append(f"result without a report: {json.dumps(r)[:200]}")
            continue
        findings[eid] = [(f.get("defect", f.get("code", "?")), f.get("detail", "")) for f in rep.get("findings", [])]
    for key in ("errors", "unreadable", "read_errors"):
        for e in report.get(key, []) or []:
            problems.append(f"{key}: {json.dumps(e)[:200]}")
    return findings, problems


def operator_flags(audit):
    """The quality flags of `corral dataset audit --json` (docs/audit.md): its `operator_flags`
    list, each {"operator", "task", "embodiment", "metric", "operator_value", "reference",
    "ratio", "reason", "n_operator", "n_others", ...}. Style profiles are never flags."""
    flags = audit.get("operator_flags")
    if not isinstance(flags, list):
        return None
    return [f for f in flags if isinstance(f, dict)]


def flag_text(f):
    ratio = f.get("ratio")
    ratio = f"{ratio:.2f}x" if isinstance(ratio, (int, float)) else "n/a"
    return (f"{f.get('operator')} on {f.get('task')}/{f.get('embodiment')}: {f.get('metric')} "
            f"{f.get('operator_value')!r} vs {f.get('reference')!r} ({ratio}; n {f.get('n_operator')}"
            f"/{f.get('n_others')})")


def score(argv):
    parser = argparse.ArgumentParser(prog="corrupt_dataset.py score",
                                     description="Score validate / audit JSON against the ground truth.")
    parser.add_argument("out", help="the corrupted dataset directory")
    parser.add_argument("--truth", help="ground truth JSON (default OUT/truth.json)")
    parser.add_argument("--validate", required=True, help="output of `corral dataset validate --json OUT`")
    parser.add_argument("--audit", help="output of `corral dataset audit --json OUT`")
    parser.add_argument("--clean-audit", help="`corral dataset audit --json` of the clean source: every "
                                              "operator flag in it is a false alarm; also shows the jerky "
                                              "operator's jerk against its own clean value")
    parser.add_argument("--min-recall", type=float, default=1.0,
                        help="share of injected defects that must be flagged to pass (default 1.0)")
    parser.add_argument("--known-gap", action="append", default=[], metavar="CLASS",
                        help="a class the tools are known to miss today (repeatable): its misses "
                             "are listed but do not fail the score; where it is caught, the score "
                             "says so, so that the flag is dropped once it is always caught")
    args = parser.parse_args(argv)
    for c in args.known_gap:
        if c not in CLASSES:
            sys.exit(f"score: unknown class {c!r} in --known-gap; see --list-classes")
    with open(args.truth or os.path.join(args.out, "truth.json")) as f:
        truth = json.load(f)
    def load(path, what):
        with open(path) as f:
            text = f.read()
        try:
            return json.loads(text)
        except ValueError:
            print(f"score: FAIL: {path} is not JSON ({len(text)} bytes): `corral dataset {what}` could "
                  f"not read the dataset? (its error goes to stderr)")
            sys.exit(1)

    findings, problems = validate_findings(load(args.validate, "validate --json"))
    audit = None
    flags = []
    if args.audit:
        audit = load(args.audit, "audit --json")
        for e in audit.get("unreadable", []) or []:
            problems.append(f"audit unreadable: {json.dumps(e)[:200]}")
        flags = operator_flags(audit)
        if flags is None:
            problems.append("audit --json has no operator_flags list")
            flags = []

    clean = load(args.clean_audit, "audit --json") if args.clean_audit else None
    clean_flags = []
    if clean is not None:
        clean_flags = operator_flags(clean)
        if clean_flags is None:
            problems.append("clean audit --json has no operator_flags list")
            clean_flags = []
    episodes = truth["episodes"]
    dup_sources = {v["copy_of"]: k for k, v in episodes.items() if v and v["class"] == "content_duplicate"}
    rows = OrderedDict((c, {"injected": 0, "flagged": 0, "missed": 0, "codes": Counter(), "missed_ids": []})
                       for c in CLASSES)
    false_pos, on_jerky = [], []
    for eid in sorted(set(episodes) | set(findings)):
        t = episodes.get(eid)
        got = findings.get(eid)
        if eid not in episodes:
            problems.append(f"validate reports episode {eid}, which the ground truth does not know")
            continue
        if got is None:
            problems.append(f"validate does not report episode {eid}")
            got = []
        if t is None:
            if eid in dup_sources:  # a duplicate may be reported on either copy
                dup = [g for g in got if "duplicate" in g[0]]
                if dup:
                    findings.setdefault(dup_sources[eid], []).extend(dup)
                got = [g for g in got if "duplicate" not in g[0]]
            false_pos += [(eid, code, detail) for code, detail in got]
        elif t["class"] == "jerky_operator":
            on_jerky += [(eid, code, detail) for code, detail in got]
    for eid, t in episodes.items():
        if not t or t["class"] == "jerky_operator":
            continue
        row = rows[t["class"]]
        row["injected"] += 1
        got = findings.get(eid) or []
        row["codes"].update(code for code, _ in got)
        # Caught means caught for what it is: the code dataset-format.md §4.1 gives the defect.
        expected = EXPECTED_CODE[t["class"]]
        if any(code == expected for code, _ in got):
            row["flagged"] += 1
        else:
            row["missed"] += 1
            other = sorted({code for code, _ in got})
            why = f" (flagged only as {', '.join(other)}, not {expected})" if other else ""
            row["missed_ids"].append((eid, t["detail"] + why))
    jerky_notes = []
    for op, t in truth.get("operators", {}).items():
        row = rows[t["class"]]
        row["injected"] += 1
        if audit is None:
            row["unscored"] = row.get("unscored", 0) + 1
            continue
        mine = [f for f in flags if f.get("operator") == op]
        hits = [f for f in mine if f.get("metric") in JERK_METRICS]
        for f in hits:
            note = f"audit jerk flag of {op}: {flag_text(f)}"
            if clean is not None:
                before = {o.get("operator_id"): o.get("jerk") for o in clean.get("operators", [])}.get(op)
                after = {o.get("operator_id"): o.get("jerk") for o in audit.get("operators", [])}.get(op)
                if isinstance(before, (int, float)) and isinstance(after, (int, float)) and before:
                    note += f"; mean jerk {after:.4g}, clean {before:.4g} (x{after / before:.2f})"
            jerky_notes.append(note)
        for f in mine:
            if f.get("metric") not in JERK_METRICS:
                jerky_notes.append(f"other flag on {op} (not counted): {flag_text(f)}")
        if hits:
            row["flagged"] += 1
            row["codes"].update("operator_flags.jerk" for _ in hits)
        else:
            row["missed"] += 1
            row["missed_ids"].append((f"operator {op}", "no operator flag on jerk in the audit "
                                                        f"({len(t['episodes'])} episodes)"))
    # Any other operator flag is a false alarm: on an operator nothing was injected into, and
    # every flag of the clean source's audit.
    injected_ops = set(truth.get("operators", {}))
    flag_false = [("corrupted", f) for f in flags if f.get("operator") not in injected_ops]
    flag_false += [("clean", f) for f in clean_flags]

    print(f"score: {args.out} (seed {truth.get('seed')}): {sum(1 for v in episodes.values() if v)} defective "
          f"of {len(episodes)} episodes, {sum(1 for v in episodes.values() if v is None)} untouched")
    header = f"{'class':30} {'group':8} {'injected':>8} {'flagged':>8} {'missed':>7}  reported as"
    print(header)
    print("-" * len(header))
    total = Counter()
    gaps_caught = []
    for c, row in rows.items():
        if not row["injected"]:
            continue
        if c in args.known_gap:
            if row["flagged"]:
                gaps_caught.append(c)
            print(f"{c:30} {CLASSES[c][2]:8} {row['injected']:8} {row['flagged']:8} {row['missed']:7}  "
                  f"known gap, not counted")
            continue
        scored = row["injected"] - row.get("unscored", 0)
        codes = ", ".join(f"{k} x{n}" if n > 1 else k for k, n in sorted(row["codes"].items())) or "-"
        if row.get("unscored"):
            codes = f"not scored: needs --audit ({row['unscored']})"
        print(f"{c:30} {CLASSES[c][2]:8} {row['injected']:8} {row['flagged']:8} {row['missed']:7}  {codes}")
        total["injected"] += scored
        total["flagged"] += row["flagged"]
        total["missed"] += row["missed"]
    print("-" * len(header))
    print(f"{'total':30} {'':8} {total['injected']:8} {total['flagged']:8} {total['missed']:7}")
    print(f"false positives (findings on untouched episodes): {len(false_pos)}")
    for eid, code, detail in false_pos:
        print(f"  {eid}: {code}: {detail}")
    if audit is not None or clean is not None:
        print(f"false alarms (operator flags on operators nothing was injected into, or on the clean "
              f"source): {len(flag_false)}")
        for where, f in flag_false:
            print(f"  {where}: {flag_text(f)}")
    if on_jerky:
        print(f"validate findings on jerky_operator episodes (not counted): {len(on_jerky)}")
        for eid, code, detail in on_jerky:
            print(f"  {eid}: {code}: {detail}")
    for note in jerky_notes:
        print(note)
    missed = [(c, eid, d) for c, row in rows.items() for eid, d in row["missed_ids"] if c not in args.known_gap]
    if missed:
        print("missed:")
        for c, eid, d in missed:
            print(f"  {c}: {eid}: {d}")
    for c in gaps_caught:
        print(f"note: known gap {c} was flagged here; drop --known-gap {c} once it always is")
    for p in problems:
        print(f"problem: {p}")
    recall = total["flagged"] / total["injected"] if total["injected"] else 1.0
    ok = recall >= args.min_recall and not false_pos and not flag_false and not problems
    print(f"recall {recall:.3f} (need {args.min_recall:.3f}), {len(false_pos)} false positives, "
          f"{len(flag_false)} false alarms, {len(problems)} problems: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


def main():
    argv = sys.argv[1:]
    if argv and argv[0] == "score":
        return score(argv[1:])
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("src", nargs="?", help="clean dataset directory")
    parser.add_argument("out", nargs="?", help="new directory for the corrupted copy")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--classes", help="comma-separated class ids, or 'all' (default: every episode-level class)")
    parser.add_argument("--fraction", type=float, default=0.5, help="share of episodes to corrupt (default 0.5)")
    parser.add_argument("--truth", help="ground truth JSON (default OUT/truth.json)")
    parser.add_argument("--list-classes", action="store_true")
    args = parser.parse_args(argv)
    if args.list_classes:
        for name, (_a, _i, group, desc) in CLASSES.items():
            print(f"{name:30} [{group}] {desc}")
        return 0
    if not args.src or not args.out or args.seed is None:
        parser.error("SRC, OUT and --seed are required")
    try:
        return generate(args)
    except Failure as e:
        print(f"corrupt_dataset: FAILED: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

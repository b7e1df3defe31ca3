#!/usr/bin/env python3
"""Independent reader of a corral dataset (docs/dataset-format.md), using only PyPI packages:
`mcap`, `mcap-protobuf-support` (protobuf messages decoded with the FileDescriptorSet stored in
each schema record) and `jsonschema` (`pip install mcap mcap-protobuf-support jsonschema`). It
shares no code with the Rust crate, so it checks the format contract rather than the
implementation.

Usage:
    python3 tests/read_dataset.py DATASET_DIR_OR_SHARD [--expect-episodes N]
                                  [--expect-operators alice,bob]

For every shard it:
  * reads the file linearly (chunk and data-section CRCs checked) and groups messages into
    episodes the way the format document says: the messages between the previous metadata
    record and `episode/<id>` belong to that episode, and camera / pose / joint-state /
    transform messages belong to the `/corral/step` message before them;
  * decodes every protobuf message (camera frames, poses, transforms) with the message class
    built from its channel's schema record, and validates every JSON message (step records,
    joint states) against the JSON Schema stored in its schema record;
  * checks every step's episode_id has an `episode/<id>` record, that the number of steps
    equals the `length` tag, that step sequences run 0..length-1, that each step's camera
    frames are PNGs matching its `images` list, that `/robot/ee_pose` and `/tf` repeat
    `state.ee_pose`, that `/robot/joint_states` repeats the joint state, that `action_std`
    follows its definition, and that the shard holds an `embodiment/<name>` record (and, when
    it names one, a parseable URDF attachment) before the first episode of each embodiment;
  * for a finished shard, also reads it through its summary with `make_reader(f,
    validate_crcs=True)` and checks the statistics' message counts (total and per channel)
    against the messages iterated, and the metadata records and attachments against the linear
    pass;
  * for an unfinished shard (no footer: its writer is running or died), ignores everything after
    the last complete episode record, as the format allows.

Exits 1 with a message on the first mismatch; prints a one-line summary otherwise.
"""

import argparse
import json
import math
import os
import re
import struct
import sys
from collections import Counter

import xml.etree.ElementTree as ET

try:
    import jsonschema
    from mcap.reader import make_reader
    from mcap.records import Attachment, Channel, DataEnd, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap_protobuf.decoder import DecoderFactory
except ImportError as e:  # pragma: no cover - a setup problem, not a dataset problem
    sys.exit(f"read_dataset: {e}; pip install mcap mcap-protobuf-support jsonschema")

FORMAT_NAME = "corral-dataset"
FORMAT_VERSION = "1"
STEP_TOPIC = "/corral/step"
CAMERA_PREFIX = "/camera/"
POSE_TOPIC = "/robot/ee_pose"
JOINT_STATES_TOPIC = "/robot/joint_states"
TF_TOPIC = "/tf"
EPISODE_PREFIX = "episode/"
EMBODIMENT_PREFIX = "embodiment/"
# Topic (or topic prefix) -> (message encoding, schema encoding, schema name).
CHANNEL_SCHEMAS = {
    STEP_TOPIC: ("json", "jsonschema", "corral.Step"),
    CAMERA_PREFIX: ("protobuf", "protobuf", "foxglove.CompressedImage"),
    POSE_TOPIC: ("protobuf", "protobuf", "foxglove.PoseInFrame"),
    JOINT_STATES_TOPIC: ("json", "jsonschema", "corral.JointState"),
    TF_TOPIC: ("protobuf", "protobuf", "foxglove.FrameTransforms"),
}
# Messages that follow their step record (same sequence and log time).
PER_STEP_TOPICS = (POSE_TOPIC, JOINT_STATES_TOPIC, TF_TOPIC)
MCAP_MAGIC = b"\x89MCAP0\r\n"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SHARD_NAME = re.compile(r"^episodes-\d+\.mcap$")
REQUIRED_TAGS = [
    "episode_id", "operator_id", "proficiency", "embodiment", "task_id", "instruction",
    "success", "outcome", "length", "seed", "control_rate_hz", "session_id", "worker_id",
    "software_version", "started_at_ns", "ended_at_ns", "joint_names", "action_space",
    "content_hash", "validation",
]


class Mismatch(Exception):
    pass


def check(condition, message):
    if not condition:
        raise Mismatch(message)


# --- decoding with the shard's own schemas -------------------------------------------------------

def widen(schema):
    """The stored JSON Schemas follow Foxglove's subset: a field that may be null is declared
    with its non-null type and says "Nullable" in its description, and a number may be the
    string "inf" or "-inf" (docs/dataset-format.md §3.1). Widen both for a strict validator."""
    if isinstance(schema, list):
        return [widen(v) for v in schema]
    if not isinstance(schema, dict):
        return schema
    out = {k: (widen(v) if k in ("properties", "items") or isinstance(v, (dict, list)) else v)
           for k, v in schema.items()}
    if "properties" in schema:
        out["properties"] = {name: widen(field) for name, field in schema["properties"].items()}
    if out.get("type") == "number":
        out = {"anyOf": [out, {"enum": ["inf", "-inf"]}]}
    if str(schema.get("description", "")).startswith("Nullable"):
        out = {"anyOf": [out, {"type": "null"}]}
    return out


def expected_schema(topic):
    for key, value in CHANNEL_SCHEMAS.items():
        if topic == key or (key.endswith("/") and topic.startswith(key)):
            return value
    return None


class Decoders:
    """Per shard: a decoder per channel, built from the channel's schema record."""

    def __init__(self, path):
        self.path = path
        self.schemas = {}
        self.channels = {}
        self.decoders = {}
        self.protobuf = DecoderFactory()
        self.validators = {}

    def add_schema(self, schema):
        self.schemas[schema.id] = schema

    def add_channel(self, channel):
        path = self.path
        self.channels[channel.id] = channel.topic
        expected = expected_schema(channel.topic)
        if expected is None:
            return  # a topic this reader does not know: allowed, not checked
        schema = self.schemas.get(channel.schema_id)
        check(schema is not None, f"{path}: channel {channel.topic} has no schema record")
        found = (channel.message_encoding, schema.encoding, schema.name)
        check(found == expected, f"{path}: channel {channel.topic} is {found}, expected {expected}")
        if schema.encoding == "protobuf":
            decoder = self.protobuf.decoder_for(channel.message_encoding, schema)
            check(decoder is not None, f"{path}: no protobuf decoder for {channel.topic}")
            self.decoders[channel.id] = decoder
        else:
            if schema.id not in self.validators:
                try:
                    stored = json.loads(schema.data)
                    jsonschema.Draft202012Validator.check_schema(stored)
                except (ValueError, jsonschema.SchemaError) as e:
                    raise Mismatch(f"{path}: schema {schema.name} is not a valid JSON Schema: {e}")
                self.validators[schema.id] = jsonschema.Draft202012Validator(widen(stored))
            validator = self.validators[schema.id]

            def decode(data, validator=validator, name=schema.name):
                value = json.loads(data)
                error = jsonschema.exceptions.best_match(validator.iter_errors(value))
                check(error is None, f"{path}: a {name} message does not match its schema: {error}")
                return value

            self.decoders[channel.id] = decode

    def decode(self, channel_id, data):
        decoder = self.decoders.get(channel_id)
        return decoder(data) if decoder else None


def json_float(v):
    return {"inf": float("inf"), "-inf": float("-inf")}.get(v, v) if isinstance(v, str) else v


def same_floats(a, b):
    """Bit-exact comparison (so -0.0 != 0.0)."""
    return len(a) == len(b) and all(
        struct.pack("<d", float(json_float(x))) == struct.pack("<d", float(y)) for x, y in zip(a, b)
    )


# --- one shard ---------------------------------------------------------------------------------

def is_finished(path):
    """True if the shard has a footer and a summary that make_reader can read."""
    with open(path, "rb") as f:
        f.seek(0, os.SEEK_END)
        if f.tell() < 2 * len(MCAP_MAGIC) + 29:
            return False
        f.seek(-len(MCAP_MAGIC), os.SEEK_END)
        if f.read() != MCAP_MAGIC:
            return False
        f.seek(0)
        return make_reader(f, validate_crcs=True).get_summary() is not None


def close_episode(path, name, tags, pending, embodiments):
    """Checks the messages of one episode and returns (episode_id, tags, steps)."""
    episode_id = name[len(EPISODE_PREFIX):]
    for key in REQUIRED_TAGS:
        check(key in tags, f"{path}: {name} has no {key!r} tag")
    check(tags["episode_id"] == episode_id, f"{path}: {name} carries episode_id {tags['episode_id']!r}")
    check(tags["embodiment"] in embodiments,
          f"{path}: {episode_id} comes before any {EMBODIMENT_PREFIX}{tags['embodiment']} record")
    embodiment = embodiments[tags["embodiment"]]
    check(embodiment["joint_names"] == tags["joint_names"]
          and embodiment["action_space"] == tags["action_space"],
          f"{path}: {episode_id}: joint names / action space differ from its embodiment record")
    joint_names = json.loads(tags["joint_names"])
    steps = []  # [step dict, frames, {topic: [messages]}]
    for topic, msg, decoded in pending:
        if topic == STEP_TOPIC:
            step = decoded
            check(step["episode_id"] == episode_id,
                  f"{path}: step of episode {step['episode_id']!r} has no metadata record "
                  f"(found inside the data of {episode_id})")
            check(msg.sequence == step["index"], f"{path}: {episode_id} step {step['index']} has sequence {msg.sequence}")
            check(msg.log_time == step["times"]["worker_wall_ns"] == msg.publish_time,
                  f"{path}: {episode_id} step {step['index']} log_time/publish_time differ from worker_wall_ns")
            steps.append([step, [], {t: [] for t in PER_STEP_TOPICS}])
        elif topic.startswith(CAMERA_PREFIX) or topic in PER_STEP_TOPICS:
            check(steps, f"{path}: {episode_id}: {topic} message before any step")
            step = steps[-1]
            check(msg.sequence == step[0]["index"] and msg.log_time == step[0]["times"]["worker_wall_ns"],
                  f"{path}: {episode_id}: {topic} message does not match the step before it")
            if topic.startswith(CAMERA_PREFIX):
                step[1].append((topic, decoded))
            else:
                step[2][topic].append(decoded)
    length = int(tags["length"])
    check(len(steps) == length, f"{path}: {episode_id} has {len(steps)} steps, its length tag says {length}")
    for i, (step, frames, extra) in enumerate(steps):
        where = f"{path}: {episode_id} step {i}"
        check(step["index"] == i, f"{where} has index {step['index']}")
        check(len(frames) == len(step["images"]),
              f"{where} lists {len(step['images'])} frames, {len(frames)} follow")
        for (topic, image), ref in zip(frames, step["images"]):
            check(topic == CAMERA_PREFIX + ref["camera"] and image.frame_id == ref["camera"],
                  f"{where}: frame on {topic} ({image.frame_id!r}) for camera {ref['camera']!r}")
            check(image.format == "png" and image.data.startswith(PNG_SIGNATURE),
                  f"{where}: {topic} frame is not a PNG")
            check(stamp_ns(image.timestamp) == step["times"]["worker_wall_ns"],
                  f"{where}: {topic} timestamp differs from worker_wall_ns")
        pose = step["state"]["ee_pose"]
        poses, tfs = extra[POSE_TOPIC], extra[TF_TOPIC]
        check(len(poses) == (pose is not None) and len(tfs) == (pose is not None),
              f"{where}: {len(poses)} pose and {len(tfs)} transform messages, ee_pose is {pose}")
        if pose is not None:
            p = poses[0]
            check(p.frame_id == "base" and same_floats(pose["position"], vec3(p.pose.position))
                  and same_floats(pose["orientation"], quat(p.pose.orientation)),
                  f"{where}: /robot/ee_pose differs from state.ee_pose")
            transforms = tfs[0].transforms
            check(len(transforms) == 1, f"{where}: /tf holds {len(transforms)} transforms")
            t = transforms[0]
            check(t.parent_frame_id == "base" and t.child_frame_id == "ee"
                  and same_floats(pose["position"], vec3(t.translation))
                  and same_floats(pose["orientation"], quat(t.rotation))
                  and stamp_ns(t.timestamp) == step["times"]["worker_wall_ns"],
                  f"{where}: /tf differs from state.ee_pose")
        joints = extra[JOINT_STATES_TOPIC]
        check(len(joints) == 1, f"{where}: {len(joints)} joint-state messages")
        j = joints[0]
        wall = step["times"]["worker_wall_ns"]
        check(j["name"] == joint_names and j["frame_id"] == "base"
              and j["timestamp"] == {"sec": wall // 10**9, "nsec": wall % 10**9}
              and same_floats(j["position"], step["state"]["joint_positions"])
              and same_floats(j["velocity"], step["state"]["joint_velocities"])
              and (j["effort"] == [] or same_floats(j["effort"], step["action_executed"])),
              f"{where}: /robot/joint_states differs from the step's state")
        check_action_std(where, step, steps[i + 1][0] if i + 1 < len(steps) else None)
    return episode_id, tags, len(steps)


def stamp_ns(ts):
    return ts.seconds * 10**9 + ts.nanos


def vec3(v):
    return [v.x, v.y, v.z]


def quat(q):
    return [q.x, q.y, q.z, q.w]


def quat_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return [aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz]


def rotation_vector(qa, qb):
    """Axis-angle vector of qb * qa^-1 (docs/dataset-format.md §3.1.1), angle in [0, pi]."""
    na, nb = math.sqrt(sum(v * v for v in qa)), math.sqrt(sum(v * v for v in qb))
    qa, qb = [v / na for v in qa], [v / nb for v in qb]
    x, y, z, w = quat_mul(qb, [-qa[0], -qa[1], -qa[2], qa[3]])
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return [2 * x, 2 * y, 2 * z]
    angle = 2 * math.atan2(s, w)
    return [x / s * angle, y / s * angle, z / s * angle]


def check_action_std(where, step, next_step):
    """action_std as docs/dataset-format.md §3.1.1 defines it, recomputed independently."""
    a = step.get("action_std")
    check(a is not None, f"{where}: no action_std")
    values, mask = [json_float(v) for v in a["values"]], a["mask"]
    check(len(values) == 7 and len(mask) == 7, f"{where}: action_std is not 7-dimensional")
    check(all(v == 0 for v, m in zip(values, mask) if not m), f"{where}: a masked-out action_std value is not 0")
    action = step["action_commanded"]
    kind = action["kind"] if action else None
    if kind == "end_effector_delta":
        want = [json_float(v) for v in action["translation"] + action["rotation"]]
        check(mask[:6] == [True] * 6 and same_floats(values[:6], want),
              f"{where}: action_std differs from the commanded end-effector delta")
    else:
        a_pose = step["state"]["ee_pose"]
        b_pose = next_step["state"]["ee_pose"] if next_step else None
        known = a_pose is not None and b_pose is not None
        check(mask[:6] == [known] * 6, f"{where}: action_std mask {mask[:6]}, expected {[known] * 6}")
        if known:
            pa = [json_float(v) for v in a_pose["position"]]
            pb = [json_float(v) for v in b_pose["position"]]
            want = [b - a for a, b in zip(pa, pb)] + rotation_vector(
                [json_float(v) for v in a_pose["orientation"]],
                [json_float(v) for v in b_pose["orientation"]])
            check(all(abs(x - y) <= 1e-9 * max(1.0, abs(y)) for x, y in zip(values[:6], want)),
                  f"{where}: action_std {values[:6]} is not the realized end-effector motion {want}")
    gripper = None
    if kind == "end_effector_delta":
        gripper = action.get("gripper")
    elif kind == "gripper":
        gripper = action["value"]
    known = gripper is not None and step["gripper"] is not None
    check(mask[6] == known and (not known or values[6] == json_float(gripper)),
          f"{where}: action_std gripper {values[6]} (mask {mask[6]}) for command {action}")


def check_embodiment(path, record, attachments):
    """An `embodiment/<name>` record: its keys, and its URDF attachment when it names one."""
    name = record.name[len(EMBODIMENT_PREFIX):]
    tags = record.metadata
    for key in ("name", "joint_names", "action_space", "source"):
        check(key in tags, f"{path}: {record.name} has no {key!r} key")
    check(tags["name"] == name, f"{path}: {record.name} carries name {tags['name']!r}")
    json.loads(tags["joint_names"])
    space = json.loads(tags["action_space"])
    check({"kind", "low", "high", "names"} <= set(space), f"{path}: {record.name}: action_space {space}")
    if tags["source"] == "definition":
        json.loads(tags["declaration"])
        urdf = tags["urdf_attachment"]
        check(urdf == f"{EMBODIMENT_PREFIX}{name}.urdf", f"{path}: {record.name} names attachment {urdf!r}")
        check(urdf in attachments, f"{path}: {record.name} names attachment {urdf!r}, which comes nowhere before it")
        media, data = attachments[urdf]
        check(media == "application/xml", f"{path}: {urdf} has media type {media!r}")
        try:
            root = ET.fromstring(data)
        except ET.ParseError as e:
            raise Mismatch(f"{path}: {urdf} is not XML: {e}")
        check(root.tag == "robot", f"{path}: {urdf} is not a URDF (root <{root.tag}>)")
    else:
        check(tags["source"] == "episode", f"{path}: {record.name} has source {tags['source']!r}")
    return tags


def read_linear(path, finished):
    """Linear pass. Returns (episodes, messages in committed episodes, all messages, torn
    messages, the error that stopped it, attachment names)."""
    decoders = Decoders(path)
    channels, pending, episodes = decoders.channels, [], []
    embodiments, attachments = {}, {}
    seen_dataset = False
    committed_messages = 0
    total_messages = 0
    error = None
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Schema):
                    decoders.add_schema(record)
                elif isinstance(record, Channel):
                    decoders.add_channel(record)
                elif isinstance(record, Attachment):
                    attachments[record.name] = (record.media_type, bytes(record.data))
                elif isinstance(record, Message):
                    check(record.channel_id in channels, f"{path}: message on unknown channel {record.channel_id}")
                    check(seen_dataset, f"{path}: message before the `dataset` record")
                    try:
                        decoded = decoders.decode(record.channel_id, record.data)
                    except Mismatch:
                        raise
                    except Exception as e:  # noqa: BLE001 - protobuf and JSON decode errors
                        raise Mismatch(f"{path}: message on {channels[record.channel_id]} does not "
                                       f"decode with its schema: {type(e).__name__}: {e}")
                    pending.append((channels[record.channel_id], record, decoded))
                    total_messages += 1
                elif isinstance(record, Metadata):
                    if not seen_dataset:
                        check(record.name == "dataset", f"{path}: first metadata record is {record.name!r}, not 'dataset'")
                        check(record.metadata.get("format") == FORMAT_NAME, f"{path}: not a {FORMAT_NAME} shard")
                        check(record.metadata.get("format_version") == FORMAT_VERSION,
                              f"{path}: format_version {record.metadata.get('format_version')!r}")
                        seen_dataset = True
                    elif record.name.startswith(EPISODE_PREFIX):
                        episodes.append(close_episode(path, record.name, record.metadata, pending,
                                                      embodiments))
                        committed_messages += len(pending)
                    elif record.name.startswith(EMBODIMENT_PREFIX):
                        check(not pending, f"{path}: messages before {record.name}")
                        name = record.name[len(EMBODIMENT_PREFIX):]
                        check(name not in embodiments, f"{path}: {record.name} appears twice")
                        embodiments[name] = check_embodiment(path, record, attachments)
                    pending = []
                elif isinstance(record, (DataEnd, Footer)) and not finished:
                    break
        except Mismatch:
            raise
        except Exception as e:  # noqa: BLE001 - mcap, struct, zstd and EOF errors on a cut record
            if finished:
                raise Mismatch(f"{path}: finished shard does not read linearly: {type(e).__name__}: {e}")
            error = e
    check(seen_dataset, f"{path}: no `dataset` metadata record"
          + (f" (reading stopped at {type(error).__name__}: {error})" if error else ""))
    if finished:
        check(not pending, f"{path}: {len(pending)} messages after the last episode record of a finished shard")
    torn_messages = len(pending)
    return episodes, committed_messages, total_messages, torn_messages, error, sorted(attachments)


def read_indexed(path):
    """Summary pass over a finished shard. Returns (messages per channel id, metadata names)."""
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        stats = summary.statistics
        check(stats is not None, f"{path}: summary has no statistics")
        per_channel = Counter()
        for _schema, channel, _message in reader.iter_messages(log_time_order=False):
            per_channel[channel.id] += 1
        total = sum(per_channel.values())
        check(stats.message_count == total,
              f"{path}: statistics say {stats.message_count} messages, iterated {total}")
        for channel_id, count in stats.channel_message_counts.items():
            check(per_channel[channel_id] == count,
                  f"{path}: statistics say {count} messages on channel {channel_id}, iterated {per_channel[channel_id]}")
        check(set(per_channel) <= set(stats.channel_message_counts),
              f"{path}: messages on channels missing from the statistics")
        names = [m.name for m in reader.iter_metadata()]
        check(stats.metadata_count == len(names),
              f"{path}: statistics say {stats.metadata_count} metadata records, iterated {len(names)}")
        attachments = sorted(a.name for a in reader.iter_attachments())
        check(stats.attachment_count == len(attachments),
              f"{path}: statistics say {stats.attachment_count} attachments, iterated {len(attachments)}")
        return total, names, attachments


def shard_paths(path):
    if os.path.isfile(path):
        return [path], None
    manifest_path = os.path.join(path, "manifest.json")
    check(os.path.isfile(manifest_path), f"{path}: no manifest.json")
    with open(manifest_path) as f:
        manifest = json.load(f)
    check(manifest.get("format") == FORMAT_NAME, f"{manifest_path}: format is {manifest.get('format')!r}")
    check(str(manifest.get("format_version")) == FORMAT_VERSION,
          f"{manifest_path}: format_version {manifest.get('format_version')!r}")
    listed = [s["file"] for s in manifest["shards"]]
    extra = sorted(n for n in os.listdir(path) if SHARD_NAME.match(n) and n not in listed)
    return [os.path.join(path, n) for n in listed + extra], manifest


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("path", help="dataset directory or one .mcap shard")
    parser.add_argument("--expect-episodes", type=int)
    parser.add_argument("--expect-operators", help="comma-separated operator ids")
    args = parser.parse_args()

    try:
        paths, manifest = shard_paths(args.path)
        episodes = {}  # id -> (tags, steps)
        operators = Counter()
        total_steps = 0
        total_messages = 0
        unfinished = 0
        torn_tails = 0
        torn_messages = 0
        for path in paths:
            if os.path.getsize(path) < len(MCAP_MAGIC) and manifest is not None:
                continue  # a shard whose writer died while creating it
            finished = is_finished(path)
            found, committed, linear_total, torn, error, attached = read_linear(path, finished)
            if finished:
                indexed_total, names, indexed_attached = read_indexed(path)
                check(indexed_attached == attached,
                      f"{path}: attachments {indexed_attached} through the summary, {attached} linearly")
                check(indexed_total == linear_total,
                      f"{path}: {linear_total} messages read linearly, {indexed_total} through the summary")
                episode_names = [n for n in names if n.startswith(EPISODE_PREFIX)]
                check(episode_names == [EPISODE_PREFIX + e[0] for e in found],
                      f"{path}: summary metadata records differ from the linear pass")
            else:
                unfinished += 1
                torn_messages += torn
                torn_tails += error is not None or torn > 0
            total_messages += committed
            for episode_id, tags, steps in found:
                if episode_id in episodes:
                    check(episodes[episode_id][0]["content_hash"] == tags["content_hash"],
                          f"{path}: episode {episode_id} appears twice with different content")
                    continue
                episodes[episode_id] = (tags, steps)
                operators[tags["operator_id"]] += 1
                total_steps += steps
        if manifest is not None:
            for shard in manifest["shards"]:
                for e in shard["episodes"]:
                    check(e["episode_id"] in episodes,
                          f"manifest lists episode {e['episode_id']} in {shard['file']} but it is not there")
        if args.expect_episodes is not None:
            check(len(episodes) == args.expect_episodes,
                  f"expected {args.expect_episodes} episodes, found {len(episodes)}")
        if args.expect_operators is not None:
            expected = {o for o in args.expect_operators.split(",") if o}
            check(set(operators) == expected,
                  f"expected operators {sorted(expected)}, found {sorted(operators)}")
    except Mismatch as e:
        print(f"read_dataset: FAILED: {e}", file=sys.stderr)
        return 1

    ops = ", ".join(f"{o}={n}" for o, n in sorted(operators.items()))
    tail = (f", torn tail ignored in {torn_tails} ({torn_messages} uncommitted messages)"
            if torn_tails else "")
    print(f"read_dataset: OK: {len(episodes)} episodes, {total_steps} steps, {total_messages} messages, "
          f"operators [{ops}], {len(paths)} shards ({unfinished} unfinished{tail})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

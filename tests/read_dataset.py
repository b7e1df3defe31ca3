#!/usr/bin/env python3
"""Independent reader of a corral dataset (docs/dataset-format.md), using only the PyPI `mcap`
package (`pip install mcap`). It shares no code with the Rust crate, so it checks the format
contract rather than the implementation.

Usage:
    python3 tests/read_dataset.py DATASET_DIR_OR_SHARD [--expect-episodes N]
                                  [--expect-operators alice,bob]

For every shard it:
  * reads the file linearly (chunk and data-section CRCs checked) and groups messages into
    episodes the way the format document says: the messages between the previous metadata
    record and `episode/<id>` belong to that episode, and camera / pose messages belong to the
    `/corral/step` message before them;
  * checks every step's episode_id has an `episode/<id>` record, that the number of steps
    equals the `length` tag, that step sequences run 0..length-1, that each step's camera
    frames are PNGs matching its `images` list, and that `/robot/ee_pose` repeats
    `state.ee_pose`;
  * for a finished shard, also reads it through its summary with `make_reader(f,
    validate_crcs=True)` and checks the statistics' message counts (total and per channel)
    against the messages iterated, and the metadata records against the linear pass;
  * for an unfinished shard (no footer: its writer is running or died), ignores everything after
    the last complete episode record, as the format allows.

Exits 1 with a message on the first mismatch; prints a one-line summary otherwise.
"""

import argparse
import json
import os
import re
import struct
import sys
from collections import Counter

from mcap.reader import make_reader
from mcap.records import Channel, DataEnd, Footer, Message, Metadata
from mcap.stream_reader import StreamReader

FORMAT_NAME = "corral-dataset"
FORMAT_VERSION = "1"
STEP_TOPIC = "/corral/step"
CAMERA_PREFIX = "/camera/"
POSE_TOPIC = "/robot/ee_pose"
EPISODE_PREFIX = "episode/"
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


# --- minimal protobuf decoding (foxglove.CompressedImage / PoseInFrame) -----------------------

def _varint(buf, pos):
    value, shift = 0, 0
    while True:
        check(pos < len(buf), "truncated protobuf varint")
        b = buf[pos]
        pos += 1
        value |= (b & 0x7F) << shift
        if not b & 0x80:
            return value, pos
        shift += 7


def protobuf_fields(buf):
    """field number -> last value (bytes for length-delimited, int for varint, float for I64)."""
    fields, pos = {}, 0
    while pos < len(buf):
        key, pos = _varint(buf, pos)
        number, wire = key >> 3, key & 7
        if wire == 0:
            fields[number], pos = _varint(buf, pos)
        elif wire == 1:
            check(pos + 8 <= len(buf), "truncated protobuf fixed64")
            fields[number] = struct.unpack("<d", buf[pos:pos + 8])[0]
            pos += 8
        elif wire == 2:
            length, pos = _varint(buf, pos)
            check(pos + length <= len(buf), "truncated protobuf field")
            fields[number] = bytes(buf[pos:pos + length])
            pos += length
        elif wire == 5:
            pos += 4
        else:
            raise Mismatch(f"unsupported protobuf wire type {wire}")
    return fields


def decode_image(data):
    f = protobuf_fields(data)
    return {
        "frame_id": f.get(4, b"").decode(),
        "data": f.get(2, b""),
        "format": f.get(3, b"").decode(),
    }


def decode_pose(data):
    f = protobuf_fields(data)
    pose = protobuf_fields(f.get(3, b""))
    pos = protobuf_fields(pose.get(1, b""))
    ori = protobuf_fields(pose.get(2, b""))
    # proto3 omits zero values.
    return {
        "frame_id": f.get(2, b"").decode(),
        "position": [pos.get(i, 0.0) for i in (1, 2, 3)],
        "orientation": [ori.get(i, 0.0) for i in (1, 2, 3, 4)],
    }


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


def close_episode(path, name, tags, pending):
    """Checks the messages of one episode and returns (episode_id, tags, steps)."""
    episode_id = name[len(EPISODE_PREFIX):]
    for key in REQUIRED_TAGS:
        check(key in tags, f"{path}: {name} has no {key!r} tag")
    check(tags["episode_id"] == episode_id, f"{path}: {name} carries episode_id {tags['episode_id']!r}")
    steps = []  # [step dict, frames, poses]
    for topic, msg in pending:
        if topic == STEP_TOPIC:
            step = json.loads(msg.data)
            check(step["episode_id"] == episode_id,
                  f"{path}: step of episode {step['episode_id']!r} has no metadata record "
                  f"(found inside the data of {episode_id})")
            check(msg.sequence == step["index"], f"{path}: {episode_id} step {step['index']} has sequence {msg.sequence}")
            check(msg.log_time == step["times"]["worker_wall_ns"] == msg.publish_time,
                  f"{path}: {episode_id} step {step['index']} log_time/publish_time differ from worker_wall_ns")
            steps.append([step, [], []])
        elif topic.startswith(CAMERA_PREFIX) or topic == POSE_TOPIC:
            check(steps, f"{path}: {episode_id}: {topic} message before any step")
            step = steps[-1]
            check(msg.sequence == step[0]["index"] and msg.log_time == step[0]["times"]["worker_wall_ns"],
                  f"{path}: {episode_id}: {topic} message does not match the step before it")
            (step[1] if topic != POSE_TOPIC else step[2]).append((topic, msg))
    length = int(tags["length"])
    check(len(steps) == length, f"{path}: {episode_id} has {len(steps)} steps, its length tag says {length}")
    for i, (step, frames, poses) in enumerate(steps):
        check(step["index"] == i, f"{path}: {episode_id} step {i} has index {step['index']}")
        check(len(frames) == len(step["images"]),
              f"{path}: {episode_id} step {i} lists {len(step['images'])} frames, {len(frames)} follow")
        for (topic, msg), ref in zip(frames, step["images"]):
            image = decode_image(msg.data)
            check(topic == CAMERA_PREFIX + ref["camera"] and image["frame_id"] == ref["camera"],
                  f"{path}: {episode_id} step {i}: frame on {topic} ({image['frame_id']!r}) for camera {ref['camera']!r}")
            check(image["format"] == "png" and image["data"].startswith(PNG_SIGNATURE),
                  f"{path}: {episode_id} step {i}: {topic} frame is not a PNG")
        pose = step["state"]["ee_pose"]
        check(len(poses) == (pose is not None),
              f"{path}: {episode_id} step {i}: {len(poses)} pose messages, ee_pose is {pose}")
        if pose is not None:
            p = decode_pose(poses[0][1].data)
            check(p["frame_id"] == "base" and same_floats(pose["position"], p["position"])
                  and same_floats(pose["orientation"], p["orientation"]),
                  f"{path}: {episode_id} step {i}: /robot/ee_pose differs from state.ee_pose")
    return episode_id, tags, len(steps)


def read_linear(path, finished):
    """Linear pass. Returns (episodes, messages in committed episodes, all messages, torn bytes)."""
    channels, pending, episodes = {}, [], []
    seen_dataset = False
    committed_messages = 0
    total_messages = 0
    error = None
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    check(record.channel_id in channels, f"{path}: message on unknown channel {record.channel_id}")
                    check(seen_dataset, f"{path}: message before the `dataset` record")
                    pending.append((channels[record.channel_id], record))
                    total_messages += 1
                elif isinstance(record, Metadata):
                    if not seen_dataset:
                        check(record.name == "dataset", f"{path}: first metadata record is {record.name!r}, not 'dataset'")
                        check(record.metadata.get("format") == FORMAT_NAME, f"{path}: not a {FORMAT_NAME} shard")
                        check(record.metadata.get("format_version") == FORMAT_VERSION,
                              f"{path}: format_version {record.metadata.get('format_version')!r}")
                        seen_dataset = True
                    elif record.name.startswith(EPISODE_PREFIX):
                        episodes.append(close_episode(path, record.name, record.metadata, pending))
                        committed_messages += len(pending)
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
    return episodes, committed_messages, total_messages, torn_messages, error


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
        return total, names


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
            found, committed, linear_total, torn, error = read_linear(path, finished)
            if finished:
                indexed_total, names = read_indexed(path)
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

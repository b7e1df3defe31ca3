"""Reads a corral dataset the way the export checks need it, with the PyPI `mcap` package only
(shares no code with the Rust crates): the episodes in commit order with their tags and step
records, and the flat vectors `corral dataset export` promises (docs/export.md).

Used by tests/check_lerobot.py and tests/check_robomimic.py.
"""

import json
import math
import os
import sys

try:
    from mcap.records import Message, Metadata, Channel
    from mcap.stream_reader import StreamReader
except ImportError as e:  # pragma: no cover - a setup problem, not a dataset problem
    sys.exit(f"export check: {e}; pip install mcap")

STEP_TOPIC = "/corral/step"
EPISODE_PREFIX = "episode/"


def _float(v):
    if isinstance(v, str):
        return float(v)  # "inf" / "-inf"
    return float(v)


def shard_paths(path):
    if os.path.isfile(path):
        return [path]
    with open(os.path.join(path, "manifest.json")) as f:
        manifest = json.load(f)
    listed = [s["file"] for s in manifest["shards"]]
    extra = sorted(n for n in os.listdir(path) if n.endswith(".mcap") and n not in listed)
    return [os.path.join(path, n) for n in listed + extra]


def read_episodes(path):
    """Every committed episode, in commit order: dicts with `tags` (the metadata record) and
    `steps` (the decoded step records). The first copy of an episode id wins."""
    episodes, seen = [], set()
    for shard in shard_paths(path):
        channels, pending = {}, []
        with open(shard, "rb") as f:
            try:
                for record in StreamReader(f, validate_crcs=True).records:
                    if isinstance(record, Channel):
                        channels[record.id] = record.topic
                    elif isinstance(record, Message):
                        if channels.get(record.channel_id) == STEP_TOPIC:
                            pending.append(json.loads(record.data))
                    elif isinstance(record, Metadata):
                        if record.name.startswith(EPISODE_PREFIX):
                            tags = dict(record.metadata)
                            if tags["episode_id"] not in seen:
                                seen.add(tags["episode_id"])
                                episodes.append({"tags": tags, "steps": pending})
                        pending = []
            except Exception:  # noqa: BLE001 - the torn tail of an unfinished shard
                pass
    return episodes


def exported(episodes, embodiment=None):
    """The episodes an export with default options covers: not quarantined, not empty, of
    `embodiment` when given."""
    return [
        e for e in episodes
        if e["tags"].get("validation", "passed") != "quarantined"
        and int(e["tags"]["length"]) > 0
        and (embodiment is None or e["tags"]["embodiment"] == embodiment)
    ]


def state_vector(step):
    """joint positions, joint velocities, ee position + quaternion, gripper width + force."""
    s = step["state"]
    v = [_float(x) for x in s["joint_positions"]] + [_float(x) for x in s["joint_velocities"]]
    if s.get("ee_pose") is not None:
        v += [_float(x) for x in s["ee_pose"]["position"]]
        v += [_float(x) for x in s["ee_pose"]["orientation"]]
    if step.get("gripper") is not None:
        v += [_float(step["gripper"]["width_m"]), _float(step["gripper"]["force_n"])]
    return v


def object_vector(step):
    """Task objects' poses; distractors (`distractor-<i>`, their number varies per episode) are
    not exported."""
    v = []
    for o in step.get("objects", []):
        if o.get("name", "").startswith("distractor-"):
            continue
        v += [_float(x) for x in o["pose"]["position"]] + [_float(x) for x in o["pose"]["orientation"]]
    return v


def commanded_actions(steps, tags):
    """Per step, the operator's command in the native action space: before the first command
    the joint positions (joint-position spaces) or zeros; a gripper dimension holds the last
    gripper command (0 before any) where a command leaves the gripper alone."""
    space = json.loads(tags["action_space"])
    kind, names = space["kind"], space["names"]
    joints = len(json.loads(tags["joint_names"]))
    n = 1 if kind == "discrete" else len(names)
    gripper, out = 0.0, []
    for step in steps:
        a = step.get("action_commanded")
        if a is None:
            if kind == "joint_positions":
                v = [_float(x) for x in step["state"]["joint_positions"]]
            else:
                v = [0.0] * max(n - 1, 0)
            if n > len(v):
                v.append(gripper)
            v = v[:n]
        elif a["kind"] in ("joint_positions", "joint_efforts"):
            v = [_float(x) for x in a["values"]]
            if a["kind"] == "joint_positions" and len(v) > joints:
                gripper = v[-1]
        elif a["kind"] == "end_effector_delta":
            v = [_float(x) for x in a["translation"]] + [_float(x) for x in a["rotation"]]
            if a.get("gripper") is not None:
                gripper = _float(a["gripper"])
            if n > len(v):
                v.append(gripper)
        else:
            v = [_float(a["value"])]
        out.append(v)
    return out


def task_string(tags):
    return tags["instruction"] if tags["instruction"].strip() else tags["task_id"]


def close(a, b, tol):
    return len(a) == len(b) and all(math.isclose(x, y, rel_tol=tol, abs_tol=tol) for x, y in zip(a, b))

#!/usr/bin/env python3
"""Loads a `corral dataset export lerobot` output with the `lerobot` package, offline, and
compares it with the source dataset read independently with the PyPI `mcap` package
(tests/export_source.py).

Usage (lerobot is heavy: it pulls torch; install it once in a virtual environment):
    python3 -m venv /tmp/lerobot-venv && /tmp/lerobot-venv/bin/pip install lerobot mcap
    /tmp/lerobot-venv/bin/python tests/check_lerobot.py OUT --source DATASET \
        [--embodiment NAME]

Checks: `LeRobotDataset(repo_id, root=OUT)` loads; its number of episodes and frames equal the
source's; in every episode the first, a middle and the last frame have the source's
`observation.state` and `action` (float32), `frame_index`, `episode_index`, `timestamp`
(`frame_index / fps`) and task string; camera frames decode to (3, H, W); the episodes
metadata keeps each episode's operator and proficiency; `meta.stats` holds the state's mean
over the source frames. Exits 1 on the first mismatch.
"""

import argparse
import os
import sys

os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import export_source as src  # noqa: E402

try:
    import numpy as np
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
except ImportError as e:  # pragma: no cover
    sys.exit(f"check_lerobot: {e}; pip install lerobot mcap")


def fail(msg):
    print(f"check_lerobot: FAILED: {msg}", file=sys.stderr)
    sys.exit(1)


def check(cond, msg):
    if not cond:
        fail(msg)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("out")
    p.add_argument("--source", required=True, help="the dataset that was exported")
    p.add_argument("--embodiment")
    p.add_argument("--repo-id", default="corral/export")
    args = p.parse_args()

    episodes = src.exported(src.read_episodes(args.source), args.embodiment)
    check(episodes, f"{args.source}: no episodes to compare")
    ds = LeRobotDataset(args.repo_id, root=args.out)
    frames = sum(len(e["steps"]) for e in episodes)
    check(ds.num_episodes == len(episodes), f"{ds.num_episodes} episodes, source has {len(episodes)}")
    check(ds.num_frames == frames, f"{ds.num_frames} frames, source has {frames}")
    check(len(ds) == frames, f"len(ds) = {len(ds)}, source has {frames} frames")
    fps = ds.fps
    camera_keys = ds.meta.camera_keys
    meta_eps = ds.meta.episodes
    start = 0
    checked = 0
    tasks = set()
    for e_index, e in enumerate(episodes):
        tags, steps = e["tags"], e["steps"]
        ep = meta_eps[e_index]
        check(ep["length"] == len(steps), f"episode {e_index}: length {ep['length']} != {len(steps)}")
        check(ep["dataset_from_index"] == start, f"episode {e_index}: dataset_from_index {ep['dataset_from_index']}")
        check(ep["operator_id"] == tags["operator_id"], f"episode {e_index}: operator_id {ep['operator_id']!r}")
        check(ep["proficiency"] == tags["proficiency"], f"episode {e_index}: proficiency {ep['proficiency']!r}")
        check(ep["corral_episode_id"] == tags["episode_id"], f"episode {e_index}: corral_episode_id")
        expected_actions = src.commanded_actions(steps, tags)
        for k in sorted({0, 1, len(steps) // 2, len(steps) - 1} & set(range(len(steps)))):
            item = ds[start + k]
            step = steps[k]
            where = f"{tags['episode_id']} frame {k}"
            state = item["observation.state"].numpy()
            expected = np.array(src.state_vector(step), dtype=np.float32)
            check(state.shape == expected.shape and np.array_equal(state, expected),
                  f"{where}: observation.state {state} != {expected}")
            action = item["action"].numpy()
            expected = np.array(expected_actions[k], dtype=np.float32)
            check(action.shape == expected.shape and np.array_equal(action, expected),
                  f"{where}: action {action} != {expected}")
            check(int(item["frame_index"]) == k, f"{where}: frame_index {int(item['frame_index'])}")
            check(int(item["episode_index"]) == e_index, f"{where}: episode_index {int(item['episode_index'])}")
            check(abs(float(item["timestamp"]) - k / fps) < 1e-5, f"{where}: timestamp {float(item['timestamp'])}")
            check(item["task"] == src.task_string(tags), f"{where}: task {item['task']!r} != {src.task_string(tags)!r}")
            tasks.add(item["task"])
            for key in camera_keys:
                cam = key.split(".")[-1]
                image = next(i for i in step["images"] if i["camera"] == cam)
                shape = tuple(item[key].shape)
                check(shape == (3, image["height"], image["width"]), f"{where}: {key} shape {shape}")
            checked += 1
        start += len(steps)
    all_states = np.array([src.state_vector(s) for e in episodes for s in e["steps"]], dtype=np.float64)
    mean = np.asarray(ds.meta.stats["observation.state"]["mean"], dtype=np.float64)
    check(np.allclose(mean, all_states.mean(axis=0), rtol=1e-9, atol=1e-9),
          f"stats mean {mean} != source mean {all_states.mean(axis=0)}")
    print(f"check_lerobot: LeRobotDataset loaded {ds.num_episodes} episodes, {ds.num_frames} frames "
          f"at {fps} fps, robot_type {ds.meta.robot_type}, cameras {camera_keys}; {checked} frames "
          f"compared (state, action, indices, timestamp, task); tasks {sorted(tasks)}; "
          f"operator/proficiency columns and state mean match: ok")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Checks a `corral dataset export robomimic` output with h5py against the source dataset, read
independently with the PyPI `mcap` package (tests/export_source.py).

Usage:
    python3 tests/check_robomimic.py OUT_DIR --source DATASET [--expect-files N]

For every (embodiment, task) of the source it opens `<embodiment>-<task>.hdf5` and checks: one
`data/demo_<i>` per episode in commit order with `num_samples` equal to its length, `data`'s
`total` and `env_args` (JSON naming the task), `actions`, `rewards`, `dones`, `states` and the
`obs/` arrays equal to the source step records, camera images shaped (N, H, W, 3) uint8, and
`mask/<key>` lists per operator (`operator_<id>`) and per proficiency (worse, okay, better and
their unions) equal to what the episodes' tags say. Exits 1 on the first mismatch.

Needs `pip install h5py mcap`.
"""

import argparse
import json
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import export_source as src  # noqa: E402

try:
    import h5py
    import numpy as np
except ImportError as e:  # pragma: no cover
    sys.exit(f"check_robomimic: {e}; pip install h5py mcap")

UNIONS = {
    "worse": ["worse"], "okay": ["okay"], "better": ["better"],
    "worse_okay": ["worse", "okay"], "okay_better": ["okay", "better"],
    "worse_better": ["worse", "better"],
}


def fail(msg):
    print(f"check_robomimic: FAILED: {msg}", file=sys.stderr)
    sys.exit(1)


def check(cond, msg):
    if not cond:
        fail(msg)


def file_part(name):
    return re.sub(r"[^A-Za-z0-9._-]", "_", name)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("out_dir")
    p.add_argument("--source", required=True, help="the dataset that was exported")
    p.add_argument("--expect-files", type=int)
    args = p.parse_args()

    episodes = src.exported(src.read_episodes(args.source))
    check(episodes, f"{args.source}: no episodes to compare")
    groups = {}
    for e in episodes:
        groups.setdefault((e["tags"]["embodiment"], e["tags"]["task_id"]), []).append(e)
    files = sorted(n for n in os.listdir(args.out_dir) if n.endswith(".hdf5"))
    expected_files = sorted(f"{file_part(a)}-{file_part(b)}.hdf5" for a, b in groups)
    check(files == expected_files, f"files {files}, expected {expected_files}")
    if args.expect_files is not None:
        check(len(files) == args.expect_files, f"{len(files)} files, expected {args.expect_files}")

    demos_total, frames_total, keys_seen = 0, 0, set()
    for (embodiment, task), eps in sorted(groups.items()):
        path = os.path.join(args.out_dir, f"{file_part(embodiment)}-{file_part(task)}.hdf5")
        with h5py.File(path, "r") as f:
            data = f["data"]
            check(len(data.keys()) == len(eps), f"{path}: {len(data.keys())} demos, source has {len(eps)}")
            total = sum(len(e["steps"]) for e in eps)
            check(int(data.attrs["total"]) == total, f"{path}: total {data.attrs['total']} != {total}")
            env_args = json.loads(data.attrs["env_args"])
            check(env_args["env_name"] == task, f"{path}: env_name {env_args['env_name']!r}")
            check(env_args["env_kwargs"]["embodiment"] == embodiment, f"{path}: env_kwargs embodiment")
            expected_masks = {}
            for i, e in enumerate(eps):
                tags, steps = e["tags"], e["steps"]
                name = f"demo_{i}"
                demo = data[name]
                n = len(steps)
                where = f"{path}:{name} ({tags['episode_id']})"
                check(int(demo.attrs["num_samples"]) == n, f"{where}: num_samples {demo.attrs['num_samples']} != {n}")
                check(demo.attrs["episode_id"] == tags["episode_id"], f"{where}: episode_id attr")
                check(demo.attrs["operator_id"] == tags["operator_id"], f"{where}: operator_id attr")
                actions = demo["actions"][()]
                check(actions.shape[0] == n, f"{where}: actions shape {actions.shape}")
                states = demo["states"][()]
                joint_pos = demo["obs/robot0_joint_pos"][()]
                rewards = demo["rewards"][()]
                dones = demo["dones"][()]
                check(int(dones[-1]) == 1 and int(dones[:-1].sum()) == 0, f"{where}: dones {dones}")
                expected_actions = src.commanded_actions(steps, tags)
                for k, step in enumerate(steps):
                    expected_state = src.state_vector(step) + src.object_vector(step)
                    check(src.close(list(states[k]), expected_state, 1e-12), f"{where}: states[{k}]")
                    check(src.close(list(joint_pos[k]), [float(x) for x in step["state"]["joint_positions"]], 1e-12),
                          f"{where}: obs/robot0_joint_pos[{k}]")
                    check(src.close(list(actions[k]), expected_actions[k], 1e-12), f"{where}: actions[{k}]")
                    check(abs(float(rewards[k]) - float(step["reward"])) <= 1e-12, f"{where}: rewards[{k}]")
                for image in steps[0]["images"]:
                    if image["encoding"] == "png_depth_mm16":
                        continue
                    ds = demo[f"obs/{image['camera']}_image"]
                    check(ds.dtype == np.uint8 and ds.shape == (n, image["height"], image["width"], 3),
                          f"{where}: {image['camera']}_image is {ds.dtype} {ds.shape}")
                for key, members in UNIONS.items():
                    if tags["proficiency"] in members:
                        expected_masks.setdefault(key, []).append(name)
                expected_masks.setdefault(f"operator_{tags['operator_id']}", []).append(name)
                demos_total += 1
                frames_total += n
            got = {k: [d.decode() for d in f["mask"][k][()]] for k in f["mask"].keys()}
            check(got == expected_masks, f"{path}: masks {got}, expected {expected_masks}")
            for k in f["mask"].keys():
                check(f["mask"][k].dtype.kind == "S", f"{path}: mask/{k} is {f['mask'][k].dtype}, not fixed-length bytes")
            keys_seen.update(got)
    print(f"check_robomimic: {len(files)} files, {demos_total} demos, {frames_total} frames, "
          f"filter keys [{', '.join(sorted(keys_seen))}]: ok")


if __name__ == "__main__":
    main()

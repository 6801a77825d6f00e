"""Fuzz every loader with mutated files: each must load or raise HandEyeError; never crash, hang or blow up.

Each mutated file is loaded in a worker process with an address-space limit (so a header claiming a
billion frames cannot allocate without bound) and a per-file time limit. A worker that dies (signal) or
exceeds its time is recorded as a crash or a hang; an exception other than HandEyeError is a failure.

    python benchmarks/fuzz_loaders.py --count 2000 [--loaders recording,estimate,...] [--seed 0]
"""

from __future__ import annotations

import argparse
import collections
import importlib
import json
import multiprocessing as mp
import os
import random
import resource
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

MEMORY_LIMIT_BYTES = 4 << 30
TIME_LIMIT_S = 20.0


# --------------------------------------------------------------------------- seed files per loader


def seed_recording(folder: Path) -> Path:
    import dataclasses

    import numpy as np
    from synthetic import synthetic_recording

    from handeye_opt import Target, save_recording

    rec = synthetic_recording(40, seed=0, miss_rate=0.2)
    rng = np.random.default_rng(0)
    rec = dataclasses.replace(
        rec,
        images=rng.integers(0, 256, (40, 12, 16), dtype=np.uint8),
        T_base_ecm=rec.T_ecm_psm["psm1"],
        target=Target(rec.T_ecm_psm["psm2"], np.arange(40) % 2 == 0),
    )
    return save_recording(rec, folder / "seed-recording.h5")


def seed_estimate(folder: Path) -> Path:
    import numpy as np

    from handeye_opt import Estimate, save_estimate

    T = np.broadcast_to(np.eye(4), (30, 4, 4))
    est = Estimate(
        "pnp",
        T,
        np.zeros(30),
        online=True,
        T_cam_ecm_predicted=T,
        covariance=np.broadcast_to(np.eye(6), (30, 6, 6)),
        psm_correction_m={"psm1": np.full((30, 3), 1e-3), "psm2": np.full((30, 3), -1e-3)},
        params={"a": 1},
        diagnostics={"b": [1, 2]},
    )
    return save_estimate(est, folder / "seed-estimate.h5")


def seed_pose_csv(folder: Path) -> Path:
    """An exported estimate: poses, covariance diagonal and two arms' shifts."""
    from handeye_opt import load_estimate
    from handeye_opt.exporters import export_estimate

    return export_estimate(load_estimate(seed_estimate(folder)), folder / "seed-poses.csv", "csv")


def _load_pose_csv(path: str) -> object:
    from handeye_opt.exporters import read_csv

    return read_csv(path, with_psm_correction=True)


def seed_camera_yaml(folder: Path) -> Path:
    from synthetic import DVRK_HD

    from handeye_opt.camera import save_ros_yaml

    path = folder / "seed-camera.yaml"
    save_ros_yaml(DVRK_HD, path)
    return path


def seed_camera_opencv(folder: Path) -> Path:
    from synthetic import DVRK_HD

    from handeye_opt.camera import save_opencv_yaml

    path = folder / "seed-camera-cv.yaml"
    save_opencv_yaml(DVRK_HD, path)
    return path


def seed_dlc_csv(folder: Path) -> Path:
    import test_importers_dlc as dlc  # the test suite's writer of DeepLabCut's three-row header

    return dlc.single_csv(folder / "seed-dlc.csv")


def seed_dlc_h5(folder: Path) -> Path:
    import numpy as np
    import pandas as pd

    columns = pd.MultiIndex.from_product(
        [["DLC_resnet50"], ["tip", "shaft"], ["x", "y", "likelihood"]], names=["scorer", "bodyparts", "coords"]
    )
    values = np.random.default_rng(0).uniform(0, 500, (30, 6))
    values[:, 2::3] /= 500.0  # likelihoods in [0, 1]
    path = folder / "seed-dlc.h5"
    pd.DataFrame(values, columns=columns).to_hdf(path, key="df_with_missing", format="table")
    return path


def seed_ethz_csv(folder: Path) -> Path:
    from handeye_opt.importers import load_ethz_csv

    source = SHARED / "ethz_robot_arm" / "robot_arm_complete_bag_color_and_ir_target_ir.csv"
    stream = load_ethz_csv(source)
    path = folder / "seed-ethz.csv"
    path.write_text("\n".join(source.read_text().splitlines()[:60]) + "\n")
    assert len(stream)
    return path


def seed_moveit_json(folder: Path) -> Path:
    path = folder / "seed-moveit.json"
    path.write_bytes(
        (SHARED / "moveit_calibration" / "pose_samples.json").read_bytes()[:4000].rsplit(b"]]]", 1)[0] + b"]]]]"
    )
    return path


def seed_tabb_txt(folder: Path) -> Path:
    lines = (SHARED / "tabb_ds1" / "robot_cali.txt").read_text().splitlines()
    path = folder / "seed-tabb.txt"
    path.write_text("\n".join(["5", *lines[1:25]]) + "\n")
    return path


def seed_rosbag(folder: Path) -> Path:
    import test_importers_rosbag as bags  # the test suite's ROS 1 bag writer (rosbags)

    return bags.write_measured_bag(folder / "seed.bag", 1)


def seed_checkpoint(folder: Path) -> Path:
    from learned_synthetic import recording_with_images

    from comparisons.learned import TrainConfig, train

    rec = recording_with_images(64, 0)
    config = TrainConfig().with_overrides({"epochs": 1, "sequence_length": 16, "stride": 16})
    return train(config, [rec], [], progress=False).save(folder / "seed-model.pt")


def _load_bag(path: str) -> object:
    from handeye_opt.importers import import_dvrk_bag

    return import_dvrk_bag(path, psms=("PSM1",))


def _load_model(path: str) -> object:
    from comparisons.learned import load_model

    return load_model(path)


SHARED = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "real"

LOADERS: dict[str, tuple[str, Callable[[Path], Path]]] = {
    "recording": ("handeye_opt.recording_io:load_recording", seed_recording),
    "estimate": ("handeye_opt.estimate:load_estimate", seed_estimate),
    "pose-csv": ("fuzz_loaders:_load_pose_csv", seed_pose_csv),
    "camera-ros": ("handeye_opt.camera:load_camera", seed_camera_yaml),
    "camera-opencv": ("handeye_opt.camera:load_camera", seed_camera_opencv),
    "dlc-csv": ("handeye_opt.importers:read_dlc", seed_dlc_csv),
    "dlc-h5": ("handeye_opt.importers:read_dlc", seed_dlc_h5),
    "ethz-csv": ("handeye_opt.importers:load_ethz_csv", seed_ethz_csv),
    "moveit-json": ("handeye_opt.importers:load_moveit_samples", seed_moveit_json),
    "tabb-txt": ("handeye_opt.importers:load_tabb_robot_cali", seed_tabb_txt),
    "rosbag1": ("fuzz_loaders:_load_bag", seed_rosbag),
    "checkpoint": ("fuzz_loaders:_load_model", seed_checkpoint),
}


# --------------------------------------------------------------------------- mutations


def mutate_bytes(data: bytes, rng: random.Random) -> bytes:
    """One of: flip bits, overwrite a run with random/extreme bytes, truncate, duplicate a block."""
    buf = bytearray(data)
    kind = rng.choice(["flip", "run", "truncate", "extreme", "splice"])
    if kind == "flip":
        for _ in range(rng.randint(1, 16)):
            i = rng.randrange(len(buf))
            buf[i] ^= 1 << rng.randrange(8)
    elif kind == "run":
        i = rng.randrange(len(buf))
        n = rng.randint(1, 64)
        buf[i : i + n] = bytes(rng.randrange(256) for _ in range(min(n, len(buf) - i)))
    elif kind == "truncate":
        buf = buf[: rng.randrange(len(buf))]
    elif kind == "extreme":  # plant a huge little-endian integer (sizes, dimensions)
        i = rng.randrange(max(1, len(buf) - 8))
        buf[i : i + 8] = rng.choice([2**31 - 1, 2**32 - 1, 10**9, 2**63 - 1]).to_bytes(8, "little")
    else:
        i, j = sorted(rng.randrange(len(buf)) for _ in range(2))
        buf[j:j] = buf[i : i + rng.randint(1, 256)]
    return bytes(buf)


# --------------------------------------------------------------------------- worker


def _worker(target: str, paths: list[str], queue: mp.Queue) -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT_BYTES, MEMORY_LIMIT_BYTES))
    import logging

    logging.disable(logging.CRITICAL)
    from handeye_opt.errors import HandEyeError

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    module, func = target.split(":")
    load = getattr(importlib.import_module(module), func)
    for path in paths:
        queue.put(("start", path))
        try:
            load(path)
            queue.put(("loaded", path))
        except HandEyeError:
            queue.put(("rejected", path))
        except MemoryError:
            queue.put(("memory", path))
        except Exception as exc:  # noqa: BLE001 - this is what the fuzzer looks for
            queue.put(("failed", f"{path}: {type(exc).__name__}: {exc}"))
    queue.put(("done", ""))


def fuzz_loader(name: str, count: int, seed: int, folder: Path) -> dict:
    target, make_seed = LOADERS[name]
    seed_path = make_seed(folder)
    module, func = target.split(":")
    getattr(importlib.import_module(module), func)(str(seed_path))  # the unmutated seed must load
    data = seed_path.read_bytes()
    rng = random.Random(seed)
    paths = []
    for k in range(count):
        path = folder / f"{name}-{k}{seed_path.suffix}"
        path.write_bytes(mutate_bytes(data, rng))
        paths.append(str(path))
    outcomes: collections.Counter = collections.Counter()
    failures: list[str] = []
    pending = list(paths)
    ctx = mp.get_context("spawn")
    while pending:
        queue = ctx.Queue()
        proc = ctx.Process(target=_worker, args=(target, pending, queue), daemon=True)
        proc.start()
        current, finished = None, set()
        while True:
            try:
                kind, value = queue.get(timeout=TIME_LIMIT_S)
            except Exception:  # queue.Empty: the worker hangs or died silently
                kind, value = ("hang" if proc.is_alive() else "crash"), current
            if kind == "start":
                current = value
                continue
            if kind == "done":
                break
            if kind in ("hang", "crash"):
                outcomes[kind] += 1
                failures.append(f"{kind}: {value}")
                finished.add(value)
                proc.kill()
                break
            path = value.split(": ")[0] if kind == "failed" else value
            outcomes[kind] += 1
            finished.add(path)
            if kind == "failed":
                failures.append(value)
        proc.join(5)
        pending = [p for p in pending if p not in finished and p != current]
    return {"loader": name, "tried": count, "outcomes": dict(outcomes), "failures": failures[:20]}


def run(names: list[str], count: int, seed: int) -> list[dict]:
    with tempfile.TemporaryDirectory() as tmp:
        return [fuzz_loader(name, count, seed, Path(tmp)) for name in names]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=1000, help="mutated files per loader")
    parser.add_argument("--loaders", default=",".join(LOADERS), help=f"comma-separated, of {', '.join(LOADERS)}")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", help="also write the results to this JSON file")
    args = parser.parse_args()
    start = time.perf_counter()
    results = run(args.loaders.split(","), args.count, args.seed)
    print(
        f"{'loader':<16} {'tried':>6} {'loaded':>7} {'rejected':>9} {'failed':>7} {'memory':>7} "
        f"{'crash':>6} {'hang':>5}"
    )
    for r in results:
        o = r["outcomes"]
        print(
            f"{r['loader']:<16} {r['tried']:>6} {o.get('loaded', 0):>7} {o.get('rejected', 0):>9} "
            f"{o.get('failed', 0):>7} "
            f"{o.get('memory', 0):>7} {o.get('crash', 0):>6} {o.get('hang', 0):>5}"
        )
        for failure in r["failures"]:
            print(f"    {failure}")
    print(f"{time.perf_counter() - start:.1f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    bad = sum(r["outcomes"].get(k, 0) for r in results for k in ("failed", "memory", "crash", "hang"))
    return 1 if bad else 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())

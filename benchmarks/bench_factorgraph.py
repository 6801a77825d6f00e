"""Benchmark of gtsam-window and gtsam-batch: latency, accuracy against pnp, bound ratios, coverage.

Prints four tables:

1. per-frame latency of gtsam-window (everything a frame costs: its factors, the update, reading the
   estimate and its covariance) at L = 30 and L = 100: median, p95, max (ms) and the real-time factor;
2. accuracy per preset and seed (simulator presets, and the synthetic constant / drifting rigs):
   causal clean-pixel reprojection RMS (px), 3-D tip error RMS (mm), reference-point error RMS (px)
   for pnp, gtsam-window (causal) and gtsam-batch;
3. ratios to the physical limits on the synthetic rig: gtsam-batch / Cramer-Rao bound (constant), causal
   gtsam-window / smooth-drift posterior bound (drifting);
4. the fraction of frames whose truth lies inside the 95 % marginal ellipsoid, over seeds.

Usage: ``python benchmarks/bench_factorgraph.py [--seeds 3] [--frames 2000] [--preset-frames 3000]``
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from factorgraph_synthetic import synthetic_recording  # noqa: E402

from handeye_opt.factorgraph import bounds  # noqa: E402
from handeye_opt.geometry import inverse, se3_log  # noqa: E402
from handeye_opt.methods import StreamSpec, get_method  # noqa: E402
from handeye_opt.scoring import frame_errors, reference_errors_px, score  # noqa: E402

CHI2_6_95 = 12.5916
SIGMA_PX = 2.5
PRESETS = ("glove-suturing", "prostatectomy")
EXACT = {"sigma_px": SIGMA_PX}
"""The synthetic rig's kinematics are exact: its residual scale is the detector's 2.5 px."""
SYNTHETIC_WINDOW = {**EXACT, "motion_model": "smooth"}
"""The synthetic drifting rig drifts smoothly: the window runs the smooth model there."""


def rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean(np.asarray(values) ** 2)))


def latency_table(frames: int) -> None:
    """Wall time as ``Estimate.latency_s`` records it, and the thread's CPU time (unaffected by other load)."""
    print(f"\n## 1. gtsam-window per-frame latency (synthetic drifting rig, {frames} frames at 30 Hz)")
    print(f"load average at start: {' '.join(f'{v:.2f}' for v in os.getloadavg())} on {os.cpu_count()} cores")
    print(
        "| motion model | L | wall median / p95 / max ms | CPU median / p95 / max ms | real-time factor (wall, CPU) |"
    )
    print("|---|---|---|---|---|")
    recording, _ = synthetic_recording(frames, seed=0, drift=True)
    method = get_method("gtsam-window")
    dt_ms = 1e3 * recording.duration_s / (recording.n_frames - 1)
    for motion in ("smooth", "random-walk"):
        for window in (30, 100):
            session = method.open_session(
                StreamSpec.from_recording(recording), **{**SYNTHETIC_WINDOW, "window": window, "motion_model": motion}
            )
            wall, cpu = [], []
            for frame in recording.frames():
                w0, c0 = time.perf_counter(), time.thread_time()
                session.update(frame)
                cpu.append(time.thread_time() - c0)
                wall.append(time.perf_counter() - w0)
            wall_ms, cpu_ms = np.array(wall[window:]) * 1e3, np.array(cpu[window:]) * 1e3  # full-window frames
            print(
                f"| {motion} | {window} | {_stats(wall_ms)} | {_stats(cpu_ms)} | "
                f"{dt_ms * len(wall_ms) / wall_ms.sum():.0f}x, {dt_ms * len(cpu_ms) / cpu_ms.sum():.0f}x |"
            )


def _stats(ms: np.ndarray) -> str:
    return f"{np.median(ms):.3f} / {np.percentile(ms, 95):.3f} / {ms.max():.2f}"


def _scores(recording, estimate) -> tuple[float, float, float, float]:
    s = score(estimate, recording)
    ref = frame_errors(estimate, recording)["handeye"]["reference_px"]
    return s.overall["reproj_clean_px"].rms, s.overall["tip_error_mm"].rms, rms(ref), rms(ref[100:])


def accuracy_table(seeds: int, frames: int, preset_frames: int, only: list[str] | None = None) -> None:
    from handeye_opt.sim import simulate

    print("\n## 2. Accuracy per recording and seed (causal for gtsam-window)")
    print("clean px / tip mm / reference px [reference px from frame 100] (RMS over frames; causal scoring")
    print("includes the first frames, before the window has initialised)")
    print("| recording | seed | pnp | gtsam-window | gtsam-batch | window s | batch s |")
    print("|---|---|---|---|---|---|---|")
    # presets: the defaults; the synthetic rig (exact kinematics, no ISI roll): the detector's noise and roll 0
    presets = [(p, lambda seed, p=p: simulate(p, frames=preset_frames, seed=seed), {}, {}) for p in PRESETS]
    synthetic = [
        ("synthetic-constant", lambda seed: synthetic_recording(frames, seed)[0], EXACT, SYNTHETIC_WINDOW),
        ("synthetic-drift", lambda seed: synthetic_recording(frames, seed, drift=True)[0], EXACT, SYNTHETIC_WINDOW),
    ]
    for name, make, batch_params, window_params in presets + synthetic:
        if only and name not in only:
            continue
        for seed in range(seeds):
            recording = make(seed)
            cells, times = [], []
            for method, params in (("pnp", {}), ("gtsam-window", window_params), ("gtsam-batch", batch_params)):
                start = time.perf_counter()
                try:
                    estimate = get_method(method).solve(recording, **params)
                except Exception as exc:  # a benchmark row must not stop the table
                    cells.append(f"failed: {type(exc).__name__}")
                    times.append(time.perf_counter() - start)
                    continue
                times.append(time.perf_counter() - start)
                clean, tip, ref, ref_late = _scores(recording, estimate)
                cells.append(f"{clean:.2f} / {tip:.2f} / {ref:.2f} [{ref_late:.2f}]")
            print(f"| {name} | {seed} | {' | '.join(cells)} | {times[1]:.1f} | {times[2]:.1f} |")


def bound_table(seeds: int, frames: int) -> tuple[list, list]:
    print(f"\n## 3. Ratios to the physical limits (synthetic rig, {frames} frames, sigma 2.5 px, 5 % outliers)")
    print("| seed | batch ref px | CRB px | batch/CRB | window causal px (N/4:) | posterior bound px | window/bound |")
    print("|---|---|---|---|---|---|---|")
    batch_sq, crb_sq, window_sq, bound_sq = [], [], [], []
    coverage: dict[str, list] = {"window-constant": [], "window-drift": [], "batch-constant": [], "batch-drift": []}
    for seed in range(seeds):
        constant, inliers_c = synthetic_recording(frames, seed)
        drift, inliers_d = synthetic_recording(frames, seed, drift=True)
        batch = get_method("gtsam-batch").solve(constant, **EXACT)
        crb = bounds.constant_bound(constant, SIGMA_PX, inliers_c).reference_px
        batch_err = rms(reference_errors_px(batch.T_cam_ecm, constant.truth.T_cam_ecm, constant))
        window = get_method("gtsam-window").solve(drift, **SYNTHETIC_WINDOW)
        start = frames // 4
        window_err = rms(frame_errors(window, drift)["handeye"]["reference_px"][start:])
        bound = bounds.smooth_drift_bound(drift, SIGMA_PX, inliers=inliers_d).steady_state_px(start)
        batch_sq.append(batch_err**2)
        crb_sq.append(crb**2)
        window_sq.append(window_err**2)
        bound_sq.append(bound**2)
        print(
            f"| {seed} | {batch_err:.3f} | {crb:.3f} | {batch_err / crb:.2f} | {window_err:.3f} | {bound:.3f} | "
            f"{window_err / bound:.2f} |"
        )
        coverage["batch-constant"].append(_inside(batch, constant))
        coverage["window-drift"].append(_inside(window, drift))
        coverage["window-constant"].append(
            _inside(get_method("gtsam-window").solve(constant, **SYNTHETIC_WINDOW), constant)
        )
        coverage["batch-drift"].append(_inside(get_method("gtsam-batch").solve(drift, **EXACT), drift))
    print(
        f"| all (RMS) | {np.sqrt(np.mean(batch_sq)):.3f} | {np.sqrt(np.mean(crb_sq)):.3f} | "
        f"{np.sqrt(np.mean(batch_sq) / np.mean(crb_sq)):.2f} | {np.sqrt(np.mean(window_sq)):.3f} | "
        f"{np.sqrt(np.mean(bound_sq)):.3f} | {np.sqrt(np.mean(window_sq) / np.mean(bound_sq)):.2f} |"
    )
    print("\n## 4. 95 % ellipsoid coverage (fraction of frames with the truth inside, all seeds)")
    print("| estimate | coverage | frames |")
    print("|---|---|---|")
    for name, parts in coverage.items():
        inside = np.concatenate(parts)
        print(f"| {name} | {inside.mean():.3f} | {inside.size} |")
    return batch_sq, window_sq


def _inside(estimate, recording, skip: int = 100) -> np.ndarray:
    """Whether ``Log(T_hat^-1 T_true)`` is within the 95 % ellipsoid of the covariance, per frame (after ``skip``)."""
    T_hat, cov = estimate.T_cam_ecm[skip:], estimate.covariance[skip:]
    xi = se3_log(inverse(T_hat) @ recording.truth.T_cam_ecm[skip:])
    d2 = np.einsum("ni,nij,nj->n", xi, np.linalg.inv(cov), xi)
    return d2 <= CHI2_6_95


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--frames", type=int, default=2000, help="frames of the synthetic recordings")
    parser.add_argument("--preset-frames", type=int, default=3000, help="frames of the simulator presets")
    parser.add_argument("--skip", nargs="*", default=[], choices=["latency", "accuracy", "bounds"])
    parser.add_argument("--cases", nargs="*", default=None, help="accuracy rows to run (default: all)")
    args = parser.parse_args()
    if "latency" not in args.skip:
        latency_table(args.frames)
    if "accuracy" not in args.skip:
        accuracy_table(args.seeds, args.frames, args.preset_frames, args.cases)
    if "bounds" not in args.skip:
        bound_table(args.seeds, args.frames)


if __name__ == "__main__":
    main()

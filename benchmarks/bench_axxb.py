"""Benchmark: our AX=XB solvers against OpenCV's calibrateHandEye, error and time per solve, side by side.

For each N in 10, 20, 50, 100 poses (all pairs, eye-in-hand, 0.2 deg / 1 mm PnP noise and
0.05 deg / 0.2 mm hand noise) and each method: the median rotation and translation error over seeds,
and the best-of-repeats time per solve of

- ``api``: ``calibrate_hand_eye`` with its defaults (validation, gating, degeneracy and inversion
  checks, diagnostics) — what a user calls;
- ``core``: the solver alone on prebuilt motions — what ``cv2.calibrateHandEye`` does;
- ``cv``: ``cv2.calibrateHandEye`` through the adapter.

The three are timed in turns (see :func:`best_times`); the last line names the slowest ``api/cv``.

Run: ``python benchmarks/bench_axxb.py [--seeds 10]``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from functools import partial

import numpy as np

from baselines.axxb import METHODS, calibrate_hand_eye
from baselines.axxb.motions import relative_motions
from baselines.axxb.opencv_adapter import opencv_calibrate_hand_eye
from baselines.axxb.solvers import SOLVERS
from baselines.axxb.synthetic import synthetic_scene
from handeye_opt.geometry import rotation_error, translation_error

NOISE = {"noise_rot_deg": 0.2, "noise_trans_m": 1e-3, "hand_noise_rot_deg": 0.05, "hand_noise_trans_m": 2e-4}


def best_times(fns: tuple[Callable[[], object], ...], budget_s: float = 0.2, repeats: int = 5) -> list[float]:
    """Best-of-``repeats`` mean time (s) of each of ``fns``, over loops filling ``budget_s / repeats`` each.

    The functions take turns within every repeat, so a burst of load on the shared machine hits all
    of them alike instead of the one that happened to be running.
    """
    for fn in fns:
        fn()
    best = [np.inf] * len(fns)
    for _ in range(repeats):
        for k, fn in enumerate(fns):
            loops, start = 0, time.perf_counter()
            while (elapsed := time.perf_counter() - start) < budget_s / repeats or loops == 0:
                fn()
                loops += 1
            best[k] = min(best[k], elapsed / loops)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    args = parser.parse_args()
    header = (
        f"{'N':>4} {'method':<10} | {'rot ours':>8} {'rot cv':>8} {'ratio':>5} | {'mm ours':>8} {'mm cv':>8} "
        f"{'ratio':>5} | {'api ms':>7} {'core ms':>7} {'cv ms':>7} {'api/cv':>6} {'core/cv':>7}"
    )
    print(header)
    print("-" * len(header))
    worst = (0.0, 0, "")
    for n in (10, 20, 50, 100):
        scenes = [synthetic_scene(n, seed=seed, **NOISE) for seed in range(args.seeds)]
        for method in METHODS:
            err = []
            for s in scenes:
                ours = calibrate_hand_eye(s.T_base_hand, s.T_cam_target, method).X
                cv = opencv_calibrate_hand_eye(s.T_base_hand, s.T_cam_target, method)
                err.append(
                    [
                        np.rad2deg(rotation_error(ours, s.X)),
                        np.rad2deg(rotation_error(cv, s.X)),
                        1e3 * translation_error(ours, s.X),
                        1e3 * translation_error(cv, s.X),
                    ]
                )
            rot_o, rot_c, tr_o, tr_c = np.median(err, axis=0)
            s = scenes[0]
            motions = relative_motions(s.T_base_hand, s.T_cam_target)
            t_api, t_core, t_cv = best_times(
                (
                    partial(calibrate_hand_eye, s.T_base_hand, s.T_cam_target, method),
                    partial(SOLVERS[method], motions.A, motions.B),
                    partial(opencv_calibrate_hand_eye, s.T_base_hand, s.T_cam_target, method),
                )
            )
            worst = max(worst, (t_api / t_cv, n, method))
            print(
                f"{n:>4} {method:<10} | {rot_o:8.4f} {rot_c:8.4f} {rot_o / rot_c:5.2f} | {tr_o:8.3f} {tr_c:8.3f} "
                f"{tr_o / tr_c:5.2f} | {1e3 * t_api:7.3f} {1e3 * t_core:7.3f} {1e3 * t_cv:7.3f} "
                f"{t_api / t_cv:6.2f} {t_core / t_cv:7.2f}"
            )
    print("rot: median rotation error (deg); mm: median translation error; times best-of-5 per solve (ms)")
    print(f"slowest api/cv: {worst[0]:.2f} (N = {worst[1]}, {worst[2]})")


if __name__ == "__main__":
    main()

"""The comparison harness's own figures: runs per second by executor, re-tabulation time, the bound check.

Run: ``python benchmarks/bench_compare.py [--cases 8] [--seeds 200]`` (from the repository root).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from synthetic import synthetic_recording  # noqa: E402

from comparisons import CompareConfig, cases_from_files, compare  # noqa: E402
from comparisons.bounds import case_bound  # noqa: E402
from handeye_opt import save_recording, score, solve  # noqa: E402


def throughput(n_cases: int, frames: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        paths = [
            str(save_recording(synthetic_recording(frames, s, outlier_rate=0.05), folder / f"c{s}.h5"))
            for s in range(n_cases)
        ]
        cases = tuple(cases_from_files(paths))
        runs = [("in-process", {"workers": 1}), ("process pool x2", {"workers": 2})]
        try:
            import distributed  # noqa: F401

            runs.append(("dask local x2", {"workers": 2, "dask": "local"}))
        except ImportError:
            print("dask: not installed (pip install 'handeye-opt[dask]'), skipped")
        print(f"compare: {n_cases} cases x (pnp, gtsam-batch), {frames} frames each, no figures")
        for label, run in runs:
            config = CompareConfig(cases=cases, methods=("pnp", "gtsam-batch"), figures=False, **run)
            start = time.perf_counter()
            result = compare(config, folder / label.replace(" ", "_"), progress=False)
            wall = time.perf_counter() - start
            print(f"  {label:<16} {wall:7.2f} s  {result.summary.executed / wall:6.2f} runs/s (startup included)")
            start = time.perf_counter()
            compare(config, folder / label.replace(" ", "_"), progress=False)
            print(f"  {'':<16} re-run with every run saved: {time.perf_counter() - start:.2f} s")


def bound_check(seeds: int, frames: int) -> None:
    errors, bounds = [], []
    for seed in range(seeds):
        rec = synthetic_recording(frames, seed)
        bounds.append(case_bound(rec)["static"]["reference_px"])
        errors.append(score(solve(rec, "pnp"), rec).handeye["reference_px"].rms)
    ratio = np.sqrt(np.mean(np.square(errors)) / np.mean(np.square(bounds)))
    print(
        f"Cramer-Rao check: robust PnP over {seeds} seed{'' if seeds == 1 else 's'} x {frames} frames "
        "(sigma 2.5 px, no outliers):"
    )
    rms_error, rms_bound = np.sqrt(np.mean(np.square(errors))), np.sqrt(np.mean(np.square(bounds)))
    print(
        f"  RMS reference error {rms_error:.3f} px, bound {rms_bound:.3f} px, ratio {ratio:.3f} "
        f"(+- {1 / np.sqrt(2 * seeds):.3f} Monte-Carlo)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cases", type=int, default=8)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--seeds", type=int, default=200)
    args = parser.parse_args()
    throughput(args.cases, args.frames)
    bound_check(args.seeds, args.frames)


if __name__ == "__main__":
    main()

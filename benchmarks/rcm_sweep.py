"""How the AX=XB and RCM-aware solvers degrade as the calibration motion narrows: a sweep of motion range and noise.

Sessions come from the simulator's ``calibration-rcm`` and ``calibration-free`` presets (ChArUco views
rendered and detected by OpenCV), or, with ``--source synthetic``, from
:func:`baselines.rcm.synthetic_rcm_scene` (exact kinematics, Gaussian board-pose noise, RCM only).
Each range ``r`` scales the preset's rotations by ``r / 40``: ``calibration-rcm`` (ECM yaw 8, pitch
6, roll 40 deg half-ranges) pivots with roll ``+-r``; ``calibration-free`` tilts ``+-0.875 r`` and rolls
``+-1.5 r``; the synthetic scene yaws and pitches ``+-r / 5`` and rolls ``+-r``. Every method is scored
by :func:`handeye_opt.scoring.score` against the truth; a cell is the RMS over seeds of the hand-eye
rotation error (deg), translation error (mm) and reference-point reprojection error (px), with the
seeds a method refused as degenerate counted apart.

Usage::

    python benchmarks/rcm_sweep.py --out results/rcm-sweep [--seeds 3] [--ranges 40 20 10 5 2]
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from handeye_opt.atomic import atomic_write
from handeye_opt.errors import DegenerateMotionError, HandEyeError
from handeye_opt.methods import get_method
from handeye_opt.recording import Recording
from handeye_opt.scoring import score

METHODS: dict[str, tuple[str, dict]] = {
    "tsai": ("tsai", {}),
    "park": ("park", {}),
    "horaud": ("horaud", {}),
    "andreff": ("andreff", {}),
    "daniilidis": ("daniilidis", {}),
    "rcm-axis": ("rcm-axis", {}),
    "rcm-axis+fp": ("rcm-axis", {"fixed_point": True}),
    "rcm-adjoint": ("rcm-adjoint", {}),
}
SIM_NOISE = {"low": [], "high": ["calibration.image_noise=16", "calibration.blur_px=1.5"]}
"""Simulator noise levels: the preset (2 grey levels) and a noisy, blurred sensor."""
SYNTHETIC_NOISE = {"low": (0.05, 0.05), "high": (0.3, 0.5)}
"""Synthetic board-pose noise per axis: (deg, mm)."""
METRICS = (
    ("rotation_deg", "rotation error (deg)"),
    ("translation_mm", "translation error (mm)"),
    ("reference_px", "reference points (px)"),
)
RANGE_LABELS = {"rcm": "r = roll half-range (deg)", "free": "r (deg): roll half-range 1.5 r, tilt 0.875 r"}
"""What the plotted range ``r`` is in each session (see the module docstring)."""


@dataclass
class Cell:
    """Errors of one method over the seeds of one (session, noise, range)."""

    errors: dict[str, list[float]]
    refused: int = 0
    rejected: int = 0

    def rms(self, metric: str) -> float:
        """RMS over the solved seeds; ``inf`` if a reference point fell behind the camera (NaN from the scorer)."""
        values = np.asarray(self.errors[metric])
        if not values.size:
            return math.nan
        return float(np.sqrt(np.mean(values**2))) if np.isfinite(values).all() else math.inf


Results = dict[tuple[str, str, float], dict[str, Cell]]
"""Cells by (session, noise, range) and method."""


def sim_session(session: str, noise: str, range_deg: float, seed: int, views: int) -> Recording:
    """A simulated calibration recording with its motion scaled to ``range_deg``."""
    from handeye_opt.sim.simulate import simulate

    s = range_deg / 40.0
    if session == "rcm":
        overrides = [
            f"calibration.rcm_yaw_deg={8 * s}",
            f"calibration.rcm_pitch_deg={6 * s}",
            f"calibration.rcm_roll_deg={40 * s}",
        ]
    else:
        overrides = [f"calibration.free_rotation_deg={35 * s}", f"calibration.free_roll_deg={60 * s}"]
    overrides.append(f"calibration.n_views={views}")
    return simulate(f"calibration-{session}", seed=seed, overrides=overrides + SIM_NOISE[noise])


def synthetic_session(session: str, noise: str, range_deg: float, seed: int, views: int) -> Recording:
    """A synthetic RCM recording (exact kinematics, Gaussian board noise, 1 deg axis tilt)."""
    from baselines.rcm import synthetic_rcm_scene

    rot, trans = SYNTHETIC_NOISE[noise]
    scene = synthetic_rcm_scene(
        views,
        seed=seed,
        range_deg=range_deg / 5,
        roll_deg=range_deg,
        noise_rot_deg=rot,
        noise_trans_mm=trans,
        tilt_deg=1.0,
    )
    return scene.recording(f"synthetic-rcm-{range_deg:g}")


def run_sweep(
    source: str, sessions: list[str], ranges: list[float], seeds: int, views: int, progress: bool = True
) -> Results:
    """``{(session, noise, range): {method: Cell}}`` over ``seeds`` seeds."""
    make = sim_session if source == "sim" else synthetic_session
    noises = SIM_NOISE if source == "sim" else SYNTHETIC_NOISE
    results: Results = {}
    for session in sessions:
        for noise in noises:
            for range_deg in ranges:
                cells = {name: Cell({m: [] for m, _ in METRICS}) for name in METHODS}
                for seed in range(seeds):
                    recording = make(session, noise, range_deg, seed, views)
                    for name, (method, params) in METHODS.items():
                        try:
                            estimate = get_method(method).solve(recording, **params)
                        except DegenerateMotionError:
                            cells[name].refused += 1
                            continue
                        except HandEyeError as exc:  # e.g. the inversion check: counted, reported, not fatal
                            cells[name].rejected += 1
                            print(f"  {name} on {recording.name} seed {seed}: {exc}", file=sys.stderr)
                            continue
                        handeye = score(estimate, recording).handeye
                        for metric, _ in METRICS:
                            cells[name].errors[metric].append(handeye[metric].rms)
                results[(session, noise, range_deg)] = cells
                if progress:
                    finite = {n: c.rms("reference_px") for n, c in cells.items() if np.isfinite(c.rms("reference_px"))}
                    best = min(finite, key=finite.get) if finite else "none"
                    print(f"  {session:4s} {noise:4s} {range_deg:5g} deg: best {best}", file=sys.stderr)
    return results


def _cell_text(cell: Cell, metric: str, seeds: int) -> str:
    if cell.refused == seeds:
        return "degenerate"
    if cell.refused + cell.rejected == seeds:
        return "rejected"
    value = cell.rms(metric)
    text = "behind" if math.isinf(value) else f"{value:.3g}"
    text += f" ({cell.refused}/{seeds} degenerate)" if cell.refused else ""
    return text + (f" ({cell.rejected}/{seeds} rejected)" if cell.rejected else "")


def markdown_tables(results: Results, seeds: int) -> str:
    """One markdown table per metric: rows (session, noise, range), columns methods."""
    out = []
    header = "| session | noise | range (deg) | " + " | ".join(METHODS) + " |"
    rule = "|" + "---|" * (3 + len(METHODS))
    for metric, title in METRICS:
        out += [f"### {title}, RMS over {seeds} seed{'' if seeds == 1 else 's'}", "", header, rule]
        for (session, noise, range_deg), cells in results.items():
            row = " | ".join(_cell_text(cells[name], metric, seeds) for name in METHODS)
            out.append(f"| {session} | {noise} | {range_deg:g} | {row} |")
        out.append("")
    out.append(
        "`behind`: a reference point of some seed projects behind the camera (the answer is off by tens of "
        "degrees); `degenerate`: every seed refused with DegenerateMotionError; `rejected`: refused by another "
        "input check (printed on stderr)."
    )
    return "\n".join(out)


def plot(results: Results, path: Path, sessions: list[str], source: str) -> Path:
    """Rotation error and reference-point error against the range, one panel per session and metric."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    panels = [("rotation_deg", "rotation error (deg)"), ("reference_px", "reference points (px)")]
    fig, axes = plt.subplots(len(sessions), len(panels), figsize=(11, 4.2 * len(sessions)), squeeze=False)
    colours = plt.get_cmap("tab10")
    for row, session in enumerate(sessions):
        for col, (metric, label) in enumerate(panels):
            ax = axes[row][col]
            for k, name in enumerate(METHODS):
                for noise, style in (("low", "-"), ("high", "--")):
                    keys = sorted((key for key in results if key[0] == session and key[1] == noise), key=lambda t: t[2])
                    x = [key[2] for key in keys]
                    y = [results[key][name].rms(metric) for key in keys]
                    y = [v if np.isfinite(v) else np.nan for v in y]
                    ax.plot(x, y, style, marker="o", ms=3, color=colours(k), label=name if noise == "low" else None)
            ranges = sorted({key[2] for key in results})
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xticks(ranges, [f"{r:g}" for r in ranges])
            ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
            ax.invert_xaxis()
            ax.set_xlabel(f"{RANGE_LABELS[session]}; motion narrows to the right")
            ax.set_ylabel(label)
            ax.set_title(f"calibration-{session}" if source == "sim" else f"synthetic-{session}")
            ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=8, ncol=2)
    fig.suptitle("RMS over seeds; solid: low noise, dashed: high noise (missing: a point behind the camera)")
    fig.tight_layout()
    with atomic_write(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for rcm_sweep.md and rcm_sweep.png")
    parser.add_argument("--source", choices=("sim", "synthetic"), default="sim")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--views", type=int, default=40)
    parser.add_argument("--ranges", type=float, nargs="+", default=[40, 20, 10, 5, 2])
    parser.add_argument("--sessions", nargs="+", choices=("rcm", "free"), default=["rcm", "free"])
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.views < 3 or any(r <= 0 for r in args.ranges):
        parser.error("--seeds >= 1, --views >= 3 and positive --ranges are needed")
    sessions = ["rcm"] if args.source == "synthetic" else args.sessions
    logging.basicConfig(level=logging.ERROR)
    try:
        results = run_sweep(args.source, sessions, args.ranges, args.seeds, args.views)
    except HandEyeError as exc:
        print(f"rcm_sweep: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    table = markdown_tables(results, args.seeds)
    raw = [
        {
            "session": k[0],
            "noise": k[1],
            "range_deg": k[2],
            "method": name,
            "refused": c.refused,
            "rejected": c.rejected,
            **{m: [v if np.isfinite(v) else None for v in values] for m, values in c.errors.items()},
        }
        for k, cells in results.items()
        for name, c in cells.items()
    ]
    with atomic_write(args.out / "rcm_sweep.json", suffix=".json") as tmp:
        Path(tmp).write_text(json.dumps(raw, indent=1))
    figure = plot(results, args.out / "rcm_sweep.png", sessions, args.source)
    with atomic_write(args.out / "rcm_sweep.md", suffix=".md") as tmp:
        Path(tmp).write_text(f"# RCM sweep ({args.source}, {args.views} views)\n\n{table}\n![sweep]({figure.name})\n")
    print(table)
    print(f"table: {args.out / 'rcm_sweep.md'}\nplot: {figure}\nper-seed errors: {args.out / 'rcm_sweep.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

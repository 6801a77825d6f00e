"""``handeye-opt simulate``: write a simulated recording from a preset, a scenario file and overrides."""

from __future__ import annotations

import argparse
import time

from ..atomic import check_writable
from ..recording_io import save_recording
from .scenario import DEFAULT_PRESET, preset_names
from .simulate import simulate


def run(args: argparse.Namespace) -> int:
    """Simulate, save, and print a one-line summary."""
    check_writable(args.output, inputs=[args.scenario])
    start = time.perf_counter()
    recording = simulate(
        args.preset,
        frames=args.frames,
        seed=args.seed,
        images=args.images,
        overrides=args.set,
        progress=not args.quiet,
        scenario_file=args.scenario,
    )
    path = save_recording(recording, args.output)
    elapsed = time.perf_counter() - start
    sim = recording.meta.get("sim")
    if sim is not None:
        detail = f"tip error {sim['tip_error_rms_mm']:.2f} mm RMS, detection rate {100 * sim['detection_rate']:.1f} %"
    else:
        calibration = recording.meta["calibration"]
        detail = f"board detected in {calibration['detected_views']} of {calibration['views']} views"
    images = " with images" if recording.images is not None else ""
    print(f"{recording.name}: {recording.n_frames} frames{images}, {detail}; wrote {path} ({elapsed:.1f} s)")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` command."""
    presets = ", ".join(preset_names())
    p = subparsers.add_parser(
        "simulate",
        help="write a simulated recording",
        description=(
            "Simulate a dVRK recording (kinematics with realistic errors, tip detections, truth, optionally "
            f"rendered frames) from a preset ({presets}), a scenario TOML file and key=value overrides."
        ),
    )
    p.add_argument(
        "--preset", help=f"preset to start from: {presets} (default: the scenario file's preset, else {DEFAULT_PRESET})"
    )
    p.add_argument("--scenario", metavar="FILE.toml", help="scenario file whose values replace the preset's")
    p.add_argument("--frames", type=int, help="number of frames (default: the scenario's)")
    p.add_argument("--seed", type=int, default=0, help="random seed; the same seed gives identical arrays")
    p.add_argument("--images", action="store_true", help="render the video frames (grayscale, render.image_size)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a parameter, e.g. --set detector.sigma_px=2.0 --set ecm.mode=bursts (repeatable)",
    )
    p.add_argument("-o", "--output", required=True, metavar="REC.h5", help="recording file to write")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=run)

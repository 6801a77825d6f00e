"""``handeye-opt export EST.h5 --format FORMAT -o OUT``: an estimate in a file a robot or viewer reads."""

from __future__ import annotations

import argparse
import logging

from ..atomic import check_writable
from ..errors import ParameterError, ValidationError
from ..estimate import load_estimate
from ..recording_io import load_recording
from .formats import CONVENTIONS, FORMATS, STATISTICS, export_estimate
from .readers import read_psm_base

logger = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``export`` command."""
    parser = subparsers.add_parser(
        "export",
        help="write an estimate as dVRK JSON, ROS static-transform YAML, OpenCV YAML or per-frame CSV",
        description=(
            "Write the hand-eye T_cam_ecm of an estimate file. Static formats hold one transform: the last "
            "frame's by default (--statistic median|mean over frames). dvrk-json uses the dVRK's ISI camera "
            "convention (x left, y up) unless --convention opencv; the others use the OpenCV optical frame."
        ),
    )
    parser.add_argument("estimate", help="estimate file (.h5) written by `handeye-opt solve` or save_estimate")
    parser.add_argument("--format", "-f", required=True, choices=FORMATS, dest="fmt")
    parser.add_argument("-o", "--output", required=True, help="file to write (replaced atomically)")
    parser.add_argument("--statistic", choices=STATISTICS, help="static formats: the value over frames (default last)")
    parser.add_argument(
        "--which",
        choices=("estimate", "predicted", "smoothed"),
        default="estimate",
        help="per-frame series: the estimate, an online method's one-step-ahead prediction, or the smoothed value",
    )
    parser.add_argument("--convention", choices=CONVENTIONS, help="camera frame convention (default per format)")
    parser.add_argument("--recording", help="csv: the recording the estimate was made on (fills the time column)")
    parser.add_argument("--reference-frame", help="dvrk-json: reference-frame name (default camera)")
    parser.add_argument("--parent-frame", help="ros-yaml: parent frame id (default ECM)")
    parser.add_argument(
        "--child-frame", help="ros-yaml: child frame id (default camera_optical; camera with --convention isi)"
    )
    parser.add_argument(
        "--psm-base",
        metavar="FILE.json",
        help="dvrk-json: a PSM's base-frame JSON in the ECM tip frame; writes that PSM's base-frame in the camera",
    )
    parser.set_defaults(run=run)


# the options that apply to some formats only, by their argparse names, and those formats
_FORMAT_OPTIONS = {
    "statistic": ("dvrk-json", "ros-yaml", "opencv-yaml"),
    "recording": ("csv",),
    "reference_frame": ("dvrk-json",),
    "psm_base": ("dvrk-json",),
    "parent_frame": ("ros-yaml",),
    "child_frame": ("ros-yaml",),
}


def run(args: argparse.Namespace) -> int:
    for option, formats in _FORMAT_OPTIONS.items():
        if getattr(args, option) is not None and args.fmt not in formats:
            flag = "--" + option.replace("_", "-")
            raise ParameterError(f"export: {flag} is for {', '.join(formats)} only, not {args.fmt}; leave it out")
    check_writable(args.output, inputs=[args.estimate, args.recording, args.psm_base])
    estimate = load_estimate(args.estimate)
    time = None
    if args.recording:
        recording = load_recording(args.recording)
        if recording.n_frames != estimate.n_frames:
            raise ValidationError(
                f"{args.recording}: {recording.n_frames} frames but estimate {args.estimate} has {estimate.n_frames}; "
                "pass the recording the estimate was computed on"
            )
        if estimate.recording and recording.name != estimate.recording:
            logger.warning(
                "%s is recording %r, but the estimate was made on %r; its time column comes from %s",
                args.recording, recording.name, estimate.recording, args.recording,
            )  # fmt: skip
        time = recording.time
    T_ecm_base = read_psm_base(args.psm_base) if args.psm_base else None
    # the options given, each for its format; the others take export_estimate's defaults
    given = {option: getattr(args, option) for option in _FORMAT_OPTIONS if option not in ("recording", "psm_base")}
    given = {option: value for option, value in given.items() if value is not None}
    path = export_estimate(
        estimate, args.output, args.fmt, convention=args.convention, time=time, T_ecm_base=T_ecm_base,
        which=args.which, **given,
    )  # fmt: skip
    statistic = given.get("statistic", "last")
    start = estimate.start_frame if statistic != "last" else 0
    started = f", from frame {start}, where the method started" if start else ""
    what = "per-frame" if args.fmt == "csv" else f"{statistic} of {estimate.n_frames - start} frames{started}"
    print(f"wrote {path} ({args.fmt}, {what}, method {estimate.method})")
    if estimate.psm_correction_m and args.fmt == "csv":
        print("the CSV also holds the arms' kinematic shifts (columns PSM_bx, PSM_by, PSM_bz; m, ECM frame)")
    elif estimate.psm_correction_m:
        last = ", ".join(
            f"{psm} [{', '.join(f'{1e3 * v:.2f}' for v in shifts[-1])}] mm"
            for psm, shifts in estimate.psm_correction_m.items()
        )
        print(
            f"note: the estimate also corrects the arms' kinematics (last frame, ECM frame: {last}); a {args.fmt} "
            "file holds the hand-eye alone, so tips drawn with it and the recorded kinematics miss the correction "
            "(--format csv writes the shifts per frame; the estimate file keeps them too)"
        )
    return 0

"""The ``handeye-opt`` command line: core commands here, more from the ``handeye_opt.commands`` group.

Every command is a thin layer over a library call. User errors (``HandEyeError``) print one line on
stderr and exit with status 2; no traceback.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from importlib.metadata import entry_points
from typing import Any

from .. import __version__
from ..atomic import check_writable
from ..errors import HandEyeError, ParameterError, ValidationError
from ..estimate import load_estimate, save_estimate
from ..methods.registry import available_methods, broken_methods, get_method
from ..recording_io import load_recording
from ..scoring import DEFAULT_MIN_CONFIDENCE, score
from .format import jsonable, print_score, print_summary

COMMAND_GROUP = "handeye_opt.commands"
log = logging.getLogger("handeye_opt.cli")


def parse_params(pairs: Sequence[str]) -> dict[str, str]:
    """``["window=30", "robust=huber"]`` to a dict; a pair without ``=`` is an error."""
    out: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ParameterError(f"--param {pair!r}: expected key=value, e.g. --param window=30")
        out[key.strip()] = value.strip()
    return out


def cmd_info(args: argparse.Namespace) -> int:
    rec = load_recording(args.recording, validate=False)
    summary = rec.summary()
    try:
        rec.validate()
        problem = None
    except ValidationError as exc:  # described all the same: info is how a broken file is looked into
        problem = str(exc)
    summary["valid"] = problem is None
    if problem is not None:
        summary["problem"] = problem
    if args.json:
        print(json.dumps(jsonable(summary), indent=2))
    else:
        print_summary(summary)
        if problem is not None:
            print(f"not valid: {problem} (handeye-opt validate {args.recording} checks it)")
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    rec = load_recording(args.recording, validate=True)
    print(f"{args.recording}: valid ({rec.n_frames} frames, streams: {', '.join(rec.summary()['streams']) or 'none'})")
    return 0


def cmd_methods(args: argparse.Namespace) -> int:
    methods = {name: cls.describe() for name, cls in available_methods().items()}
    if args.json:
        print(json.dumps(jsonable(methods), indent=2))
        return 0
    width = max((len(n) for n in methods), default=4)
    for name, info in methods.items():
        kind = "online" if info["online"] else "batch"
        print(f"{name:<{width}}  {kind:<6}  needs {', '.join(info['requires']) or '-'}: {info['summary']}")
        if args.verbose:
            for key, p in info["params"].items():
                print(f"{'':<{width}}    {key} = {p['default']!r}: {p['help']}")
    if args.verbose:
        for name, target in broken_methods().items():
            print(f"{name:<{width}}  (fails to load: {target}; see the log above)")
    return 0


def cmd_solve(args: argparse.Namespace) -> int:
    if args.output is not None:
        check_writable(args.output, inputs=[args.recording])
    rec = load_recording(args.recording)
    method = get_method(args.method)
    estimate = method.solve(rec, **parse_params(args.param))
    if args.output is not None:
        save_estimate(estimate, args.output)
    result: dict[str, Any] = {"estimate": estimate.summary(), "output": args.output}
    if rec.has("truth") or (rec.has("keypoints") and rec.has("kinematics")):  # something to score against
        result["score"] = score(estimate, rec, min_confidence=args.min_confidence).to_dict()
    if args.json:
        print(json.dumps(jsonable(result), indent=2))
    else:
        lat = result["estimate"]["latency_ms"]
        print(
            f"{estimate.method} on {rec.name}: {estimate.n_frames} frames, latency median {lat['median']:.3f} ms, "
            f"p95 {lat['p95']:.3f} ms" + (f"; wrote {args.output}" if args.output is not None else "")
        )
        fit = _fit_line(estimate.diagnostics)
        if fit:
            print(fit)
        if "score" in result:
            print_score(result["score"])
    return 0


def _fit_line(diagnostics: dict[str, Any]) -> str | None:
    """How well a calibration method's X fits its motions (a real session has no truth to score against)."""
    rotation, translation = diagnostics.get("residual_rotation_deg_rms"), diagnostics.get("residual_translation_mm_rms")
    if rotation is None or translation is None:
        return None
    used = diagnostics.get("n_used", diagnostics.get("n_motions"))
    motions = f" over {used} motions" if used is not None else ""
    return f"  AX=XB residual {rotation:.3g} deg / {translation:.3g} mm RMS{motions}"


def cmd_score(args: argparse.Namespace) -> int:
    rec = load_recording(args.recording)
    estimate = load_estimate(args.estimate)
    result = score(
        estimate, rec, min_confidence=args.min_confidence, use_psm_correction=not args.kinematics_as_recorded
    ).to_dict()
    if args.json:
        print(json.dumps(jsonable(result), indent=2))
    else:
        print_score(result)
        if not (result["keypoints"] or result["handeye"]):
            print(
                f"  nothing to score against: {args.recording} has no truth and no detections (a real calibration "
                "session; `handeye-opt solve` prints its AX=XB residuals)"
            )
    return 0


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of the core commands and the commands of the ``handeye_opt.commands`` entry points.

    Loading a command's entry point imports its module (the harness, torch and matplotlib load only when
    a command runs, but a module can still cost a second): given the ``command`` about to run, only the entry
    point of that name is loaded (none for a core command). Without one, or for a name no entry point
    has (an unknown command, whose error lists them all), every entry point is loaded.
    """
    parser = argparse.ArgumentParser(
        prog="handeye-opt",
        description="Hand-eye calibration for surgical robots: simulate, import, solve, score, compare.",
    )
    parser.add_argument("--version", action="version", version=f"handeye-opt {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="log progress (-vv for debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("info", help="describe a recording", description="Print what a recording holds.")
    p.add_argument("recording", help="recording file (.h5)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(run=cmd_info)

    p = sub.add_parser("validate", help="check a recording", description="Check every field of a recording.")
    p.add_argument("recording")
    p.set_defaults(run=cmd_validate)

    p = sub.add_parser("methods", help="list registered methods", description="List the registered methods.")
    p.add_argument("--json", action="store_true")
    p.add_argument("-v", "--verbose", action="store_true", help="show parameters and broken plugins")
    p.set_defaults(run=cmd_methods)

    p = sub.add_parser("solve", help="run a method on a recording", description="Estimate T_cam_ecm with a method.")
    p.add_argument("recording")
    p.add_argument("--method", "-m", required=True, help="method name (see `handeye-opt methods`)")
    p.add_argument("--param", "-p", action="append", default=[], metavar="KEY=VALUE", help="method parameter")
    p.add_argument("--output", "-o", help="write the estimate (.h5)")
    p.add_argument("--min-confidence", type=float, default=DEFAULT_MIN_CONFIDENCE, help="scoring threshold")
    p.add_argument("--json", action="store_true", help="print a JSON summary (with the score)")
    p.set_defaults(run=cmd_solve)

    p = sub.add_parser("score", help="score a saved estimate", description="Score an estimate on its recording.")
    p.add_argument("estimate")
    p.add_argument("recording")
    p.add_argument("--min-confidence", type=float, default=DEFAULT_MIN_CONFIDENCE)
    p.add_argument(
        "--kinematics-as-recorded",
        action="store_true",
        help="place the keypoints with the recorded kinematics, without the method's arm correction",
    )
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=cmd_score)

    plugins = sorted(entry_points(group=COMMAND_GROUP), key=lambda e: e.name)
    if command in sub.choices:  # a core command, added above
        plugins = []
    elif any(ep.name == command for ep in plugins):
        plugins = [ep for ep in plugins if ep.name == command]
    for ep in plugins:
        try:
            ep.load()(sub)
        except Exception as exc:  # a broken plugin must not take the core commands down
            log.warning("command %s (%s) failed to load: %s: %s", ep.name, ep.value, type(exc).__name__, exc)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    verbosity = sum(a.count("v") for a in argv if a.startswith("-v") and set(a[1:]) == {"v"}) + argv.count("--verbose")
    logging.basicConfig(
        level=logging.DEBUG if verbosity > 1 else logging.INFO if verbosity else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        parser = build_parser(_command_word(argv))  # most of the start-up: it imports the command's module
    except KeyboardInterrupt:
        print("handeye-opt: interrupted", file=sys.stderr)
        return 130
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.run(args) or 0)
    except HandEyeError as exc:
        print(f"handeye-opt {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"handeye-opt {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


def _command_word(argv: Sequence[str]) -> str | None:
    """The command named on the command line: its first word that is not an option (the top-level options,
    ``-v``, ``--version``, ``-h``, take no value); None if there is none."""
    return next((arg for arg in argv if not arg.startswith("-")), None)


if __name__ == "__main__":
    sys.exit(main())

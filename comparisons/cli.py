"""The ``compare`` and ``bench`` subcommands (entry points ``comparisons.cli:register_compare/register_bench``)."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from handeye_opt.errors import ValidationError

from .cases import RecordingSpec, cases_from_files, cases_from_presets
from .config import CompareConfig, load_config, parse_param_overrides, parse_variants
from .paper import paper_config
from .tables import render_markdown

DEFAULT_FRAMES = 600


def positive_int(text: str) -> int:
    """An argparse type: a whole number >= 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number >= 1")
    return value


def method_names(text: str | None) -> tuple[str, ...] | None:
    """``--methods a,b`` as a tuple of names, each once, in order; None without ``--methods`` (every method)."""
    if text is None:
        return None
    names = tuple(dict.fromkeys(m.strip() for m in text.split(",") if m.strip()))
    if not names:
        raise ValidationError(
            f"--methods {text!r} names no method; give names, e.g. --methods pnp,gtsam-window, or omit it for all"
        )
    return names


COMPARISON_OPTIONS = (
    "--preset", "--seed", "--frames", "--images", "--calibration", "--train", "--methods", "--param", "--variant",
    "--train-set", "--min-confidence", "--config", "--workers", "--dask", "--paper", "--no-figures",
)  # fmt: skip
"""The options that describe a comparison or how to run it (all but --out, --retabulate and --no-progress)."""


def _given(args: argparse.Namespace, *flags: str) -> list[str]:
    """Those of the options ``flags`` (``--train``, ...) that the command line gives."""
    values = {flag: getattr(args, flag[2:].replace("-", "_")) for flag in flags}
    return [flag for flag, value in values.items() if value is not None and value is not False and value != []]


def config_from_args(args: argparse.Namespace) -> CompareConfig:
    """The comparison the command line describes (``--config FILE`` with command-line overrides, or cases)."""
    methods = method_names(args.methods)
    params = parse_param_overrides(args.param)
    training = parse_param_overrides(args.train_set, "--train-set")
    variants = parse_variants(args.variant)
    run = {"workers": args.workers or 1, "dask": args.dask}
    if args.config:
        if not Path(args.config).is_file():
            raise ValidationError(f"--config {args.config}: no such file")
        if args.recordings or args.preset or args.paper:
            raise ValidationError("give cases either in --config FILE or on the command line, not both")
        conflicts = _given(args, "--calibration", "--train", "--frames", "--seed", "--images")
        if conflicts:
            raise ValidationError(
                f"{conflicts[0]} describes cases, which --config FILE holds; set it in the file's [[cases]] "
                "or drop --config"
            )
        config = load_config(args.config)
        overrides = {k: v for k, v in (("methods", methods),) if v is not None}
        if params:
            overrides["params"] = {**config.params, **params}
        if training:
            overrides["training"] = {**config.training, **training}
        if variants:
            overrides["variants"] = {**config.variants, **variants}
        if args.min_confidence is not None:
            overrides["min_confidence"] = args.min_confidence
        if args.no_figures:
            overrides["figures"] = False
        return replace(config, **overrides).with_run(workers=args.workers, dask=args.dask)
    common = {
        "methods": methods,
        "params": params,
        "training": training,
        "variants": variants,
        "figures": not args.no_figures,
        **run,
    }
    if args.min_confidence is not None:
        common["min_confidence"] = args.min_confidence
    if args.paper:
        if args.recordings or args.preset:
            raise ValidationError("--paper simulates its own cases; give no recordings or --preset with it")
        conflicts = _given(args, "--calibration", "--train")
        if conflicts:
            raise ValidationError(
                f"--paper trains on its own simulated splits and has no calibration session; drop {conflicts[0]}"
            )
        if len(args.seed) > 1:
            raise ValidationError("--paper takes one --seed (each preset is simulated once); run one compare per seed")
        return paper_config(args.frames or 1300, (args.seed or [0])[0], **common)
    if args.recordings and args.preset:
        raise ValidationError("give recordings or --preset, not both")
    if args.preset:
        cases = cases_from_presets(
            args.preset,
            args.seed or [0],
            args.frames or DEFAULT_FRAMES,
            calibration=args.calibration,
            training=args.train,
            images=args.images,
        )
    else:
        if args.seed or args.frames or args.images:
            raise ValidationError("--seed, --frames and --images apply to --preset cases only")
        cases = cases_from_files(args.recordings, calibration=args.calibration, training=args.train)
    return CompareConfig(cases=tuple(cases), **common)


def run_compare(args: argparse.Namespace) -> int:
    from .api import compare, tabulate  # the harness loads every method and matplotlib: not for the help

    if args.retabulate:
        described = _given(args, *COMPARISON_OPTIONS) + (["recordings"] if args.recordings else [])
        if described:
            raise ValidationError(
                f"--retabulate rewrites the tables of the comparison saved in --out as it was run, so {described[0]} "
                "would be ignored; drop it, or run compare without --retabulate to change the comparison"
            )
        result = tabulate(args.out)
    else:
        config = config_from_args(args)
        try:
            result = compare(config, args.out, progress=not args.no_progress)
        except KeyboardInterrupt:
            print(
                f"the runs finished so far are saved in {args.out}; the same command again continues from them "
                "(and a training from its last finished epoch)",
                file=sys.stderr,
            )
            raise
    for table in result.tables:
        print(render_markdown(table))
    summary = result.summary
    failed = summary.failed
    print(
        f"{len(summary.records)} runs: {summary.executed} executed, {summary.rescored} re-scored, "
        f"{summary.reused} re-used, "
        f"{summary.not_applicable} n/a without running, {len(failed)} failed; "
        f"report: {Path(args.out) / 'report.md'}"
    )
    for record in failed:
        print(f"failed: {record['method']} on {record['case']}: {record['error']}", file=sys.stderr)
    return 1 if failed else 0


def register_compare(subparsers: argparse._SubParsersAction) -> None:
    """Add ``handeye-opt compare``."""
    p = subparsers.add_parser(
        "compare",
        help="score every method on the same recordings; tables, figures, report",
        description=(
            "Run every applicable method on the same recordings (files or simulator presets), score them with "
            "the one scorer, and write results.csv/json, table.md/tex, figures and report.md into --out. Saved "
            "runs are re-used: a repeated compare re-runs only what changed, and an interrupted one resumes."
        ),
    )
    p.add_argument("recordings", nargs="*", metavar="REC", help="scene recordings (.h5), one case each")
    p.add_argument("--preset", action="append", default=[], metavar="NAME", help="simulated case (repeatable)")
    p.add_argument("--seed", type=int, action="append", default=[], metavar="S", help="simulator seed (repeatable)")
    p.add_argument(
        "--frames", type=positive_int, metavar="N", help=f"frames per simulated case (default {DEFAULT_FRAMES})"
    )
    p.add_argument("--images", action="store_true", help="render the simulated cases' frames (learned methods)")
    p.add_argument("--calibration", metavar="REC", help="calibration session of the same rig (for AX=XB methods)")
    p.add_argument("--train", nargs="+", default=[], metavar="REC", help="training recordings (learned methods)")
    p.add_argument("--methods", metavar="A,B,...", help="methods to compare (default: every registered method)")
    p.add_argument("--param", action="append", default=[], metavar="METHOD.KEY=VALUE", help="method parameter")
    p.add_argument(
        "--variant", action="append", default=[], metavar="LABEL=METHOD", help="a method again under a new name"
    )
    p.add_argument(
        "--train-set", action="append", default=[], metavar="METHOD.KEY=VALUE", help="training setting (learned)"
    )
    p.add_argument("--min-confidence", type=float, help="scoring threshold on detector confidence (default 0.5)")
    p.add_argument("--config", metavar="FILE.toml", help="comparison file (cases, methods, parameters)")
    p.add_argument("--workers", type=positive_int, metavar="N", help="parallel runs (processes, or Dask workers)")
    p.add_argument("--dask", metavar="ADDRESS|local", help="run on a Dask cluster ('local' starts one)")
    p.add_argument("--paper", action="store_true", help="the seed paper's protocol on the simulated presets")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--retabulate", action="store_true", help="rewrite tables/figures/report from --out's runs only")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", "-o", required=True, metavar="DIR", help="output folder")
    p.set_defaults(run=run_compare)


def run_bench(args: argparse.Namespace) -> int:
    from .bench import bench, format_bench  # as compare's harness

    if bool(args.recording) == bool(args.preset):
        raise ValidationError("give a recording or --preset NAME (with --frames N)")
    spec = (
        RecordingSpec(path=args.recording)
        if args.recording
        else RecordingSpec(preset=args.preset, seed=args.seed, frames=args.frames, images=args.images)
    )
    calibration = RecordingSpec(path=args.calibration) if args.calibration else None
    methods = method_names(args.methods)
    result = bench(
        spec, methods=methods, calibration=calibration, repeat=args.repeat, params=parse_param_overrides(args.param),
        progress=not args.no_progress,
    )  # fmt: skip
    print(format_bench(result))
    return 1 if any(row.status == "failed" for row in result.rows) else 0  # as compare: a failed run is 1


def register_bench(subparsers: argparse._SubParsersAction) -> None:
    """Add ``handeye-opt bench``."""
    p = subparsers.add_parser(
        "bench",
        help="time every method on one recording",
        description=(
            "Run every method on the same recording, each in a fresh process, and print time per frame (online) "
            "or per solve (batch), peak memory, and ratios to the fastest; AX=XB solvers also against OpenCV's."
        ),
    )
    p.add_argument("recording", nargs="?", metavar="REC", help="recording (.h5)")
    p.add_argument("--preset", metavar="NAME", help="simulate this preset instead")
    p.add_argument("--frames", type=positive_int, default=DEFAULT_FRAMES, metavar="N", help="frames to simulate")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="simulator seed")
    p.add_argument("--images", action="store_true", help="render the simulated frames (learned methods)")
    p.add_argument("--calibration", metavar="REC", help="calibration session for the AX=XB methods")
    p.add_argument("--methods", metavar="A,B,...", help="methods (default: every registered method)")
    p.add_argument("--param", action="append", default=[], metavar="METHOD.KEY=VALUE", help="method parameter")
    p.add_argument("--repeat", type=int, default=1, metavar="R", help="runs per method; the fastest is kept")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=run_bench)

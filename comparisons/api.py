"""The library entry points of the harness: ``compare`` (run or re-use, then tabulate) and ``tabulate`` (files only)."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from handeye_opt.errors import HandEyeError
from handeye_opt.methods import Method

from . import figures as figs
from .cases import safe_name
from .config import CONFIG_NAME, CompareConfig, load_config
from .paper import paper_table
from .report import write_report
from .runner import RunSummary, load_run_estimate, read_json, run_all, saved_records, write_json
from .tables import Table, build_tables, write_results, write_tables

log = logging.getLogger(__name__)

FIGURE_LIST = "drawn.json"


@dataclass
class CompareResult:
    """What a compare wrote: the run summary, the tables, and every output file by name."""

    out_dir: Path
    summary: RunSummary
    tables: list[Table]
    files: dict[str, Any] = field(default_factory=dict)


def compare(
    config: CompareConfig,
    out_dir: str | os.PathLike,
    *,
    registry: Mapping[str, type[Method]] | None = None,
    progress: bool = True,
) -> CompareResult:
    """Run every (case, method) of ``config`` (re-using saved runs), then write tables, figures and report.

    Parameters
    ----------
    config : CompareConfig
        Cases, methods, parameters and execution settings; written to ``out_dir/compare.toml``.
    out_dir : path
        Output folder (created); saved runs in it are re-used when their key matches.
    registry : mapping of name to Method class, optional
        The methods to choose from; default the registered ones (``available_methods()``).
    progress : bool
        A progress bar over the runs on stderr.

    Returns
    -------
    CompareResult
        The run records (``summary.records``: status, reason or error, score dict), the tables and the
        paths written (``results.csv``, ``results.json``, ``table.md``, ``table.tex``, ``report.md``, figures).

    Raises
    ------
    HandEyeError
        For a bad configuration (unknown method, bad parameter, unreadable recording); a run that fails
        is reported in its record, never raised.

    Examples
    --------
    >>> cases = cases_from_presets(["glove-suturing"], [0, 1], 600)  # doctest: +SKIP
    >>> result = compare(CompareConfig(cases=tuple(cases), methods=("pnp", "gtsam-window")), "cmp")  # doctest: +SKIP
    """
    summary = run_all(config, out_dir, registry=registry, progress=progress)
    return write_outputs(config, out_dir, summary)


def tabulate(out_dir: str | os.PathLike) -> CompareResult:
    """Re-write the tables, figures and report of ``out_dir`` from its saved runs, running nothing."""
    out = Path(out_dir)
    if not (out / CONFIG_NAME).exists():
        raise HandEyeError(f"{out}: no {CONFIG_NAME}; this folder holds no comparison (run `handeye-opt compare`)")
    config = load_config(out / CONFIG_NAME)
    return write_outputs(config, out, saved_records(out, config))


def write_outputs(config: CompareConfig, out_dir: str | os.PathLike, summary: RunSummary) -> CompareResult:
    """``results.csv/json``, ``table.md/tex`` (with the published figures under ``paper``), figures, ``report.md``."""
    out = Path(out_dir)
    extra = [paper_table(summary.records)] if config.paper else []
    csv_path, json_path = write_results(out, summary.records, summary.bounds)
    md_path, tex_path = write_tables(out, summary.records, summary.bounds, extra)
    tables = build_tables(summary.records, summary.bounds) + extra
    figure_files = draw_figures(config, out, summary) if config.figures else {}
    report = write_report(out, tables, summary.records, figure_files)
    files = {
        "results.csv": csv_path,
        "results.json": json_path,
        "table.md": md_path,
        "table.tex": tex_path,
        "report.md": report,
        "figures": figure_files,
    }
    return CompareResult(out, summary, tables, files)


def draw_figures(config: CompareConfig, out: Path, summary: RunSummary) -> dict[str, dict[str, list[Path]]]:
    """Per-case figures and per-dataset box plots in ``out/figures``, from the saved estimates.

    The files drawn are listed in ``figures/drawn.json``; those an earlier compare drew there and this one
    does not (a case gone or without a successful run, a training no longer run) are removed, so that the
    folder never holds a figure of results that are not the tables'. Other files there are left alone.
    """
    folder = out / "figures"
    drawn = _draw(config, out, summary, folder)
    files = sorted(p.name for kinds in drawn.values() for paths in kinds.values() for p in paths)
    listed = read_json(folder / FIGURE_LIST)
    earlier = listed.get("files", []) if isinstance(listed, dict) else []
    for name in set(earlier) - set(files):
        if isinstance(name, str) and Path(name).name == name:  # a file of this folder, not a path elsewhere
            (folder / name).unlink(missing_ok=True)
    if files or listed is not None:
        write_json(folder / FIGURE_LIST, {"files": files})
    return drawn


def _draw(config: CompareConfig, out: Path, summary: RunSummary, folder: Path) -> dict[str, dict[str, list[Path]]]:
    drawn: dict[str, dict[str, list[Path]]] = {}
    pooled: dict[str, dict[str, list[np.ndarray]]] = {}
    for case in config.cases:
        runs = [r for r in summary.records if r["case"] == case.name and r["status"] == "ok"]
        if not runs:
            continue
        try:
            recording = case.scene.load()
        except HandEyeError as exc:
            log.warning("figures for %s skipped: %s", case.name, exc)
            continue
        estimates = {r["method"]: load_run_estimate(out, case.name, r["method"]) for r in runs}
        histories = {r["method"]: r["training_history"] for r in runs if r.get("training_history")}
        bound = summary.bounds.get(case.name, {})
        files, samples = figs.case_figures(
            recording,
            estimates,
            folder,
            case.name,
            min_confidence=config.min_confidence,
            crb_reference_px=bound.get("reference_px_causal_per_frame") if bound.get("status") == "ok" else None,
            histories=histories,
        )
        drawn[case.name] = files
        for method, values in samples.items():
            pooled.setdefault(case.dataset, {}).setdefault(method, []).append(values)
    for dataset, methods in pooled.items():
        samples = {m: np.concatenate(v) for m, v in methods.items()}
        title = f"{dataset}: per-detection reprojection error (px), online methods causal"
        drawn.setdefault(f"dataset {dataset}", {})["boxplot"] = figs.boxplot_figure(
            samples, title, folder / f"boxplot_{safe_name(dataset)}"
        )
    return drawn

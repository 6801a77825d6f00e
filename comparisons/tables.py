"""Result tables from saved runs: ``results.csv``/``results.json`` (every metric) and ``table.md``/``table.tex``.

The paper-layout tables pool the cases of a dataset (several seeds) exactly: a cell's mean and std are
those of all the per-frame errors of its cases together (from each case's count, mean and std), and an
RMS pools as ``sqrt(sum n rms^2 / sum n)``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from handeye_opt.atomic import atomic_write

RESULTS_SCHEMA_VERSION = 1
ID_COLUMNS = ("case", "dataset", "method", "family", "online", "causal", "status", "source", "reason", "error")

METRIC_DESCRIPTIONS = {
    "reproj_px": "reprojection error of the tips against the detections (px), detections below min_confidence excluded",
    "reproj_clean_px": "reprojection error against the clean (noise-free) tip pixels (px; simulated data)",
    "tip_error_mm": "3-D tip error in the camera frame against the true tip (mm; simulated data)",
    "rotation_deg": "hand-eye rotation error, angle of R_est^T R_true (deg; simulated data)",
    "translation_mm": "hand-eye translation error, |t_est - t_true| (mm; simulated data)",
    "reference_px": "RMS reprojection error of 9 reference points fixed in the camera frame at the tips' depth "
    "(px; the metric of the Cramer-Rao limits)",
    "latency_ms": "time per frame (online: that frame's update; batch: the solve spread evenly) (ms)",
    "x_crb": "reference_px RMS as a multiple of the Cramer-Rao bound (static bound for batch methods, "
    "causal bound for online ones)",
}
CAUSAL_NOTE = (
    "Online methods (marked *) are scored causally: frame t is scored with the prediction made from frames "
    "before t. Batch methods are scored with their estimate over the whole recording."
)
CALIBRATION_NOTE = (
    "Methods marked ^ calibrated on the case's calibration session; their static answer is scored on the scene."
)
CORRECTION_NOTE = (
    "Methods marked + also estimate the arms' kinematic errors (psm_correction_mm): their keypoint metrics "
    "place each keypoint with the method's shift added to the kinematics; the hand-eye metrics are the "
    "hand-eye's alone."
)


# --------------------------------------------------------------------------- pooling


@dataclass(frozen=True)
class Pooled:
    """Count, mean, std and RMS of a union of samples."""

    n: int
    mean: float
    std: float
    rms: float


def pool(stats: Iterable[Mapping[str, Any] | None]) -> Pooled | None:
    """Exact mean/std/RMS of the union of samples summarised by ``{"n", "mean", "std", "rms"}`` dicts."""
    parts = [s for s in stats if s and s.get("n", 0) > 0]
    if not parts:
        return None
    n = sum(int(s["n"]) for s in parts)
    mean = sum(s["n"] * s["mean"] for s in parts) / n
    var = sum(s["n"] * (s["std"] ** 2 + (s["mean"] - mean) ** 2) for s in parts) / n
    rms = math.sqrt(sum(s["n"] * s["rms"] ** 2 for s in parts) / n)
    return Pooled(n, mean, math.sqrt(max(var, 0.0)), rms)


def psm_stats(scores: Iterable[Mapping[str, Any]], psm: str, metric: str) -> Pooled | None:
    """One PSM's statistics of a per-keypoint metric, pooled over its keypoints and the given score dicts."""
    return pool(kp.get(metric) for score in scores for kp in score["keypoints"].values() if kp["psm"] == psm)


def crb_ratio(record: Mapping[str, Any], bound: Mapping[str, Any] | None) -> float | None:
    """A run's reference_px RMS over its bound (causal bound for online runs, static otherwise)."""
    if record.get("status") != "ok" or not bound or bound.get("status") != "ok":
        return None
    ref = record["score"].get("handeye", {}).get("reference_px")
    kind = "causal" if record["score"].get("causal") else "static"
    limit = bound.get(kind, {}).get("reference_px")
    if not ref or not ref.get("n") or not limit:
        return None
    return ref["rms"] / limit


# --------------------------------------------------------------------------- flat results


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts to ``{"a.b.c": value}``."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def result_rows(records: Sequence[Mapping[str, Any]], bounds: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One flat row per (case, method): identity columns, every metric of the score, the CRB and ratio."""
    rows = []
    for record in records:
        row = {col: record.get(col, "") for col in ID_COLUMNS}
        if record.get("status") == "ok":
            score = record["score"]
            row["causal"] = score["causal"]
            row["psm_corrected"] = bool(score.get("psm_corrected"))
            row["frames_scored"] = score["frames_scored"]
            row.update(flatten({k: score[k] for k in ("overall", "handeye", "keypoints") if score.get(k)}))
            if score.get("latency_ms"):
                row.update(flatten({"latency_ms": score["latency_ms"]}))
        bound = bounds.get(record["case"])
        if bound and bound.get("status") == "ok":
            kind = "causal" if row.get("causal") is True else "static"
            for metric, value in bound.get(kind, {}).items():
                row[f"crb.{metric}"] = value
        ratio = crb_ratio(record, bound)
        row["x_crb"] = "" if ratio is None else ratio
        rows.append(row)
    return rows


def write_results(
    out_dir: str | os.PathLike, records: Sequence[Mapping[str, Any]], bounds: Mapping[str, Mapping[str, Any]]
) -> tuple[Path, Path]:
    """Write ``results.csv`` (one row per run, every metric) and ``results.json`` (runs, scores, bounds)."""
    out = Path(out_dir)
    rows = result_rows(records, bounds)
    columns = list(ID_COLUMNS) + sorted({k for row in rows for k in row} - set(ID_COLUMNS))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, restval="", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    csv_path, json_path = out / "results.csv", out / "results.json"
    with atomic_write(csv_path, suffix=".csv") as tmp:
        tmp.write_text(buffer.getvalue(), encoding="utf-8")
    payload = {
        "schema_version": RESULTS_SCHEMA_VERSION,
        "metrics": METRIC_DESCRIPTIONS,
        "notes": [CAUSAL_NOTE, CALIBRATION_NOTE, CORRECTION_NOTE],
        "runs": [{k: v for k, v in r.items() if k != "folder"} for r in records],
        "bounds": {case: {k: v for k, v in b.items() if not k.endswith("_per_frame")} for case, b in bounds.items()},
    }
    with atomic_write(json_path, suffix=".json") as tmp:
        tmp.write_text(json.dumps(payload, indent=2, allow_nan=True), encoding="utf-8")
    return csv_path, json_path


# --------------------------------------------------------------------------- table model


@dataclass
class Table:
    """A table before rendering: column groups, columns, rows of cell strings, notes."""

    title: str
    groups: list[tuple[str, int]]
    columns: list[str]
    rows: list[list[str]]
    notes: list[str] = field(default_factory=list)
    rules_after: set[int] = field(default_factory=set)


def _pm(p: Pooled | None, digits: int = 2) -> str:
    return "-" if p is None else f"{p.mean:.{digits}f} +- {p.std:.{digits}f}"


def _method_label(runs: Sequence[Mapping[str, Any]]) -> str:
    """The method's name with its marks: * online, ^ calibrated on a session, + arms corrected (any run)."""
    first = runs[0]
    marks = ("*" if first.get("online") else "") + ("^" if first.get("source") == "calibration" else "")
    marks += "+" if any(psm_corrected(r) for r in runs) else ""
    return f"{first['method']}{marks}"


def psm_corrected(record: Mapping[str, Any]) -> bool:
    """Whether the run's keypoints were scored with the method's arm correction."""
    return bool((record.get("score") or {}).get("psm_corrected"))


def _group(records: Sequence[Mapping[str, Any]]) -> tuple[list[str], list[str], dict[tuple[str, str], list]]:
    methods = list(dict.fromkeys(r["method"] for r in records))
    datasets = list(dict.fromkeys(r["dataset"] for r in records))
    cells: dict[tuple[str, str], list] = {}
    for r in records:
        cells.setdefault((r["method"], r["dataset"]), []).append(r)
    return methods, datasets, cells


def _status_cell(runs: list[Mapping[str, Any]], notes: dict[tuple[str, str], list[str]]) -> str | None:
    """``n/a [k]`` / ``failed [k]`` when no run of the cell succeeded (k numbers the reason note)."""
    if any(r["status"] == "ok" for r in runs):
        return None
    r = runs[0]
    key = (r["method"], r.get("reason") or r.get("error") or r["status"])
    cases = notes.setdefault(key, [])
    cases.extend(c["case"] for c in runs if c["case"] not in cases)
    return f"{r['status']} [{list(notes).index(key) + 1}]"


def _reason_notes(notes: dict[tuple[str, str], list[str]]) -> list[str]:
    return [
        f"[{i}] {method} on {', '.join(cases)}: {text}" for i, ((method, text), cases) in enumerate(notes.items(), 1)
    ]


def _common_notes(records: Sequence[Mapping[str, Any]]) -> list[str]:
    notes = [CAUSAL_NOTE]
    if any(r.get("source") == "calibration" for r in records):
        notes.append(CALIBRATION_NOTE)
    if any(psm_corrected(r) for r in records):
        notes.append(CORRECTION_NOTE)
    return notes


def _psms(records: Sequence[Mapping[str, Any]]) -> list[str]:
    found = {kp["psm"] for r in records if r["status"] == "ok" for kp in r["score"]["keypoints"].values()}
    return sorted(found)


ALL_PSMS = "PSMs"
"""The one column per dataset of the reprojection table when no run scored a PSM (every run n/a or failed)."""


def _label_rows(methods, cells, datasets) -> list[str]:
    labels = {}
    for m in methods:
        runs = [r for d in datasets for r in cells.get((m, d), [])]
        labels[m] = _method_label(runs) if runs else m
    return [labels[m] for m in methods]


def reprojection_table(records: Sequence[Mapping[str, Any]]) -> Table:
    """The paper's table: reprojection error against the detections, mean +- std (px), per PSM per dataset."""
    methods, datasets, cells = _group(records)
    psms = _psms(records)
    columns = [p.upper() for p in psms] or [ALL_PSMS]  # no PSM scored: still a column for the n/a and failed cells
    notes: dict[tuple[str, str], list[str]] = {}
    rows = []
    for label, m in zip(_label_rows(methods, cells, datasets), methods, strict=True):
        row = [label]
        for d in datasets:
            runs = cells.get((m, d), [])
            status = _status_cell(runs, notes) if runs else "-"
            ok = [r["score"] for r in runs if r["status"] == "ok"]
            values = [_pm(psm_stats(ok, psm, "reproj_px")) for psm in psms] or ["-"]
            row += [status] * len(columns) if status else values
        rows.append(row)
    return Table(
        title="Reprojection error of the instrument tips against the detections, mean +- std (px)",
        groups=[("", 1)] + [(d, len(columns)) for d in datasets],
        columns=["method"] + columns * len(datasets),
        rows=rows,
        notes=[
            METRIC_DESCRIPTIONS["reproj_px"] + "; cells pool every frame of the dataset's cases.",
        ]
        + _common_notes(records)
        + _reason_notes(notes),
    )


def _handeye_pool(runs: list[Mapping[str, Any]], metric: str) -> Pooled | None:
    return pool(r["score"].get("handeye", {}).get(metric) for r in runs)


def truth_table(records: Sequence[Mapping[str, Any]], bounds: Mapping[str, Mapping[str, Any]]) -> Table | None:
    """With truth: 3-D tip error (mm), hand-eye rotation (deg) and translation (mm) errors, reference px, x CRB.

    The reference row is the Cramer-Rao bound (RMS) of the static estimate; ratios use each run's bound.
    """
    ok = [r for r in records if r["status"] == "ok" and r["score"].get("handeye")]
    if not ok:
        return None
    methods, datasets, cells = _group(records)
    notes: dict[tuple[str, str], list[str]] = {}
    per = ["tip (mm)", "rot. (deg)", "trans. (mm)", "ref. RMS (px)", "x CRB"]
    rows = []
    for label, m in zip(_label_rows(methods, cells, datasets), methods, strict=True):
        row = [label]
        for d in datasets:
            runs = cells.get((m, d), [])
            status = _status_cell(runs, notes) if runs else "-"
            good = [r for r in runs if r["status"] == "ok" and r["score"].get("handeye")]
            if status or not good:
                row += [status or "-"] * len(per)
                continue
            tip = pool(r["score"]["overall"].get("tip_error_mm") for r in good)
            ref = _handeye_pool(good, "reference_px")
            ratio = _pooled_ratio(good, bounds)
            row += [
                _pm(tip),
                _pm(_handeye_pool(good, "rotation_deg"), 3),
                _pm(_handeye_pool(good, "translation_mm")),
                "-" if ref is None else f"{ref.rms:.2f}",
                "-" if ratio is None else f"{ratio:.2f}",
            ]
        rows.append(row)
    crb_row = ["Cramer-Rao bound (static, RMS)"]
    for d in datasets:
        cases = list(dict.fromkeys(r["case"] for r in records if r["dataset"] == d))
        found = [bounds[c] for c in cases if bounds.get(c, {}).get("status") == "ok"]
        if not found:
            crb_row += ["n/a"] * len(per)
            continue
        weights = [b["frames"] for b in found]

        def rms(metric: str, found=found, weights=weights) -> str:
            values = [b["static"].get(metric) for b in found]
            if any(v is None for v in values):
                return "-"
            return f"{math.sqrt(sum(w * v * v for w, v in zip(weights, values, strict=True)) / sum(weights)):.3g}"

        crb_row += [rms("tip_error_mm"), rms("rotation_deg"), rms("translation_mm"), rms("reference_px"), "1"]
    rows.append(crb_row)
    return Table(
        title="Errors against the truth (simulated data), mean +- std; reference points as RMS",
        groups=[("", 1)] + [(d, len(per)) for d in datasets],
        columns=["method"] + per * len(datasets),
        rows=rows,
        rules_after={len(rows) - 2},
        notes=[
            "tip: " + METRIC_DESCRIPTIONS["tip_error_mm"],
            "rot., trans.: " + METRIC_DESCRIPTIONS["rotation_deg"] + "; " + METRIC_DESCRIPTIONS["translation_mm"],
            "ref. RMS: " + METRIC_DESCRIPTIONS["reference_px"],
            "x CRB: " + METRIC_DESCRIPTIONS["x_crb"] + "; the bound counts only the detections' information "
            "(priors a method adds, or a calibration session's data for ^, can take it below 1).",
        ]
        + _common_notes(records)
        + _reason_notes(notes),
    )


def _pooled_ratio(runs: list[Mapping[str, Any]], bounds: Mapping[str, Mapping[str, Any]]) -> float | None:
    num = den = 0.0
    for r in runs:
        bound = bounds.get(r["case"])
        ref = r["score"]["handeye"].get("reference_px")
        kind = "causal" if r["score"].get("causal") else "static"
        if not bound or bound.get("status") != "ok" or not ref or not ref.get("n") or not bound.get(kind):
            return None
        num += ref["n"] * ref["rms"] ** 2
        den += ref["n"] * bound[kind]["reference_px"] ** 2
    return math.sqrt(num / den) if den > 0 else None


def latency_table(records: Sequence[Mapping[str, Any]]) -> Table:
    """Per-frame latency (median and p95 ms) for online methods, time per solve (s) for batch ones."""
    methods, datasets, cells = _group(records)
    notes: dict[tuple[str, str], list[str]] = {}
    rows = []
    for label, m in zip(_label_rows(methods, cells, datasets), methods, strict=True):
        row = [label]
        for d in datasets:
            runs = cells.get((m, d), [])
            status = _status_cell(runs, notes) if runs else "-"
            good = [r for r in runs if r["status"] == "ok"]
            if status or not good:
                row += [status or "-"] * 2
                continue
            lat = [r["score"]["latency_ms"] for r in good]
            if good[0].get("online"):
                median = sorted(s["median"] for s in lat)[len(lat) // 2]
                row += [f"{median:.3g} ms/frame", f"{max(s['p95'] for s in lat):.3g} ms"]
            else:
                per_solve = [s["mean"] * s["n"] / 1e3 for s in lat]
                row += [f"{sum(per_solve) / len(per_solve):.3g} s/solve", "-"]
        rows.append(row)
    return Table(
        title="Computation time",
        groups=[("", 1)] + [(d, 2) for d in datasets],
        columns=["method"] + ["time", "p95"] * len(datasets),
        rows=rows,
        notes=[
            "Online methods: median and 95th percentile of the per-frame update time; batch methods: the solve "
            "(for calibrated methods, the calibration session's solve)."
        ]
        + _common_notes(records)
        + _reason_notes(notes),
    )


# --------------------------------------------------------------------------- rendering


def render_markdown(table: Table) -> str:
    """GitHub markdown: a bold title, the group names folded into the header, numbered notes."""
    header = []
    groups = [name for name, width in table.groups for _ in range(width)]
    for group, col in zip(groups, table.columns, strict=True):
        header.append(f"{group} {col}".strip() if group else col)
    lines = [f"**{table.title}**", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell.replace("|", "/") for cell in row) + " |" for row in table.rows]
    lines += [""] + [f"- {note}" for note in table.notes]
    return "\n".join(lines) + "\n"


_TEX_ESCAPES = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textsuperscript{\dag}",
}


def tex_escape(text: str) -> str:
    """Escape LaTeX specials; ``+-`` becomes ``$\\pm$`` and a trailing ``*`` marks online methods."""
    out = "".join(_TEX_ESCAPES.get(ch, ch) for ch in text)
    return out.replace("+-", r"$\pm$").replace("*", r"\textsuperscript{*}")


TEX_MAX_COLUMNS = 8


def render_latex(table: Table) -> str:
    """A booktabs ``table`` environment with grouped column heads and the notes below.

    Tables wider than :data:`TEX_MAX_COLUMNS` columns are scaled to the line width (``graphicx``).
    """
    spec = "l" + "c" * (len(table.columns) - 1)
    wide = len(table.columns) > TEX_MAX_COLUMNS
    lines = [
        r"\begin{table}[t]",
        r"\centering",
        rf"\caption{{{tex_escape(table.title)}}}",
        *([r"\resizebox{\linewidth}{!}{%"] if wide else []),
        rf"\begin{{tabular}}{{{spec}}}",
        r"\toprule",
    ]
    if any(name for name, _ in table.groups):
        heads, rules, col = [], [], 1
        for name, width in table.groups:
            heads.append(rf"\multicolumn{{{width}}}{{c}}{{{tex_escape(name)}}}" if width > 1 else tex_escape(name))
            if name:
                rules.append(rf"\cmidrule(lr){{{col}-{col + width - 1}}}")
            col += width
        lines += [" & ".join(heads) + r" \\", " ".join(rules)]
    lines += [" & ".join(tex_escape(c) for c in table.columns) + r" \\", r"\midrule"]
    for i, row in enumerate(table.rows):
        lines.append(" & ".join(tex_escape(c) for c in row) + r" \\")
        if i in table.rules_after:
            lines.append(r"\midrule")
    lines += [r"\bottomrule", r"\end{tabular}" + ("}" if wide else "")]
    if table.notes:
        lines.append(r"\par\smallskip\footnotesize")
        lines += [tex_escape(note) + r"\par" for note in table.notes]  # not \\: a note may open with [k]
    lines.append(r"\end{table}")
    return "\n".join(lines) + "\n"


def build_tables(records: Sequence[Mapping[str, Any]], bounds: Mapping[str, Mapping[str, Any]]) -> list[Table]:
    """The paper-layout tables for these runs (the truth table only when some run has truth metrics)."""
    tables = [reprojection_table(records)]
    truth = truth_table(records, bounds)
    if truth is not None:
        tables.append(truth)
    tables.append(latency_table(records))
    return tables


def write_tables(
    out_dir: str | os.PathLike,
    records: Sequence[Mapping[str, Any]],
    bounds: Mapping[str, Mapping[str, Any]],
    extra: Sequence[Table] = (),
) -> tuple[Path, Path]:
    """Write ``table.md`` and ``table.tex`` (booktabs); ``extra`` tables are appended (e.g. published figures)."""
    out = Path(out_dir)
    tables = build_tables(records, bounds) + list(extra)
    md_path, tex_path = out / "table.md", out / "table.tex"
    with atomic_write(md_path, suffix=".md") as tmp:
        tmp.write_text("\n".join(render_markdown(t) for t in tables), encoding="utf-8")
    with atomic_write(tex_path, suffix=".tex") as tmp:
        header = "% needs \\usepackage{booktabs} and \\usepackage{graphicx}\n"
        tmp.write_text(header + "\n".join(render_latex(t) for t in tables), encoding="utf-8")
    return md_path, tex_path

"""``report.md``: the comparison's tables, its figures and every n/a or failed run, linked from one page."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from handeye_opt.atomic import atomic_write

from .config import CONFIG_NAME
from .tables import Table, render_markdown

_FIGURE_TITLES = {
    "reprojection": "Detections and re-projected tips on sample frames (cf. the paper's Figure 3)",
    "errors": "Per-frame errors",
    "translation": "Hand-eye translation over time, camera motion shaded (cf. Figure 4a)",
    "training": "Validation error over training (cf. Figure 4b)",
    "boxplot": "Per-frame reprojection errors per method",
}


def write_report(
    out_dir: str | os.PathLike,
    tables: Sequence[Table],
    records: Sequence[Mapping[str, Any]],
    figures: Mapping[str, Mapping[str, Sequence[Path]]],
) -> Path:
    """Write ``report.md`` in ``out_dir``: tables, figures (PNG shown, PDF linked), n/a and failed runs, and
    the warnings of the runs with a result (their estimates' ``diagnostics["warnings"]``).

    ``figures`` maps a case or dataset name to ``{kind: [png, pdf]}``.
    """
    out = Path(out_dir)
    lines = ["# Comparison report", ""]
    lines += [
        f"Configuration: [`{CONFIG_NAME}`]({CONFIG_NAME}) (re-run with `handeye-opt compare --config {CONFIG_NAME} "
        "--out DIR`; saved runs are re-used). Every metric: [`results.csv`](results.csv), "
        "[`results.json`](results.json). Tables: [`table.md`](table.md), [`table.tex`](table.tex) (booktabs).",
        "",
    ]
    for table in tables:
        lines += [render_markdown(table), ""]
    problems = [r for r in records if r["status"] != "ok"]
    if problems:
        lines += ["## Runs without a result", "", "| case | method | status | reason |", "|---|---|---|---|"]
        for r in problems:
            text = (r.get("reason") or r.get("error") or "").replace("|", "/").replace("\n", " ")
            lines.append(f"| {r['case']} | {r['method']} | {r['status']} | {text} |")
        lines.append("")
    warned = [(r, w) for r in records if r["status"] == "ok" for w in r.get("warnings") or ()]
    if warned:
        lines += ["## Warnings of runs with a result", "", "| case | method | warning |", "|---|---|---|"]
        for r, warning in warned:
            lines.append(f"| {r['case']} | {r['method']} | {warning.replace('|', '/').replace(chr(10), ' ')} |")
        lines.append("")
    for name, kinds in figures.items():
        if not kinds:
            continue
        lines += [f"## {name}", ""]
        for kind, paths in kinds.items():
            png = next((p for p in paths if p.suffix == ".png"), None)
            pdf = next((p for p in paths if p.suffix == ".pdf"), None)
            if png is None:
                continue
            rel = png.relative_to(out).as_posix()
            link = f" ([PDF]({pdf.relative_to(out).as_posix()}))" if pdf else ""
            lines += [f"**{_FIGURE_TITLES.get(kind, kind)}**{link}", "", f"![{kind} {name}]({rel})", ""]
    target = out / "report.md"
    with atomic_write(target, suffix=".md") as tmp:
        tmp.write_text("\n".join(lines), encoding="utf-8")
    return target

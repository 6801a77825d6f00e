"""Table arithmetic and rendering: exact pooling, booktabs LaTeX, the paper table beside the published figures."""

from __future__ import annotations

import numpy as np
import pytest

from comparisons.paper import PUBLISHED, paper_config, paper_table, split
from comparisons.tables import (
    Table,
    pool,
    render_latex,
    render_markdown,
    reprojection_table,
    result_rows,
    tex_escape,
)
from handeye_opt.errors import ValidationError
from handeye_opt.scoring import Stats


def _stats(values):
    s = Stats.of(values)
    return {"n": s.n, "mean": s.mean, "std": s.std, "rms": s.rms}


def test_pooling_summaries_equals_the_statistics_of_the_union():
    rng = np.random.default_rng(0)
    parts = [rng.gamma(2.0, 3.0, size=n) + shift for n, shift in ((40, 0.0), (7, 5.0), (300, -1.0))]
    pooled = pool(_stats(p) for p in parts)
    union = Stats.of(np.concatenate(parts))
    assert pooled.n == union.n
    assert pooled.mean == pytest.approx(union.mean, rel=1e-12)
    assert pooled.std == pytest.approx(union.std, rel=1e-10)
    assert pooled.rms == pytest.approx(union.rms, rel=1e-12)
    assert pool([None, {"n": 0, "mean": np.nan, "std": np.nan, "rms": np.nan}]) is None


def test_latex_is_booktabs_with_escaped_names():
    table = Table(
        "Errors (px)",
        [("", 1), ("glove_suturing", 2)],
        ["method", "PSM1", "PSM2"],
        [["gtsam-window*", "1.00 +- 0.50", "n/a [1]"], ["tsai^", "2 +- 1", "3 +- 1"]],
        notes=["[1] 100% missing & more"],
    )
    tex = render_latex(table)
    for rule in (
        r"\toprule",
        r"\midrule",
        r"\bottomrule",
        r"\cmidrule(lr){2-3}",
        r"\multicolumn{2}{c}{glove\_suturing}",
    ):
        assert rule in tex
    assert r"1.00 $\pm$ 0.50" in tex and r"gtsam-window\textsuperscript{*}" in tex
    assert r"100\% missing \& more" in tex
    assert tex_escape("a_b#c$") == r"a\_b\#c\$"
    md = render_markdown(table)
    assert "| glove_suturing PSM1 |" in md and "- [1] 100% missing & more" in md


def test_paper_table_shows_ours_beside_the_published_numbers_labelled():
    score = {
        "keypoints": {
            "psm1_tip": {"psm": "psm1", "reproj_px": _stats(np.array([10.0, 12.0]))},
            "psm2_tip": {"psm": "psm2", "reproj_px": _stats(np.array([4.0, 6.0]))},
        }
    }
    records = [
        {"method": "lstm", "dataset": "glove-suturing", "case": "g", "status": "ok", "score": score},
        {"method": "lstm", "dataset": "prostatectomy", "case": "p", "status": "n/a", "reason": "no images"},
    ]
    table = paper_table(records)
    text = render_markdown(table)
    assert "| lstm | ours, simulated | 11.00 +- 1.00 | 5.00 +- 1.00 | n/a | n/a |" in text
    m1, m2 = PUBLISHED["lstm"]["glove-suturing"]
    assert f"| proposed network (lstm) | published, real data | {m1[0]:.2f} +- {m1[1]:.2f} | 10.59 +- 5.01 |" in text
    assert "16.88 +- 6.12" in text and "27.70 +- 16.01" in text and "21.83 +- 12.86" in text
    assert "different (real)" in text


def test_paper_protocol_splits_in_the_papers_proportions():
    config = paper_config(1300, seed=2)
    glove, prost = config.cases
    assert (glove.scene.start, glove.scene.frames) == (1000, 1300)  # 10,000 : 3,000
    assert (prost.scene.start, prost.scene.frames) == (900, 1100)  # 9,000 : 2,000
    assert [t.stop for t in glove.training] == [1000, 900] and glove.training == prost.training
    assert config.paper
    with pytest.raises(ValidationError, match="too few"):
        split(1, (10, 3))


def _wide_table():
    return Table(
        "Errors",
        [("", 1), ("glove", 5), ("prostatectomy", 5)],
        ["method"] + ["tip", "rot.", "trans.", "ref.", "x CRB"] * 2,
        [["pnp^", *(["1.00 +- 0.10"] * 10)], ["lstm*", *(["n/a [1]"] * 10)]],
        notes=["[1] lstm on a, b: no images_here & 5% of frames"],
    )


def test_latex_notes_never_follow_a_line_break_with_a_bracket():
    # "\\\\" then "[1]" on the next line would read as \\[1] (a length): notes end with \par instead
    tex = render_latex(_wide_table())
    assert "\\\\\n[" not in tex and r"\par" in tex
    assert r"\resizebox{\linewidth}{!}{%" in tex and tex.count("{tabular}") == 2


def test_latex_tables_compile(tmp_path):
    import shutil
    import subprocess

    if shutil.which("pdflatex") is None:
        pytest.skip("pdflatex is not installed")
    body = render_latex(_wide_table()) + render_latex(
        Table("Small", [("", 1), ("d", 2)], ["method", "PSM1", "PSM2"], [["tsai^", "1 +- 2", "failed [2]"]])
    )
    doc = "\\documentclass{article}\\usepackage{booktabs}\\usepackage{graphicx}\\begin{document}\n"
    (tmp_path / "t.tex").write_text(doc + body + "\\end{document}\n")
    run = subprocess.run(
        ["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "t.tex"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stdout[-2000:]
    assert "Overfull" not in run.stdout


def test_a_method_that_corrects_the_arms_is_marked_and_the_mark_explained():
    keypoints = {"psm1_tip": {"psm": "psm1", "reproj_px": _stats(np.array([3.0, 5.0]))}}
    score = {"keypoints": keypoints, "causal": False, "frames_scored": 2}
    corrected = score | {"psm_corrected": True}
    records = [
        {"method": "gtsam-batch", "dataset": "d", "case": "a", "status": "ok", "score": score},
        {"method": "gtsam-batch", "dataset": "d", "case": "b", "status": "ok", "score": corrected},
        {"method": "pnp", "dataset": "d", "case": "a", "status": "ok", "score": score},
    ]
    text = render_markdown(reprojection_table(records))
    assert "| gtsam-batch+ |" in text and "| pnp |" in text
    assert "Methods marked + also estimate the arms' kinematic errors" in text
    assert "marked +" not in render_markdown(reprojection_table(records[2:]))
    paper = render_markdown(paper_table([dict(r, dataset="glove-suturing") for r in records]))
    assert "| gtsam-batch+ | ours, simulated |" in paper and "Methods marked + also" in paper
    assert [row["psm_corrected"] for row in result_rows(records, {})] == [False, True, False]

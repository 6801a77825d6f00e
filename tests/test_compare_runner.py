"""compare: every output file, re-use of saved runs, failures, n/a, calibration cases, resumption, tables vs score()."""

from __future__ import annotations

import csv
import dataclasses
import json
import re

import numpy as np
import pytest
from compare_helpers import (
    CountingPnP,
    FailingMethod,
    ImageMethod,
    InterruptingMethod,
    ParkBoardMethod,
    without_latency,
    write_recordings,
)

from baselines.pnp import PnPMethod
from comparisons import CompareConfig, cases_from_files, compare, tabulate
from comparisons.cases import Case, RecordingSpec
from comparisons.runner import run_dir
from handeye_opt import load_estimate, load_recording, score, solve
from handeye_opt.errors import HandEyeError, UnknownMethodError, ValidationError
from handeye_opt.scoring import Stats, frame_errors


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return write_recordings(tmp_path_factory.mktemp("recordings"))


def _config(files, methods, **kw):
    return CompareConfig(cases=tuple(cases_from_files([files["a"], files["b"]])), methods=tuple(methods), **kw)


REGISTRY = {
    cls.name: cls for cls in (PnPMethod, CountingPnP, FailingMethod, ImageMethod, InterruptingMethod, ParkBoardMethod)
}


def test_compare_writes_every_output_file(files, tmp_path):
    result = compare(_config(files, ["pnp"]), tmp_path, registry=REGISTRY, progress=False)
    for name in ("compare.toml", "results.csv", "results.json", "table.md", "table.tex", "report.md"):
        assert (tmp_path / name).stat().st_size > 0, name
    for case in ("a", "b"):
        folder = run_dir(tmp_path, case, "pnp")
        assert {p.name for p in folder.iterdir()} == {"estimate.h5", "score.json", "run.json"}
        assert json.loads((tmp_path / "runs" / case / "crb.json").read_text())["status"] == "ok"
        for kind in ("reprojection", "errors", "translation"):
            assert (tmp_path / "figures" / f"{kind}_{case}.png").stat().st_size > 0
            assert (tmp_path / "figures" / f"{kind}_{case}.pdf").stat().st_size > 0
        assert (tmp_path / "figures" / f"boxplot_{case}.png").exists()
    report = (tmp_path / "report.md").read_text()
    assert "figures/reprojection_a.png" in report and "results.csv" in report
    assert not list(tmp_path.rglob("*.tmp")), "an atomic write left a temporary file"
    assert result.summary.executed == 2 and result.summary.reused == 0


def test_rerun_reuses_saved_runs_and_reruns_only_the_changed_one(files, tmp_path):
    config = _config(files, ["counting-pnp", "pnp"], figures=False)
    CountingPnP.calls = 0
    compare(config, tmp_path, registry=REGISTRY, progress=False)
    assert CountingPnP.calls == 2
    estimate_file = run_dir(tmp_path, "a", "pnp") / "estimate.h5"
    mtime = estimate_file.stat().st_mtime_ns
    again = compare(config, tmp_path, registry=REGISTRY, progress=False)
    assert CountingPnP.calls == 2 and again.summary.executed == 0 and again.summary.reused == 4
    assert estimate_file.stat().st_mtime_ns == mtime
    changed = CompareConfig(
        cases=config.cases, methods=config.methods, params={"counting-pnp": {"sigma_px": "3.0"}}, figures=False
    )
    third = compare(changed, tmp_path, registry=REGISTRY, progress=False)
    assert CountingPnP.calls == 4 and third.summary.executed == 2
    assert estimate_file.stat().st_mtime_ns == mtime
    saved = json.loads((run_dir(tmp_path, "a", "counting-pnp") / "run.json").read_text())
    assert saved["params"]["sigma_px"] == 3.0


def test_a_new_scoring_threshold_rescores_the_saved_estimates_without_solving(files, tmp_path):
    config = _config(files, ["counting-pnp"], figures=False)
    first = compare(config, tmp_path, registry=REGISTRY, progress=False)
    estimate_file = run_dir(tmp_path, "a", "counting-pnp") / "estimate.h5"
    mtime = estimate_file.stat().st_mtime_ns
    CountingPnP.calls = 0
    stricter = dataclasses.replace(config, min_confidence=0.8)
    second = compare(stricter, tmp_path, registry=REGISTRY, progress=False)
    assert CountingPnP.calls == 0 and second.summary.rescored == 2 and second.summary.executed == 0
    assert estimate_file.stat().st_mtime_ns == mtime
    rec = load_recording(files["a"])
    expected = score(load_estimate(estimate_file), rec, min_confidence=0.8).to_dict()
    assert without_latency(second.summary.records[0]["score"]) == without_latency(expected)
    # confidence is uniform in [0.5, 1], so about 3/5 of the detections fall below 0.8 and are excluded
    excluded = second.summary.records[0]["score"]["keypoints"]["psm1_tip"]["low_confidence_excluded"]
    assert excluded > first.summary.records[0]["score"]["keypoints"]["psm1_tip"]["low_confidence_excluded"] + 50


def test_a_variant_runs_a_method_again_under_its_own_name_and_parameters(files, tmp_path):
    config = CompareConfig(
        cases=tuple(cases_from_files([files["a"]])),
        methods=("pnp", "pnp-linear"),
        variants={"pnp-linear": "pnp"},
        params={"pnp-linear": {"robust": "linear"}},
        figures=False,
    )
    result = compare(config, tmp_path, registry=REGISTRY, progress=False)
    plain, linear = result.summary.records
    assert (plain["method"], linear["method"], linear["base_method"]) == ("pnp", "pnp-linear", "pnp")
    assert plain["params"]["robust"] == "cauchy" and linear["params"]["robust"] == "linear"
    # 5 % outliers: the robust loss ignores them, plain least squares is pulled off (limits.md: 6.5x the bound)
    assert linear["score"]["handeye"]["reference_px"]["rms"] > 2 * plain["score"]["handeye"]["reference_px"]["rms"]
    assert "| pnp-linear |" in (tmp_path / "table.md").read_text()
    with pytest.raises(ValidationError, match="name of a registered method"):
        compare(dataclasses.replace(config, variants={"pnp": "pnp"}), tmp_path, registry=REGISTRY, progress=False)
    with pytest.raises(UnknownMethodError, match="unknown method 'nope'"):
        compare(dataclasses.replace(config, variants={"pnp-linear": "nope"}), tmp_path, registry=REGISTRY)


def test_figures_of_results_no_longer_tabulated_are_removed(files, tmp_path):
    compare(_config(files, ["pnp"]), tmp_path, registry=REGISTRY, progress=False)
    (tmp_path / "figures" / "notes.txt").write_text("mine")
    only_a = CompareConfig(cases=tuple(cases_from_files([files["a"]])), methods=("pnp",))
    compare(only_a, tmp_path, registry=REGISTRY, progress=False)
    names = {p.name for p in (tmp_path / "figures").iterdir()}
    assert {"reprojection_a.png", "errors_a.pdf", "boxplot_a.png"} <= names
    assert not [n for n in names if n.endswith(("_b.png", "_b.pdf"))], "case b is not in the tables any more"
    assert "notes.txt" in names, "a file compare did not draw is left alone"
    assert json.loads((tmp_path / "figures" / "drawn.json").read_text())["files"] == sorted(
        names - {"notes.txt", "drawn.json"}
    )


def test_interrupted_compare_resumes_with_the_missing_runs_only(files, tmp_path):
    config = _config(files, ["counting-pnp"], figures=False)
    compare(config, tmp_path, registry=REGISTRY, progress=False)
    (run_dir(tmp_path, "b", "counting-pnp") / "run.json").unlink()  # as if killed before the run was complete
    CountingPnP.calls = 0
    resumed = compare(config, tmp_path, registry=REGISTRY, progress=False)
    assert CountingPnP.calls == 1 and resumed.summary.executed == 1 and resumed.summary.reused == 1


def test_ctrl_c_stops_the_compare_and_the_next_one_resumes(files, tmp_path):
    config = _config(files, ["counting-pnp", "interrupting"], figures=False)
    with pytest.raises(KeyboardInterrupt):
        compare(config, tmp_path, registry=REGISTRY, progress=False)
    # the run that finished before the interrupt is saved whole; nothing is half-written
    assert json.loads((run_dir(tmp_path, "a", "counting-pnp") / "run.json").read_text())["status"] == "ok"
    assert not list(tmp_path.rglob("*.tmp"))
    CountingPnP.calls = 0
    resumed = compare(_config(files, ["counting-pnp"], figures=False), tmp_path, registry=REGISTRY, progress=False)
    assert resumed.summary.reused >= 1 and CountingPnP.calls == resumed.summary.executed <= 1
    assert [r["status"] for r in resumed.summary.records] == ["ok", "ok"]


def test_a_failing_method_is_reported_and_the_others_complete(files, tmp_path):
    result = compare(_config(files, ["failing", "pnp"], figures=False), tmp_path, registry=REGISTRY, progress=False)
    status = {(r["case"], r["method"]): r for r in result.summary.records}
    assert all(status[(c, "pnp")]["status"] == "ok" for c in ("a", "b"))
    failed = status[("a", "failing")]
    assert failed["status"] == "failed" and "SolverError: deliberate failure" in failed["error"]
    assert "deliberate failure" in (run_dir(tmp_path, "a", "failing") / "error.txt").read_text()
    table = (tmp_path / "table.md").read_text()
    assert re.search(r"\| failing \| failed \[1\] \|", table) and "deliberate failure" in table
    rows = list(csv.DictReader((tmp_path / "results.csv").open()))
    assert {r["status"] for r in rows if r["method"] == "failing"} == {"failed"}
    # a failed run is attempted again by the next compare (it may have been transient)
    assert (
        compare(
            _config(files, ["failing", "pnp"], figures=False), tmp_path, registry=REGISTRY, progress=False
        ).summary.executed
        == 2
    )


def test_missing_stream_and_missing_calibration_are_na_with_the_reason(files, tmp_path):
    result = compare(
        _config(files, ["needs-images", "park-board"], figures=False), tmp_path, registry=REGISTRY, progress=False
    )
    status = {(r["case"], r["method"]): r for r in result.summary.records}
    assert status[("a", "needs-images")]["status"] == "n/a"
    assert "needs stream 'images'" in status[("a", "needs-images")]["reason"]
    assert status[("b", "park-board")]["status"] == "n/a"
    assert "calibration session" in status[("b", "park-board")]["reason"]
    table = (tmp_path / "table.md").read_text()
    assert "needs stream 'images'" in table and "| n/a [1] |" in table


def test_a_learned_method_without_training_is_na_naming_the_option_and_the_file_key(files, tmp_path):
    # the reason gave only the comparison file's syntax, to a user who had run compare with --preset
    config = CompareConfig(cases=tuple(cases_from_files([files["a"]])), methods=("lstm",), figures=False)
    (record,) = compare(config, tmp_path, progress=False).summary.records
    assert record["status"] == "n/a" and "--train REC.h5" in record["reason"], record["reason"]
    assert "training = [{ path = FILE }]" in record["reason"] and "--param lstm.model=MODEL.pt" in record["reason"]


class WarningPnP(PnPMethod):
    """Tip PnP whose estimate carries a warning, as an AX=XB solve on a moved board's session does."""

    name = "warning-pnp"

    def fit(self, recording, params):
        estimate = super().fit(recording, params)
        return dataclasses.replace(estimate, diagnostics={**estimate.diagnostics, "warnings": ["the board moved"]})


def test_a_methods_warnings_reach_the_record_and_the_report_and_survive_a_rescore(files, tmp_path):
    # they were printed once on stderr, and a re-used or re-scored run said nothing
    registry = {**REGISTRY, WarningPnP.name: WarningPnP}
    config = _config(files, ["warning-pnp", "pnp"], figures=False)
    compare(config, tmp_path, registry=registry, progress=False)
    records = json.loads((tmp_path / "results.json").read_text())["runs"]
    warned = {(r["case"], r["method"]): r.get("warnings") for r in records}
    assert warned == {("a", "warning-pnp"): ["the board moved"], ("b", "warning-pnp"): ["the board moved"],
                      ("a", "pnp"): None, ("b", "pnp"): None}  # fmt: skip
    report = (tmp_path / "report.md").read_text()
    assert "## Warnings of runs with a result" in report and "| a | warning-pnp | the board moved |" in report
    compare(dataclasses.replace(config, min_confidence=0.9), tmp_path, registry=registry, progress=False)
    assert "| b | warning-pnp | the board moved |" in (tmp_path / "report.md").read_text()


def test_a_scene_that_is_also_a_training_recording_is_warned_of(files, tmp_path, caplog):
    # compare X --train X scored the model on the frames it was trained on, without a word
    from comparisons.runner import plan

    same = CompareConfig(cases=tuple(cases_from_files([files["a"]], training=[files["a"]])), methods=("lstm",))
    with caplog.at_level("WARNING"):
        plan(same, tmp_path)
    assert "shares frames with the training recording" in caplog.text
    caplog.clear()
    split = Case(
        "s", RecordingSpec(preset="glove-suturing", frames=400, start=300),
        training=(RecordingSpec(preset="glove-suturing", frames=400, stop=300),),
    )  # fmt: skip
    with caplog.at_level("WARNING"):
        plan(CompareConfig(cases=(split,), methods=("lstm",)), tmp_path)
    assert "shares frames" not in caplog.text


def test_na_runs_count_as_na_on_every_compare_not_as_reused(files, tmp_path):
    config = _config(files, ["needs-images", "park-board", "pnp"], figures=False)
    first = compare(config, tmp_path, registry=REGISTRY, progress=False).summary
    assert (first.executed, first.reused, first.not_applicable) == (4, 0, 2)  # park-board: n/a without running
    again = compare(config, tmp_path, registry=REGISTRY, progress=False).summary
    assert (again.executed, again.rescored, again.reused, again.not_applicable) == (0, 0, 2, 4)
    retabulated = tabulate(tmp_path).summary
    assert (retabulated.reused, retabulated.not_applicable) == (2, 4)


def test_a_compare_where_no_run_succeeded_still_tabulates_every_cell(files, tmp_path):
    compare(_config(files, ["needs-images", "failing"], figures=False), tmp_path, registry=REGISTRY, progress=False)
    table = (tmp_path / "table.md").read_text()
    assert "| method | a PSMs | b PSMs |" in table
    assert re.search(r"\| needs-images \| n/a \[1\] \| n/a \[2\] \|", table)
    assert re.search(r"\| failing \| failed \[3\] \| failed \[3\] \|", table)
    tex = (tmp_path / "table.tex").read_text()
    assert r"\begin{tabular}{lcc}" in tex and r"\cmidrule(lr){2-2} \cmidrule(lr){3-3}" in tex
    assert r"needs-images & n/a [1] & n/a [2] \\" in tex


def test_a_calibrating_method_is_scored_on_the_scene_with_its_static_answer(files, tmp_path):
    case = Case("a-cal", RecordingSpec(path=files["a"]), calibration=RecordingSpec(path=files["board"]))
    config = CompareConfig(cases=(case,), methods=("park-board",), figures=False)
    result = compare(config, tmp_path, registry=REGISTRY, progress=False)
    record = result.summary.records[0]
    assert record["status"] == "ok" and record["source"] == "calibration" and record["calibrated_on"] == "board"
    estimate = load_estimate(run_dir(tmp_path, "a-cal", "park-board") / "estimate.h5")
    scene = load_recording(files["a"])
    assert estimate.n_frames == scene.n_frames and not estimate.online
    assert np.ptp(estimate.T_cam_ecm, axis=0).max() == 0.0  # one static answer on every scene frame
    # the board session is noise-free, so AX=XB recovers the rig's hand-eye to rounding (1e-9 of a 5 mm offset)
    assert record["score"]["handeye"]["translation_mm"]["max"] < 1e-6
    assert record["score"] == score(estimate, scene).to_dict() | {"latency_ms": record["score"]["latency_ms"]}
    assert "^" in (tmp_path / "table.md").read_text()


def test_tables_hold_the_numbers_score_gives(files, tmp_path):
    compare(_config(files, ["pnp"], figures=False), tmp_path, registry=REGISTRY, progress=False)
    recordings = {c: load_recording(files[c]) for c in ("a", "b")}
    direct = {c: score(solve(rec, "pnp"), rec) for c, rec in recordings.items()}
    rows = {r["case"]: r for r in csv.DictReader((tmp_path / "results.csv").open())}
    for c, sc in direct.items():
        kp = sc.keypoints["psm1_tip"]["reproj_px"]
        assert float(rows[c]["keypoints.psm1_tip.reproj_px.mean"]) == pytest.approx(kp.mean, rel=1e-12)
        assert float(rows[c]["handeye.rotation_deg.rms"]) == pytest.approx(sc.handeye["rotation_deg"].rms, rel=1e-12)
        assert float(rows[c]["overall.tip_error_mm.mean"]) == pytest.approx(sc.overall["tip_error_mm"].mean, rel=1e-12)
    table = (tmp_path / "table.md").read_text()
    for sc in direct.values():
        for psm in ("psm1", "psm2"):
            kp = sc.keypoints[f"{psm}_tip"]["reproj_px"]
            assert f"{kp.mean:.2f} +- {kp.std:.2f}" in table
    # a dataset of two cases pools every frame: the cell equals the statistics of the concatenated errors
    pooled = CompareConfig(
        cases=tuple(Case(c, RecordingSpec(path=files[c]), dataset="both") for c in ("a", "b")),
        methods=("pnp",),
        figures=False,
    )
    compare(pooled, tmp_path / "pooled", registry=REGISTRY, progress=False)
    errors = np.concatenate(
        [frame_errors(solve(rec, "pnp"), rec)["keypoints"]["psm2_tip"]["reproj_px"] for rec in recordings.values()]
    )
    expected = Stats.of(errors)
    assert f"{expected.mean:.2f} +- {expected.std:.2f}" in (tmp_path / "pooled" / "table.md").read_text()


def test_tabulate_rewrites_the_outputs_from_saved_runs_only(files, tmp_path):
    compare(_config(files, ["counting-pnp"], figures=False), tmp_path, registry=REGISTRY, progress=False)
    before = (tmp_path / "results.json").read_text()
    (tmp_path / "results.json").unlink()
    CountingPnP.calls = 0
    result = tabulate(tmp_path)
    assert CountingPnP.calls == 0 and result.summary.executed == 0
    assert json.loads((tmp_path / "results.json").read_text())["runs"] == json.loads(before)["runs"]
    with pytest.raises(HandEyeError, match="no compare.toml"):
        tabulate(tmp_path / "empty")


def test_process_pool_gives_the_same_results_as_in_process(files, tmp_path):
    inline = compare(_config(files, ["pnp"], figures=False), tmp_path / "inline", progress=False)
    pooled = compare(_config(files, ["pnp"], figures=False, workers=2), tmp_path / "pool", progress=False)
    for a, b in zip(inline.summary.records, pooled.summary.records, strict=True):
        assert without_latency(a["score"]) == without_latency(b["score"])
        T_a = load_estimate(run_dir(tmp_path / "inline", a["case"], "pnp") / "estimate.h5").T_cam_ecm
        T_b = load_estimate(run_dir(tmp_path / "pool", b["case"], "pnp") / "estimate.h5").T_cam_ecm
        np.testing.assert_array_equal(T_a, T_b)


def test_in_process_runs_do_not_overlap_the_saving_of_the_one_before(files, tmp_path, monkeypatch):
    # with one worker the runs execute in this process: a run that overlapped the saving and scoring of the
    # one before shared the interpreter with it, which inflated its per-frame latency (gtsam-window
    # 1.07-1.09 against 0.62-0.70 ms a frame alone); one task is in flight at a time
    import time

    from comparisons import runner

    intervals: dict[str, list[tuple[float, float]]] = {"run": [], "save": []}

    def timed(kind, function):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                time.sleep(0.02)  # a save slow enough for a queued run to start within it
                intervals[kind].append((start, time.perf_counter()))

        return wrapper

    monkeypatch.setattr(runner, "execute", timed("run", runner.execute))
    monkeypatch.setattr(runner, "save_outcome", timed("save", runner.save_outcome))
    compare(_config(files, ["pnp", "counting-pnp"]), tmp_path, registry=REGISTRY, progress=False)
    assert len(intervals["run"]) == 4 and len(intervals["save"]) == 4
    for run_start, run_end in intervals["run"]:
        assert not any(start < run_end and run_start < end for start, end in intervals["save"])


def test_in_process_runs_execute_in_the_calling_thread(files, tmp_path, monkeypatch):
    # so Ctrl-C interrupts the run itself: a worker thread went on to the end of a long training after
    # the compare had said it was interrupted, and what it then finished was not saved
    import threading

    from comparisons import runner

    threads = []
    execute = runner.execute
    monkeypatch.setattr(runner, "execute", lambda task: threads.append(threading.current_thread()) or execute(task))
    compare(_config(files, ["pnp"], figures=False), tmp_path, registry=REGISTRY, progress=False)
    assert threads == [threading.main_thread()] * 2


def test_pool_workers_are_interrupted_in_a_task_only():
    # Ctrl-C reaches every process of the group; an idle pool worker printed a traceback from its queue
    import os
    import signal
    import time

    from comparisons import runner

    def interrupted_while_running():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(5)

    previous = signal.getsignal(signal.SIGINT)
    try:
        runner._idle_workers_ignore_interrupts()
        os.kill(os.getpid(), signal.SIGINT)  # waiting for a task: ignored
        start = time.perf_counter()
        with pytest.raises(KeyboardInterrupt):
            runner.interruptible(interrupted_while_running)
        assert time.perf_counter() - start < 4, "the task itself was interrupted"
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN, "idle again: ignored again"
        assert runner.interruptible(sum, [1, 2]) == 3
    finally:
        signal.signal(signal.SIGINT, previous)

"""``handeye-opt bench``: every method on the same recording, timed in a fresh process each, with peak memory.

Online methods are timed per frame (median of their per-frame update times), batch methods per solve
(wall time of ``solve``); each is repeated ``repeat`` times and the fastest run kept. Memory is the
process's peak resident set (``resource.getrusage``): the absolute peak and the rise during the solve
above the peak after loading the recording. Methods that calibrate on a board session (AX=XB) run on the
calibration recording and are also compared with OpenCV's ``calibrateHandEye`` on the same poses
(through ``baselines.axxb.opencv_adapter``): its time and the difference of the two answers.
"""

from __future__ import annotations

import multiprocessing
import resource
import sys
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from handeye_opt.errors import MissingStreamError, UnknownMethodError, ValidationError
from handeye_opt.geometry import rotation_error, translation_error
from handeye_opt.methods import Method, available_methods

from .cases import RecordingSpec
from .runner import method_source


@dataclass
class BenchRow:
    """One timed method: ``kind`` is ``online``, ``batch`` or ``opencv`` (OpenCV's solver of that name)."""

    method: str
    kind: str
    status: str = "ok"
    reason: str = ""
    frames: int = 0
    seconds: float = float("nan")
    peak_rss_mb: float = float("nan")
    solve_rss_mb: float = float("nan")
    ratio: float = float("nan")
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def unit(self) -> str:
        return "s/frame" if self.kind == "online" else "s/solve"


@dataclass
class BenchResult:
    recording: str
    frames: int
    rows: list[BenchRow]


def _maxrss_mb() -> float:
    scale = 1.0 if sys.platform == "darwin" else 1024.0  # bytes on macOS, KiB on Linux
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * scale / 2**20


def _opencv_rows(name: str, recording: Any, T_ours: np.ndarray, repeat: int) -> list[BenchRow]:
    try:
        from baselines.axxb.opencv_adapter import OPENCV_METHODS, opencv_calibrate_hand_eye
    except ImportError:
        return []
    if name not in OPENCV_METHODS or recording.target is None or recording.T_base_ecm is None:
        return []
    valid = recording.target.valid
    T_base_ecm, T_cam_target = recording.T_base_ecm[valid], recording.target.T_cam_target[valid]
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        T_cv = opencv_calibrate_hand_eye(T_base_ecm, T_cam_target, method=name)
        best = min(best, time.perf_counter() - start)
    extra = {
        "vs_ours_deg": float(np.degrees(rotation_error(T_cv, T_ours))),
        "vs_ours_mm": float(translation_error(T_cv, T_ours) * 1e3),
    }
    return [BenchRow(f"opencv-{name}", "opencv", frames=int(valid.sum()), seconds=best, extra=extra)]


def bench_one(
    name: str,
    method_cls: type[Method],
    spec: RecordingSpec,
    calibration: RecordingSpec | None,
    params: Mapping[str, Any],
    repeat: int,
) -> list[BenchRow]:
    """Time one method (in the calling process); returns its row and, for AX=XB, OpenCV's row."""
    kind = "online" if method_cls.online else "batch"
    source = method_source(method_cls, params)
    try:
        if source == "calibration":
            recording = calibration.load()
        else:
            recording = spec.load()
        method = method_cls()
        loaded_mb = _maxrss_mb()
        best, estimate = float("inf"), None
        for _ in range(repeat):
            start = time.perf_counter()
            estimate = method.solve(recording, **dict(params))
            wall = time.perf_counter() - start
            best = min(best, float(np.median(estimate.started_latency_s)) if kind == "online" else wall)
        peak = _maxrss_mb()
        row = BenchRow(
            name,
            kind,
            frames=recording.n_frames,
            seconds=best,
            peak_rss_mb=peak,
            solve_rss_mb=max(0.0, peak - loaded_mb),
        )
        return (
            [row] + _opencv_rows(name, recording, estimate.T_cam_ecm[-1], repeat) if source == "calibration" else [row]
        )
    except MissingStreamError as exc:
        return [BenchRow(name, kind, status="n/a", reason=str(exc))]
    except Exception as exc:  # one failing method does not stop the benchmark
        return [BenchRow(name, kind, status="failed", reason=f"{type(exc).__name__}: {exc}")]


def _cannot_run(name: str, method_cls: type[Method], calibration: RecordingSpec | None, params: Mapping) -> str:
    """Why a method cannot be benchmarked with what was given ('' if it can)."""
    source = method_source(method_cls, params)
    if source == "training":
        return f"method {name} needs a trained model; pass --param {name}.model=MODEL.pt"
    if source == "calibration" and calibration is None:
        return (
            f"method {name} calibrates on a board session and the recording has no board poses; pass --calibration REC"
        )
    return ""


def _check_params(
    names: Sequence[str], registry: Mapping[str, type[Method]], params: Mapping[str, Mapping[str, Any]]
) -> None:
    """Raise, before anything runs, for parameters of an unknown or unbenched method or with a bad name or value."""
    for method in sorted(params):
        if method not in registry:
            known = ", ".join(registry) or "none"
            raise UnknownMethodError(f"parameters given for unknown method {method!r}; available methods: {known}")
        if method not in names:
            raise ValidationError(
                f"parameters given for {method!r}, which is not among the methods benched; add it to --methods"
            )
    for name in names:
        registry[name]().resolve_params(params.get(name, {}))  # a ParameterError naming the parameter


def bench(
    spec: RecordingSpec,
    *,
    methods: Sequence[str] | None = None,
    calibration: RecordingSpec | None = None,
    repeat: int = 1,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    registry: Mapping[str, type[Method]] | None = None,
    progress: bool = False,
) -> BenchResult:
    """Benchmark methods on one recording, each in a fresh worker process (so memory peaks are its own).

    Parameters
    ----------
    spec : RecordingSpec
        The recording (file or preset).
    methods : sequence of str, optional
        Default: every registered method.
    calibration : RecordingSpec, optional
        Calibration session for methods that need board poses; default: the recording itself if it is one
        (it has board poses), as ``solve`` takes it.
    repeat : int
        Timed runs per method; the fastest is kept.
    params : dict
        ``{method: {key: value}}`` parameter overrides.
    progress : bool
        A progress bar on stderr, one step per method.
    """
    if repeat < 1:
        raise ValidationError(f"--repeat {repeat}: must be >= 1")
    registry = dict(available_methods() if registry is None else registry)
    names = list(registry) if methods is None else list(methods)
    unknown = [m for m in names if m not in registry]
    if unknown:
        raise ValidationError(f"unknown method {unknown[0]!r}; available methods: {', '.join(registry) or 'none'}")
    params = params or {}
    _check_params(names, registry, params)
    recording = spec.load()
    if calibration is None and recording.has("target"):  # a board session: the calibration methods' own input
        calibration = spec
    rows: list[BenchRow] = []
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload([__name__])
    bar = tqdm(names, desc="bench", unit="method", file=sys.stderr, disable=not progress)
    for name in bar:
        bar.set_postfix_str(name)
        cls = registry[name]
        reason = _cannot_run(name, cls, calibration, params.get(name, {}))
        if reason:
            rows.append(BenchRow(name, "online" if cls.online else "batch", status="n/a", reason=reason))
            continue
        with ProcessPoolExecutor(1, mp_context=context) as pool:
            future = pool.submit(bench_one, name, cls, spec, calibration, params.get(name, {}), repeat)
            try:
                rows += future.result()
            except Exception as exc:  # the worker died
                rows.append(BenchRow(name, "batch", status="failed", reason=f"{type(exc).__name__}: {exc}"))
    for kind in ("online", "batch"):
        timed = [r for r in rows if r.status == "ok" and (r.kind == kind or (kind == "batch" and r.kind == "opencv"))]
        if timed:
            fastest = min(r.seconds for r in timed)
            for r in timed:
                r.ratio = r.seconds / fastest if fastest > 0 else float("nan")
    return BenchResult(recording.name or spec.label, recording.n_frames, rows)


def format_bench(result: BenchResult) -> str:
    """A plain-text table of a benchmark (times, ratio to the fastest of the same kind, memory)."""
    lines = [
        f"bench on {result.recording} ({result.frames} frames); online: median time per frame, batch: time per "
        "solve; ratio to the fastest of the same kind (OpenCV's solvers count as batch); memory: process peak RSS "
        "and its rise during the solve",
        f"{'method':<20} {'kind':<7} {'time':>14} {'ratio':>7} {'peak MB':>8} {'solve MB':>9}  notes",
    ]
    for r in result.rows:
        if r.status != "ok":
            lines.append(f"{r.method:<20} {r.kind:<7} {r.status:>14}  {r.reason}")
            continue
        note = ""
        if r.kind == "opencv":
            note = f"vs ours: {r.extra['vs_ours_deg']:.2e} deg, {r.extra['vs_ours_mm']:.2e} mm"
        elif r.kind == "batch":
            note = f"{r.frames} frames"
        time_text = f"{r.seconds * 1e3:.3f} ms" if r.kind == "online" else f"{r.seconds:.4f} s"
        peak = "-" if np.isnan(r.peak_rss_mb) else f"{r.peak_rss_mb:.0f}"
        solve = "-" if np.isnan(r.solve_rss_mb) else f"{r.solve_rss_mb:.1f}"
        lines.append(f"{r.method:<20} {r.kind:<7} {time_text:>14} {r.ratio:>7.2f} {peak:>8} {solve:>9}  {note}")
    return "\n".join(lines)

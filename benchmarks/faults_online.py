"""Fault injection into the online stream of an online method (gtsam-window, lstm): a table of faults survived.

Each fault corrupts frames ``[start, start + length)`` of a simulated stream (the hand-eye jump
persists). For every fault the session must never raise and its estimate must stay finite; we report
how many frames after the fault ends its causal error (reference-point reprojection against the
truth, px) takes to come back within ``max(2 x, +3 px)`` of a fault-free run, and how the session's
diagnostics changed (which counters saw the fault).

    python benchmarks/faults_online.py [--method gtsam-window] [--frames 900] [--param k=v ...]

The stream is simulated without kinematic error unless ``--with-kinematic-error``; pass
``--param sigma_px=2.5`` to gtsam-window to match the detector's noise then.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from handeye_opt.geometry import compose, make_transform, so3_exp, transform_points
from handeye_opt.methods import FrameEstimate, StreamSpec, get_method
from handeye_opt.recording import Frame, Recording
from handeye_opt.scoring import reference_errors_px

RECOVERY_WINDOW = 30  # frames the error must stay recovered
EXACT_KINEMATICS = (
    "kinematic_error.arm_offset_deg=[0, 0]",
    "kinematic_error.insertion_offset_mm=[0, 0]",
    "kinematic_error.roll_offset_deg=[0, 0]",
    "kinematic_error.wrist_offset_deg=[0, 0]",
    "kinematic_error.backlash_deg=[0, 0]",
    "kinematic_error.deflection_mm=0",
)
"""Simulator overrides that remove the kinematic error, so the fault-free error is the detection noise's
(about 1 px) and recovery is measured against it, not against tens of pixels of kinematic error."""
JUMP = make_transform(so3_exp(np.radians([0.0, 1.0, 1.5])), [0.003, -0.002, 0.002])  # 1.8 deg, 4.1 mm


@dataclasses.dataclass(frozen=True)
class Fault:
    name: str
    description: str
    corrupt: Callable[[list[Frame], int, int, np.random.Generator, Recording], list[Frame]]
    stream: str  # what it corrupts: kinematics, keypoints (detections and their ECM points), time, truth
    persistent: bool = False


def _replace(frames: list[Frame], start: int, stop: int, fn: Callable[[Frame], Frame]) -> list[Frame]:
    return [fn(f) if start <= k < stop else f for k, f in enumerate(frames)]


def _nan_pose(frames, a, b, rng, rec):
    def fn(f):
        T = {psm: np.full((4, 4), np.nan) if psm == "psm1" else T for psm, T in f.T_ecm_psm.items()}
        pts = f.points_ecm.copy()
        pts[[i for i, n in enumerate(f.keypoint_names) if n.startswith("psm1")]] = np.nan
        return dataclasses.replace(f, T_ecm_psm=T, points_ecm=pts)

    return _replace(frames, a, b, fn)


def _inf_pose(frames, a, b, rng, rec):
    return _replace(frames, a, b, lambda f: dataclasses.replace(f, points_ecm=np.full_like(f.points_ecm, np.inf)))


def _inf_pixels(frames, a, b, rng, rec):
    return _replace(frames, a, b, lambda f: dataclasses.replace(f, pixels=np.full_like(f.pixels, np.inf)))


def _nan_pixels(frames, a, b, rng, rec):
    return _replace(
        frames, a, b,
        lambda f: dataclasses.replace(f, pixels=np.full_like(f.pixels, np.nan), confidence=np.ones_like(f.confidence)),
    )  # fmt: skip


def _outliers(frames, a, b, rng, rec):
    w, h = rec.camera.image_size

    def fn(f):
        px = np.column_stack([rng.uniform(0, w, len(f.pixels)), rng.uniform(0, h, len(f.pixels))])
        return dataclasses.replace(f, pixels=px, confidence=np.full(len(px), 0.9))

    return _replace(frames, a, b, fn)


def _blackout(frames, a, b, rng, rec):
    return _replace(
        frames, a, b,
        lambda f: dataclasses.replace(f, pixels=np.full_like(f.pixels, np.nan), confidence=np.zeros_like(f.confidence)),
    )  # fmt: skip


def _out_of_order(frames, a, b, rng, rec):
    out = list(frames)
    for k in range(a, b - 1, 2):
        out[k], out[k + 1] = frames[k + 1], frames[k]
    return out


def _duplicate(frames, a, b, rng, rec):
    out = []
    for k, f in enumerate(frames):
        out.append(f)
        if a <= k < b:
            out.append(f)
    return out


def _handeye_jump(frames, a, b, rng, rec):
    """From frame ``a`` on the camera sits at ``JUMP @ T_cam_ecm``: detections move accordingly."""

    def fn(f):
        i = f.index
        T_old = rec.truth.T_cam_ecm[i]
        p_true = np.stack([rec.points_ecm(n, truth=True)[i] for n in f.keypoint_names])
        clean_old = rec.camera.project(transform_points(T_old, p_true))
        clean_new = rec.camera.project(transform_points(compose(JUMP, T_old), p_true))
        return dataclasses.replace(f, pixels=f.pixels + (clean_new - clean_old))

    return _replace(frames, a, len(frames), fn)


FAULTS = (
    Fault("nan-pose", "PSM1 pose NaN (kinematics dropout)", _nan_pose, "kinematics"),
    Fault("inf-points", "every keypoint's ECM point inf", _inf_pose, "keypoints"),
    Fault("inf-pixels", "detections inf", _inf_pixels, "keypoints"),
    Fault("nan-pixels", "detections NaN with confidence 1", _nan_pixels, "keypoints"),
    Fault("outlier-burst", "detections uniform in the image, confidence 0.9", _outliers, "keypoints"),
    Fault("blackout", "no detections", _blackout, "keypoints"),
    Fault("out-of-order", "consecutive frames swapped (time goes back)", _out_of_order, "time"),
    Fault("duplicate", "each frame delivered twice (same stamp)", _duplicate, "time"),
    Fault(
        "handeye-jump", "the true hand-eye jumps 1.8 deg / 4.1 mm and stays", _handeye_jump, "truth", persistent=True
    ),
)


def run_stream(method: str, spec: StreamSpec, frames: list[Frame], params: dict[str, Any]) -> dict[str, Any]:
    """Feed frames through a fresh session; per recording frame keep the last prediction made for it."""
    session = get_method(method).open_session(spec, **params)
    n = max(f.index for f in frames) + 1
    predicted = np.full((n, 4, 4), np.nan)
    raised, non_finite = None, 0
    for frame in frames:
        try:
            out: FrameEstimate = session.update(frame)
        except Exception as exc:  # noqa: BLE001 - the session must never raise; we record it if it does
            raised = f"{type(exc).__name__}: {exc}"
            break
        if not (np.isfinite(out.T_cam_ecm).all() and np.isfinite(out.T_cam_ecm_predicted).all()):
            non_finite += 1
        predicted[frame.index] = out.T_cam_ecm_predicted
    return {"predicted": predicted, "raised": raised, "non_finite": non_finite, "diagnostics": session.diagnostics()}


NOT_COUNTERS = ("window", "hidden_size", "init_inliers", "longest_blackout")
"""Integer diagnostics that are settings or snapshots (a count at one moment, a longest run), not counts."""


def _is_counter(name: str, value: Any) -> bool:
    """A count of events, frames or detections: an integer, neither a frame number (``*_frame``) nor a setting
    or snapshot (:data:`NOT_COUNTERS`); fractions, measurements and unset values (None) are not counts."""
    integer = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    return integer and not name.endswith("_frame") and name not in NOT_COUNTERS


def diagnostics_changes(
    before: dict[str, Any], after: dict[str, Any]
) -> tuple[dict[str, int], dict[str, tuple[Any, Any]]]:
    """How a session's diagnostics moved from the fault-free run to the faulted one: the counters' increments
    (a counter the fault-free run lacks counted from 0), and every other scalar that changed as
    ``(fault-free, faulted)`` (one the fault-free run lacks: None)."""
    counted, changed = {}, {}
    for name, value in after.items():
        if _is_counter(name, value) and _is_counter(name, before.get(name, 0)):
            if value != before.get(name, 0):
                counted[name] = int(value - before.get(name, 0))
        elif isinstance(value, (int, float, str, type(None))) and value != before.get(name):
            changed[name] = (before.get(name), value)
    return counted, changed


def inject(
    rec: Recording,
    method: str,
    params: dict[str, Any],
    start: int,
    length: int,
    seed: int = 0,
    faults: tuple[Fault, ...] = FAULTS,
) -> list[dict[str, Any]]:
    """Run every fault and the fault-free baseline; one result row per fault."""
    spec = StreamSpec.from_recording(rec)
    clean = list(rec.frames(images="images" in get_method(method).requires))
    base = run_stream(method, spec, clean, params)
    truth = rec.truth.T_cam_ecm
    ok = np.isfinite(base["predicted"]).all(axis=(1, 2))
    e_base = np.full(rec.n_frames, np.nan)
    e_base[ok] = reference_errors_px(base["predicted"][ok], truth[ok], rec)
    rows = []
    for fault in faults:
        rng = np.random.default_rng(seed)
        stream = fault.corrupt(clean, start, start + length, rng, rec)
        result = run_stream(method, spec, stream, params)
        T_true = truth.copy()
        if fault.persistent:
            T_true[start:] = compose(JUMP, truth[start:])
        P = result["predicted"]
        finite = np.isfinite(P).all(axis=(1, 2))
        err = np.full(rec.n_frames, np.inf)
        err[finite] = reference_errors_px(P[finite], T_true[finite], rec)
        good = err <= np.maximum(2.0 * e_base, e_base + 3.0)
        after = start if fault.persistent else start + length
        recovered = None
        for t in range(after, rec.n_frames - RECOVERY_WINDOW):
            if good[t : t + RECOVERY_WINDOW].all():
                recovered = t - after
                break
        counted, changed = diagnostics_changes(base["diagnostics"], result["diagnostics"])
        rows.append({
            "fault": fault.name, "stream": fault.stream, "description": fault.description, "raised": result["raised"],
            "non_finite": result["non_finite"], "recovered_after": recovered,
            "peak_error_px": float(np.max(err[start:])) if np.isfinite(err[start:]).any() else float("inf"),
            "diagnostics": counted, "changed": changed,
        })  # fmt: skip
    return rows


def _scalar(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def format_table(rows: list[dict[str, Any]], method: str) -> str:
    lines = [
        f"faults survived by {method} (recovery: frames after the fault until the causal error is back)",
        f"{'fault':<14} {'raised':<7} {'non-finite':>10} {'recovered':>10}  diagnostics that counted it",
        f"{'':<46}(other diagnostics that changed: fault-free -> faulted)",
    ]
    for r in rows:
        rec = "never" if r["recovered_after"] is None else str(r["recovered_after"])
        diag = ", ".join(f"{k} {v:+d}" for k, v in sorted(r["diagnostics"].items()) if k not in ("frames",)) or "-"
        lines.append(f"{r['fault']:<14} {'yes' if r['raised'] else 'no':<7} {r['non_finite']:>10} {rec:>10}  {diag}")
        if r["changed"]:
            moved = ", ".join(f"{k} {_scalar(old)} -> {_scalar(new)}" for k, (old, new) in sorted(r["changed"].items()))
            lines.append(f"{'':<46}({moved})")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="gtsam-window")
    parser.add_argument("--preset", default="glove-suturing")
    parser.add_argument("--frames", type=int, default=900)
    parser.add_argument("--start", type=int, default=300)
    parser.add_argument("--length", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--param", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument(
        "--with-kinematic-error", action="store_true", help="keep the preset's kinematic error (default: exact)"
    )
    args = parser.parse_args()
    from handeye_opt.sim import simulate

    params = dict(p.split("=", 1) for p in args.param)
    needs_images = "images" in get_method(args.method).requires
    overrides = () if args.with_kinematic_error else EXACT_KINEMATICS
    rec = simulate(args.preset, frames=args.frames, seed=args.seed, images=needs_images, overrides=overrides)
    rows = inject(rec, args.method, params, args.start, args.length, args.seed)
    print(format_table(rows, args.method))
    return 1 if any(r["raised"] or r["non_finite"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())

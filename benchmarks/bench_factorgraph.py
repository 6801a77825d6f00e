"""Benchmark of gtsam-window and gtsam-batch: latency, accuracy against pnp, bound ratios, coverage.

Prints four tables:

1. per-frame latency of gtsam-window (everything a frame costs: its factors, the update, reading the
   estimate and its covariance) at L = 30 and L = 100, on the synthetic rig and the presets, in
   interleaved rounds: median, p95 (and its range over the rounds), max (ms) and the real-time factor;
2. accuracy per preset and seed (simulator presets, and the synthetic constant / drifting rigs):
   causal clean-pixel reprojection RMS (px), 3-D tip error RMS (mm), reference-point error RMS (px)
   for pnp, gtsam-window (causal) and gtsam-batch (on the presets both also with ``psm_correction_auto=false``),
   beside the Cramer-Rao bounds; and (2b) the window after its start-up (frames 300:) against pnp
   re-solved causally on the frames so far; (2c) the presets with setup-joint errors of 15 mm per arm,
   the window and the batch uncorrected, by default (the correction on by itself) and with
   ``psm_correction_mm=15``;
3. ratios to the physical limits on the synthetic rig: gtsam-batch / Cramer-Rao bound (constant), causal
   gtsam-window / smooth-drift posterior bound (drifting);
4. consistency of the covariances: the fraction of frames whose truth lies inside the 95 % marginal
   ellipsoid and the mean normalised error (ANEES), where the model matches the truth and where not.

Usage: ``python benchmarks/bench_factorgraph.py [--seeds 3] [--frames 2000] [--preset-frames 3000]
[--latency-rounds 3]``
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import chi2

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from factorgraph_synthetic import synthetic_recording  # noqa: E402

from comparisons.bounds import case_bound  # noqa: E402
from handeye_opt.errors import DegenerateMotionError  # noqa: E402
from handeye_opt.estimate import Estimate  # noqa: E402
from handeye_opt.factorgraph import bounds  # noqa: E402
from handeye_opt.factorgraph.arm_correction import SHIFT_RESIDUAL_SIGMA_M  # noqa: E402
from handeye_opt.factorgraph.arm_errors import ARM_ROTATION_SIGMA_RAD  # noqa: E402
from handeye_opt.factorgraph.methods import WINDOW_PARAMS  # noqa: E402
from handeye_opt.geometry import inverse, se3_log  # noqa: E402
from handeye_opt.methods import StreamSpec, get_method  # noqa: E402
from handeye_opt.recording import Recording  # noqa: E402
from handeye_opt.scoring import frame_errors, reference_errors_px, score  # noqa: E402

CHI2_6_95 = 12.5916
SIGMA_PX = 2.5
PRESETS = ("glove-suturing", "prostatectomy")
EXACT = {"sigma_px": SIGMA_PX}
"""The synthetic rig's kinematics are exact: its residual scale is the detector's 2.5 px."""
WINDOW_DEFAULTS = {name: param.default for name, param in WINDOW_PARAMS.items()}
SYNTHETIC_WINDOW = {**EXACT, "motion_model": "smooth"}
"""The synthetic drifting rig drifts smoothly: the window runs the smooth model there."""


def rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean(np.asarray(values) ** 2)))


def latency_table(frames: int, preset_frames: int, rounds: int) -> None:
    """Wall time as ``Estimate.latency_s`` records it, and the thread's CPU time, in interleaved rounds.

    This machine's speed varies by up to 1.6x between runs minutes apart, so every configuration runs once
    per round, and the table gives the median over the rounds of each run's median and p95, the range of
    the p95 over the rounds, and the slowest frame of all.
    """
    from handeye_opt.sim import simulate

    print(f"\n## 1. gtsam-window per-frame latency ({rounds} interleaved rounds)")
    print(f"load average at start: {' '.join(f'{v:.2f}' for v in os.getloadavg())} on {os.cpu_count()} cores")
    print(f"synthetic: the drifting rig, {frames} frames at 30 Hz, whose exact kinematics never turn the arm")
    print("correction on; its rows force it (psm_correction_mm=2) to time what it adds")
    print(f"presets: seed 0, {preset_frames} frames, the defaults, where the arm correction turns itself on")
    print("frames timed: from the window's first full window (synthetic) or frame 300 (presets)")
    recordings = {"synthetic": synthetic_recording(frames, seed=0, drift=True)[0]}
    recordings.update({preset: simulate(preset, frames=preset_frames, seed=0) for preset in PRESETS})
    cases = [
        ("synthetic", motion, "on" if correction_mm else "off", window,
         {**SYNTHETIC_WINDOW, "motion_model": motion, "psm_correction_mm": correction_mm})
        for motion in ("random-walk", "smooth") for correction_mm in (0.0, 2.0) for window in (30, 100)
    ] + [
        (preset, motion, "auto", window, {"motion_model": motion})
        for preset in PRESETS for motion in ("random-walk", "smooth") for window in (30, 100)
    ]  # fmt: skip
    runs: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {i: [] for i in range(len(cases))}
    for round_ in range(rounds):
        for i, (name, _, _, window, params) in enumerate(cases):
            skip = window if name == "synthetic" else 300
            runs[i].append(_timed_run(recordings[name], {**params, "window": window}, skip))
        print(f"  round {round_ + 1} of {rounds} done", file=sys.stderr)
    print(
        "| recording | motion model | arm correction | L | wall median / p95 (p95 range) / max ms | "
        "CPU median / p95 (p95 range) / max ms | real-time factor (wall, CPU) |"
    )
    print("|---|---|---|---|---|---|---|")
    for i, (name, motion, correction, window, _) in enumerate(cases):
        recording = recordings[name]
        dt_ms = 1e3 * recording.duration_s / (recording.n_frames - 1)
        wall, cpu = [run[0] for run in runs[i]], [run[1] for run in runs[i]]
        factors = ", ".join(f"{dt_ms / np.median([ms.mean() for ms in times]):.0f}x" for times in (wall, cpu))
        cells = [name, motion, correction, str(window), _round_stats(wall), _round_stats(cpu), factors]
        print(f"| {' | '.join(cells)} |")
    print(f"load average at end: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


def _timed_run(recording: Recording, params: dict[str, Any], skip: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame wall and CPU times (ms) of one session over ``recording``, from frame ``skip``."""
    session = get_method("gtsam-window").open_session(StreamSpec.from_recording(recording), **params)
    wall, cpu = [], []
    for frame in recording.frames():
        w0, c0 = time.perf_counter(), time.thread_time()
        session.update(frame)
        cpu.append(time.thread_time() - c0)
        wall.append(time.perf_counter() - w0)
    return np.array(wall[skip:]) * 1e3, np.array(cpu[skip:]) * 1e3


def _round_stats(runs: list[np.ndarray]) -> str:
    """Median over the rounds of each run's median and p95, the p95's range, and the slowest frame (ms)."""
    medians = [np.median(ms) for ms in runs]
    p95s = [np.percentile(ms, 95) for ms in runs]
    spread = f" ({min(p95s):.3f}-{max(p95s):.3f})" if len(runs) > 1 else ""
    return f"{np.median(medians):.3f} / {np.median(p95s):.3f}{spread} / {max(ms.max() for ms in runs):.2f}"


def _scores(recording, estimate, use_psm_correction: bool = True) -> tuple[float, float, float, float]:
    s = score(estimate, recording, use_psm_correction=use_psm_correction)
    ref = frame_errors(estimate, recording)["handeye"]["reference_px"]
    return s.overall["reproj_clean_px"].rms, s.overall["tip_error_mm"].rms, rms(ref), rms(ref[100:])


def _keypoint_rms(errors: dict[str, Any], start: int) -> tuple[float, float]:
    """Clean px and tip mm RMS over every keypoint's frames ``start:`` of :func:`frame_errors`' output."""
    keypoints = errors["keypoints"].values()
    clean = rms(np.concatenate([k["reproj_clean_px"][start:] for k in keypoints]))
    tip = rms(np.concatenate([k["tip_error_mm"][start:] for k in keypoints]))
    return clean, tip


def _corrected_mark(estimate: Estimate) -> str:
    """`` +`` for an estimate with an arm correction (its keypoints placed with the shifts), else empty."""
    return "" if estimate.psm_correction_m is None else " +"


def _as_recorded(recording, estimate, start: int = 0) -> str:
    """For an estimate with an arm correction, its clean px / tip mm with the kinematics as recorded (RMS over
    frames ``start:``), as a cell suffix; empty otherwise."""
    if estimate.psm_correction_m is None:
        return ""
    clean, tip = _keypoint_rms(frame_errors(estimate, recording, use_psm_correction=False), start)
    return f" (as recorded {clean:.2f} / {tip:.2f})"


def causal_pnp(recording, every: int = 100) -> Estimate:
    """``pnp`` re-solved every ``every`` frames on the frames before: a causal static yardstick.

    Frames ``[t, t + every)`` get the pose from frames ``< t``; the first ``every`` frames get the first
    solve's (not causal: score from frame ``every``).
    """
    n = recording.n_frames
    T = np.empty((n, 4, 4))
    for start in range(every, n, every):
        T[start : start + every] = get_method("pnp").solve(recording, frames=start).T_cam_ecm[0]
    T[:every] = T[every]
    return Estimate(method="pnp-causal", T_cam_ecm=T, latency_s=np.zeros(n), online=False, recording=recording.name)


CORRECTED_CELLS = (
    "+ cells: keypoints placed where the method puts them, with its arm shifts (the scorer's default); "
    "'as recorded': clean px / tip mm of its hand-eye with the kinematics as recorded"
)

CAUSAL_START = 300
"""Table 2b scores from this frame: on the presets the window's PnP initialisation waits until frame
125-216 (reference std below 10 px); before, any estimate from the frames so far is 15-40 mm off in 3-D
(pnp on frames 0..t, t <= 200), which dominates an RMS over the recording."""


def true_hand_eye(recording) -> Estimate:
    """The simulator's true ``T_cam_ecm`` as an estimate: with erroneous kinematics its clean-pixel and tip
    errors are the kinematic errors' own, the floor no hand-eye is measured against."""
    n = recording.n_frames
    return Estimate(
        method="truth", T_cam_ecm=recording.truth.T_cam_ecm, latency_s=np.zeros(n), online=False,
        recording=recording.name,
    )  # fmt: skip


def _late_scores(recording, estimate, start: int = CAUSAL_START) -> str:
    """Clean px / tip mm / reference px RMS over frames ``start:`` (and as recorded, with an arm correction)."""
    errors = frame_errors(estimate, recording)
    clean, tip = _keypoint_rms(errors, start)
    reference = rms(errors["handeye"]["reference_px"][start:])
    mark = _corrected_mark(estimate)
    return f"{clean:.2f} / {tip:.2f} / {reference:.2f}{mark}{_as_recorded(recording, estimate, start)}"


def causal_table(seeds: int, frames: int, preset_frames: int, only: list[str] | None = None) -> None:
    """The window against a static estimator that is causal too (``pnp`` on the frames so far)."""
    from handeye_opt.sim import simulate

    print(
        f"\n## 2b. Causal comparison after the start-up: clean px / tip mm / reference px (RMS over frames "
        f"{CAUSAL_START}:)"
    )
    print("pnp-causal: pnp re-solved every 100 frames on the frames before (the static estimate a live user has)")
    print("gtsam-window: the defaults, + where the arm correction turned itself on; uncorrected: the same with")
    print("psm_correction_auto=false (presets only)")
    print("true hand-eye: the simulator's T_cam_ecm scored the same way (on the presets, the kinematic errors' own)")
    print(CORRECTED_CELLS)
    print(
        "| recording | seed | pnp-causal | gtsam-window | gtsam-window uncorrected | pnp (all frames, not causal) | "
        "true hand-eye | init frame |"
    )
    print("|---|---|---|---|---|---|---|---|")
    cases = [(p, lambda seed, p=p: simulate(p, frames=preset_frames, seed=seed), {}) for p in PRESETS] + [
        ("synthetic-constant", lambda seed: synthetic_recording(frames, seed)[0], SYNTHETIC_WINDOW),
        ("synthetic-drift", lambda seed: synthetic_recording(frames, seed, drift=True)[0], SYNTHETIC_WINDOW),
    ]
    for name, make, window_params in cases:
        if only and name not in only:
            continue
        for seed in range(seeds):
            recording = make(seed)
            window = get_method("gtsam-window").solve(recording, **window_params)
            uncorrected = "-"
            if name in PRESETS:  # the synthetic rig's kinematics are exact: the correction never turns on
                params = {**window_params, "psm_correction_auto": False}
                uncorrected = _late_scores(recording, get_method("gtsam-window").solve(recording, **params))
            cells = [
                _late_scores(recording, causal_pnp(recording)),
                _late_scores(recording, window),
                uncorrected,
                _late_scores(recording, get_method("pnp").solve(recording)),
                _late_scores(recording, true_hand_eye(recording)),
                str(window.diagnostics["init_frame"]),
            ]
            print(f"| {name} | {seed} | {' | '.join(cells)} |")


def accuracy_table(seeds: int, frames: int, preset_frames: int, only: list[str] | None = None) -> None:
    from handeye_opt.sim import simulate

    print("\n## 2. Accuracy per recording and seed (causal for gtsam-window)")
    print("clean px / tip mm / reference px [reference px from frame 100] (RMS over frames; causal scoring")
    print("includes the first frames, before the window has initialised). CRB: the constant hand-eye's reference-px")
    print("bound, static (all frames: pnp's and the batch's yardstick) / causal from frame 100 (frames < t: the")
    print("window's); on the presets it takes the kinematics as exact, so their errors are far above it")
    print("default: a cell marked + had the arm correction turn itself on (2 mm; the start, or the window's second")
    print("test, found the arms apart beyond chance): the window filters the arms' relative shift online, the batch")
    print("estimates a constant shift per arm; uncorrected: psm_correction_auto=false (presets only; on the synthetic")
    print("rig it never turns on)")
    print("true hand-eye: clean px / tip mm of the simulator's T_cam_ecm (on the presets, the kinematic errors' own)")
    print(CORRECTED_CELLS)
    print(
        "| recording | seed | pnp | gtsam-window | gtsam-window uncorrected | gtsam-batch | gtsam-batch uncorrected | "
        "CRB static / causal | true hand-eye | window s | batch s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    # presets: the defaults; the synthetic rig (exact kinematics): the detector's noise
    presets = [(p, lambda seed, p=p: simulate(p, frames=preset_frames, seed=seed), {}, {}) for p in PRESETS]
    synthetic = [
        ("synthetic-constant", lambda seed: synthetic_recording(frames, seed)[0], EXACT, SYNTHETIC_WINDOW),
        ("synthetic-drift", lambda seed: synthetic_recording(frames, seed, drift=True)[0], EXACT, SYNTHETIC_WINDOW),
    ]
    for name, make, batch_params, window_params in presets + synthetic:
        if only and name not in only:
            continue
        uncorrected = {"psm_correction_auto": False}
        runs = [("pnp", {}), ("gtsam-window", window_params), ("gtsam-window", {**window_params, **uncorrected}),
                ("gtsam-batch", batch_params), ("gtsam-batch", {**batch_params, **uncorrected})]  # fmt: skip
        if name not in PRESETS:  # exact kinematics: the correction never turns on, uncorrected is the default
            runs = [runs[0], runs[1], None, runs[3], None]
        for seed in range(seeds):
            recording = make(seed)
            cells, times = [], []
            for run in runs:
                if run is None:
                    cells.append("-")
                    times.append(0.0)
                    continue
                method, params = run
                start = time.perf_counter()
                try:
                    estimate = get_method(method).solve(recording, **params)
                except Exception as exc:  # a benchmark row must not stop the table
                    cells.append(f"failed: {type(exc).__name__}")
                    times.append(time.perf_counter() - start)
                    continue
                times.append(time.perf_counter() - start)
                clean, tip, ref, ref_late = _scores(recording, estimate)
                cells.append(
                    f"{clean:.2f} / {tip:.2f} / {ref:.2f} [{ref_late:.2f}]{_corrected_mark(estimate)}"
                    f"{_as_recorded(recording, estimate)}"
                )
            bound = case_bound(recording)
            causal = np.sqrt(np.nanmean(np.asarray(bound["reference_px_causal_per_frame"])[100:] ** 2))
            crb = f"{bound['static']['reference_px']:.2f} / {causal:.2f}"
            truth_clean, truth_tip, _, _ = _scores(recording, true_hand_eye(recording))
            truth = f"{truth_clean:.2f} / {truth_tip:.2f}"
            print(f"| {name} | {seed} | {' | '.join(cells)} | {crb} | {truth} | {times[1]:.1f} | {times[3]:.1f} |")


SUJ_OVERRIDES = ["kinematic_error.suj_translation_mm=15"]
"""Setup-joint registration error, 15 mm per arm (``dvrk.md``: up to 25 mm / 2 deg through the SUJ)."""
SUJ_CORRECTION = {"psm_correction_mm": 15.0}
"""The arm correction's prior at the setup-joint errors' scale."""


def solved_or_refused(method: str, recording: Recording, params: dict[str, Any]) -> Estimate | None:
    """``method``'s estimate, or None where it refuses the recording (a window that never started, a batch
    without a start)."""
    try:
        return get_method(method).solve(recording, **params)
    except DegenerateMotionError:
        return None


def suj_table(seeds: int, frames: int) -> None:
    """The presets with setup-joint errors: arms that disagree by centimetres."""
    from handeye_opt.sim import simulate

    print(
        f"\n## 2c. Setup-joint errors ({SUJ_OVERRIDES[0]}, {frames} frames): clean px / tip mm / reference px "
        "(RMS over all frames)"
    )
    print(
        "uncorrected: psm_correction_auto=false; default: the correction turns itself on (2 mm) for arms apart "
        "beyond chance or more than 10 mm; +psm15: psm_correction_mm=15; refused: no start; a cell marked + has "
        "the arms corrected (keypoints placed with the method's shifts)"
    )
    print(
        "| recording | seed | pnp | window uncorrected | window default | window +psm15 | batch uncorrected | "
        "batch default | batch +psm15 | true hand-eye | window start (uncorrected / default) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    settings = ({"psm_correction_auto": False}, {}, SUJ_CORRECTION)
    for preset in PRESETS:
        for seed in range(seeds):
            recording = simulate(preset, frames=frames, seed=seed, overrides=SUJ_OVERRIDES)
            windows = [solved_or_refused("gtsam-window", recording, params) for params in settings]
            batches = [solved_or_refused("gtsam-batch", recording, params) for params in settings]
            estimates = (get_method("pnp").solve(recording), *windows, *batches, true_hand_eye(recording))
            cells = [_suj_cell(recording, e) for e in estimates]
            starts = " / ".join("never" if w is None else str(w.diagnostics["init_frame"]) for w in windows[:2])
            print(f"| {preset} | {seed} | {' | '.join(cells)} | {starts} |", flush=True)


def _suj_cell(recording: Recording, estimate: Estimate | None) -> str:
    if estimate is None:
        return "refused"
    return "{:.0f} / {:.1f} / {:.0f}".format(*_scores(recording, estimate)[:3]) + _corrected_mark(estimate)


def bound_table(seeds: int, frames: int) -> None:
    print(f"\n## 3. Ratios to the physical limits (synthetic rig, {frames} frames, sigma 2.5 px, 5 % outliers)")
    print("one realisation's error is ~bound * sqrt(chi2_6 / 6): a single seed's ratio spreads 0.4-1.9x; the")
    print("RMS over seeds is the estimate of the ratio (its standard error ~0.29 / sqrt(seeds))")
    print(
        "| seed | batch ref px | CRB px | batch/CRB | batch model | window causal px (N/4:) | bound px | window/bound |"
    )
    print("|---|---|---|---|---|---|---|---|")
    batch_sq, crb_sq, window_sq, bound_sq, corrected = [], [], [], [], 0
    for seed in range(seeds):
        constant, inliers_c = synthetic_recording(frames, seed)
        drift, inliers_d = synthetic_recording(frames, seed, drift=True)
        batch = get_method("gtsam-batch").solve(constant, **EXACT, covariance=False)
        crb = bounds.constant_bound(constant, SIGMA_PX, inliers_c).reference_px
        batch_err = rms(reference_errors_px(batch.T_cam_ecm, constant.truth.T_cam_ecm, constant))
        window = get_method("gtsam-window").solve(drift, **SYNTHETIC_WINDOW)
        start = frames // 4
        window_err = rms(frame_errors(window, drift)["handeye"]["reference_px"][start:])
        bound = bounds.smooth_drift_bound(drift, SIGMA_PX, inliers=inliers_d).steady_state_px(start)
        corrected += sum(e.diagnostics["psm_correction_auto_on"] for e in (batch, window))
        batch_sq.append(batch_err**2)
        crb_sq.append(crb**2)
        window_sq.append(window_err**2)
        bound_sq.append(bound**2)
        print(
            f"| {seed} | {batch_err:.3f} | {crb:.3f} | {batch_err / crb:.2f} | {batch.diagnostics['drift_model']} | "
            f"{window_err:.3f} | {bound:.3f} | {window_err / bound:.2f} |"
        )
    print(
        f"| all (RMS) | {np.sqrt(np.mean(batch_sq)):.3f} | {np.sqrt(np.mean(crb_sq)):.3f} | "
        f"{np.sqrt(np.mean(batch_sq) / np.mean(crb_sq)):.2f} | | {np.sqrt(np.mean(window_sq)):.3f} | "
        f"{np.sqrt(np.mean(bound_sq)):.3f} | {np.sqrt(np.mean(window_sq) / np.mean(bound_sq)):.2f} |"
    )
    print(f"the arm correction turned itself on in {corrected} of {2 * seeds} solves (exact kinematics: none expected)")


def coverage_table(seeds: int, frames: int) -> None:
    """Coverage of the 95 % marginal ellipsoid and the mean normalised error (ANEES), per estimator and truth.

    Consistency (Bar-Shalom's NEES test) is a property of a model on the process it models: the batch's
    static model on a constant truth (one sample per seed: its frames share one error) and the window's
    random walk on a truth that is that random walk. On a truth the model does not describe (a constant
    truth under a random walk, a deterministic ramp under the smooth model) the covariance is the model's
    posterior and is conservative by design (a Kalman filter's error on a constant truth has variance
    ``K R / (2 - K)`` against its ``K R``: half). The presets' rows run the defaults on kinematic errors
    that no model here describes: what their covariance holds there, not a consistency test.
    """
    from handeye_opt.sim import simulate

    print("\n## 4. 95 % ellipsoid coverage and mean d^2 / 6 (ANEES; 1 = consistent, from frame 100)")
    print("the interval is chi2's for independent samples: frames of one run are correlated, so it is optimistic")
    print(
        "| estimate | truth | model matches truth | frames x seeds | coverage | ANEES | ANEES 95 % interval | samples |"
    )
    print("|---|---|---|---|---|---|---|---|")
    walk = {"walk": (WINDOW_DEFAULTS["q_rot"], WINDOW_DEFAULTS["q_trans"])}  # the window's own random walk
    # the synthetic rig's arms are exact, and its rows say so but the forced one: the automatic correction's
    # covariance carries the arms' common shift at its prior on every frame
    exact = {**EXACT, "psm_correction_auto": False}
    forced = {**EXACT, "psm_correction_mm": 2.0}  # the arm correction on, the arms exact
    smooth = {**SYNTHETIC_WINDOW, "psm_correction_auto": False}
    rows = (  # one sample per seed for a static estimate (its frames share one error): many short seeds
        ("gtsam-batch", "constant", {}, exact, True, (600, seeds), "one"),
        ("gtsam-window", "random walk (window's q)", walk, exact, True, (frames, 5), "frames"),
        ("gtsam-window", "constant", {}, exact, False, (frames, 5), "frames"),
        ("gtsam-window arm-corrected", "random walk (window's q)", walk, forced, False, (frames, 5), "frames"),
        ("gtsam-window smooth", "smooth ramp", {"drift": True}, smooth, False, (frames, 5), "frames"),
        ("gtsam-batch", "smooth ramp", {"drift": True}, exact, False, (frames, 5), "frames"),
    ) + tuple(  # the presets' kinematic errors, under the defaults (the arm correction on by itself)
        (method, f"{preset} (kinematic errors)", preset, {}, False, (600, seeds_of), "frames")
        for method, seeds_of in (("gtsam-window", 10), ("gtsam-batch", 6))
        for preset in PRESETS
    )
    for label, truth, make, params, matched, (n_frames, n_seeds), samples in rows:
        d2 = []
        synthetic = not isinstance(make, str)  # else a preset's name
        for seed in range(n_seeds):
            if synthetic:
                recording, _ = synthetic_recording(n_frames, seed, **make)
            else:
                recording = simulate(make, frames=n_frames, seed=seed)
            estimate = get_method(label.split()[0]).solve(recording, **params)
            values = _nees(estimate, recording)
            d2.append(values[len(values) // 2 : len(values) // 2 + 1] if samples == "one" else values)
        d2 = np.concatenate(d2)
        low, high = (chi2.ppf(q, 6 * d2.size) / (6 * d2.size) for q in (0.025, 0.975))
        print(
            f"| {label} | {truth} | {'yes' if matched else 'no'} | {n_frames} x {n_seeds} | "
            f"{np.mean(d2 <= CHI2_6_95):.3f} | {d2.mean() / 6:.2f} | {low:.2f}-{high:.2f} | {d2.size} ({samples}) |"
        )
    print("synthetic rows: the arms declared exact (psm_correction_auto=false) but the arm-corrected one")
    common_mm = forced["psm_correction_mm"] / np.sqrt(2)  # the prior's sigma of two arms' mean shift
    floor_mm = 1e3 * SHIFT_RESIDUAL_SIGMA_M
    print(f"arm-corrected: its covariance holds the arms' common shift at its prior ({common_mm:.1f} mm per")
    print(f"axis), their contrasts known no better than {floor_mm:.0f} mm and their turns at")
    print(f"{np.degrees(ARM_ROTATION_SIGMA_RAD):.0f} deg per axis, errors the synthetic rig's exact arms lack:")
    print("conservative there by design")


def _nees(estimate, recording, skip: int = 100) -> np.ndarray:
    """``d^2`` of ``Log(T_hat^-1 T_true)`` under the estimate's covariance, per frame (after ``skip``)."""
    T_hat, cov = estimate.T_cam_ecm[skip:], estimate.covariance[skip:]
    xi = se3_log(inverse(T_hat) @ recording.truth.T_cam_ecm[skip:])
    return np.einsum("ni,nij,nj->n", xi, np.linalg.inv(cov), xi)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--frames", type=int, default=2000, help="frames of the synthetic recordings")
    parser.add_argument("--preset-frames", type=int, default=3000, help="frames of the simulator presets")
    parser.add_argument("--suj-frames", type=int, default=1500, help="frames of the setup-joint-error presets")
    parser.add_argument("--latency-rounds", type=int, default=3, help="interleaved rounds of table 1")
    parser.add_argument("--coverage-seeds", type=int, default=40, help="seeds of the batch's constant-truth row")
    parser.add_argument(
        "--skip", nargs="*", default=[], choices=["latency", "accuracy", "causal", "suj", "bounds", "coverage"]
    )
    parser.add_argument("--cases", nargs="*", default=None, help="accuracy rows to run (default: all)")
    args = parser.parse_args()
    if "latency" not in args.skip:
        latency_table(args.frames, args.preset_frames, args.latency_rounds)
    if "accuracy" not in args.skip:
        accuracy_table(args.seeds, args.frames, args.preset_frames, args.cases)
    if "causal" not in args.skip:
        causal_table(args.seeds, args.frames, args.preset_frames, args.cases)
    if "suj" not in args.skip:
        suj_table(args.seeds, args.suj_frames)
    if "bounds" not in args.skip:
        bound_table(args.seeds, args.frames)
    if "coverage" not in args.skip:
        coverage_table(args.coverage_seeds, args.frames)


if __name__ == "__main__":
    main()

"""The comparison's figures (matplotlib Agg, PNG and PDF): re-projected tips, error curves, hand-eye over time, boxes.

- ``reprojection_<case>``: detections and each method's re-projected tips on sample frames (the seed
  paper's Figure 3), on the recording's images if it has them, else on a blank canvas of the image size;
- ``errors_<case>``: per-frame reprojection error of each method (and, with truth, the reference-point
  error beside the causal Cramer-Rao bound);
- ``translation_<case>``: the hand-eye translation over time with camera-motion periods shaded (Figure 4a)
  and each method's 95 % band where it has a covariance;
- ``training_<case>``: validation error over training epochs for learned methods (Figure 4b);
- ``boxplot_<dataset>``: per-frame reprojection errors per method over the dataset's cases.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

from handeye_opt.atomic import atomic_write
from handeye_opt.estimate import Estimate
from handeye_opt.geometry import inverse, so3_log, transform_points
from handeye_opt.recording import Recording
from handeye_opt.scoring import frame_errors, placed_points_ecm, psm_correction, scoring_transforms

FORMATS = ("png", "pdf")
MOTION_ROTATION_RAD = 1e-4
MOTION_TRANSLATION_M = 1e-5
"""A frame is in a camera-motion period if ``T_base_ecm`` moved more than this since the previous frame."""
BAND_SIGMAS = 1.96
"""Half-width of the translation figure's uncertainty band in marginal sigmas (95 % per axis)."""


def save_figure(fig: Figure, stem: str | os.PathLike) -> list[Path]:
    """Write ``stem.png`` and ``stem.pdf`` atomically; returns the paths."""
    paths = []
    for fmt in FORMATS:
        target = Path(f"{stem}.{fmt}")
        with atomic_write(target, suffix=f".{fmt}") as tmp:
            fig.savefig(tmp, format=fmt, dpi=150)
        paths.append(target)
    return paths


def _figure(width: float, height: float, rows: int = 1, cols: int = 1) -> tuple[Figure, Any]:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, squeeze=False)


def _colours(n: int) -> list[Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def camera_motion(recording: Recording) -> NDArray[np.bool_] | None:
    """Frames ``(N,)`` during which the camera (``T_base_ecm``) moves; None without that stream."""
    if recording.T_base_ecm is None:
        return None
    T = recording.T_base_ecm
    step = inverse(T[:-1]) @ T[1:]
    angle = np.linalg.norm(so3_log(step[:, :3, :3]), axis=-1)
    moved = (angle > MOTION_ROTATION_RAD) | (np.linalg.norm(step[:, :3, 3], axis=-1) > MOTION_TRANSLATION_M)
    return np.concatenate([[False], moved])


def _spans(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Contiguous ``[start, stop)`` runs of True."""
    edges = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def sample_frames(recording: Recording, count: int = 3) -> list[int]:
    """``count`` frames spread over the recording, preferring frames where every keypoint is detected."""
    detected = np.ones(recording.n_frames, dtype=bool)
    for kp in recording.keypoints.values():
        detected &= kp.detected
    candidates = np.flatnonzero(detected) if detected.any() else np.arange(recording.n_frames)
    picks = np.linspace(0, len(candidates) - 1, count + 2)[1:-1].round().astype(int)
    return sorted({int(candidates[i]) for i in picks})


def reprojection_figure(
    recording: Recording, estimates: Mapping[str, Estimate], stem: str | os.PathLike, frames: Sequence[int] = ()
) -> list[Path]:
    """Detections (red) and each method's re-projected tips on sample frames (the paper's Figure 3)."""
    frames = list(frames) or sample_frames(recording)
    w, h = recording.camera.image_size
    fig, axes = _figure(4.2 * len(frames), 4.2 * h / w + 0.9, 1, len(frames))
    colours = _colours(len(estimates))
    transforms = {name: scoring_transforms(est)[0] for name, est in estimates.items()}
    placed = {  # (N, K, 3) m: the keypoints where each method places them, as the scorer does
        name: np.stack(
            [placed_points_ecm(recording, k, psm_correction(est, recording)) for k in recording.keypoints], axis=1
        )
        for name, est in estimates.items()
    }
    for ax, i in zip(axes[0], frames, strict=True):
        if recording.images is not None:
            image = np.asarray(recording.images[i])
            ax.imshow(image, cmap="gray" if image.ndim == 2 else None, extent=(-0.5, w - 0.5, h - 0.5, -0.5))
        else:
            ax.set_facecolor("0.92")
        for name, kp in recording.keypoints.items():
            if kp.detected[i]:
                ax.plot(
                    *kp.pixels[i],
                    "o",
                    ms=7,
                    mfc="none",
                    mec="red",
                    mew=1.5,
                    label="detection" if name == next(iter(recording.keypoints)) else None,
                )
        for (method, T), colour in zip(transforms.items(), colours, strict=True):
            if not np.isfinite(T[i]).all():
                continue
            pixels = recording.camera.project(transform_points(T[i], placed[method][i]))
            ax.plot(pixels[:, 0], pixels[:, 1], "+", ms=9, mew=1.5, color=colour, label=method)
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
        ax.set_title(f"frame {i} (t = {recording.time[i]:.2f} s)", fontsize=9)
        ax.tick_params(labelsize=7)
    axes[0][0].legend(fontsize=7, loc="upper left", framealpha=0.8)
    fig.suptitle(
        f"{recording.name}: detections (red circles) and re-projected tips (+; online methods causal)", fontsize=10
    )
    return save_figure(fig, stem)


def _mean_over_keypoints(errors: Mapping[str, Any], metric: str) -> NDArray[np.float64] | None:
    """Per-frame mean ``(N,)`` of a keypoint metric over the keypoints that have it (NaN where none)."""
    arrays = [entry[metric] for entry in errors["keypoints"].values() if metric in entry]
    if not arrays:
        return None
    stack = np.stack(arrays)
    finite = np.isfinite(stack)
    count = finite.sum(axis=0)
    return np.where(count > 0, np.where(finite, stack, 0.0).sum(axis=0) / np.maximum(count, 1), np.nan)


def _running_mean(values: NDArray[np.float64], width: int) -> NDArray[np.float64]:
    ok = np.isfinite(values)
    kernel = np.ones(width)
    num = np.convolve(np.where(ok, values, 0.0), kernel, mode="same")
    den = np.convolve(ok.astype(float), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / den, np.nan)


def error_curves_figure(
    recording: Recording,
    errors: Mapping[str, Mapping[str, Any]],
    stem: str | os.PathLike,
    crb_reference_px: Sequence[float] | None = None,
) -> list[Path]:
    """Per-frame reprojection error per method (mean over keypoints, running mean bold), and reference px."""
    with_truth = any(e["handeye"] for e in errors.values())
    fig, axes = _figure(9.0, 5.6 if with_truth else 3.2, 2 if with_truth else 1, 1)
    colours = _colours(len(errors))
    width = max(1, recording.n_frames // 50)
    x = np.arange(recording.n_frames)
    ax = axes[0][0]
    for (method, err), colour in zip(errors.items(), colours, strict=True):
        per_frame = _mean_over_keypoints(err, "reproj_px")
        if per_frame is None:
            continue
        ax.plot(x, per_frame, color=colour, alpha=0.25, lw=0.6)
        ax.plot(x, _running_mean(per_frame, width), color=colour, lw=1.6, label=method)
    ax.set_ylabel("reprojection error (px)")
    ax.set_title(f"{recording.name}: reprojection error against the detections (online methods causal)", fontsize=9)
    ax.legend(fontsize=7, ncol=3)
    if with_truth:
        ax = axes[1][0]
        for (method, err), colour in zip(errors.items(), colours, strict=True):
            if err["handeye"]:
                ax.semilogy(x, err["handeye"]["reference_px"], color=colour, lw=1.0, label=method)
        if crb_reference_px is not None:
            ax.semilogy(x, np.asarray(crb_reference_px, dtype=float), "k--", lw=1.2, label="Cramer-Rao (causal)")
        ax.set_ylabel("reference-point error (px)")
        ax.set_xlabel("frame")
        ax.legend(fontsize=7, ncol=3)
    else:
        ax.set_xlabel("frame")
    return save_figure(fig, stem)


def translation_figure(recording: Recording, estimates: Mapping[str, Estimate], stem: str | os.PathLike) -> list[Path]:
    """The hand-eye translation (x, y, z, mm) over time per method, truth dashed, camera motion shaded (Fig. 4a).

    Methods with a covariance get a band of +-1.96 marginal sigmas per axis (95 %).
    """
    fig, axes = _figure(9.0, 6.0, 3, 1)
    colours = _colours(len(estimates))
    t = recording.time - recording.time[0]
    moving = camera_motion(recording)
    truth = recording.truth.T_cam_ecm if recording.has("truth") else None
    spans = _spans(moving) if moving is not None else []
    std_m = {method: est.translation_std_m() for method, est in estimates.items()}  # (N, 3) m or None
    for k, axis in enumerate("xyz"):
        ax = axes[k][0]
        for j, (start, stop) in enumerate(spans):
            label = "camera moving" if k == 0 and j == 0 else None
            ax.axvspan(t[start], t[min(stop, len(t) - 1)], color="0.85", lw=0, label=label)
        lines = []
        for (method, est), colour in zip(estimates.items(), colours, strict=True):
            mm = est.T_cam_ecm[:, k, 3] * 1e3
            ax.plot(t, mm, color=colour, lw=1.2, label=method if k == 0 else None)
            if std_m[method] is not None:
                half_mm = BAND_SIGMAS * std_m[method][:, k] * 1e3
                ax.fill_between(t, mm - half_mm, mm + half_mm, color=colour, alpha=0.2, lw=0)
            lines.append(mm)
        if truth is not None:
            ax.plot(t, truth[:, k, 3] * 1e3, "k--", lw=1.0, label="truth" if k == 0 else None)
            lines.append(truth[:, k, 3] * 1e3)
        _limit_to(ax, lines)
        ax.set_ylabel(f"t_{axis} (mm)")
    axes[2][0].set_xlabel("time (s)")
    shading = "camera motion (from T_base_ecm) shaded" if moving is not None else "no T_base_ecm: camera motion unknown"
    axes[0][0].set_title(f"{recording.name}: hand-eye translation T_cam_ecm over time; {shading}", fontsize=9)
    axes[0][0].legend(fontsize=7, ncol=4)
    return save_figure(fig, stem)


def _limit_to(ax: Any, lines: Sequence[NDArray[np.float64]], pad_fraction: float = 0.15, min_pad: float = 1.0) -> None:
    """Fit the y-axis to ``lines`` (a band as wide as a start-up prior would flatten them)."""
    values = np.concatenate([np.ravel(v) for v in lines]) if lines else np.empty(0)
    values = values[np.isfinite(values)]
    if values.size:
        lo, hi = float(values.min()), float(values.max())
        pad = max(pad_fraction * (hi - lo), min_pad)
        ax.set_ylim(lo - pad, hi + pad)


def training_title(case: str) -> str:
    """The training figure's title, on two lines so that it fits the figure's width."""
    return f"{case}: validation error over training\n(validation: the scenes of the cases sharing the model)"


def training_figure(histories: Mapping[str, Mapping[str, Any]], title: str, stem: str | os.PathLike) -> list[Path]:
    """Validation reprojection error over training epochs per learned method (Fig. 4b)."""
    from matplotlib.ticker import MaxNLocator

    fig, axes = _figure(6.0, 3.6)
    ax = axes[0][0]
    for (method, history), colour in zip(histories.items(), _colours(len(histories)), strict=True):
        val = np.asarray(history.get("val_px", []), dtype=float)
        ax.plot(np.arange(1, len(val) + 1), val, "o-", ms=3, color=colour, label=method)
    nominal = sorted({round(h["val_px_nominal"], 9) for h in histories.values() if "val_px_nominal" in h})
    for k, value in enumerate(nominal):
        ax.axhline(value, color="0.5", ls=":", lw=1.0, label="nominal hand-eye (before training)" if k == 0 else None)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("epoch")
    ax.set_ylabel("validation reprojection error (px)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    return save_figure(fig, stem)


def boxplot_figure(samples: Mapping[str, NDArray[np.float64]], title: str, stem: str | os.PathLike) -> list[Path]:
    """Box plots of per-frame reprojection errors per method (whiskers 5-95 %, no fliers)."""
    names = [m for m, v in samples.items() if np.isfinite(v).any()]
    fig, axes = _figure(max(4.0, 1.1 * len(names) + 2.0), 3.8)
    ax = axes[0][0]
    if names:
        data = [samples[m][np.isfinite(samples[m])] for m in names]
        ax.boxplot(data, tick_labels=names, whis=(5, 95), showfliers=False)
        ax.tick_params(axis="x", labelrotation=30, labelsize=8)
    ax.set_ylabel("reprojection error (px)")
    ax.set_title(title, fontsize=9)
    return save_figure(fig, stem)


def case_figures(
    recording: Recording,
    estimates: Mapping[str, Estimate],
    out_dir: str | os.PathLike,
    case: str,
    *,
    min_confidence: float,
    crb_reference_px: Sequence[float] | None = None,
    histories: Mapping[str, Mapping[str, Any]] | None = None,
) -> tuple[dict[str, list[Path]], dict[str, NDArray[np.float64]]]:
    """Every per-case figure; returns the files by kind and each method's per-detection errors (for boxes)."""
    out = Path(out_dir)
    files: dict[str, list[Path]] = {}
    errors = {m: frame_errors(est, recording, min_confidence=min_confidence) for m, est in estimates.items()}
    if estimates:
        files["reprojection"] = reprojection_figure(recording, estimates, out / f"reprojection_{case}")
        files["errors"] = error_curves_figure(recording, errors, out / f"errors_{case}", crb_reference_px)
        files["translation"] = translation_figure(recording, estimates, out / f"translation_{case}")
    if histories:
        files["training"] = training_figure(histories, training_title(case), out / f"training_{case}")
    samples = {
        m: np.concatenate([entry["reproj_px"] for entry in err["keypoints"].values()]) for m, err in errors.items()
    }
    return files, samples

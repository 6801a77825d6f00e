"""A method's answer: the per-frame hand-eye with its latency, uncertainty and diagnostics; its file.

Covariances are 6x6 in GTSAM's ``Pose3`` tangent at the estimate, ``T = T_hat * Exp([omega, v])``
(rotation first, rad then m), so they drop straight into a factor graph.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import RecordingFormatError, ValidationError
from .geometry import check_transforms
from .h5file import check_header, group, open_h5, put, read_array, reading, write_h5
from .recording import check_metres

if TYPE_CHECKING:
    from .recording import Recording

FORMAT = "handeye-opt estimate"
SCHEMA_VERSION = 1
MAX_CORRECTION_M = 0.5
"""An arm correction beyond this (m) is refused: a unit mistake, not a kinematic error."""
PLAUSIBLE_HAND_EYE_M = 10.0
"""A hand-eye translation with a median beyond this (m) is refused: millimetres. The bound is the
recordings' for ``T_base_ecm``, since an eye-to-hand solve gives ``T_cam_base``; so a hand-eye of more
than 10 mm written in millimetres is caught, a smaller one is not."""


def _flag(value: Any, name: str) -> bool:
    """A boolean attribute as written (``bool``, numpy's, or the integers 0 and 1); anything else is refused
    (``bool("false")`` is True)."""
    if isinstance(value, bool | np.bool_) or (isinstance(value, int | np.integer) and value in (0, 1)):
        return bool(value)
    raise RecordingFormatError(f"{name} is {value!r}, expected a boolean (true or false)")


def _frozen(a: ArrayLike | None) -> NDArray | None:
    if a is None:
        return None
    out = np.array(a, dtype=np.float64, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Estimate:
    """Per-frame hand-eye estimates of one method on one recording.

    Parameters
    ----------
    method : str
        Registered method name.
    T_cam_ecm : array-like, shape (N, 4, 4)
        The estimate for each frame. Online methods: after the update with frame t (frames <= t).
        Static methods repeat their one answer.
    latency_s : array-like, shape (N,)
        Time spent on each frame (online: that frame's update; batch: the solve spread evenly).
    online : bool
        Whether ``T_cam_ecm[t]`` used frames up to t only; online estimates are scored causally.
    T_cam_ecm_predicted : array-like, shape (N, 4, 4), optional
        Online methods: the prediction for frame t made from frames < t (the causal score uses it).
    T_cam_ecm_smoothed : array-like, shape (N, 4, 4), optional
        Smoothed estimates (a fixed-lag smoother's value of a frame as it leaves the window, and of the
        frames still in it after the last; before an online method starts, its causal estimate).
    covariance : array-like, shape (N, 6, 6), optional
        Marginal covariance of ``T_cam_ecm[t]`` (tangent ``[omega, v]``, rad and m).
    psm_correction_m : dict of str to array-like, shape (N, 3), optional
        Methods that estimate the arms' kinematic errors as well (``psm_correction_mm``): per PSM, the
        shift (m, ECM frame) added to that arm's kinematic points at frame t, so that the method places a
        keypoint at ``T_cam_ecm[t] @ (points_ecm[t] + psm_correction_m[psm][t])``. Online methods: the
        shift applied to frame t, estimated from frames < t. The scorer uses it; None: the kinematics as
        recorded.
    recording : str
        Name of the recording it was computed on.
    params, diagnostics : dict
        The parameters the method ran with; what it reports (counts, iterations, conditioning).
    """

    method: str
    T_cam_ecm: NDArray[np.float64]
    latency_s: NDArray[np.float64]
    online: bool = False
    T_cam_ecm_predicted: NDArray[np.float64] | None = None
    T_cam_ecm_smoothed: NDArray[np.float64] | None = None
    covariance: NDArray[np.float64] | None = None
    psm_correction_m: dict[str, NDArray[np.float64]] | None = None
    recording: str = ""
    params: dict[str, Any] = field(default_factory=dict)
    diagnostics: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("T_cam_ecm", "latency_s", "T_cam_ecm_predicted", "T_cam_ecm_smoothed", "covariance"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        if self.psm_correction_m is not None:
            if not isinstance(self.psm_correction_m, dict):
                raise ValidationError(
                    f"estimate {self.method}: psm_correction_m must be a dict {{psm: (N, 3) shifts}}, got "
                    f"{type(self.psm_correction_m).__name__}"
                )
            object.__setattr__(
                self, "psm_correction_m", {str(psm): _frozen(v) for psm, v in self.psm_correction_m.items()}
            )
        self.validate()

    @classmethod
    def static(
        cls,
        method: str,
        recording: Recording,
        T_cam_ecm: ArrayLike,
        solve_s: float,
        *,
        covariance: ArrayLike | None = None,
        params: dict[str, Any] | None = None,
        diagnostics: dict[str, Any] | None = None,
    ) -> Estimate:
        """A static method's estimate: ``T_cam_ecm (4, 4)`` (and ``covariance (6, 6)``) on every frame of
        ``recording``, the solve time ``solve_s`` spread evenly over the frames."""
        n = recording.n_frames
        return cls(
            method=method,
            T_cam_ecm=np.broadcast_to(T_cam_ecm, (n, 4, 4)),
            latency_s=np.full(n, solve_s / n),
            covariance=None if covariance is None else np.broadcast_to(covariance, (n, 6, 6)),
            recording=recording.name,
            params=dict(params or {}),
            diagnostics={**(diagnostics or {}), "solve_s": solve_s},
        )

    @property
    def n_frames(self) -> int:
        return int(self.T_cam_ecm.shape[0])

    def __len__(self) -> int:
        return self.n_frames

    @property
    def start_frame(self) -> int:
        """The first frame whose estimate comes from the data: an online method that waits for enough frames
        to start (``diagnostics["init_frame"]``, as ``gtsam-window``) outputs its starting guess before it;
        0 otherwise."""
        start = self.diagnostics.get("init_frame") if self.online else None
        return start if isinstance(start, int) and 0 <= start < self.n_frames else 0

    @property
    def started_latency_s(self) -> NDArray[np.float64]:
        """Per-frame latency ``(N - start_frame,)`` s from :attr:`start_frame` on: an online method's frames
        before it are buffered, not estimated, and their time is not its latency."""
        return self.latency_s[self.start_frame :]

    def validate(self) -> Estimate:
        """Check shapes and values; raise ValidationError naming the field."""
        n = self.T_cam_ecm.shape[0] if self.T_cam_ecm.ndim == 3 else -1
        check_transforms(self.T_cam_ecm, f"estimate {self.method}: T_cam_ecm")
        check_metres(self.T_cam_ecm[:, :3, 3], f"estimate {self.method}: T_cam_ecm", PLAUSIBLE_HAND_EYE_M)
        if self.latency_s.shape != (n,):
            raise ValidationError(
                f"estimate {self.method}: latency_s has shape {self.latency_s.shape}, T_cam_ecm {n} frames; "
                "give one latency per frame"
            )
        if not np.isfinite(self.latency_s).all() or (self.latency_s < 0).any():
            raise ValidationError(f"estimate {self.method}: latency_s must be finite and >= 0 s")
        for name in ("T_cam_ecm_predicted", "T_cam_ecm_smoothed"):
            value = getattr(self, name)
            if value is not None:
                if value.shape != (n, 4, 4):
                    raise ValidationError(f"estimate {self.method}: {name} shape {value.shape}, expected ({n}, 4, 4)")
                rows = np.isfinite(value).all(axis=(1, 2))
                partial = ~rows & ~np.isnan(value).all(axis=(1, 2))
                if partial.any():
                    raise ValidationError(
                        f"estimate {self.method}: {name} at frame {int(np.flatnonzero(partial)[0])} is partly NaN; "
                        "a frame without a value is NaN throughout"
                    )
                if rows.any():
                    check_transforms(value[rows], f"estimate {self.method}: {name}")
                    check_metres(value[rows, :3, 3], f"estimate {self.method}: {name}", PLAUSIBLE_HAND_EYE_M)
        if self.covariance is not None:
            _check_covariance(self.covariance, f"estimate {self.method}: covariance", n)
        for psm, shifts in (self.psm_correction_m or {}).items():
            if shifts.shape != (n, 3):
                raise ValidationError(
                    f"estimate {self.method}: psm_correction_m[{psm!r}] must be ({n}, 3) shifts (m), got shape "
                    f"{shifts.shape}"
                )
            if not np.isfinite(shifts).all():
                frame = int(np.flatnonzero(~np.isfinite(shifts).all(axis=1))[0])
                raise ValidationError(
                    f"estimate {self.method}: psm_correction_m[{psm!r}] is not finite at frame {frame}; write "
                    "zeros where the method applied no shift"
                )
            if (np.abs(shifts) > MAX_CORRECTION_M).any():
                raise ValidationError(
                    f"estimate {self.method}: psm_correction_m[{psm!r}] reaches "
                    f"{np.abs(shifts).max():.3g} m; the shifts are in metres (more than {MAX_CORRECTION_M} m is "
                    "not a kinematic error)"
                )
        for name in ("params", "diagnostics"):
            try:
                json.dumps(getattr(self, name))
            except (TypeError, ValueError) as exc:
                raise ValidationError(f"estimate {self.method}: {name} are not JSON-serialisable ({exc})") from None
        return self

    def translation_std_m(self) -> NDArray[np.float64] | None:
        """Standard deviation ``(N, 3)`` m of each axis of ``T_cam_ecm``'s translation, or None without covariance.

        The tangent's ``v`` is in the body frame (``T = T_hat Exp([omega, v])``), so to first order the
        translation's covariance is ``R Sigma_vv R^T``.
        """
        if self.covariance is None:
            return None
        R = self.T_cam_ecm[:, :3, :3]
        cov = R @ self.covariance[:, 3:, 3:] @ np.swapaxes(R, 1, 2)
        return np.sqrt(np.clip(np.diagonal(cov, axis1=1, axis2=2), 0.0, None))

    def summary(self) -> dict[str, Any]:
        """Latency statistics (of :attr:`started_latency_s`; ``total_s`` of all frames) and diagnostics,
        JSON-serialisable."""
        lat = self.started_latency_s
        return {
            "method": self.method,
            "recording": self.recording,
            "frames": self.n_frames,
            "online": self.online,
            "latency_ms": {
                "median": float(np.median(lat) * 1e3),
                "p95": float(np.percentile(lat, 95) * 1e3),
                "max": float(lat.max() * 1e3),
                "total_s": float(self.latency_s.sum()),
            },
            "params": self.params,
            "diagnostics": self.diagnostics,
        }


def save_estimate(estimate: Estimate, path: str | os.PathLike) -> Path:
    """Write an estimate to HDF5 atomically. Returns the path."""
    target = Path(path)
    with write_h5(target) as fh:
        fh.attrs["format"] = FORMAT
        fh.attrs["schema_version"] = SCHEMA_VERSION
        fh.attrs["method"] = estimate.method
        fh.attrs["recording"] = estimate.recording
        fh.attrs["online"] = bool(estimate.online)
        fh.attrs["params"] = json.dumps(estimate.params)
        fh.attrs["diagnostics"] = json.dumps(estimate.diagnostics)
        put(fh, "T_cam_ecm", estimate.T_cam_ecm)
        put(fh, "latency_s", estimate.latency_s)
        for name in ("T_cam_ecm_predicted", "T_cam_ecm_smoothed", "covariance"):
            value = getattr(estimate, name)
            if value is not None:
                put(fh, name, value)
        if estimate.psm_correction_m is not None:
            arms = fh.create_group("psm_correction_m")
            for psm, shifts in estimate.psm_correction_m.items():
                put(arms, psm, shifts)
    return target


def load_estimate(path: str | os.PathLike) -> Estimate:
    """Read an estimate file written by :func:`save_estimate` (no pickles, numeric datasets only)."""
    p = Path(path)
    with reading(p, "estimate"), open_h5(p, "estimate") as fh:
        check_header(fh, p, FORMAT, SCHEMA_VERSION)

        def attr(key: str) -> Any:
            if key not in fh.attrs:
                raise RecordingFormatError(f"{p}: attribute {key!r} is missing")
            value = fh.attrs[key]
            return value.decode() if isinstance(value, bytes) else value

        try:
            params, diagnostics = json.loads(attr("params")), json.loads(attr("diagnostics"))
        except (json.JSONDecodeError, TypeError):
            raise RecordingFormatError(f"{p}: params or diagnostics attribute is not valid JSON") from None
        optional = {
            name: read_array(fh, name, p)
            for name in ("T_cam_ecm_predicted", "T_cam_ecm_smoothed", "covariance")
            if name in fh
        }
        shifts = group(fh, "psm_correction_m", p)
        if shifts is not None:
            optional["psm_correction_m"] = {psm: read_array(fh, f"psm_correction_m/{psm}", p) for psm in shifts}
        try:
            return Estimate(
                method=str(attr("method")),
                T_cam_ecm=read_array(fh, "T_cam_ecm", p),
                latency_s=read_array(fh, "latency_s", p),
                online=_flag(attr("online"), f"{p}: attribute 'online'"),
                recording=str(attr("recording")),
                params=params if isinstance(params, dict) else {},
                diagnostics=diagnostics if isinstance(diagnostics, dict) else {},
                **optional,
            )
        except ValidationError as exc:
            raise ValidationError(f"{p}: {exc}") from None


def _check_covariance(covariance: NDArray[np.float64], name: str, n: int) -> None:
    """Raise unless ``covariance`` is ``(n, 6, 6)`` finite, symmetric, with non-negative eigenvalues."""
    if covariance.shape != (n, 6, 6):
        raise ValidationError(f"{name} shape {covariance.shape}, expected ({n}, 6, 6)")
    if not np.isfinite(covariance).all():
        raise ValidationError(f"{name} is not finite; leave it out (None) where it is unknown")
    scale = np.abs(covariance).max(axis=(1, 2))
    asymmetric = np.abs(covariance - covariance.transpose(0, 2, 1)).max(axis=(1, 2)) > 1e-9 * scale
    negative = np.linalg.eigvalsh(0.5 * (covariance + covariance.transpose(0, 2, 1)))[:, 0] < -1e-9 * scale
    bad = asymmetric | negative
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValidationError(
            f"{name} at frame {i} is not a covariance ({'not symmetric' if asymmetric[i] else 'a negative eigenvalue'})"
        )

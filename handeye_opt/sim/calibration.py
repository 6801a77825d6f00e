"""The conventional calibration session: an endoscope moved in front of a ChArUco board, rendered and detected."""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from ..camera import Camera
from ..errors import ValidationError
from ..geometry import check_transforms, inverse, make_transform, rotation_error, so3_exp, translation_error
from ..recording import Recording, Target, Truth
from . import checks
from .cameras import CAMERA_MODELS
from .charuco import CharucoTarget, board_on_ray
from .kinematic_error import KinematicErrorConfig, KinematicErrors
from .kinematics import ECM_JOINT_NAMES, ECM_LIMITS
from .motion import HandEyeConfig, hand_eye_mounting
from .rig import Rig, RigConfig

logger = logging.getLogger(__name__)

MOTIONS = ("rcm", "free")
"""Session motions: ``rcm`` (the ECM pivoting about its remote centre), ``free`` (an industrial 6-DoF arm)."""

_FREE_T_BASE_TARGET = make_transform(so3_exp(np.array([np.pi, 0.0, 0.0])), [0.55, 0.0, 0.02])
"""``free`` motion: the board lies on the table 0.55 m in front of the arm's base, face up (z down)."""


@dataclass(frozen=True)
class CalibrationConfig:
    """How a conventional hand-eye calibration session is simulated.

    Angles are degrees and lengths metres here (the scenario file's units); ranges are half-ranges
    (``+-`` about the central view). Every field is checked on construction; a bad value raises
    :class:`~handeye_opt.errors.ValidationError` naming ``calibration.<field>``.

    Parameters
    ----------
    motion : {"rcm", "free"}
        ``rcm``: the ECM joints (yaw, pitch, insertion, roll) move about the remote centre of motion;
        ``free``: the camera is carried by an unconstrained 6-DoF arm (the contrast case).
    n_views : int
        Number of views (frames) in the session, >= 3 (AX=XB needs two motions).
    view_interval_s : float
        Time between views, s.
    board_squares : (int, int)
        ChArUco squares along x and y (columns, rows), each >= 2.
    board_square_m, board_marker_m : float
        Square side and ArUco marker side, m; ``0 < marker < square``.
    board_dictionary : str
        OpenCV ArUco dictionary name (``DICT_4X4_50``, ``DICT_5X5_100``, ...); it must hold at least as
        many markers as the board has white squares.
    board_distance_m : float
        Distance from the camera to the board centre in the central view, m; the centre lies on the
        ray through the image centre.
    board_tilt_deg : float
        Tilt of the board normal away from that ray, deg (``|tilt| < 60``).
    ecm_insertion_m : float
        Central ECM insertion (joint 3), m; ``insertion +- rcm_insertion_m`` must stay inside the joint range.
    rcm_yaw_deg, rcm_pitch_deg, rcm_roll_deg : float
        Half-ranges of the ECM yaw, pitch and roll joints about the central view (0 rad), deg.
    rcm_insertion_m : float
        Half-range of the insertion joint, m.
    free_rotation_deg : float
        ``free`` motion: half-range of the camera's orbit about the board centre, per tilt axis, deg (< 80).
    free_roll_deg : float
        ``free`` motion: half-range of the rotation about the viewing ray, deg.
    free_translation_m : float
        ``free`` motion: half-range of the camera's offsets along its x, y and z, m (< board distance / 2).
    image_size : (int, int)
        Rendered image size (width, height), px; the full-resolution camera is resized to it.
    image_noise : float
        Standard deviation of the sensor noise, grey levels (0-255).
    blur_px : float
        Gaussian defocus blur sigma at ``image_size``, px (0 = none).
    min_corners : int
        Fewest ChArUco corners for a pose (>= 4); views with fewer are marked invalid.
    """

    motion: str = "rcm"
    n_views: int = 40
    view_interval_s: float = 1.0
    board_squares: tuple[int, int] = (7, 5)
    board_square_m: float = 0.008
    board_marker_m: float = 0.006
    board_dictionary: str = "DICT_4X4_50"
    board_distance_m: float = 0.10
    board_tilt_deg: float = 15.0
    ecm_insertion_m: float = 0.08
    rcm_yaw_deg: float = 8.0
    rcm_pitch_deg: float = 6.0
    rcm_roll_deg: float = 40.0
    rcm_insertion_m: float = 0.02
    free_rotation_deg: float = 30.0
    free_roll_deg: float = 60.0
    free_translation_m: float = 0.02
    image_size: tuple[int, int] = (640, 360)
    image_noise: float = 6.0
    blur_px: float = 1.0
    min_corners: int = 6

    def __post_init__(self) -> None:
        def field(name: str) -> str:
            return f"calibration.{name}"

        checks.choice(field("motion"), self.motion, MOTIONS)
        checks.integer(field("n_views"), self.n_views, 3)
        checks.integer(field("min_corners"), self.min_corners, 4)
        object.__setattr__(self, "image_size", checks.size(field("image_size"), self.image_size))
        squares = self.board_squares
        if not (
            isinstance(squares, tuple | list)
            and len(squares) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) and v >= 2 for v in squares)
        ):
            checks.fail(field("board_squares"), f"{squares!r}, expected [columns, rows], integers >= 2")
        object.__setattr__(self, "board_squares", (int(squares[0]), int(squares[1])))
        for name in ("view_interval_s", "board_square_m", "board_marker_m", "board_distance_m"):
            checks.number(field(name), getattr(self, name), 0.0, strict=True)
        if self.board_marker_m >= self.board_square_m:
            checks.fail(
                field("board_marker_m"),
                f"{self.board_marker_m!r} m must be smaller than board_square_m {self.board_square_m!r} m",
            )
        checks.number(field("board_tilt_deg"), self.board_tilt_deg, -60.0, 60.0)
        checks.number(field("ecm_insertion_m"), self.ecm_insertion_m)
        for name in ("rcm_yaw_deg", "rcm_pitch_deg", "rcm_roll_deg", "rcm_insertion_m", "free_roll_deg"):
            checks.number(field(name), getattr(self, name), 0.0)
        checks.number(field("free_rotation_deg"), self.free_rotation_deg, 0.0, 80.0)
        # the free motion's translation must keep the board in front of the camera; the rcm motion has none
        free_limit = self.board_distance_m / 2 if self.motion == "free" else math.inf
        checks.number(field("free_translation_m"), self.free_translation_m, 0.0, free_limit)
        checks.number(field("image_noise"), self.image_noise, 0.0, 64.0)
        checks.number(field("blur_px"), self.blur_px, 0.0, 20.0)
        self._check_joint_ranges()
        self._check_dictionary()

    def _check_joint_ranges(self) -> None:
        limits = dict(zip(ECM_JOINT_NAMES, ECM_LIMITS, strict=True))
        for joint, name in (("yaw", "rcm_yaw_deg"), ("pitch", "rcm_pitch_deg"), ("roll", "rcm_roll_deg")):
            half = math.radians(getattr(self, name))
            low, high = limits[joint]
            if not (low <= -half and half <= high):
                checks.fail(
                    f"calibration.{name}",
                    f"+-{getattr(self, name)!r} deg about 0 leaves the ECM {joint} range "
                    f"[{math.degrees(low):.1f}, {math.degrees(high):.1f}] deg",
                )
        low, high = limits["insertion"]
        lo, hi = self.ecm_insertion_m - self.rcm_insertion_m, self.ecm_insertion_m + self.rcm_insertion_m
        if lo < low or hi > high:
            checks.fail(
                "calibration.ecm_insertion_m",
                f"insertion {self.ecm_insertion_m!r} +- {self.rcm_insertion_m!r} m spans [{lo:.4f}, {hi:.4f}] m, "
                f"outside the ECM insertion range [{low:g}, {high:g}] m",
            )

    def _check_dictionary(self) -> None:
        dictionary_id = getattr(cv2.aruco, str(self.board_dictionary), None)
        if not str(self.board_dictionary).startswith("DICT_") or not isinstance(dictionary_id, int):
            checks.fail(
                "calibration.board_dictionary",
                f"{self.board_dictionary!r} is not an OpenCV ArUco dictionary (e.g. DICT_4X4_50)",
            )
        size = cv2.aruco.getPredefinedDictionary(dictionary_id).bytesList.shape[0]
        needed = self.board_squares[0] * self.board_squares[1] // 2
        if needed > size:
            checks.fail(
                "calibration.board_dictionary",
                f"{self.board_dictionary} holds {size} markers but a {self.board_squares[0]}x{self.board_squares[1]} "
                f"board needs {needed}; choose a larger dictionary",
            )


# --------------------------------------------------------------------------- the session


@dataclass(frozen=True, eq=False)
class _Session:
    """What a session is simulated from, whatever the caller passed."""

    config: CalibrationConfig
    camera: Camera
    rig: Rig
    hand_eye: HandEyeConfig
    kinematic_error: KinematicErrorConfig


def simulate_calibration(
    source: Any,
    seed: int,
    progress: bool = False,
    *,
    camera: Camera | None = None,
    rig: Rig | None = None,
    hand_eye: HandEyeConfig | None = None,
    kinematic_error: KinematicErrorConfig | None = None,
    images: bool = True,
    T_cam_ecm: NDArray[np.float64] | None = None,
) -> Recording:
    """Simulate a conventional hand-eye calibration session and return it as a :class:`Recording`.

    Parameters
    ----------
    source : CalibrationConfig or Scenario
        The session's configuration, or a scenario whose ``calibration`` section it is; a scenario
        also gives the camera (``camera.build()``), the rig, the hand-eye and the kinematic errors,
        unless the keyword arguments below override them.
    seed : int
        Seed of everything random (hand-eye mounting, motion, ECM joint offsets, sensor noise); the
        same seed gives the same arrays.
    progress : bool
        Show a tqdm progress bar over the views on stderr.
    camera : Camera, optional
        Full-resolution camera (default: the dVRK HD calibration); views are rendered at
        ``config.image_size`` with ``camera.resized(...)``.
    rig : Rig, optional
        Where the ECM's RCM sits in the base (cart) frame (default ``Rig.from_config(RigConfig())``),
        and the endoscope (``rig.scope``); ``rcm`` motion only.
    hand_eye : HandEyeConfig, optional
        The true hand-eye's mounting tilt, roll and offset (default ``HandEyeConfig()``); the session
        is short, so the hand-eye is constant (``drift_*`` are not used).
    kinematic_error : KinematicErrorConfig, optional
        Its ``ecm_offset_deg`` and ``ecm_insertion_offset_mm`` offset the reported ECM joints from
        the true ones (``rcm`` motion; default no error).
    images : bool
        Keep the rendered views in the recording's ``images`` stream.
    T_cam_ecm : array-like, shape (4, 4), optional
        The true hand-eye, e.g. a scene's (see :func:`handeye_opt.sim.calibration_of_scene`); by
        default it is drawn from ``hand_eye`` with the session's seed.

    Returns
    -------
    Recording
        One frame per view: ``time``, ``camera`` (full resolution), ``T_base_ecm`` (reported
        kinematics), ``target`` (``T_cam_target`` from ChArUco detection + PnP, ``valid`` where the
        board was found), ``truth`` (the constant ``T_cam_ecm``), ``images`` (``(N, H, W)`` at
        ``config.image_size``) and ``meta["calibration"]``: the configuration, detected views,
        corners per view, the detections' errors against the truth, the true ``T_base_target`` and,
        for ``rcm``, the true and measured ECM joints. No instruments (``T_ecm_psm`` is empty).

    Notes
    -----
    ``rcm``: true joints ``q = q_c + s(t) * half_range`` with ``q_c = (0, 0, ecm_insertion_m, 0)``
    and ``s`` smooth signals spanning ``[-1, 1]``; true ``T_base_ecm = T_base_rcm @ ecm_fk(q)``, the
    reported one is the same FK of the measured joints ``q + dq``. ``free``: the camera orbits the
    board centre (two tilt angles), rolls about the viewing ray and shifts along its own axes, all
    smooth; ``T_base_ecm = T_base_target @ T_target_cam @ T_cam_ecm`` (an industrial arm's accurate
    kinematics). The board is placed so that in the central view its centre lies ``board_distance_m``
    down the ray through the image centre; its true pose per view is
    ``T_cam_target = T_cam_ecm @ inv(T_base_ecm_true) @ T_base_target``.
    """
    session = _resolve(source, camera, rig, hand_eye, kinematic_error)
    config = session.config
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise ValidationError(f"seed: {seed!r}, expected an integer")
    streams = np.random.SeedSequence([int(seed), 0xCA11B]).spawn(4)
    rng_hand_eye, rng_motion, rng_joints, rng_images = (np.random.default_rng(s) for s in streams)

    drawn = hand_eye_mounting(session.hand_eye, rng_hand_eye)[0]
    T_cam_ecm = drawn if T_cam_ecm is None else check_transforms(T_cam_ecm, "T_cam_ecm", single=True)
    # 128 texels per square keep the print sharp at 640x360 (a square spans ~45 px there, 90 supersampled)
    texels = int(128 * max(1.0, config.image_size[0] / 640))
    target = CharucoTarget(
        config.board_squares, config.board_square_m, config.board_marker_m, config.board_dictionary, texels
    )
    view_camera = session.camera.resized(config.image_size)
    centre_ray = view_camera.undistort_points(
        np.array([[(view_camera.width - 1) / 2, (view_camera.height - 1) / 2]]), normalized=True
    )[0]
    T_cam_target_central = board_on_ray(
        target, np.append(centre_ray, 1.0), config.board_distance_m, math.radians(config.board_tilt_deg)
    )
    joints = None
    if config.motion == "rcm":
        errors = KinematicErrors.sample(session.kinematic_error, rng_joints)
        T_base_ecm_true, T_base_ecm, T_base_target, joints = _rcm_motion(
            config, session.rig, errors, T_cam_ecm, T_cam_target_central, rng_motion
        )
    else:
        T_base_ecm_true, T_base_target = _free_motion(
            config, target.centre_target, T_cam_ecm, T_cam_target_central, rng_motion
        )
        T_base_ecm = T_base_ecm_true
    T_cam_target_true = T_cam_ecm @ inverse(T_base_ecm_true) @ T_base_target

    n = config.n_views
    frames = np.empty((n, config.image_size[1], config.image_size[0]), dtype=np.uint8)
    detected = np.full((n, 4, 4), np.nan)
    valid = np.zeros(n, dtype=bool)
    corner_counts = np.zeros(n, dtype=int)
    rms_px = np.full(n, np.nan)
    for i in tqdm(range(n), disable=not progress, desc="calibration views", unit="view"):
        frames[i] = target.render(
            view_camera, T_cam_target_true[i], rng=rng_images, noise=config.image_noise, blur_px=config.blur_px
        )
        detection = target.detect(frames[i], view_camera, min_corners=config.min_corners)
        corner_counts[i] = detection.n_corners
        if detection.T_cam_target is not None:
            detected[i], valid[i], rms_px[i] = detection.T_cam_target, True, detection.rms_px

    meta = _session_report(config, valid, corner_counts, rms_px, detected, T_cam_target_true, T_base_target, joints)
    logger.info("calibration session (%s): board detected in %d of %d views", config.motion, int(valid.sum()), n)
    return Recording(
        time=np.arange(n) * config.view_interval_s,
        camera=session.camera,
        T_base_ecm=T_base_ecm,
        images=frames if images else None,
        target=Target(detected, valid),
        truth=Truth(T_cam_ecm=np.repeat(T_cam_ecm[None], n, axis=0)),
        scope_axis_ecm=np.array([0.0, 0.0, 1.0]),  # ecm_fk's z is the optical axis for every scope
        name=getattr(source, "name", "") or f"calibration-{config.motion}",
        meta={"calibration": meta, "seed": int(seed)},
    ).validate()


def _resolve(
    source: Any,
    camera: Camera | None,
    rig: Rig | None,
    hand_eye: HandEyeConfig | None,
    kinematic_error: KinematicErrorConfig | None,
) -> _Session:
    """The configuration, camera, rig, hand-eye and errors a session uses, from a config or a scenario."""
    if isinstance(source, CalibrationConfig):
        config = source
    elif isinstance(getattr(source, "calibration", None), CalibrationConfig):
        config = source.calibration
        camera = camera if camera is not None else source.camera.build()
        rig = rig if rig is not None else Rig.from_config(source.rig)
        hand_eye = hand_eye if hand_eye is not None else source.hand_eye
        kinematic_error = kinematic_error if kinematic_error is not None else source.kinematic_error
    else:
        raise ValidationError(
            "simulate_calibration: expected a CalibrationConfig or a Scenario (with its calibration section), "
            f"got {type(source).__name__}"
        )
    for name, value, kind in (
        ("camera", camera, Camera),
        ("rig", rig, Rig),
        ("hand_eye", hand_eye, HandEyeConfig),
        ("kinematic_error", kinematic_error, KinematicErrorConfig),
    ):
        if value is not None and not isinstance(value, kind):
            raise ValidationError(f"simulate_calibration: {name} is {type(value).__name__}, expected {kind.__name__}")
    return _Session(
        config,
        camera if camera is not None else CAMERA_MODELS["dvrk-hd"],
        rig if rig is not None else Rig.from_config(RigConfig()),
        hand_eye if hand_eye is not None else HandEyeConfig(),
        kinematic_error if kinematic_error is not None else _NO_ECM_ERROR,
    )


_NO_ECM_ERROR = KinematicErrorConfig(ecm_offset_deg=0.0, ecm_insertion_offset_mm=0.0)


def _smooth_signals(rng: np.random.Generator, n: int, dims: int) -> NDArray[np.float64]:
    """Smooth band-limited signals ``(n, dims)`` that each span exactly ``[-1, 1]``.

    Each is a sum of three sinusoids of 0.4-1.6 cycles over the session with random phases and
    weights, shifted and scaled so that its minimum is -1 and its maximum +1.
    """
    t = np.linspace(0.0, 1.0, n)[:, None, None]
    cycles = rng.uniform(0.4, 1.6, size=(1, dims, 3))
    phases = rng.uniform(0.0, 2 * np.pi, size=(1, dims, 3))
    weights = rng.uniform(0.5, 1.0, size=(1, dims, 3))
    signal = (weights * np.sin(2 * np.pi * cycles * t + phases)).sum(axis=2)
    low, high = signal.min(axis=0), signal.max(axis=0)
    return 2.0 * (signal - low) / np.maximum(high - low, 1e-12) - 1.0


def _rcm_motion(
    config: CalibrationConfig,
    rig: Rig,
    errors: KinematicErrors,
    T_cam_ecm: NDArray[np.float64],
    T_cam_target_central: NDArray[np.float64],
    rng: np.random.Generator,
) -> tuple[NDArray, NDArray, NDArray, dict[str, Any]]:
    """True and reported ``T_base_ecm (N, 4, 4)``, ``T_base_target (4, 4)`` and the joints' summary."""
    q_centre = np.array([0.0, 0.0, config.ecm_insertion_m, 0.0])
    half_range = np.array(
        [
            math.radians(config.rcm_yaw_deg),
            math.radians(config.rcm_pitch_deg),
            config.rcm_insertion_m,
            math.radians(config.rcm_roll_deg),
        ]
    )
    q_true = q_centre + _smooth_signals(rng, config.n_views, 4) * half_range
    q_measured = errors.measured_ecm(q_true)
    T_base_cam_central = rig.T_base_ecm(q_centre[None])[0] @ inverse(T_cam_ecm)
    joints = {
        "names": list(ECM_JOINT_NAMES),
        "true": q_true.tolist(),
        "measured": q_measured.tolist(),
        "units": "rad, rad, m, rad",
    }
    return rig.T_base_ecm(q_true), rig.T_base_ecm(q_measured), T_base_cam_central @ T_cam_target_central, joints


def _free_motion(
    config: CalibrationConfig,
    board_centre_target: NDArray[np.float64],
    T_cam_ecm: NDArray[np.float64],
    T_cam_target_central: NDArray[np.float64],
    rng: np.random.Generator,
) -> tuple[NDArray, NDArray]:
    """True ``T_base_ecm (N, 4, 4)`` of a 6-DoF arm viewing the board, and ``T_base_target (4, 4)``."""
    n = config.n_views
    s = _smooth_signals(rng, n, 6)
    tilt = math.radians(config.free_rotation_deg) * s[:, :2]
    orbit = make_transform(so3_exp(np.concatenate([tilt, np.zeros((n, 1))], axis=1)), np.zeros(3))
    to_centre = make_transform(np.eye(3), board_centre_target)
    T_orbit = to_centre @ orbit @ inverse(to_centre)
    roll = math.radians(config.free_roll_deg) * s[:, 2]
    rotvec = np.stack([np.zeros(n), np.zeros(n), roll], axis=1)
    local = make_transform(so3_exp(rotvec), config.free_translation_m * s[:, 3:])
    T_target_cam = T_orbit @ inverse(T_cam_target_central) @ local
    return _FREE_T_BASE_TARGET @ T_target_cam @ T_cam_ecm, _FREE_T_BASE_TARGET


def _session_report(
    config: CalibrationConfig,
    valid: NDArray[np.bool_],
    corner_counts: NDArray[np.int_],
    rms_px: NDArray[np.float64],
    detected: NDArray[np.float64],
    T_cam_target_true: NDArray[np.float64],
    T_base_target: NDArray[np.float64],
    joints: dict[str, Any] | None,
) -> dict[str, Any]:
    """``meta["calibration"]``: configuration, detection counts and the detections' errors against truth."""
    report: dict[str, Any] = {
        "config": asdict(config),
        "views": int(config.n_views),
        "detected_views": int(valid.sum()),
        "detected_fraction": float(valid.mean()),
        "corners_per_view": corner_counts.tolist(),
        "T_base_target": T_base_target.tolist(),
        "images_size": list(config.image_size),
    }
    if valid.any():
        rotation_deg = np.degrees(rotation_error(detected[valid], T_cam_target_true[valid]))
        translation_mm = 1e3 * translation_error(detected[valid], T_cam_target_true[valid])
        report["median_reprojection_rms_px"] = float(np.median(rms_px[valid]))
        report["target_rotation_error_deg_rms"] = float(np.sqrt(np.mean(rotation_deg**2)))
        report["target_translation_error_mm_rms"] = float(np.sqrt(np.mean(translation_mm**2)))
    if joints is not None:
        report["ecm_joints"] = joints
    return report

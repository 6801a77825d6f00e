"""Starting points for the graph: RANSAC PnP over the first frames' detections, or a nominal rig transform."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ..camera import Camera
from ..geometry import make_transform, point_jacobian, rotation_error, so3_exp, so3_log
from .arm_correction import zero_sum_basis

_MIN_POINTS = 6
MAX_START_STD_PX = 10.0
"""A start (PnP, or the arm correction's joint fit) is accepted when its detections alone determine it to a
reference std (px) of at most this."""
UNCORRECTED_ARM_SIGMA_M = 2e-3
"""The arms' relative kinematic error (m, per arm and axis) assumed where the arm correction is off: in a
PnP guess's std and in the start's check of how far apart the arms are (``dvrk.md``: 2-5 mm RMS at the
tips)."""
_RANSAC_IMAGE_FRACTION = 0.006  # RANSAC threshold cap, of the image diagonal (about 13 px at 1920x1080)
_REFERENCE_GRID = (0.2, 0.5, 0.8)  # as handeye_opt.scoring.reference_points_cam


@dataclass(frozen=True)
class Initialisation:
    """A PnP pose ``T_cam_ecm`` (4, 4), its tangent covariance (6, 6), inliers, RMS px, reference std px.

    ``accepted`` says whether the pose is determined well enough (reference std within the limit) to
    start the graph; a pose that is not is still the best guess so far. ``kinematic_covariance (6, 6)``
    and ``kinematic_std_px`` add the arms' relative kinematic errors (:func:`kinematic_covariance`); they
    equal ``covariance`` and ``std_px`` when none were given.
    """

    T_cam_ecm: NDArray[np.float64]
    covariance: NDArray[np.float64]
    inliers: int
    rms_px: float
    std_px: float
    accepted: bool
    kinematic_covariance: NDArray[np.float64]
    kinematic_std_px: float


def pose_information(
    T_cam_ecm: NDArray[np.float64], points_ecm: NDArray[np.float64], camera: Camera, sigmas_px: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Fisher information ``(6, 6)`` of the pose tangent from detections of ``points_ecm (M, 3)``.

    ``sum_i J_i^T J_i / sigma_i^2`` with ``J_i = J_pi(p_cam) [-R [p]_x, R]`` (2, 6), GTSAM's tangent.
    """
    J_x, _, ok = _detection_jacobians(T_cam_ecm, points_ecm, camera)
    return _weighted_products(1.0 / sigmas_px[ok] ** 2, J_x[ok], J_x[ok])


def kinematic_covariance(
    T_cam_ecm: NDArray[np.float64],
    points_ecm: NDArray[np.float64],
    arm: NDArray[np.intp],
    camera: Camera,
    sigmas_px: NDArray[np.float64],
    arm_sigma_m: float,
) -> NDArray[np.float64]:
    """Pose covariance ``(6, 6)`` of a fit to ``points_ecm (M, 3)`` whose arms (``arm (M,)``) err relatively.

    Each arm's points are shifted by an unknown constant ``b_a``, zero-sum over the arms (a shift common
    to all is a translation of the hand-eye) with sigma ``arm_sigma_m`` per contrast and axis, as
    :mod:`~handeye_opt.factorgraph.arm_correction` models them. A fit that ignores the shifts absorbs them:
    ``d xi / d b = -H^-1 G`` with ``H`` the detections' information and ``G = sum J_x^T W J_b``, so the
    covariance is ``H^-1 + (H^-1 G) Sigma_b (H^-1 G)^T`` (a consider covariance). Unlike ``H^-1`` it does
    not shrink with more frames of the same motion: a narrow view leaves the arms' shifts and the camera's
    depth confounded. With one arm it is ``H^-1``.
    """
    J_x, J_b, ok = _detection_jacobians(T_cam_ecm, points_ecm, camera)
    w = 1.0 / sigmas_px**2
    H_inv = np.linalg.inv(_weighted_products(w[ok], J_x[ok], J_x[ok]))
    arms = int(arm.max()) + 1 if len(arm) else 0
    if arms < 2 or arm_sigma_m <= 0.0:
        return H_inv
    G = np.zeros((6, 3 * arms))
    for a in range(arms):
        on_arm = ok & (arm == a)
        G[:, 3 * a : 3 * a + 3] = _weighted_products(w[on_arm], J_x[on_arm], J_b[on_arm])
    C = zero_sum_basis(arms)
    S = H_inv @ G @ C  # pose sensitivity to the contrasts
    return H_inv + arm_sigma_m**2 * S @ S.T


def _detection_jacobians(
    T_cam_ecm: NDArray[np.float64], points_ecm: NDArray[np.float64], camera: Camera
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Each detection's pixel Jacobians in the pose tangent ``(M, 2, 6)`` and in its ECM point ``(M, 2, 3)``
    (``J_pi R``), and where they are finite ``(M,)``."""
    R, t = T_cam_ecm[:3, :3], T_cam_ecm[:3, 3]
    _, J_pi = camera.project_with_jacobian(points_ecm @ R.T + t)
    J_x = J_pi @ point_jacobian(R, points_ecm)
    return J_x, J_pi @ R, np.isfinite(J_x).all(axis=(1, 2))


def _weighted_products(w: NDArray[np.float64], A: NDArray[np.float64], B: NDArray[np.float64]) -> NDArray[np.float64]:
    """``sum_m w_m A_m^T B_m`` of ``(M, 2, i)`` and ``(M, 2, j)`` rows, ``(i, j)``."""
    return np.einsum("m,mki,mkj->ij", w, A, B)


def pnp_initialisation(
    points_ecm: NDArray[np.float64],
    pixels: NDArray[np.float64],
    sigmas_px: NDArray[np.float64],
    camera: Camera,
    *,
    T_nominal: NDArray[np.float64] | None = None,
    max_deviation_rad: float = np.pi,
    threshold_sigmas: float = 4.0,
    max_std_px: float = MAX_START_STD_PX,
    arm: NDArray[np.intp] | None = None,
    arm_sigma_m: float = 0.0,
) -> Initialisation | None:
    """Robust PnP on ``points_ecm (M, 3)`` / ``pixels (M, 2)``: the best of two starts, each refined.

    The starts are RANSAC (SQPnP minimal sets, threshold the smaller of ``threshold_sigmas`` detection
    sigmas and 0.6 % of the image diagonal, as :mod:`baselines.pnp`) and, when given, the nominal rig
    ``T_nominal (4, 4)``. Each is refined by :func:`refine_pose` (inliers re-selected, LM re-solved) and
    the pose with the most inliers wins (then the lower RMS). If its rotation is more than
    ``max_deviation_rad`` from the nominal rig's, there is no pose: on few frames that is a flipped PnP
    solution (it fits a few points and is hundreds of pixels off elsewhere; wait for more frames), on
    many a camera mounted other than the nominal rig says. A worse-fitting pose is never chosen for
    being nearer the nominal.

    Returns ``None`` when there is no pose: fewer than 6 inliers, failed solves, points behind the
    camera, or the best pose too far from the nominal rig. A pose so poorly determined that its
    projected std on reference points spread over the image exceeds ``max_std_px`` comes back with
    ``accepted=False`` (an online caller waits for more frames). With each point's ``arm (M,)`` and the
    arms' relative kinematic sigma ``arm_sigma_m``, ``kinematic_std_px`` accounts for kinematic errors.
    """
    if len(points_ecm) < _MIN_POINTS:
        return None
    obj = np.ascontiguousarray(points_ecm, dtype=np.float64)
    img = np.ascontiguousarray(pixels, dtype=np.float64)
    starts = []
    ransac_px = min(
        float(threshold_sigmas * np.median(sigmas_px)), _RANSAC_IMAGE_FRACTION * float(np.hypot(*camera.image_size))
    )
    try:
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            obj, img, camera.K, camera.dist, reprojectionError=ransac_px, iterationsCount=200,
            confidence=0.999, flags=cv2.SOLVEPNP_SQPNP,
        )  # fmt: skip
    except cv2.error:
        ok = False
    if ok and inliers is not None and len(inliers) >= _MIN_POINTS:
        starts.append(make_transform(so3_exp(rvec.ravel()), tvec.ravel()))
    if T_nominal is not None:
        starts.append(np.asarray(T_nominal, dtype=np.float64))
    refined = [
        r for r in (refine_pose(obj, img, sigmas_px, camera, T, threshold_sigmas=threshold_sigmas) for T in starts) if r
    ]
    if not refined:
        return None
    best = max(refined, key=lambda r: (r[1].sum(), -r[2]))
    if T_nominal is not None and rotation_error(best[0], T_nominal) > max_deviation_rad:
        return None
    T, mask, rms = best
    determined = detections_covariance(T, obj[mask], camera, sigmas_px[mask])
    if determined is None:
        return None
    cov, std_px, depth = determined
    accepted = bool(np.isfinite(std_px) and std_px <= max_std_px)
    kinematic_cov, kinematic_std_px = cov, std_px
    if arm is not None and arm_sigma_m > 0.0:
        kinematic_cov = kinematic_covariance(T, obj[mask], arm[mask], camera, sigmas_px[mask], arm_sigma_m)
        kinematic_cov = 0.5 * (kinematic_cov + kinematic_cov.T)
        kinematic_std_px = reference_std_px(T, kinematic_cov, camera, depth)
    return Initialisation(T, cov, int(mask.sum()), rms, std_px, accepted, kinematic_cov, kinematic_std_px)


def detections_covariance(
    T_cam_ecm: NDArray[np.float64], points_ecm: NDArray[np.float64], camera: Camera, sigmas_px: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float, float] | None:
    """How well detections of ``points_ecm (M, 3)`` determine the pose: the inverse Fisher information
    ``(6, 6)``, its reference std (px, :func:`reference_std_px`) at the points' median depth, that depth (m).
    None when the information is singular."""
    try:
        cov = np.linalg.inv(pose_information(T_cam_ecm, points_ecm, camera, sigmas_px))
    except np.linalg.LinAlgError:
        return None
    if not np.isfinite(cov).all():
        return None
    cov = 0.5 * (cov + cov.T)
    depth = float(np.median((points_ecm @ T_cam_ecm[:3, :3].T + T_cam_ecm[:3, 3])[:, 2]))
    return cov, reference_std_px(T_cam_ecm, cov, camera, depth), depth


def refine_pose(
    points_ecm: NDArray[np.float64],
    pixels: NDArray[np.float64],
    sigmas_px: NDArray[np.float64],
    camera: Camera,
    T_start: NDArray[np.float64],
    *,
    threshold_sigmas: float = 4.0,
    max_rounds: int = 12,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], float] | None:
    """LM on re-selected inliers from ``T_start (4, 4)``: ``(T_cam_ecm, inlier mask (M,), RMS px)`` or None.

    Each round keeps the detections within a gate of ``max(threshold_sigmas, 3 median(|r| / sigma))``
    sigmas of the current pose and re-solves (``cv2.solvePnPRefineLM``); the gate anneals to
    ``threshold_sigmas`` as the pose improves, so a start a few degrees off (the nominal rig) converges
    as a RANSAC start does. Re-selection is what brings RANSAC to the bound (its own pose is 1.3-1.5x off it).
    The mask is the final pose's inliers at ``threshold_sigmas`` (in front of the camera). ``None``:
    fewer than 6 inliers.
    """
    rvec = so3_log(T_start[:3, :3]).reshape(3, 1)
    tvec = np.asarray(T_start[:3, 3], dtype=np.float64).reshape(3, 1).copy()
    T, mask = T_start, None
    for _ in range(max_rounds):
        u = normalised_residuals(camera, T, points_ecm, pixels, sigmas_px)
        gate = max(threshold_sigmas, 3.0 * float(np.median(u[np.isfinite(u)]))) if np.isfinite(u).any() else 0.0
        new_mask = u < gate
        if new_mask.sum() < _MIN_POINTS:
            return None
        if mask is not None and np.array_equal(new_mask, mask) and gate == threshold_sigmas:
            break
        mask = new_mask
        rvec, tvec = cv2.solvePnPRefineLM(points_ecm[mask], pixels[mask], camera.K, camera.dist, rvec, tvec)
        T = make_transform(so3_exp(rvec.ravel()), tvec.ravel())
    # the inliers of the final pose at the final gate: a start too far off to converge within the rounds
    # keeps a wide gate, and its wide mask must not count as inliers
    u = normalised_residuals(camera, T, points_ecm, pixels, sigmas_px)
    mask = u < threshold_sigmas
    if mask.sum() < _MIN_POINTS:
        return None
    return T, mask, float(np.sqrt(np.mean((u[mask] * sigmas_px[mask]) ** 2)))


def normalised_residuals(
    camera: Camera,
    T_cam_ecm: NDArray[np.float64],
    points_ecm: NDArray[np.float64],
    pixels: NDArray[np.float64],
    sigmas_px: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``|pi(T p) - z| / sigma`` ``(M,)`` of points ``(M, 3)`` m against pixels ``(M, 2)``; inf for points
    behind the camera or non-finite projections.

    ``cv2.projectPoints`` is the camera's OpenCV model (as :meth:`Camera.project`) at a fraction of its
    cost for ~100 points, which keeps the change checks well below the frame budget.
    """
    if not len(points_ecm):
        return np.zeros(0)
    rvec = cv2.Rodrigues(np.ascontiguousarray(T_cam_ecm[:3, :3]))[0]
    tvec = np.ascontiguousarray(T_cam_ecm[:3, 3], dtype=np.float64)
    points = np.ascontiguousarray(points_ecm, dtype=np.float64)
    projected, _ = cv2.projectPoints(points, rvec, tvec, camera.K, camera.dist)
    with np.errstate(invalid="ignore"):
        u = np.linalg.norm(projected.reshape(-1, 2) - pixels, axis=1) / sigmas_px
    in_front = points @ T_cam_ecm[2, :3] + T_cam_ecm[2, 3] > 1e-6
    return np.where(in_front & np.isfinite(u), u, np.inf)


def reference_std_px(
    T_cam_ecm: NDArray[np.float64], covariance: NDArray[np.float64], camera: Camera, depth_m: float
) -> float:
    """RMS projected std (px) of a 3x3 grid of image points at ``depth_m`` under the pose ``covariance``.

    The pose's uncertainty in the metric of :func:`handeye_opt.scoring.reference_errors_px`; inf when the
    covariance is not positive semi-definite there (the information was singular to rounding).
    """
    G = reference_jacobians(T_cam_ecm, camera, depth_m)
    variance = float(np.mean(np.einsum("mki,ij,mkj->mk", G, covariance, G).sum(axis=1)))
    return math.sqrt(variance) if variance >= 0.0 else math.inf


def reference_jacobians(T_cam_ecm: NDArray[np.float64], camera: Camera, depth_m: float) -> NDArray[np.float64]:
    """``(9, 2, 6)`` Jacobians of the reference points' pixels w.r.t. the pose tangent (reference metric).

    Reference points ``p_cam`` (a 3x3 grid at 20/50/80 % of the image at ``depth_m``) are fixed in the
    camera frame; the estimate maps them through ``X_hat^{-1}`` then ``X = X_hat Exp(xi)``.
    """
    w, h = camera.image_size
    grid = np.array([[fx * (w - 1), fy * (h - 1)] for fy in _REFERENCE_GRID for fx in _REFERENCE_GRID])
    rays = camera.undistort_points(grid, normalized=True)
    p_cam = np.column_stack([rays * depth_m, np.full(len(rays), depth_m)])
    R, t = T_cam_ecm[:3, :3], T_cam_ecm[:3, 3]
    q_ecm = (p_cam - t) @ R
    _, J_pi = camera.project_with_jacobian(p_cam)
    return J_pi @ point_jacobian(R, q_ecm)


def nominal_transform(scope_axis_ecm: NDArray[np.float64], roll_rad: float = np.pi) -> NDArray[np.float64]:
    """The nominal rig ``T_cam_ecm``: scope axis onto the optical axis, then ``roll_rad`` about it, no offset.

    The smallest rotation taking ``scope_axis_ecm`` to the camera's ``+z``, followed by a roll about
    ``+z``; the default roll of pi is the dVRK convention (the OpenCV optical frame is the ISI camera
    frame turned 180 deg about z).
    """
    a = np.asarray(scope_axis_ecm, dtype=np.float64)
    a = a / np.linalg.norm(a)
    e_z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(a, e_z)
    s, c = np.linalg.norm(axis), float(a @ e_z)
    if s < 1e-12:
        R = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        R = so3_exp(axis / s * np.arctan2(s, c))
    return make_transform(so3_exp(np.array([0.0, 0.0, roll_rad])) @ R, np.zeros(3))

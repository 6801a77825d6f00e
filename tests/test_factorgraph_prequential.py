"""The window's static alternative: the static filter's estimate and covariance, and the online model choice."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from factorgraph_synthetic import synthetic_recording
from scipy.stats import chi2

from handeye_opt.factorgraph import bounds
from handeye_opt.factorgraph.factors import DEFAULT_ROBUST_K, LeanCamera, robust_covariance_scale, robust_kernel
from handeye_opt.factorgraph.graph import FrameCounts, detection_sigmas, usable_detections
from handeye_opt.factorgraph.methods import WINDOW_PARAMS, GtsamWindowMethod, graph_config
from handeye_opt.factorgraph.prequential import (
    ModelChoice,
    StaticChoiceConfig,
    StaticFilter,
    prediction_costs,
    residuals,
)
from handeye_opt.factorgraph.selection import robust_loss, robust_root_weight
from handeye_opt.geometry import inverse, se3_exp, se3_log
from handeye_opt.scoring import frame_errors

SIGMA_PX = 2.5  # the synthetic rig's detector noise (exact kinematics)
HORIZON = 150  # frames: the default 5 s at 30 Hz
MARGIN = StaticChoiceConfig().standard_errors  # 3


def _gaps(rng: np.random.Generator, mean: float, n: int) -> np.ndarray:
    return rng.normal(mean, 1.0, n)


@pytest.mark.parametrize("seed", range(5))
def test_the_choice_stays_static_while_the_static_predictions_are_better(seed) -> None:
    # a static advantage of 0.1 (in units of the gaps' spread) over 3000 frames: the drift model would
    # need its EW mean 3 SE (~0.24 at 150 effective frames) above zero, i.e. 4.3 SE from the truth;
    # measured 0 frames of drift over 20 seeds even at a 2-SE margin
    choice = ModelChoice(HORIZON, MARGIN)
    chosen = []
    for gap in _gaps(np.random.default_rng(seed), -0.1, 3000):
        choice.add(gap, 0.0)
        chosen.append(choice.drift)
    assert not any(chosen) and choice.switches == 0


@pytest.mark.parametrize("seed", range(5))
def test_the_choice_follows_a_drift_model_that_predicts_better_and_returns(seed) -> None:
    # a drift advantage of 0.5 exceeds 3 SE (3 / sqrt(n)) after 36 frames: it is chosen within 100;
    # when the static side becomes 0.5 better the EW mean (weight 1/150 per frame) crosses zero after
    # ~150 ln 2 ~ 104 frames; 300 is the failure line
    rng = np.random.default_rng(seed)
    choice = ModelChoice(HORIZON, MARGIN)
    first = None
    for i, gap in enumerate(_gaps(rng, 0.5, 300)):
        choice.add(gap, 0.0)
        first = i if first is None and choice.drift else first
    assert first is not None and first < 100 and choice.drift
    back = None
    for i, gap in enumerate(_gaps(rng, -0.5, 600)):
        choice.add(gap, 0.0)
        back = i if back is None and not choice.drift else back
    assert back is not None and back < 300 and not choice.drift


def test_the_static_filter_reaches_the_cramer_rao_bound_and_reports_it() -> None:
    # one Gauss-Newton step per frame on a Gaussian summary is the recursive M-estimate: its error lies
    # inside the bound's 99.9 % ellipsoid (chi2_6), and its information is the Fisher information of the
    # inliers within the IRLS weights' mean (Cauchy at 2.38 sigma: E[w] = 0.78 on inliers; outliers add
    # a little): 0.8-1.3x the bound in reference px, at the sandwich scale (1.29x in variance, batch)
    recording, inliers = synthetic_recording(600, seed=2)
    graph = _graph()
    camera = LeanCamera.from_camera(recording.camera)
    static = StaticFilter()
    T_true = recording.truth.T_cam_ecm[0]
    start_sigmas = np.array([np.radians(2.0)] * 3 + [5e-3] * 3)
    static.reset(T_true @ se3_exp(start_sigmas * np.array([1, -1, 1, 1, -1, 1])), np.diag(start_sigmas**2))
    for frame in recording.frames():
        use = usable_detections(
            frame.points_ecm,
            frame.pixels,
            frame.confidence,
            graph.min_confidence,
            FrameCounts(),
            recording.camera.image_size,
        )
        sigmas = detection_sigmas(graph, frame.confidence[use])
        data = (frame.points_ecm[use], frame.pixels[use], sigmas, camera)
        static.update(residuals(static.T_cam_ecm, *data, with_jacobian=True, robust=graph.robust))
    bound = bounds.constant_bound(recording, SIGMA_PX, inliers)
    error = se3_log(inverse(static.T_cam_ecm) @ T_true)
    assert error @ np.linalg.solve(bound.covariance, error) < chi2.ppf(0.999, 6)
    G = bounds.reference_jacobians(recording)[0]
    covariance = robust_covariance_scale(graph.robust) * np.linalg.inv(static.information)
    assert 0.8 < bounds.reference_px(covariance, G) / bound.reference_px < 1.3
    assert static.failed_updates == 0


def test_residual_jacobians_match_finite_differences() -> None:
    # central differences of the whitened residual in the pose's tangent (GTSAM's retract): agreement to
    # 1e-6 relative (the step 1e-6 and float64 rounding of ~1e3 px residuals give ~1e-8)
    recording, _ = synthetic_recording(20, seed=1)
    frame = next(iter(recording.frames()))
    use = np.isfinite(frame.pixels).all(axis=1)
    sigmas = np.full(use.sum(), SIGMA_PX)
    data = (frame.points_ecm[use], frame.pixels[use], sigmas, LeanCamera.from_camera(recording.camera))
    T = recording.truth.T_cam_ecm[0]
    analytic = residuals(T, *data, with_jacobian=True).jacobian
    numeric = np.zeros_like(analytic)
    for j in range(6):
        step = np.zeros(6)
        step[j] = 1e-6
        plus = residuals(gtsam.Pose3(T).retract(step).matrix(), *data, with_jacobian=False).whitened
        minus = residuals(gtsam.Pose3(T).retract(-step).matrix(), *data, with_jacobian=False).whitened
        numeric[:, :, j] = (plus - minus) / 2e-6
    np.testing.assert_allclose(analytic, numeric, rtol=1e-6, atol=1e-6 * np.abs(analytic).max())


@pytest.mark.parametrize("robust", [None, "cauchy", "huber"])
def test_residuals_on_arrays_are_those_point_by_point(robust) -> None:
    # many detections (a test's sample) go through arrays, a frame's few point by point: the same values to
    # rounding, with a point behind the camera, a missing pixel and an outlier among them
    recording, _ = synthetic_recording(40, seed=2)
    names = list(recording.keypoints)
    points = np.concatenate([recording.points_ecm(n) for n in names])
    pixels = np.concatenate([recording.keypoints[n].pixels for n in names])
    use = np.isfinite(pixels).all(axis=1)
    points, pixels = points[use][:60], pixels[use][:60].copy()
    pixels[3] = np.nan
    pixels[7] += 80.0
    T = recording.truth.T_cam_ecm[0].copy()
    points[11] = np.linalg.inv(T)[:3, :3] @ (np.array([0.0, 0.0, -0.05]) - T[:3, 3])  # 5 cm behind the camera
    sigmas = np.linspace(2.0, 4.0, len(points))
    camera = LeanCamera.from_camera(recording.camera)
    whole = residuals(T, points, pixels, sigmas, camera, with_jacobian=True, robust=robust)
    chunks = [slice(i, i + 10) for i in range(0, len(points), 10)]  # point by point below 40
    parts = [residuals(T, points[c], pixels[c], sigmas[c], camera, with_jacobian=True, robust=robust) for c in chunks]
    assert np.isnan(whole.distance[[3, 11]]).all() and whole.weighted == (robust is not None)
    for name in ("distance", "whitened", "jacobian"):
        expected = np.concatenate([getattr(part, name) for part in parts])
        np.testing.assert_allclose(getattr(whole, name), expected, rtol=1e-12, atol=1e-12)


def test_prediction_costs_score_only_detections_in_front_of_both_poses() -> None:
    recording, _ = synthetic_recording(50, seed=0)
    graph = _graph()
    frame = next(iter(recording.frames()))
    use = np.isfinite(frame.pixels).all(axis=1)
    sigmas = detection_sigmas(graph, frame.confidence[use])
    data = (frame.points_ecm[use], frame.pixels[use], sigmas, LeanCamera.from_camera(recording.camera))
    T = recording.truth.T_cam_ecm[0]
    at_truth = residuals(T, *data, with_jacobian=False)
    static, drift, scored = prediction_costs(at_truth, at_truth, graph)
    assert scored == use.sum() and static == drift > 0
    behind = T.copy()
    behind[:3, 3] -= [0.0, 0.0, 1.0]  # the camera 1 m in front of the tips: every tip behind it
    _, _, scored = prediction_costs(at_truth, residuals(behind, *data, with_jacobian=False), graph)
    assert scored == 0


def _graph():
    return graph_config({name: p.default for name, p in WINDOW_PARAMS.items()} | {"sigma_px": SIGMA_PX})


def _reference_rms(recording, start: int, **params) -> tuple[float, dict]:
    estimate = GtsamWindowMethod().solve(recording, **{"sigma_px": SIGMA_PX, **params})
    errors = frame_errors(estimate, recording)["handeye"]["reference_px"][start:]
    return float(np.sqrt(np.nanmean(errors**2))), estimate.diagnostics


def test_the_window_outputs_the_static_estimate_on_a_constant_hand_eye() -> None:
    # the constant truth: the static filter's predictions are better, it is output on every frame, and
    # the error is half the drift model's (measured 0.35 vs 0.70 px; the drift model's random walk lets
    # the pose wander); 0.75x is the failure line
    recording, _ = synthetic_recording(1200, seed=0)
    with_static, diagnostics = _reference_rms(recording, 300)
    without, _ = _reference_rms(recording, 300, static_choice=False)
    after_init = recording.n_frames - diagnostics["init_frame"] - 1  # every frame after the window starts
    assert diagnostics["frames_static_output"] == after_init and diagnostics["model_switches"] == 0
    assert with_static < 0.75 * without


def test_the_window_outputs_the_drift_model_once_the_hand_eye_drifts() -> None:
    # a smooth ramp of 0.54 deg / 2.15 mm: the static filter falls behind, the drift model is output from
    # early on (measured from frame ~330 of 1200) and the error is the drift model's alone within 10 %
    recording, _ = synthetic_recording(1200, seed=1, drift=True)
    with_static, diagnostics = _reference_rms(recording, 600, motion_model="smooth")
    without, _ = _reference_rms(recording, 600, motion_model="smooth", static_choice=False)
    assert diagnostics["frames_static_output"] < 0.5 * recording.n_frames
    assert diagnostics["static_resets"] > 0
    assert with_static < 1.1 * without


def test_the_static_filter_keeps_its_state_on_a_singular_reset_or_a_frame_behind_the_camera() -> None:
    graph = _graph()
    static = StaticFilter()
    T = np.eye(4)
    T[2, 3] = 0.1
    static.reset(T, np.eye(6) * 1e-4)
    static.reset(np.eye(4), np.zeros((6, 6)))  # singular: refused, counted
    assert static.failed_updates == 1 and np.array_equal(static.T_cam_ecm, T)
    behind = residuals(
        T,
        np.array([[0.0, 0.0, -0.5]]),
        np.array([[900.0, 600.0]]),
        np.array([SIGMA_PX]),
        LeanCamera.from_camera(synthetic_recording(2, seed=0)[0].camera),
        with_jacobian=True,
        robust=graph.robust,
    )
    assert np.isnan(behind.distance).all()
    static.update(behind)  # nothing to use: the state stays
    assert np.array_equal(static.T_cam_ecm, T)


@pytest.mark.parametrize("robust", ["cauchy", "huber"])
def test_robust_loss_and_weight_are_gtsams(robust: str) -> None:
    # the static filter and the arm correction weigh residuals with these, as GTSAM's robust factors do
    kernel = robust_kernel(robust, None)
    u = np.array([0.0, 0.3, 1.0, 1.345, 2.0, 5.0, 40.0])
    np.testing.assert_allclose(robust_loss(u, robust, None), [kernel.loss(x) for x in u], rtol=1e-12)
    width = DEFAULT_ROBUST_K[robust]
    root_weights = np.array([robust_root_weight(x, robust, width) for x in u])
    np.testing.assert_allclose(root_weights**2, [kernel.weight(x) for x in u], rtol=1e-12)

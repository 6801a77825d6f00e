"""The residuals' serial correlation (``factorgraph.serial``) and the batch's covariance scaled by it."""

from __future__ import annotations

import numpy as np
import pytest
from factorgraph_synthetic import CHI2_6_95, synthetic_recording, truth_d2

from handeye_opt.factorgraph.methods import GtsamBatchMethod
from handeye_opt.factorgraph.serial import long_run_variance_ratio
from handeye_opt.sim import simulate

SIGMA_PX = 2.5  # the synthetic rig's detector noise


def ar1_tracks(rng: np.random.Generator, tracks: int, frames: int, rho: float) -> np.ndarray:
    """``(tracks, frames, 2)`` stationary AR(1) residuals of lag-1 correlation ``rho``."""
    noise = rng.normal(size=(tracks, frames, 2))
    series = np.empty_like(noise)
    series[:, 0] = noise[:, 0] / np.sqrt(1.0 - rho**2)
    for t in range(1, frames):
        series[:, t] = rho * series[:, t - 1] + noise[:, t]
    return series


def test_independent_residuals_are_worth_what_they_are() -> None:
    # 4 tracks of 2000 frames, 90 lags: the Bartlett sum's sampling sd is ~0.09 (measured over 30 seeds:
    # mean 1.02, largest 1.20), so three of them above 1 fails an estimator that reads correlation into noise
    rng = np.random.default_rng(0)
    assert 1.0 <= long_run_variance_ratio(rng.normal(size=(4, 2000, 2)), 90) < 1.27


def test_an_ar1_tracks_ratio_is_its_long_run_variance_over_its_variance() -> None:
    # rho = 0.6 over 90 Bartlett-weighted lags: E = 1 + 2 sum (1 - k/91) 0.6^k = 3.92 (the infinite sum's
    # (1 + rho) / (1 - rho) = 4, less the weights' share); measured 3.76 +- 0.21 over 30 seeds (8 tracks of
    # 3000 frames; the tracks' means removed bias it low), and 3.76 +- 0.23 with 30 % of the residuals
    # missing, as a pair's variance share normalises each lag. Within 0.8 of 3.92 both ways
    rng = np.random.default_rng(1)
    series = ar1_tracks(rng, 8, 3000, 0.6)
    expected = 1.0 + 2.0 * sum((1.0 - k / 91.0) * 0.6**k for k in range(1, 91))
    gappy = series.copy()
    gappy[rng.random(series.shape[:2]) < 0.3] = np.nan
    assert abs(long_run_variance_ratio(series, 90) - expected) < 0.8
    assert abs(long_run_variance_ratio(gappy, 90) - expected) < 0.8


def test_a_track_too_short_for_any_lag_is_taken_as_independent() -> None:
    assert long_run_variance_ratio(np.ones((2, 1, 2)), 90) == 1.0
    assert long_run_variance_ratio(np.full((2, 50, 2), np.nan), 90) == 1.0


def test_on_the_synthetic_rig_the_batchs_covariance_is_left_as_it_was() -> None:
    # independent detector noise: the ratio is 1 (measured median 1.00, largest 1.59 over 40 seeds of
    # 600 frames), so the batch's consistency on a constant truth stays (table 4: 0.975, ANEES 0.92)
    recording, _ = synthetic_recording(600, seed=0)
    scaled = GtsamBatchMethod().solve(recording, sigma_px=SIGMA_PX, psm_correction_auto=False)
    independent = GtsamBatchMethod().solve(
        recording, sigma_px=SIGMA_PX, psm_correction_auto=False, serial_correlation=False
    )
    factor = scaled.diagnostics["residual_correlation_factor"]
    assert 1.0 <= factor < 1.3 and independent.diagnostics["residual_correlation_factor"] == 1.0
    np.testing.assert_array_equal(scaled.T_cam_ecm, independent.T_cam_ecm)
    np.testing.assert_allclose(scaled.covariance, factor * independent.covariance, rtol=1e-12)


@pytest.mark.parametrize(("preset", "seed"), [("glove-suturing", 5), ("prostatectomy", 0)])
def test_on_a_preset_the_batchs_ellipsoid_allows_for_serially_correlated_residuals(preset: str, seed: int) -> None:
    # the presets' kinematic errors that nothing models leave each keypoint's residuals correlated over
    # seconds (the long-run variance ratio 28-41 here), and the batch, which averages all 600 frames, took
    # them as independent: its 95 % ellipsoid held the truth on 21 % and 7 % of these recordings' frames
    # from 100 (ANEES 2.2, 2.9). With the detections' share scaled by the ratio: 100 % (ANEES 0.97, 1.6)
    recording = simulate(preset, frames=600, seed=seed)
    scaled = GtsamBatchMethod().solve(recording)
    independent = GtsamBatchMethod().solve(recording, serial_correlation=False)
    assert scaled.diagnostics["residual_correlation_factor"] > 10.0
    assert np.mean(truth_d2(independent, recording) <= CHI2_6_95) < 0.5
    assert np.mean(truth_d2(scaled, recording) <= CHI2_6_95) > 0.9

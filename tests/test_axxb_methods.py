"""The five AX=XB solvers as registered methods, run on calibration recordings through the registry."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from baselines.rcm import synthetic_rcm_scene
from handeye_opt.errors import DegenerateMotionError, MissingStreamError, ParameterError
from handeye_opt.geometry import rotation_error, translation_error
from handeye_opt.methods import available_methods, get_method
from handeye_opt.recording import Target

AXXB = ("tsai", "park", "horaud", "andreff", "daniilidis")
# noise-free views: closed forms are exact to round-off (the target is 1e-9)
EXACT = 1e-9


@pytest.fixture(scope="module")
def scene():
    return synthetic_rcm_scene(15, seed=7, range_deg=15.0)


def _with_invalid(recording, frames):
    valid = np.ones(recording.n_frames, dtype=bool)
    valid[list(frames)] = False
    garbage = np.array(recording.target.T_cam_target)
    garbage[list(frames)] = np.eye(4) * 3.0  # never read: invalid rows become NaN in Target
    return dataclasses.replace(recording, target=Target(garbage, valid))


@pytest.mark.parametrize("name", AXXB)
def test_registered_method_recovers_the_hand_eye(name, scene):
    assert name in available_methods()
    recording = scene.recording()
    estimate = get_method(name).solve(recording)
    assert estimate.method == name and not estimate.online
    assert estimate.n_frames == recording.n_frames
    assert np.all(estimate.T_cam_ecm == estimate.T_cam_ecm[0])  # static: one answer repeated
    assert rotation_error(estimate.T_cam_ecm[0], scene.T_cam_ecm) < EXACT
    assert translation_error(estimate.T_cam_ecm[0], scene.T_cam_ecm) < EXACT
    assert estimate.latency_s.sum() == pytest.approx(estimate.diagnostics["solve_s"], rel=1e-9)
    assert estimate.diagnostics["frames_used"] == recording.n_frames
    assert estimate.diagnostics["n_motions"] == recording.n_frames * (recording.n_frames - 1) // 2


def test_invalid_frames_are_skipped(scene):
    recording = _with_invalid(scene.recording(), [2, 5, 9])
    estimate = get_method("park").solve(recording)
    assert estimate.diagnostics["frames_used"] == recording.n_frames - 3
    assert rotation_error(estimate.T_cam_ecm[0], scene.T_cam_ecm) < EXACT


def test_params_parse_from_strings(scene):
    estimate = get_method("horaud").solve(scene.recording(), pairs="consecutive", ransac="true", min_rotation_deg="2")
    assert estimate.params["pairs"] == "consecutive" and estimate.params["ransac"] is True
    assert estimate.diagnostics["n_motions"] == scene.T_base_ecm.shape[0] - 1
    assert rotation_error(estimate.T_cam_ecm[0], scene.T_cam_ecm) < EXACT
    with pytest.raises(ParameterError, match="pairs"):
        get_method("park").solve(scene.recording(), pairs="some")
    with pytest.raises(ParameterError, match="unknown parameter 'sigma'"):
        get_method("park").solve(scene.recording(), sigma=1.0)
    with pytest.raises(ParameterError, match="seed=-1: must be >= 0"):  # numpy's generator raised, deep inside
        get_method("tsai").solve(scene.recording(), ransac="true", seed="-1")


def test_missing_streams_are_named(scene):
    recording = dataclasses.replace(scene.recording(), target=None)
    with pytest.raises(MissingStreamError, match="method tsai needs stream 'target'"):
        get_method("tsai").solve(recording)
    recording = dataclasses.replace(scene.recording(), T_base_ecm=None)
    with pytest.raises(MissingStreamError, match="'T_base_ecm'"):
        get_method("daniilidis").solve(recording)


def test_too_few_board_views_is_degenerate(scene):
    recording = _with_invalid(scene.recording(), range(2, scene.T_base_ecm.shape[0]))
    with pytest.raises(DegenerateMotionError, match="board was found in 2 of 15 frames"):
        get_method("andreff").solve(recording)


def test_the_library_call_is_re_exported_at_the_top():
    import baselines
    import baselines.axxb

    assert baselines.calibrate_hand_eye is baselines.axxb.calibrate_hand_eye
    assert baselines.HandEyeResult is baselines.axxb.HandEyeResult


def test_degenerate_motion_passes_through_with_its_message():
    roll_only = synthetic_rcm_scene(12, seed=0, range_deg=0.0, roll_deg=30.0, insertion_m=0.0)
    with pytest.raises(DegenerateMotionError, match="one rotation axis"):
        get_method("park").solve(roll_only.recording())

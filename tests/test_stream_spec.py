"""StreamSpec: what a live session is opened with, checked once when it is built; open_session's argument."""

import dataclasses
import math

import numpy as np
import pytest
from synthetic import synthetic_recording

from handeye_opt import get_method
from handeye_opt.errors import HandEyeError, ValidationError
from handeye_opt.methods.base import StreamSpec


@pytest.fixture(scope="module")
def rec():
    return synthetic_recording(40, seed=1)


@pytest.fixture(scope="module")
def spec(rec):
    return StreamSpec.from_recording(rec)


def test_from_recording_is_normalised(rec, spec):
    assert spec.keypoint_names == ("psm1_tip", "psm2_tip") and spec.keypoint_psms == ("psm1", "psm2")
    assert spec.psms == ("psm1", "psm2") and spec.image_size is None
    assert isinstance(spec.rate_hz, float) and spec.rate_hz == pytest.approx(30.0)
    assert spec.keypoint_offsets.dtype == np.float64 and spec.keypoint_offsets.shape == (2, 3)
    assert spec.scope_axis_ecm.dtype == np.float64 and spec.scope_axis_ecm.shape == (3,)
    assert not spec.keypoint_offsets.flags.writeable and not spec.scope_axis_ecm.flags.writeable
    images = np.zeros((rec.n_frames, 36, 64), np.uint8)
    with_images = StreamSpec.from_recording(dataclasses.replace(rec, images=images))
    assert with_images.image_size == (64, 36) and all(type(v) is int for v in with_images.image_size)


def test_a_hand_built_spec_takes_lists_and_stores_tuples_and_float64_arrays(rec, spec):
    by_hand = StreamSpec(
        camera=rec.camera,
        keypoint_names=["psm1_tip", "psm2_tip"],
        keypoint_psms=["psm1", "psm2"],
        keypoint_offsets=[[0, 0, 0.0102], [0, 0, 0.0102]],
        psms=["psm1", "psm2"],
        scope_axis_ecm=[0, 0, 1],
        image_size=[np.int64(640), 360],
        rate_hz=np.float32(30),
    )
    assert by_hand.keypoint_names == spec.keypoint_names and by_hand.psms == spec.psms
    assert by_hand.keypoint_psms == spec.keypoint_psms and by_hand.image_size == (640, 360)
    assert type(by_hand.rate_hz) is float and by_hand.keypoint_offsets.dtype == np.float64
    np.testing.assert_array_equal(by_hand.keypoint_offsets, spec.keypoint_offsets)
    np.testing.assert_array_equal(by_hand.scope_axis_ecm, [0.0, 0.0, 1.0])


BAD_SPECS = [
    ({"camera": None}, r"camera: NoneType, expected a handeye_opt\.Camera"),
    ({"camera": np.eye(3)}, r"camera: ndarray, expected a handeye_opt\.Camera"),
    ({"keypoint_names": ()}, r"keypoint_names: empty; .*at least one keypoint"),
    ({"keypoint_names": "psm1_tip"}, r"keypoint_names: a string .*a sequence of names"),
    ({"keypoint_names": ("psm1_tip", "psm1_tip")}, r"keypoint_names: 'psm1_tip' appears twice"),
    ({"keypoint_names": ("psm1_tip", 2)}, r"keypoint_names: 2 \(int\) is not a string"),
    ({"keypoint_names": ("a", "b", "c")}, r"keypoint_psms: 2 PSMs for 3 keypoint_names"),
    ({"keypoint_psms": ("psm1", "psm9")}, r"keypoint_psms: 'psm9' \(of psm2_tip\) is not among psms psm1, psm2"),
    ({"psms": ()}, r"keypoint_psms: 'psm1' \(of psm1_tip\) is not among psms none"),
    ({"psms": ("psm1", "psm2", "psm1")}, r"psms: 'psm1' appears twice"),
    ({"keypoint_offsets": np.zeros(3)}, r"keypoint_offsets: shape \(3,\), expected \(2, 3\)"),
    ({"keypoint_offsets": np.full((2, 3), np.nan)}, r"keypoint_offsets: .*not finite"),
    ({"keypoint_offsets": "zero"}, r"keypoint_offsets: not numeric"),
    ({"keypoint_offsets": np.full((2, 3), 10.2)}, r"keypoint_offsets/psm1_tip: .*millimetres.*divide by 1000"),
    ({"scope_axis_ecm": np.zeros(3)}, r"scope_axis_ecm: \[0\.0, 0\.0, 0\.0\], expected a unit vector \(3,\)"),
    ({"scope_axis_ecm": np.full(3, np.nan)}, r"scope_axis_ecm: \[nan, nan, nan\], expected a unit vector"),
    ({"scope_axis_ecm": np.array([0, 0, 2.0])}, r"scope_axis_ecm: \[0\.0, 0\.0, 2\.0\], .*divide it by its norm"),
    ({"scope_axis_ecm": np.array([0, 1.0])}, r"scope_axis_ecm: \[0\.0, 1\.0\], expected a unit vector \(3,\)"),
    ({"image_size": (640,)}, r"image_size: \(640,\), expected \(width, height\)"),
    ({"image_size": (640, 0)}, r"image_size: \(640, 0\), expected \(width, height\) in whole pixels > 0"),
    ({"image_size": (640.5, 360)}, r"image_size: \(640\.5, 360\), expected \(width, height\)"),
    ({"rate_hz": 0.0}, r"rate_hz: 0\.0, expected a finite frame rate > 0 .*or None"),
    ({"rate_hz": -30.0}, r"rate_hz: -30\.0, expected a finite frame rate > 0"),
    ({"rate_hz": math.nan}, r"rate_hz: nan, expected a finite frame rate > 0"),
    ({"rate_hz": math.inf}, r"rate_hz: inf, expected a finite frame rate > 0"),
    ({"rate_hz": "30"}, r"rate_hz: '30' \(str\), expected a number"),
    ({"rate_hz": True}, r"rate_hz: True \(bool\), expected a number"),
]


@pytest.mark.parametrize(("changes", "message"), BAD_SPECS, ids=[m[:40] for _, m in BAD_SPECS])
def test_a_malformed_spec_is_refused_naming_the_field(spec, changes, message):
    with pytest.raises(ValidationError, match=message):
        dataclasses.replace(spec, **changes)


def test_a_recording_given_for_a_spec_says_to_build_one_from_it(rec):
    with pytest.raises(ValidationError, match=r"expected a StreamSpec, got Recording; .*StreamSpec\.from_recording"):
        get_method("gtsam-window").open_session(rec)
    with pytest.raises(ValidationError, match=r"expected a StreamSpec, got NoneType"):
        get_method("gtsam-window").open_session(None)


@pytest.mark.parametrize("name", ["gtsam-batch", "pnp"])
def test_open_session_on_a_batch_method_says_it_is_not_online(spec, name):
    with pytest.raises(HandEyeError, match=rf"method {name} is not an online method.*solve\(recording\)"):
        get_method(name).open_session(spec)


def test_a_valid_hand_built_spec_opens_a_session_that_runs(rec, spec):
    session = get_method("gtsam-window").open_session(dataclasses.replace(spec, rate_hz=None), window=10)
    outputs = [session.update(frame) for frame in rec.frames()]
    assert all(np.isfinite(out.T_cam_ecm).all() for out in outputs)


def test_a_live_frame_built_from_the_spec_is_the_recordings_frame():
    # a live loop has poses and detections, not points_ecm: the spec computes them as T_ecm_psm @ offset
    recording = synthetic_recording(40, seed=3)
    spec = StreamSpec.from_recording(recording)
    session = get_method("gtsam-window").open_session(spec)
    replay = get_method("gtsam-window").open_session(spec)
    for frame in recording.frames():
        live = spec.frame(frame.index, frame.time, frame.T_ecm_psm, frame.pixels, frame.confidence)
        np.testing.assert_allclose(live.points_ecm, frame.points_ecm, atol=1e-12)
        np.testing.assert_array_equal(session.update(live).T_cam_ecm, replay.update(frame).T_cam_ecm)
    psm = spec.psms[0]
    with pytest.raises(ValidationError, match=rf"frame 3: no T_ecm_psm for '{psm}'; give every PSM"):
        spec.frame(3, 0.1, {}, frame.pixels, frame.confidence)
    with pytest.raises(ValidationError, match=rf"frame 3: T_ecm_psm\['{psm}'\] shape \(3, 4\), expected a \(4, 4\)"):
        spec.frame(3, 0.1, {p: np.eye(4)[:3] for p in spec.psms}, frame.pixels, frame.confidence)


def test_a_live_pose_that_is_not_rigid_is_refused_and_a_missed_one_passes():
    # a transposed pose (row- against column-major) or a scaled rotation once went through unchecked: the
    # window never started and gave the nominal rig on every frame, without a word
    recording = synthetic_recording(40, seed=3)
    spec, frame = StreamSpec.from_recording(recording), recording.frame(5)
    psm = spec.psms[0]

    def live(T_first: np.ndarray):
        return spec.frame(5, frame.time, {**frame.T_ecm_psm, psm: T_first}, frame.pixels, frame.confidence)

    T = frame.T_ecm_psm[psm]
    with pytest.raises(ValidationError, match=rf"frame 5: T_ecm_psm\['{psm}'\]: bottom row is not \[0, 0, 0, 1\]"):
        live(T.T)
    scaled = T.copy()
    scaled[:3, :3] *= 1.001
    with pytest.raises(ValidationError, match=r"rotation is not orthonormal .* det = 1.003.*project_to_so3"):
        live(scaled)
    mirrored = T @ np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(ValidationError, match=r"det = -1[, ]"):
        live(mirrored)
    assert np.isnan(live(np.full((4, 4), np.nan)).points_ecm[list(spec.keypoint_psms).index(psm)]).all()
    with pytest.raises(ValidationError, match=r"T_ecm_psm is list, expected a mapping \{psm: \(4, 4\) pose"):
        spec.frame(5, frame.time, list(frame.T_ecm_psm.values()), frame.pixels, frame.confidence)

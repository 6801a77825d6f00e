"""QA of ``import video`` and ``import dlc``: the camera, frame numbering, frame rate and options they must not
lose or accept silently."""

from __future__ import annotations

import argparse

import cv2
import numpy as np
import pytest

from handeye_opt.camera import Camera
from handeye_opt.errors import ParameterError, RecordingFormatError, ValidationError
from handeye_opt.geometry import make_transform
from handeye_opt.importers.cli import register
from handeye_opt.importers.dlc import add_dlc_tracks, parse_pairs, read_dlc
from handeye_opt.importers.video import add_video, read_video, recording_from_video
from handeye_opt.recording import Keypoint, Recording, Truth
from handeye_opt.recording_io import load_recording, save_recording

N = 12
CAMERA = Camera(np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]]), np.zeros(5), (64, 48))
TIPS = np.column_stack([10.0 + np.arange(N), np.full(N, 20.0)])  # frame k's tip at (10 + k, 20) px


def recording(n: int = N) -> Recording:
    """``n`` frames at 30 Hz, the 64x48 camera, a tip keypoint and its truth pixels."""
    T = np.repeat(make_transform(np.eye(3), [0.0, 0.0, 0.1])[None], n, axis=0)
    tips = TIPS[:n]
    return Recording(
        time=np.arange(n) / 30.0,
        camera=CAMERA,
        T_ecm_psm={"psm1": T},
        keypoints={"psm1_tip": Keypoint(tips, np.ones(n), "psm1", np.zeros(3))},
        truth=Truth(None, {"psm1": T}, {"psm1_tip": tips}),
        name="rec",
    )


def write_video(path, fps: float = 30, size=(64, 48), frames: int = N):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    for k in range(frames):
        writer.write(np.full((size[1], size[0], 3), 10 * k, np.uint8))
    writer.release()
    return path


def write_dlc(path, frames=range(N)):
    """A DeepLabCut CSV of body part ``tip``: the row of video frame f holds (40 + f, 30) px."""
    lines = ["scorer,S,S,S", "bodyparts,tip,tip,tip", "coords,x,y,likelihood"]
    lines += [f"{f},{40 + f},30,0.9" for f in frames]
    path.write_text("\n".join(lines) + "\n")
    return path


def cli(argv):
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.run(args)


# --------------------------------------------------------------------------- video


def test_a_video_added_at_a_working_size_keeps_the_camera_and_the_pixels(tmp_path):
    """Shrinking the camera alone left the keypoints (and truth) at the old scale: pnp was 44 deg off."""
    rec = recording()
    out, report = add_video(rec, read_video(write_video(tmp_path / "v.avi"), size=(32, 24)))
    assert out.camera == CAMERA and out.images.shape == (N, 24, 32)
    np.testing.assert_array_equal(out.keypoints["psm1_tip"].pixels, TIPS)
    np.testing.assert_array_equal(out.truth.keypoints["psm1_tip"], TIPS)
    assert "working size of 32x24; the camera and the pixels stay at 64x48" in report.line()


def test_a_full_size_video_into_a_smaller_camera_names_the_size_to_decode_at(tmp_path):
    small = Recording(time=np.arange(N) / 30.0, camera=CAMERA.resized((32, 24)), name="small")
    path = write_video(tmp_path / "v.avi")
    with pytest.raises(ValidationError, match=r"frames are 64x48 .* calibrated at 32x24; .*\(--size 32x24\)"):
        add_video(small, read_video(path))
    assert add_video(small, read_video(path, size=(32, 24)))[0].camera == small.camera
    save_recording(small, tmp_path / "small.h5")
    with pytest.raises(ValidationError, match=r"--size 32x24"):
        cli(["import", "video", str(path), "--into", str(tmp_path / "small.h5"), "-o", str(tmp_path / "o.h5")])


def test_a_size_of_another_aspect_ratio_is_refused(tmp_path):
    with pytest.raises(ParameterError, match=r"32x32 changes the aspect ratio of the 64x48 video; .* e.g. 32x24"):
        read_video(write_video(tmp_path / "v.avi"), size=(32, 32))


def test_a_video_at_another_frame_rate_than_the_recording_is_refused(tmp_path):
    """A 60 fps video paired frame by frame with 30 Hz kinematics covers half their time."""
    path = write_video(tmp_path / "v60.avi", fps=60)
    with pytest.raises(ValidationError, match=r"the video is 60 fps but recording 'rec' has frames at 30 Hz.*--fps 30"):
        add_video(recording(), read_video(path))
    out, report = add_video(recording(), read_video(path, fps=30))  # the container's rate declared wrong
    assert out.meta["video"]["fps"] == 30 and "30 fps (the recording's 30 Hz)" in report.line()
    with pytest.raises(ParameterError, match=r"fps \(--fps\) 0.0: expected a positive number"):
        read_video(path, fps=0.0)


def test_a_video_into_a_recording_that_lacks_frames_is_refused(tmp_path):
    # a bag's kinematics gap dropped frames 5-9; --truncate then put video frame 5 on the frame at 0.33 s
    import dataclasses

    path = write_video(tmp_path / "v.avi")
    whole = recording()
    gapped = dataclasses.replace(whole, time=whole.time + np.where(np.arange(N) >= 5, 5 / 30, 0.0))
    with pytest.raises(ValidationError, match=r"steps 0.2 s after frame 4 \(median 0.03333 s\): it lacks frames"):
        add_video(gapped, read_video(path), truncate=True)
    jitter = 1 / 30 * np.r_[0, np.cumsum(1 + 0.3 * np.cos(np.arange(N - 1)))]  # stamps 30 % apart: no gap
    assert add_video(dataclasses.replace(whole, time=jitter), read_video(path))[0].n_frames == N


def test_images_the_recording_has_are_replaced_only_when_asked(tmp_path):
    path = write_video(tmp_path / "v.avi")
    with_images, _ = add_video(recording(), read_video(path))
    with pytest.raises(ValidationError, match=r"already has images \(12 frames, 64x48\); pass replace \(--replace\)"):
        add_video(with_images, read_video(path, size=(32, 24)))
    assert add_video(with_images, read_video(path, size=(32, 24)), replace=True)[0].images.shape == (N, 24, 32)
    save_recording(with_images, tmp_path / "rec.h5")
    into = ["import", "video", str(path), "--into", str(tmp_path / "rec.h5")]
    with pytest.raises(ValidationError, match="--replace"):
        cli(into)
    assert cli([*into, "--replace", "--size", "32x24"]) == 0
    assert load_recording(tmp_path / "rec.h5").images.shape == (N, 24, 32)


# --------------------------------------------------------------------------- video frames into DeepLabCut rows


def test_dlc_rows_go_to_the_video_frames_a_video_start_placed_the_recording_on(tmp_path):
    """After ``import video --start 4``, recording frame k is video frame k + 4, and so DLC row k + 4."""
    rec, _ = add_video(recording(), read_video(write_video(tmp_path / "v.avi"), start=4))
    assert rec.meta["video"] == {
        "source": str(tmp_path / "v.avi"),
        "fps": 30.0,
        "first_frame": 4,
        "step": 1,
        "n_frames": 8,
    }
    tracks = read_dlc(write_dlc(tmp_path / "d.csv"))
    with pytest.raises(ValidationError, match=r"as recording frames -4..7\) .*video frames 4::1\).*--frame-offset"):
        add_dlc_tracks(rec, tracks, {"tip": "psm1_tip"}, replace=True)
    out, report = add_dlc_tracks(rec, tracks, {"tip": "psm1_tip"}, truncate=True, replace=True)
    np.testing.assert_array_equal(out.keypoints["psm1_tip"].pixels[:, 0], 40 + np.arange(4, N))
    assert report.dropped["file frames outside the recording"] == 4


def test_dlc_rows_between_the_frames_of_a_video_step_are_dropped(tmp_path):
    rec, _ = add_video(recording(), read_video(write_video(tmp_path / "v.avi"), start=2, step=3))
    out, report = add_dlc_tracks(rec, read_dlc(write_dlc(tmp_path / "d.csv")), {"tip": "psm1_tip"}, replace=True)
    np.testing.assert_array_equal(out.keypoints["psm1_tip"].pixels[:, 0], [42, 45, 48, 51])
    assert report.dropped == {"file frames between the recording's video frames (2::3)": 8}
    with pytest.raises(ValidationError, match=r"has 3 frames but its video .* was placed on 4 .*cut since"):
        add_dlc_tracks(rec[1:], read_dlc(tmp_path / "d.csv"), {"tip": "psm1_tip"}, replace=True)


def test_dlc_rows_go_to_the_video_frames_of_a_recording_made_from_part_of_a_video(tmp_path):
    """``import video --start 2 --step 3 -o REC``: recording frames 0..3 are video frames 2, 5, 8, 11."""
    rec, _ = recording_from_video(read_video(write_video(tmp_path / "v.avi"), start=2, step=3), CAMERA)
    rec = Recording(time=rec.time, camera=rec.camera, T_ecm_psm=recording(4).T_ecm_psm, meta=rec.meta)
    out, _ = add_dlc_tracks(rec, read_dlc(write_dlc(tmp_path / "d.csv")), {"tip": "psm1_tip"})
    np.testing.assert_array_equal(out.keypoints["psm1_tip"].pixels[:, 0], [42, 45, 48, 51])


def test_labelled_rows_from_two_videos_are_refused_naming_both(tmp_path):
    path = tmp_path / "CollectedData_me.csv"
    path.write_text(
        "scorer,,,me,me\nbodyparts,,,tip,tip\ncoords,,,x,y\n"
        "labeled-data,vidA,img001.png,1,2\nlabeled-data,vidB,img006.png,3,4\n"
    )
    with pytest.raises(
        RecordingFormatError, match=r"two videos, 'labeled-data/vidA' \(row 0\) and 'labeled-data/vidB'"
    ):
        read_dlc(path)


def test_labelled_rows_from_two_videos_in_an_h5_row_index_are_refused(tmp_path):
    pd = pytest.importorskip("pandas")
    pytest.importorskip("tables")
    columns = pd.MultiIndex.from_product([["me"], ["tip"], ["x", "y"]], names=["scorer", "bodyparts", "coords"])
    index = pd.MultiIndex.from_tuples([("labeled-data", "vidA", "img001.png"), ("labeled-data", "vidB", "img006.png")])
    pd.DataFrame([[1.0, 2.0], [3.0, 4.0]], index=index, columns=columns).to_hdf(
        tmp_path / "l.h5", key="df_with_missing"
    )
    with pytest.raises(RecordingFormatError, match=r"'labeled-data/vidA' \(row 0\) and 'labeled-data/vidB' \(row 1\)"):
        read_dlc(tmp_path / "l.h5")


def test_napari_deeplabcut_labels_are_read(tmp_path):
    """napari-deeplabcut saves ``CollectedData_*.h5`` with ``to_hdf(path, key="keypoints")``."""
    pd = pytest.importorskip("pandas")
    pytest.importorskip("tables")
    columns = pd.MultiIndex.from_product([["me"], ["tip"], ["x", "y"]], names=["scorer", "bodyparts", "coords"])
    index = pd.MultiIndex.from_tuples([("labeled-data", "vid", "img0003.png")])
    path = tmp_path / "CollectedData_me.h5"
    pd.DataFrame([[10.0, 20.0]], index=index, columns=columns).to_hdf(path, key="keypoints", mode="w")
    tracks = read_dlc(path)
    np.testing.assert_array_equal(tracks.frames, [3])
    np.testing.assert_array_equal(tracks.pixels["tip"], [[10.0, 20.0]])


# --------------------------------------------------------------------------- options


def test_an_option_key_given_twice_is_refused():
    with pytest.raises(ParameterError, match=r"--map tip1= is given twice \('psm1_tip' and 'psm2_tip'\)"):
        parse_pairs(["tip1=psm1_tip", "tip1=psm2_tip"], "--map")


def test_a_psm_or_offset_for_a_keypoint_not_mapped_is_refused(tmp_path):
    tracks = read_dlc(write_dlc(tmp_path / "d.csv"))
    rec = recording()
    with pytest.raises(ParameterError, match=r"--offset psm1_tp=: no body part is mapped to keypoint 'psm1_tp'"):
        add_dlc_tracks(rec, tracks, {"tip": "psm1_tip"}, offsets={"psm1_tp": [0, 0, 0.01]}, replace=True)
    with pytest.raises(ParameterError, match=r"--psm psm1_tp=: .*\(--map gives psm1_tip\)"):
        add_dlc_tracks(rec, tracks, {"tip": "psm1_tip"}, psm={"psm1_tp": "psm1"}, replace=True)


def test_cli_refuses_a_repeated_offset(tmp_path):
    save_recording(recording(), tmp_path / "rec.h5")
    argv = ["import", "dlc", str(write_dlc(tmp_path / "d.csv")), "--into", str(tmp_path / "rec.h5"), "--replace"]
    offsets = ["--offset", "psm1_tip=0,0,0.01", "--offset", "psm1_tip=0,0,0.02"]
    with pytest.raises(ParameterError, match="--offset psm1_tip= is given twice"):
        cli([*argv, "--map", "tip=psm1_tip", *offsets])

"""Exported estimates (dVRK JSON, ROS static YAML, OpenCV YAML, CSV) read back and compared exactly."""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
import pytest

from handeye_opt.camera import Camera, load_camera, save_opencv_yaml
from handeye_opt.errors import ParameterError, RecordingFormatError
from handeye_opt.estimate import Estimate, save_estimate
from handeye_opt.exporters import (
    export_estimate,
    read_csv,
    read_dvrk_json,
    read_opencv_yaml,
    read_ros_static_yaml,
    rotation_geodesic_median,
    static_transform,
)
from handeye_opt.exporters.cli import register
from handeye_opt.exporters.formats import write_ros_static_yaml
from handeye_opt.geometry import T_CAM_ISI, inverse, make_transform, rotation_error, so3_exp, translation_error
from handeye_opt.importers.poses import xyz_quat_from_transforms

RNG = np.random.default_rng(12)
N = 20
T_TRUE = make_transform(so3_exp([0.2, -0.1, 0.3]), [0.01, -0.02, 0.005])


def estimate(covariance: bool = True) -> Estimate:
    T = T_TRUE[None] @ np.stack(
        [
            make_transform(so3_exp(w), v)
            for w, v in zip(RNG.normal(scale=1e-3, size=(N, 3)), RNG.normal(scale=1e-4, size=(N, 3)), strict=True)
        ]
    )
    cov = np.stack([np.diag(RNG.uniform(1e-8, 1e-6, 6)) for _ in range(N)]) if covariance else None
    return Estimate(method="gtsam-window", T_cam_ecm=T, latency_s=np.full(N, 1e-3), online=True, covariance=cov)


def test_dvrk_json_isi_and_opencv(tmp_path):
    est = estimate()
    export_estimate(est, tmp_path / "reg.json", "dvrk-json")
    T, frame = read_dvrk_json(tmp_path / "reg.json")
    assert frame == "camera"
    np.testing.assert_array_equal(T, T_CAM_ISI @ est.T_cam_ecm[-1])  # json floats round-trip exactly
    # x and y of the camera flip between ISI (x left, y up) and OpenCV (x right, y down)
    np.testing.assert_array_equal(T[:2], -est.T_cam_ecm[-1][:2])
    export_estimate(est, tmp_path / "cv.json", "dvrk-json", convention="opencv", reference_frame="left_camera")
    T, frame = read_dvrk_json(tmp_path / "cv.json")
    np.testing.assert_array_equal(T, est.T_cam_ecm[-1])
    assert frame == "left_camera"
    doc = json.loads((tmp_path / "cv.json").read_text())
    assert set(doc) == {"base-frame"} and set(doc["base-frame"]) == {"reference-frame", "transform"}


def test_dvrk_json_composed_with_a_psm_base(tmp_path):
    """The PSM's base-frame in the camera: T_isi_ecm @ T_ecm_rcm, as the dVRK registration script writes it."""
    est = estimate()
    T_ecm_rcm = make_transform(so3_exp([0.0, 0.4, 0.1]), [0.1, -0.05, 0.02])
    export_estimate(est, tmp_path / "psm.json", "dvrk-json", T_ecm_base=T_ecm_rcm)
    np.testing.assert_array_equal(read_dvrk_json(tmp_path / "psm.json")[0], T_CAM_ISI @ est.T_cam_ecm[-1] @ T_ecm_rcm)
    with pytest.raises(ParameterError, match="only be composed into dvrk-json"):
        export_estimate(est, tmp_path / "x.csv", "csv", T_ecm_base=T_ecm_rcm)


def test_dvrk_fragment_as_the_registration_script_prints_it(tmp_path):
    T = T_TRUE.tolist()
    (tmp_path / "frag.json").write_text('"base-frame": ' + json.dumps({"reference-frame": "ECM", "transform": T}))
    np.testing.assert_array_equal(read_dvrk_json(tmp_path / "frag.json")[0], T_TRUE)


def test_dvrk_json_rounded_to_printed_decimals_is_re_orthonormalised(tmp_path):
    """A registration typed or printed with 5 decimals is off SO(3) by ~1e-5: read, projected, not refused."""
    rounded = np.round(T_TRUE, 5)
    (tmp_path / "r5.json").write_text(
        json.dumps({"base-frame": {"reference-frame": "ECM", "transform": rounded.tolist()}})
    )
    T, _ = read_dvrk_json(tmp_path / "r5.json")
    np.testing.assert_allclose(T.T[:3, :3] @ T[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(T, T_TRUE, atol=2e-5)
    assert np.abs(rounded[:3, :3].T @ rounded[:3, :3] - np.eye(3)).max() > 1e-6  # the old tolerance refused it
    rounded[:3, :3] *= 1.01
    (tmp_path / "bad.json").write_text(json.dumps({"base-frame": {"transform": rounded.tolist()}}))
    with pytest.raises(RecordingFormatError, match=r"base-frame/transform: rotation is not orthonormal"):
        read_dvrk_json(tmp_path / "bad.json")


def test_ros_static_yaml(tmp_path):
    est = estimate()
    export_estimate(est, tmp_path / "tf.yaml", "ros-yaml", parent_frame="ECM", child_frame="cam_opt")
    T, parent, child = read_ros_static_yaml(tmp_path / "tf.yaml")
    assert (parent, child) == ("ECM", "cam_opt")
    # the file holds the camera in the ECM: T_ecm_cam; exact in the quaternion, 1e-15 after conversion
    xyz, q = xyz_quat_from_transforms(inverse(est.T_cam_ecm[-1])[None])
    text = (tmp_path / "tf.yaml").read_text()
    assert f"--qw {float(q[0, 3])!r}" in text and "static_transform_publisher" in text
    import yaml

    doc = yaml.safe_load(text)
    assert [doc["transform"]["rotation"][k] for k in "xyzw"] == q[0].tolist()  # exact
    assert [doc["transform"]["translation"][k] for k in "xyz"] == xyz[0].tolist()
    assert rotation_error(T, inverse(est.T_cam_ecm[-1])) < 1e-14
    assert translation_error(T, inverse(est.T_cam_ecm[-1])) < 1e-15


def test_opencv_yaml(tmp_path):
    est = estimate()
    export_estimate(est, tmp_path / "he.yaml", "opencv-yaml", statistic="median")
    np.testing.assert_array_equal(read_opencv_yaml(tmp_path / "he.yaml"), static_transform(est.T_cam_ecm, "median"))
    import cv2

    fs = cv2.FileStorage(str(tmp_path / "he.yaml"), cv2.FILE_STORAGE_READ)
    assert fs.getNode("camera_convention").string() == "opencv"
    np.testing.assert_array_equal(fs.getNode("t_cam_ecm").mat()[:, 0], static_transform(est.T_cam_ecm, "median")[:3, 3])
    fs.release()


@pytest.mark.parametrize("covariance", [True, False])
def test_csv_per_frame(tmp_path, covariance):
    est = estimate(covariance)
    time = 10.0 + np.arange(N) / 30.0
    export_estimate(est, tmp_path / "e.csv", "csv", time=time)
    frames, t, T, var = read_csv(tmp_path / "e.csv")
    np.testing.assert_array_equal(frames, np.arange(N))
    np.testing.assert_array_equal(t, time)
    xyz, q = xyz_quat_from_transforms(est.T_cam_ecm)
    np.testing.assert_array_equal(T[:, :3, 3], xyz)  # repr text is exact
    assert rotation_error(T, est.T_cam_ecm).max() < 1e-14
    if covariance:
        np.testing.assert_array_equal(var, np.diagonal(est.covariance, axis1=1, axis2=2))
    else:
        assert var is None
    export_estimate(est, tmp_path / "notime.csv", "csv")
    assert np.isnan(read_csv(tmp_path / "notime.csv")[1]).all()


@pytest.mark.parametrize("covariance", [True, False])
def test_csv_carries_the_arm_correction(tmp_path, covariance):
    base = estimate(covariance)
    shifts = {"psm1": RNG.normal(scale=2e-3, size=(N, 3)), "psm2": RNG.normal(scale=2e-3, size=(N, 3))}
    predicted = base.T_cam_ecm.copy()
    predicted[0] = np.nan
    est = dataclasses.replace(base, T_cam_ecm_predicted=predicted, psm_correction_m=shifts)
    # the estimate series (with the covariance diagonal when there is one), and the prediction (no covariance)
    export_estimate(est, tmp_path / "e.csv", "csv")
    _, _, _, var, back = read_csv(tmp_path / "e.csv", with_psm_correction=True)
    assert (var is None) == (not covariance)
    for psm in shifts:
        np.testing.assert_array_equal(back[psm], shifts[psm])  # repr text is exact
    export_estimate(est, tmp_path / "c.csv", "csv", which="predicted")
    text = (tmp_path / "c.csv").read_text()
    assert "psm1_bx,psm1_by,psm1_bz,psm2_bx,psm2_by,psm2_bz\n" in text and "ECM frame" in text
    frames, _, T, var, back = read_csv(tmp_path / "c.csv", with_psm_correction=True)
    np.testing.assert_array_equal(frames, np.arange(1, N))  # the frames the series has, shifts with them
    assert set(back) == {"psm1", "psm2"} and var is None
    for psm in shifts:
        np.testing.assert_array_equal(back[psm], shifts[psm][1:])
    assert len(read_csv(tmp_path / "c.csv")) == 4  # the plain reading is as it was
    export_estimate(base, tmp_path / "plain.csv", "csv")
    assert read_csv(tmp_path / "plain.csv", with_psm_correction=True)[4] is None
    header = text.splitlines()[2]
    (tmp_path / "bad.csv").write_text(text.replace(header, header.replace("psm2_bz", "psm2_b_z")))
    with pytest.raises(RecordingFormatError, match="bad.csv, line 3: header .* shift PSM_bx"):
        read_csv(tmp_path / "bad.csv")


def test_predicted_series_skips_undefined_frames(tmp_path):
    base = estimate()
    predicted = base.T_cam_ecm.copy()
    predicted[0] = np.nan  # no prediction for the first frame
    est = Estimate(
        method="m",
        T_cam_ecm=base.T_cam_ecm,
        latency_s=base.latency_s,
        online=True,
        T_cam_ecm_predicted=predicted,
        covariance=base.covariance,
    )
    export_estimate(est, tmp_path / "p.csv", "csv", which="predicted", time=np.arange(N) * 0.1)
    frames, t, T, var = read_csv(tmp_path / "p.csv")
    np.testing.assert_array_equal(frames, np.arange(1, N))
    np.testing.assert_array_equal(t, np.arange(1, N) * 0.1)
    assert var is None and rotation_error(T, predicted[1:]).max() < 1e-14
    export_estimate(est, tmp_path / "p.yaml", "opencv-yaml", which="predicted", statistic="mean")
    np.testing.assert_array_equal(read_opencv_yaml(tmp_path / "p.yaml"), static_transform(predicted[1:], "mean"))
    with pytest.raises(ParameterError, match="no smoothed series"):
        export_estimate(est, tmp_path / "s.csv", "csv", which="smoothed")


def test_static_statistics_leave_out_the_starting_guess_before_an_online_method_started(tmp_path):
    # gtsam-window outputs the nominal rig until it starts (diagnostics' init_frame): a median over every
    # frame was pulled to it (a translation component exactly 0); from the start on it is the estimate's
    base = estimate()
    T = base.T_cam_ecm.copy()
    T[:8] = make_transform(np.eye(3), [0.0, 0.0, 0.0])  # the starting guess
    est = dataclasses.replace(base, T_cam_ecm=T, diagnostics={"init_frame": 8})
    assert est.start_frame == 8 and dataclasses.replace(est, online=False).start_frame == 0
    for statistic in ("median", "mean"):
        export_estimate(est, tmp_path / f"{statistic}.yaml", "opencv-yaml", statistic=statistic)
        expected = static_transform(T[8:], statistic)
        np.testing.assert_allclose(read_opencv_yaml(tmp_path / f"{statistic}.yaml"), expected, atol=1e-15)
    assert translation_error(static_transform(T, "mean"), static_transform(T[8:], "mean")) > 5e-3  # the defect here
    export_estimate(est, tmp_path / "all.csv", "csv")
    np.testing.assert_array_equal(read_csv(tmp_path / "all.csv")[0], np.arange(N))  # the CSV keeps every row


def test_ros_yaml_refuses_frame_ids_tf2_would_not_take(tmp_path):
    T = estimate().T_cam_ecm[0]
    for parent, child, message in (
        ("", "camera_optical", "parent frame ''"),
        ("ECM", " camera", "child frame ' camera'"),
        ("/ECM", "camera", "leading '/'"),
        ("ECM", "ECM", "both 'ECM'"),
    ):
        with pytest.raises(ParameterError, match=message):
            write_ros_static_yaml(T, tmp_path / "t.yaml", parent_frame=parent, child_frame=child)
    assert not (tmp_path / "t.yaml").exists()


def test_statistics():
    est = estimate()
    assert np.array_equal(static_transform(est.T_cam_ecm, "last"), est.T_cam_ecm[-1])
    # the frames scatter 1 mrad about T_TRUE: mean and median are within 3 sigma / sqrt(N) ~ 0.7 mrad
    for stat in ("mean", "median"):
        T = static_transform(est.T_cam_ecm, stat)
        assert rotation_error(T, T_TRUE) < 3e-3 / np.sqrt(N) * 1.5
        assert translation_error(T, T_TRUE) < 3e-4 / np.sqrt(N) * 1.5 * np.sqrt(3)
    # an outlier frame moves the mean but hardly the median
    T = est.T_cam_ecm.copy()
    T[:3] = make_transform(so3_exp([0.0, 0.0, 1.0]), [0.1, 0, 0]) @ T[:3]
    assert (
        rotation_error(static_transform(T, "median"), T_TRUE) < rotation_error(static_transform(T, "mean"), T_TRUE) / 5
    )
    with pytest.raises(ParameterError, match="statistic 'mode'"):
        static_transform(est.T_cam_ecm, "mode")


def test_geodesic_median_of_symmetric_set_is_centre():
    centre = so3_exp([0.3, 0.2, -0.1])
    R = np.stack([centre @ so3_exp(s * axis) for axis in np.eye(3) for s in (0.2, -0.2)])
    assert (
        rotation_error(make_transform(rotation_geodesic_median(R), np.zeros(3)), make_transform(centre, np.zeros(3)))
        < 1e-10
    )


def test_unknown_format_and_bad_files(tmp_path):
    with pytest.raises(ParameterError, match="export format 'xml'"):
        export_estimate(estimate(), tmp_path / "x", "xml")
    (tmp_path / "bad.json").write_text('{"base-frame": {"transform": [[1, 0], [0, 1]]}}')
    with pytest.raises(RecordingFormatError, match=r"bad.json: base-frame/transform has shape \(2, 2\)"):
        read_dvrk_json(tmp_path / "bad.json")
    (tmp_path / "bad.yaml").write_text("header: {frame_id: ECM}\nchild_frame_id: c\ntransform: {translation: {x: 0}}\n")
    with pytest.raises(RecordingFormatError, match="bad.yaml: expected header/frame_id"):
        read_ros_static_yaml(tmp_path / "bad.yaml")
    (tmp_path / "bad.csv").write_text("frame,time,x\n0,,1\n")
    with pytest.raises(RecordingFormatError, match="bad.csv, line 1: header"):
        read_csv(tmp_path / "bad.csv")


def test_cli_export(tmp_path, capsys):
    est = estimate()
    save_estimate(est, tmp_path / "est.h5")
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(
        [
            "export",
            str(tmp_path / "est.h5"),
            "--format",
            "dvrk-json",
            "-o",
            str(tmp_path / "o.json"),
            "--statistic",
            "mean",
        ]
    )
    assert args.run(args) == 0
    np.testing.assert_array_equal(
        read_dvrk_json(tmp_path / "o.json")[0], T_CAM_ISI @ static_transform(est.T_cam_ecm, "mean")
    )
    out = capsys.readouterr().out
    assert f"mean of {N} frames, method" in out and "corrects the arms" not in out
    started = dataclasses.replace(est, diagnostics={"init_frame": 5})
    save_estimate(started, tmp_path / "started.h5")
    args = parser.parse_args(["export", str(tmp_path / "started.h5"), "-f", "opencv-yaml", "--statistic", "median",
                              "-o", str(tmp_path / "s.yaml")])  # fmt: skip
    assert args.run(args) == 0
    assert f"median of {N - 5} frames, from frame 5, where the method started" in capsys.readouterr().out
    shifts = np.zeros((est.n_frames, 3))
    shifts[-1] = [0.001, -0.0025, 0.0]
    corrected = Estimate(est.method, est.T_cam_ecm, est.latency_s, psm_correction_m={"psm1": shifts})
    save_estimate(corrected, tmp_path / "corrected.h5")
    args = parser.parse_args(["export", str(tmp_path / "corrected.h5"), "-f", "csv", "-o", str(tmp_path / "c.csv")])
    assert args.run(args) == 0
    assert "the CSV also holds the arms' kinematic shifts" in capsys.readouterr().out
    args = parser.parse_args(["export", str(tmp_path / "corrected.h5"), "-f", "ros-yaml", "-o", str(tmp_path / "c.y")])
    assert args.run(args) == 0
    out = capsys.readouterr().out
    assert "corrects the arms' kinematics (last frame, ECM frame: psm1 [1.00, -2.50, 0.00] mm); a ros-yaml" in out


def test_a_question_mark_in_the_path_names_the_file_written_and_read(tmp_path):
    # OpenCV took everything after '?' as options: run?2/calib.yaml was written to run (overwriting it)
    (tmp_path / "run").write_text("precious")
    (tmp_path / "run?2").mkdir()
    path = tmp_path / "run?2" / "calib.yaml"
    est = estimate()
    export_estimate(est, path, "opencv-yaml")
    assert (tmp_path / "run").read_text() == "precious"
    np.testing.assert_array_equal(read_opencv_yaml(path), est.T_cam_ecm[-1])
    camera = Camera(np.array([[1000.0, 0, 640], [0, 1000, 360], [0, 0, 1]]), np.zeros(5), (1280, 720))
    save_opencv_yaml(camera, tmp_path / "cam?.yaml")
    assert load_camera(tmp_path / "cam?.yaml") == camera
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cam?.yaml", "run", "run?2"]


def test_csv_quaternions_keep_their_side_from_row_to_row(tmp_path):
    # a hand-eye near a half turn has w ~ 0: w >= 0 on every row flipped q to -q for a 0.2 deg change
    half_turn = make_transform(so3_exp([0.0, 0.0, np.pi - 0.002]), [0.0, 0.0, 0.01])
    T = half_turn[None] @ np.stack([make_transform(so3_exp([0.0, 0.0, a]), [0, 0, 0]) for a in (0, 0.004, -0.004)])
    est = Estimate(method="pnp", T_cam_ecm=T, latency_s=np.zeros(3), online=False)
    export_estimate(est, tmp_path / "q.csv", "csv")
    rows = [line.split(",") for line in (tmp_path / "q.csv").read_text().splitlines() if line[0].isdigit()]
    q = np.array([[float(v) for v in row[5:9]] for row in rows])
    assert q[0, 3] >= 0 and (np.einsum("ij,ij->i", q[1:], q[:-1]) > 0).all()
    assert max(rotation_error(a, b) for a, b in zip(read_csv(tmp_path / "q.csv")[2], T, strict=True)) < 1e-12


def test_ros_yaml_names_the_isi_frame_camera_and_quotes_the_command_lines(tmp_path):
    write_ros_static_yaml(T_TRUE, tmp_path / "isi.yaml", convention="isi")
    assert read_ros_static_yaml(tmp_path / "isi.yaml")[2] == "camera"  # not an *_optical (OpenCV) frame
    write_ros_static_yaml(T_TRUE, tmp_path / "cam.yaml", child_frame="my cam")
    ros2, ros1 = (tmp_path / "cam.yaml").read_text().splitlines()[1:3]
    assert ros2.endswith("--frame-id ECM --child-frame-id 'my cam'") and ros1.endswith(" ECM 'my cam'")
    assert ros1.startswith("# rosrun tf2_ros static_transform_publisher ")


@pytest.mark.parametrize(
    "fmt, option, message",
    [
        ("dvrk-json", ["--parent-frame", "foo"], "--parent-frame is for ros-yaml only, not dvrk-json"),
        ("csv", ["--statistic", "mean"], "--statistic is for dvrk-json, ros-yaml, opencv-yaml only, not csv"),
        ("opencv-yaml", ["--recording", "r.h5"], "--recording is for csv only, not opencv-yaml"),
        ("ros-yaml", ["--reference-frame", "camera"], "--reference-frame is for dvrk-json only, not ros-yaml"),
    ],
)
def test_cli_export_refuses_options_its_format_would_ignore(tmp_path, fmt, option, message):
    save_estimate(estimate(), tmp_path / "est.h5")
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["export", str(tmp_path / "est.h5"), "-f", fmt, "-o", str(tmp_path / "o"), *option])
    with pytest.raises(ParameterError, match=message):
        args.run(args)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["est.h5"]


def test_cli_export_passes_an_empty_frame_id_on_to_be_refused(tmp_path):
    # `--parent-frame ""` was replaced by the default ECM (an `or` on the option) and written silently
    save_estimate(estimate(), tmp_path / "est.h5")
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(
        ["export", str(tmp_path / "est.h5"), "-f", "ros-yaml", "--parent-frame", "", "-o", str(tmp_path / "o.yaml")]
    )
    with pytest.raises(ParameterError, match="ros-yaml parent frame ''"):
        args.run(args)

"""JIGSAWS kinematics (rotation layout from velocities), video decoding, calibration files, the import CLI."""

from __future__ import annotations

import argparse

import cv2
import numpy as np
import pytest

from handeye_opt.camera import Camera, load_camera, save_opencv_yaml, save_ros_yaml
from handeye_opt.errors import ParameterError, RecordingFormatError, ValidationError
from handeye_opt.geometry import make_transform, rotation_error, so3_exp, so3_log, translation_error
from handeye_opt.importers.cameras import load_calibration, load_stereo_ini
from handeye_opt.importers.cli import register
from handeye_opt.importers.jigsaws import jigsaws_recording, read_jigsaws_kinematics
from handeye_opt.importers.video import add_video, read_video, recording_from_video
from handeye_opt.recording_io import load_recording, save_recording

CAMERA = Camera(
    np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]]), np.array([-0.1, 0.01, 0, 0, 0]), (640, 480)
)
N = 90


def tool(t, phase):
    rotvec = np.stack([0.4 * np.sin(1.5 * t + phase), 0.3 * np.cos(t), 0.5 * t + phase], axis=1)
    return make_transform(so3_exp(rotvec), np.stack([0.01 * np.sin(t), 0.02 * t, 0.1 + 0 * t], axis=1))


def spatial_velocity(t, phase, h=1e-5):
    R1, R0 = tool(t + h, phase)[:, :3, :3], tool(t - h, phase)[:, :3, :3]
    return so3_log(np.einsum("nij,nkj->nik", R1, R0)) / (2 * h)


def write_jigsaws(path, layout, *, zero_velocity=False, lines=N):
    t = np.arange(lines) / 30.0
    rows = np.zeros((lines, 76))
    for arm, phase in ((2, 0.0), (3, 1.0)):  # slave-left, slave-right
        T = tool(t, phase)
        R = T[:, :3, :3] if layout == "row" else np.swapaxes(T[:, :3, :3], 1, 2)
        c = 19 * arm
        rows[:, c : c + 3] = T[:, :3, 3]
        rows[:, c + 3 : c + 12] = R.reshape(lines, 9)
        rows[:, c + 15 : c + 18] = 0.0 if zero_velocity else spatial_velocity(t, phase)
    for arm in (0, 1):  # masters: identity rotations
        rows[:, 19 * arm + 3 : 19 * arm + 12] = np.eye(3).reshape(9)
    np.savetxt(path, rows, fmt="%.7e")  # JIGSAWS prints about 7 significant digits
    return path


@pytest.mark.parametrize("layout", ["row", "column"])
def test_jigsaws_layout_resolved_by_angular_velocity(tmp_path, layout):
    kin = read_jigsaws_kinematics(write_jigsaws(tmp_path / "k.txt", layout))
    assert kin.layout == layout
    t = np.arange(N) / 30.0
    # 7 printed digits: rotation entries err by < 5e-8, so the projected rotation by < 1e-7 rad
    assert rotation_error(kin.arms["slave_left"].T, tool(t, 0.0)).max() < 1e-6
    assert translation_error(kin.arms["slave_right"].T, tool(t, 1.0)).max() < 1e-8
    # the finite-difference residual of the true layout is the O(dt^2) differencing error only; the wrong
    # layout's is of the order of the angular speed itself (~0.5 rad/s)
    assert kin.residuals[layout] < 0.05 < kin.residuals["row" if layout == "column" else "column"]
    rec, report = jigsaws_recording(kin, CAMERA)
    assert set(rec.T_ecm_psm) == {"psm1", "psm2"} and rec.n_frames == N
    assert f"rotation layout {layout}-major" in report.line()


def test_jigsaws_ambiguous_explicit_and_malformed(tmp_path):
    path = write_jigsaws(tmp_path / "z.txt", "column", zero_velocity=True)
    with pytest.raises(ValidationError, match="rotation layout is ambiguous.*explicitly"):
        read_jigsaws_kinematics(path)
    kin = read_jigsaws_kinematics(path, rotation_layout="column")
    assert rotation_error(kin.arms["slave_left"].T, tool(np.arange(N) / 30.0, 0.0)).max() < 1e-6
    lines = path.read_text().splitlines()
    (tmp_path / "cut.txt").write_text("\n".join(lines[:5] + [" ".join(lines[5].split()[:40])]) + "\n")
    with pytest.raises(RecordingFormatError, match=r"cut.txt, line 6: 40 columns, expected 76"):
        read_jigsaws_kinematics(tmp_path / "cut.txt")
    shifted = [" ".join(line.split()[1:] + ["0"]) for line in lines]
    (tmp_path / "shift.txt").write_text("\n".join(shifted) + "\n")
    with pytest.raises(RecordingFormatError, match=r"shift.txt, line \d+: slave_left rotation is not orthonormal"):
        read_jigsaws_kinematics(tmp_path / "shift.txt")


def write_video(path, frames=12, size=(64, 48), fourcc="MJPG"):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 30, size)
    for k in range(frames):
        image = np.zeros((size[1], size[0], 3), np.uint8)
        image[:, : size[0] // 2] = 20 * k  # left half brightens frame by frame
        writer.write(image)
    writer.release()
    return path


@pytest.mark.parametrize(("name", "fourcc"), [("v.avi", "MJPG"), ("v.mp4", "mp4v")])
def test_video_decoded_to_grayscale_at_size(tmp_path, name, fourcc):
    video = read_video(write_video(tmp_path / name, fourcc=fourcc), size=(32, 24))
    assert video.frames.shape == (12, 24, 32) and video.frames.dtype == np.uint8
    np.testing.assert_allclose(video.time, np.arange(12) / 30.0)
    # lossy codecs: the flat halves come back within a few grey levels
    np.testing.assert_allclose(video.frames[:, 12, 4].astype(float), 20 * np.arange(12), atol=6)
    assert (video.frames[:, 12, 28] < 6).all()
    camera = Camera(np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]]), np.zeros(5), (64, 48))
    rec, report = recording_from_video(video, camera)
    assert rec.camera == camera.resized((32, 24)) and rec.images.shape == (12, 24, 32)
    half = read_video(tmp_path / name, start=2, stop=10, step=3)
    np.testing.assert_allclose(half.time, np.array([2, 5, 8]) / 30.0)


def test_video_errors_and_add_to_recording(tmp_path):
    (tmp_path / "junk.mp4").write_bytes(b"not a video")
    with pytest.raises(RecordingFormatError, match="junk.mp4: OpenCV cannot open"):
        read_video(tmp_path / "junk.mp4")
    video = read_video(write_video(tmp_path / "v.avi"))
    kin = read_jigsaws_kinematics(write_jigsaws(tmp_path / "k.txt", "row", lines=10))
    camera = Camera(np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]]), np.zeros(5), (64, 48))
    with pytest.raises(ValidationError, match="10 kinematics lines but video .* has 12 frames"):
        jigsaws_recording(kin, camera, video=video)
    rec, report = jigsaws_recording(kin, camera, video=video, truncate=True)
    assert rec.images.shape[0] == 10 and report.dropped == {"video frames beyond the kinematics": 2}
    with pytest.raises(ValidationError, match="12 frames but recording"):
        add_video(rec, video, replace=True)
    out, report = add_video(rec, video, truncate=True, replace=True)
    assert out.n_frames == 10


def test_a_video_decoded_from_a_start_or_at_a_step_pairs_its_frames_with_the_recordings(tmp_path):
    """Video frame i is recording frame i: frames 2, 5, 8 of the video go with recording frames 2, 5, 8."""
    path = write_video(tmp_path / "v.avi")
    every = read_video(path)
    kin = read_jigsaws_kinematics(write_jigsaws(tmp_path / "k.txt", "row", lines=12))
    camera = Camera(np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]]), np.zeros(5), (64, 48))
    rec, _ = jigsaws_recording(kin, camera)
    part = read_video(path, start=2, step=3)
    out, report = add_video(rec, part)
    np.testing.assert_array_equal(out.time, rec.time[2::3])
    np.testing.assert_array_equal(out.T_ecm_psm["psm1"], rec.T_ecm_psm["psm1"][2::3])
    np.testing.assert_array_equal(out.images, every.frames[2::3])
    assert report.dropped == {"recording frames between the video's (start, step)": 8}
    with pytest.raises(ValidationError, match=r"3 frames but recording .* has 12 \(video frames 2::3: 4 of"):
        add_video(rec, read_video(path, start=2, stop=10, step=3))
    out, _ = add_video(rec, read_video(path, start=2, stop=10, step=3), truncate=True)
    np.testing.assert_array_equal(out.time, rec.time[2:9:3])
    with pytest.raises(ValidationError, match="kinematics line i is video frame i; decode the whole video"):
        jigsaws_recording(kin, camera, video=part)


def test_calibrations(tmp_path):
    ini = tmp_path / "StereoCalibration.ini"
    ini.write_text(
        "[StereoLeft]\nres_x=1400\nres_y=986\nfc_x=1000.5\nfc_y=1001.5\ncc_x=700.25\ncc_y=493.75\n"
        "kc_0=-0.2\nkc_1=0.05\nkc_2=0.001\nkc_3=-0.002\nkc_4=0.0\n"
        "[StereoRight]\nres_x=1400\nres_y=986\nfc_x=990\nfc_y=991\ncc_x=710\ncc_y=490\n"
    )
    left = load_stereo_ini(ini)
    np.testing.assert_array_equal(left.K, [[1000.5, 0, 700.25], [0, 1001.5, 493.75], [0, 0, 1]])
    np.testing.assert_array_equal(left.dist, [-0.2, 0.05, 0.001, -0.002, 0.0])
    assert left.image_size == (1400, 986)
    right = load_calibration(ini, "right", one_based=True)
    assert right.K[0, 2] == 709.0 and right.dist.size == 0
    (tmp_path / "bad.ini").write_text("[StereoLeft]\nres_x=1400\n")
    with pytest.raises(RecordingFormatError, match=r"bad.ini: \[StereoLeft\] lacks res_y"):
        load_stereo_ini(tmp_path / "bad.ini")
    with pytest.raises(ParameterError, match="camera side 'middle'"):
        load_stereo_ini(ini, "middle")
    save_opencv_yaml(CAMERA, tmp_path / "cv.yaml")
    save_ros_yaml(CAMERA, tmp_path / "ros.yaml")
    assert load_calibration(tmp_path / "cv.yaml") == CAMERA == load_calibration(tmp_path / "ros.yaml")


def cli(argv):
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.run(args)


def test_cli_jigsaws_then_dlc(tmp_path, capsys):
    save_opencv_yaml(CAMERA, tmp_path / "cam.yaml")
    write_jigsaws(tmp_path / "k.txt", "column")
    assert (
        cli(
            [
                "import",
                "jigsaws",
                str(tmp_path / "k.txt"),
                "--camera",
                str(tmp_path / "cam.yaml"),
                "-o",
                str(tmp_path / "rec.h5"),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "import jigsaws" in out and "column-major" in out
    rows = ["scorer,S,S,S", "bodyparts,tip,tip,tip", "coords,x,y,likelihood"]
    rows += [f"{i},{100 + i},{200 + i},0.9" for i in range(N)]
    (tmp_path / "d.csv").write_text("\n".join(rows) + "\n")
    assert (
        cli(
            [
                "import",
                "dlc",
                str(tmp_path / "d.csv"),
                "--into",
                str(tmp_path / "rec.h5"),
                "--map",
                "tip=psm1_tip",
                "--offset",
                "psm1_tip=0,0,0.01",
            ]
        )
        == 0
    )
    rec = load_recording(tmp_path / "rec.h5")
    np.testing.assert_array_equal(rec.keypoints["psm1_tip"].pixels[:, 0], 100 + np.arange(N))
    assert [m["kind"] for m in rec.meta["imports"]] == ["jigsaws", "dlc"]
    assert "kept 90 of 90 frames" in capsys.readouterr().out


def test_cli_poses_and_camera(tmp_path, capsys):
    save_ros_yaml(CAMERA, tmp_path / "cam.yaml")
    (tmp_path / "robot_cali.txt").write_text("2\n" + "1 0 0 10\n0 1 0 0\n0 0 1 0\n0 0 0 1\n\n" * 2)
    assert (
        cli(
            [
                "import",
                "poses",
                "--format",
                "tabb",
                "--hand",
                str(tmp_path / "robot_cali.txt"),
                "--camera",
                str(tmp_path / "cam.yaml"),
                "-o",
                str(tmp_path / "p.h5"),
            ]
        )
        == 0
    )
    rec = load_recording(tmp_path / "p.h5")
    np.testing.assert_allclose(rec.T_base_ecm[0, :3, 3], [-0.01, 0, 0])  # inverse of +10 mm along x
    assert cli(["import", "camera", str(tmp_path / "cam.yaml"), "-o", str(tmp_path / "cv.yaml")]) == 0
    assert load_camera(tmp_path / "cv.yaml") == CAMERA
    save_recording(rec, tmp_path / "p2.h5")
    with pytest.raises(SystemExit):
        cli(["import", "video", "x.mp4", "-o", "y.h5", "--size", "abc"])


def test_cli_video_new_and_into(tmp_path, capsys):
    camera = Camera(np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]]), np.zeros(5), (64, 48))
    save_opencv_yaml(camera, tmp_path / "cam.yaml")
    write_video(tmp_path / "v.avi")
    out = str(tmp_path / "v.h5")
    assert (
        cli(
            [
                "import",
                "video",
                str(tmp_path / "v.avi"),
                "--camera",
                str(tmp_path / "cam.yaml"),
                "-o",
                out,
                "--size",
                "32x24",
            ]
        )
        == 0
    )
    rec = load_recording(out)
    assert rec.images.shape == (12, 24, 32) and rec.camera == camera.resized((32, 24))
    write_jigsaws(tmp_path / "k.txt", "row", lines=12)
    kin_out = str(tmp_path / "k.h5")
    assert (
        cli(["import", "jigsaws", str(tmp_path / "k.txt"), "--camera", str(tmp_path / "cam.yaml"), "-o", kin_out]) == 0
    )
    assert cli(["import", "video", str(tmp_path / "v.avi"), "--into", kin_out]) == 0  # replaces --into
    both = load_recording(kin_out)
    assert both.has("images") and both.has("kinematics") and both.images.shape == (12, 48, 64)
    assert "import video" in capsys.readouterr().out
    with pytest.raises(ParameterError, match=r"pass -o REC.h5 \(or --into REC.h5"):
        cli(["import", "video", str(tmp_path / "v.avi"), "--camera", str(tmp_path / "cam.yaml")])
    same = ["--arm-names", "psm1,psm1", "-o", str(tmp_path / "j.h5")]
    with pytest.raises(ParameterError, match="expected two different names"):
        cli(["import", "jigsaws", str(tmp_path / "k.txt"), "--camera", str(tmp_path / "cam.yaml"), *same])


@pytest.mark.parametrize("column, what", [(42, "slave_left rotation"), (73, "slave_right angular velocity")])
def test_jigsaws_non_finite_value_names_its_line_and_column(tmp_path, column, what):
    path = write_jigsaws(tmp_path / "k.txt", "row")
    lines = path.read_text().splitlines()
    tokens = lines[10].split()
    tokens[column] = "nan"
    lines[10] = " ".join(tokens)
    path.write_text("\n".join(lines) + "\n")
    message = rf"k.txt, line 11: non-finite value nan in column {column + 1} \({what}\)"
    with pytest.raises(RecordingFormatError, match=message):
        read_jigsaws_kinematics(path)


def test_jigsaws_non_finite_values_in_columns_not_read_are_ignored(tmp_path):
    # the master arms (columns 1-38) are not read by default: neither stored nor used, so a NaN there is harmless
    path = write_jigsaws(tmp_path / "k.txt", "row")
    clean = read_jigsaws_kinematics(path)
    lines = path.read_text().splitlines()
    tokens = lines[10].split()
    tokens[0], tokens[25], tokens[37] = "nan", "inf", "-inf"  # master-left x, master-right rotation and gripper
    lines[10] = " ".join(tokens)
    path.write_text("\n".join(lines) + "\n")
    kin = read_jigsaws_kinematics(path)
    assert set(kin.arms) == {"slave_left", "slave_right"} and kin.layout == clean.layout
    for arm in kin.arms:
        assert np.array_equal(kin.arms[arm].T, clean.arms[arm].T)
    rec, _ = jigsaws_recording(kin, CAMERA)
    assert rec.n_frames == N and all(np.isfinite(T).all() for T in rec.T_ecm_psm.values())
    # the same columns are refused once their arm is read, and a used column always is
    with pytest.raises(RecordingFormatError, match=r"k.txt, line 11: non-finite value nan in column 1 \(master_left"):
        read_jigsaws_kinematics(path, arms=("master_left", "slave_left"), rotation_layout="row")
    tokens[38] = "nan"  # slave-left x
    lines[10] = " ".join(tokens)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(RecordingFormatError, match=r"k.txt, line 11: non-finite value nan in column 39 \(slave_left"):
        read_jigsaws_kinematics(path)

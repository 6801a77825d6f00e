"""Pose files (ethz-asl CSV, moveit JSON, Tabb robot_cali.txt), time-offset estimation and pose recordings."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from handeye_opt.camera import Camera
from handeye_opt.errors import ParameterError, RecordingFormatError, ValidationError
from handeye_opt.geometry import inverse, make_transform, rotation_error, so3_exp, translation_error
from handeye_opt.importers.poses import (
    PoseStream,
    estimate_time_offset,
    load_ethz_csv,
    load_moveit_samples,
    load_tabb_robot_cali,
    pose_recording,
    save_ethz_csv,
    synchronise,
)

REAL = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "real"
ETHZ = REAL / "ethz_robot_arm"
HAND_CSV = ETHZ / "robot_arm_complete_bag_color_and_ir_base_link_sr300_hinge.csv"
TARGET_CSV = ETHZ / "robot_arm_complete_bag_color_and_ir_target_ir.csv"
CAMERA = Camera(np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]]), np.zeros(5), (640, 480))


def needs(path: Path):
    return pytest.mark.skipif(not path.exists(), reason=f"real data {path} not available")


def motion(t):
    """A hand motion with varying rotation speed (rad/s up to ~1.3), (N, 4, 4)."""
    rotvec = np.stack([0.5 * np.sin(1.3 * t), 0.4 * np.sin(0.7 * t + 1), 0.3 * np.cos(2.1 * t)], axis=1)
    return make_transform(so3_exp(rotvec), np.stack([0.1 * np.sin(t), 0.05 * t, 0 * t], axis=1))


def test_offset_recovered_on_synthetic_streams_with_noise():
    """A camera rigidly on the hand sees a fixed target; its clock lags by 37.3 ms and it samples at 30 Hz."""
    rng = np.random.default_rng(3)
    X = make_transform(so3_exp([0.1, -0.2, 0.3]), [0.02, 0.0, 0.05])  # T_hand_cam
    T_base_target = make_transform(so3_exp([0.0, 0.3, 0.0]), [0.5, 0.0, 0.2])
    t_hand = np.arange(0, 40, 0.02)
    true_offset = -0.0373  # t_hand = t_cam + offset
    t_cam = np.arange(0.5, 39.5, 1 / 30.0)
    T_cam_target = inverse(motion(t_cam + true_offset) @ X) @ T_base_target
    # vision noise: 0.3 deg per frame, as PnP on a board
    noise = so3_exp(rng.normal(scale=np.deg2rad(0.3), size=(t_cam.size, 3)))
    T_cam_target[:, :3, :3] = noise @ T_cam_target[:, :3, :3]
    hand = PoseStream(motion(t_hand), t_hand, "base", "hand")
    cam = PoseStream(T_cam_target, t_cam, "cam", "target")
    found = estimate_time_offset(hand, cam)
    # the windowed speed (0.2 s) averages the noise down to ~0.02 rad/s on a ~0.5 rad/s signal; the
    # correlation peak is then located to well under a millisecond: 2 ms is a conservative bound
    assert abs(found.offset_s - true_offset) < 2e-3
    assert found.correlation > 0.95
    reverse = estimate_time_offset(cam, hand)
    assert abs(reverse.offset_s + found.offset_s) < 1e-3


@needs(HAND_CSV)
def test_ethz_real_streams_offset():
    hand = load_ethz_csv(HAND_CSV, parent="base", child="hand")
    target = load_ethz_csv(TARGET_CSV, parent="cam", child="target")
    assert len(hand) == 2817 and len(target) == 1703
    assert hand.report.dropped == {} and target.report.dropped == {}
    found = estimate_time_offset(hand, target)
    # measured: -17.4 ms (the hinge stream's clock is 17 ms behind the camera's), correlation 0.978
    assert found.correlation > 0.95
    assert -0.025 < found.offset_s < -0.010
    # the same offset from each half of the hand stream: an estimate, not an artefact of one segment
    half = len(hand) // 2
    first = estimate_time_offset(PoseStream(hand.T[:half], hand.time[:half], "base", "hand"), target)
    second = estimate_time_offset(PoseStream(hand.T[half:], hand.time[half:], "base", "hand"), target)
    assert abs(first.offset_s - second.offset_s) < 3e-3
    rec, report = pose_recording(hand, CAMERA, target=target)
    assert rec.has("T_base_ecm") and rec.has("target")
    assert "time offset -0.01" in report.line() and "estimated" in report.line()
    assert rec.n_frames == report.frames_kept > 1600


def test_synchronise_drops_samples_outside_and_in_gaps():
    t = np.concatenate([np.arange(0, 1, 0.01), np.arange(2, 3, 0.01)])  # a 1 s gap
    ref = PoseStream(motion(t), t, "base", "hand")
    t_other = (np.arange(40) - 5) * 0.1 + 0.05  # -0.45 .. 3.45 s, never on a boundary
    other = PoseStream(motion(t_other), t_other, "cam", "target")
    time, T_ref, T_other, report = synchronise(ref, other, 0.0)
    assert ((time <= 0.99) | (time >= 2.0)).all()
    assert report.dropped["samples outside the reference stream"] == 10
    assert report.dropped["samples in a gap of the reference stream"] == 10
    # interpolation at 100 Hz of a motion with accelerations < 3 rad/s^2: error < dt^2/8 * 3 ~ 4e-5 rad
    assert rotation_error(T_ref, motion(time)).max() < 1e-4


def test_ethz_csv_round_trip_and_errors(tmp_path):
    t = np.arange(0, 1, 0.05)
    stream = PoseStream(motion(t), t, "base", "hand")
    save_ethz_csv(stream, tmp_path / "s.csv")
    back = load_ethz_csv(tmp_path / "s.csv")
    np.testing.assert_array_equal(back.time, t)
    assert rotation_error(back.T, stream.T).max() < 1e-12
    lines = (tmp_path / "s.csv").read_text().splitlines()
    (tmp_path / "dup.csv").write_text("\n".join([lines[0], lines[0], *lines[1:]]) + "\n")
    assert load_ethz_csv(tmp_path / "dup.csv").report.dropped == {"duplicate stamps": 1}
    (tmp_path / "short.csv").write_text("\n".join(lines[:3] + [lines[3][:20]]) + "\n")
    with pytest.raises(RecordingFormatError, match=r"short.csv, line 4: \d columns, expected 8"):
        load_ethz_csv(tmp_path / "short.csv")
    (tmp_path / "quat.csv").write_text("0, 0, 0, 0, 0, 0, 0, 2\n")
    with pytest.raises(RecordingFormatError, match=r"quat.csv, line 1: quaternion .* norm 2"):
        load_ethz_csv(tmp_path / "quat.csv")
    with pytest.raises(RecordingFormatError, match="no such"):
        load_ethz_csv(tmp_path / "absent.csv")
    save_ethz_csv(PoseStream(motion(t), 1.5e18 + t * 1e9, "base", "hand"), tmp_path / "ns.csv")
    ns = r"ns.csv: 20 stamps up to 1.5e\+18 s, median step 5e\+07 s: .* nanoseconds"
    with pytest.raises(ValidationError, match=ns):
        load_ethz_csv(tmp_path / "ns.csv")
    # epoch stamps in ms at 20 Hz: a 50 "s" step passes the step check, not the epoch one
    save_ethz_csv(PoseStream(motion(t), 1.7e12 + t * 1e3, "base", "hand"), tmp_path / "ms.csv")
    with pytest.raises(ValidationError, match=r"ms.csv: 20 stamps up to 1.7e\+12 s, median step 50 s: .* milliseconds"):
        load_ethz_csv(tmp_path / "ms.csv")
    (tmp_path / "digits.csv").write_text("".join("1.5e9" + line[line.index(",") :] + "\n" for line in lines))
    with pytest.raises(ValidationError, match="19 of 20 lines repeat an earlier stamp; .* full precision"):
        load_ethz_csv(tmp_path / "digits.csv")


def test_a_header_maps_the_columns_by_name(tmp_path):
    """A file with w first reads right when its header says so; an unknown header is named."""
    t = np.arange(0.0, 2.0, 0.05)
    stream = PoseStream(motion(t), t, "base", "hand")
    save_ethz_csv(stream, tmp_path / "s.csv")
    rows = np.loadtxt(tmp_path / "s.csv", delimiter=",")
    wxyz = rows[:, [0, 1, 2, 3, 7, 4, 5, 6]]
    np.savetxt(tmp_path / "w.csv", wxyz, delimiter=",", header="time,x,y,z,qw,qx,qy,qz", comments="")
    back = load_ethz_csv(tmp_path / "w.csv")
    assert rotation_error(back.T, stream.T).max() < 1e-12
    assert "columns by the header on line 1" in back.report.line()
    np.savetxt(tmp_path / "c.csv", rows, delimiter=",", header="# a comment\nt,x,y,z,qx,qy,qz,qw", comments="")
    assert rotation_error(load_ethz_csv(tmp_path / "c.csv").T, stream.T).max() < 1e-12
    np.savetxt(tmp_path / "bad.csv", rows, delimiter=",", header="t,x,y,z,rx,ry,rz,rw", comments="")
    with pytest.raises(RecordingFormatError, match=r"bad.csv, line 1: header 't,x,y,z,rx,ry,rz,rw': expected"):
        load_ethz_csv(tmp_path / "bad.csv")


def test_streams_that_do_not_align_are_refused():
    """Unrelated motions correlate weakly at every offset; stamps on different clocks do not overlap."""
    t = np.arange(0.0, 30.0, 0.02)
    hand = PoseStream(motion(t), t, "base", "hand")
    other = PoseStream(motion(1.9 * t + 4.0), t, "cam", "target")
    assert estimate_time_offset(hand, other).correlation < 0.5
    with pytest.raises(ValidationError, match=r"rotation speeds do not match .* \(--time-offset\)"):
        pose_recording(hand, CAMERA, target=other)
    late = PoseStream(motion(t), t + 1000.0, "cam", "target")
    with pytest.raises(ValidationError, match=r"spans 0..29.98 s but .* no sample pairs up"):
        pose_recording(hand, CAMERA, target=late, time_offset_s=0.0)


def test_sparse_views_are_not_aligned_by_rotation_speed():
    # views 1 s apart: the speed between them is the interpolation's; stamped together they found a spurious
    # -0.068 s at correlation 0.999, dropped a view and cost the hand-eye 0.35 mm
    t = np.arange(0.0, 40.0, 1.0)
    hand, target = PoseStream(motion(t), t, "base", "hand"), PoseStream(motion(t), t, "cam", "target")
    rec, report = pose_recording(hand, CAMERA, target=target)
    assert rec.n_frames == 40 and "time offset 0: both streams have the same stamps" in report.line()
    later = PoseStream(motion(t), t + 0.01, "cam", "target")
    with pytest.raises(
        ValidationError, match=r"poses every 1 s .* too sparse to estimate a time offset .*\(--time-offset; 0 for views"
    ):
        pose_recording(hand, CAMERA, target=later)
    assert pose_recording(hand, CAMERA, target=later, time_offset_s=0.01)[0].n_frames >= 39


def test_relative_millisecond_stamps_are_refused(tmp_path):
    # a 30 Hz tracker stamped in ms from 0 steps 33 "s": called too sparse, whose advice (--time-offset 0)
    # wrote 1688 frames over 56308 s; over 100 poses a step beyond 10 s is named as milliseconds
    t = np.arange(0.0, 20.0, 1 / 30)
    save_ethz_csv(PoseStream(motion(t), 1e3 * t, "base", "hand"), tmp_path / "ms.csv")
    with pytest.raises(ValidationError, match=r"ms.csv: 600 stamps up to 19966.7 s, median step 33.33 s: .* milli"):
        load_ethz_csv(tmp_path / "ms.csv")
    views = np.arange(0.0, 40 * 30.0, 30.0)  # 40 views at rest 30 s apart: a session, not milliseconds
    save_ethz_csv(PoseStream(motion(views), views, "base", "hand"), tmp_path / "views.csv")
    assert len(load_ethz_csv(tmp_path / "views.csv")) == 40


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"max_offset_s": float("nan")}, r"max_offset_s \(--max-offset\) is nan"),
        ({"max_offset_s": 1e9}, r"at most the streams' span \(29.98 s\)"),  # asked for 1.46 TiB
        ({"max_offset_s": -1.0}, r"is -1.0; expected seconds above 0"),
        ({"time_offset_s": float("nan")}, r"time_offset_s \(--time-offset\) is nan"),
    ],
)
def test_offset_options_are_checked(options, message):
    t = np.arange(0.0, 30.0, 0.02)
    hand, target = PoseStream(motion(t), t, "base", "hand"), PoseStream(motion(t), t + 0.01, "cam", "target")
    with pytest.raises(ParameterError, match=message):
        pose_recording(hand, CAMERA, target=target, **options)


def test_the_files_own_reports_reach_the_summary(tmp_path):
    # the hand file's dropped duplicates and re-sorting were in neither the summary line nor meta["imports"]
    t = np.arange(0.0, 10.0, 0.02)
    save_ethz_csv(PoseStream(motion(t), t, "base", "hand"), tmp_path / "hand.csv")
    lines = (tmp_path / "hand.csv").read_text().splitlines()
    (tmp_path / "hand.csv").write_text("\n".join([lines[1], lines[0], lines[1], *lines[2:]]) + "\n")
    hand = load_ethz_csv(tmp_path / "hand.csv", parent="base", child="hand")
    rec, report = pose_recording(hand, CAMERA, target=PoseStream(motion(t), t, "cam", "target"), time_offset_s=0.0)
    line = report.line()
    assert "hand.csv: 1 duplicate stamps dropped" in line and "hand.csv: stamps were out of order" in line, line
    assert [entry["source"] for entry in rec.meta["imports"]][0].endswith("hand.csv")


@needs(REAL / "moveit_calibration" / "pose_samples.json")
def test_moveit_samples():
    hand, target = load_moveit_samples(REAL / "moveit_calibration" / "pose_samples.json")
    assert len(hand) == len(target) == 50
    assert hand.parent == "base" and target.parent == "cam"
    # first sample, transcribed from the file (row-major): effector translation and object translation
    np.testing.assert_allclose(hand.T[0, :3, 3], [0.263275187959874, 0.11594185945790944, 0.03908420968284165])
    np.testing.assert_allclose(target.T[0, :3, 3], [0.2174373617805338, 0.07975562167402647, 0.9215995861113058])
    rec, report = pose_recording(hand, CAMERA, target=target)
    assert rec.n_frames == 50 and "paired by index" in report.line()


@needs(REAL / "tabb_ds1" / "robot_cali.txt")
@needs(REAL / "moveit_calibration" / "pose_samples.json")
def test_cli_refuses_a_target_file_the_format_does_not_read(tmp_path, capsys):
    from handeye_opt.camera import save_opencv_yaml
    from handeye_opt.cli.main import main

    save_opencv_yaml(CAMERA, tmp_path / "cam.yaml")
    sample = str(REAL / "moveit_calibration" / "pose_samples.json")
    args = ["import", "poses", "--format", "moveit", "--hand", sample, "--camera", str(tmp_path / "cam.yaml")]
    assert main([*args, "--target", sample, "-o", str(tmp_path / "m.h5")]) == 2
    assert "--target is for ethz; a moveit file holds both streams" in capsys.readouterr().err
    assert not (tmp_path / "m.h5").exists()
    assert main([*args, "-o", str(tmp_path / "m.h5")]) == 0


@needs(REAL / "moveit_calibration" / "pose_samples.json")
def test_eye_to_hand_samples_solve_through_a_recording():
    """A fixed camera and a target on the hand: with setup eye-to-hand the base plays the ECM, and the
    recording methods give the direct eye-to-hand solve's T_cam_base; as eye-in-hand they are refused."""
    from baselines.axxb import calibrate_hand_eye
    from handeye_opt import solve

    hand, target = load_moveit_samples(REAL / "moveit_calibration" / "pose_samples.json")
    rec, report = pose_recording(hand, CAMERA, target=target, setup="eye-to-hand")
    assert rec.meta["setup"] == "eye-to-hand" and "a solve gives T_cam_base" in report.line()
    direct = calibrate_hand_eye(hand.T, target.T, "park", setup="eye-to-hand").X
    T_cam_base = solve(rec, "park").T_cam_ecm[0]
    assert rotation_error(T_cam_base, direct) < 1e-9 and translation_error(T_cam_base, direct) < 1e-9
    with pytest.raises(ValidationError, match="looks inverted.*import poses --setup eye-to-hand"):
        solve(pose_recording(hand, CAMERA, target=target)[0], "park")


def test_tabb_robot_cali_in_metres():
    stream = load_tabb_robot_cali(REAL / "tabb_ds1" / "robot_cali.txt")
    assert len(stream) == 88 and (stream.parent, stream.child) == ("hand", "base")
    # first matrix of the file: translation (-525.397105, 907.647285, -11.588263) mm
    np.testing.assert_allclose(stream.T[0, :3, 3], [-0.525397105, 0.907647285, -0.011588263], rtol=0, atol=1e-15)
    # the README's check: hand positions in the base frame lie on the grid x in [-650, -200] mm,
    # y in [-600, 600] mm, z in [0, 900] mm (within 1 mm of rounding in the file)
    hand_in_base = inverse(stream.T)[:, :3, 3]
    assert (hand_in_base[:, 0] > -0.651).all() and (hand_in_base[:, 0] < -0.199).all()
    assert (np.abs(hand_in_base[:, 1]) < 0.601).all()
    assert (hand_in_base[:, 2] > -0.001).all() and (hand_in_base[:, 2] < 0.901).all()


def test_tabb_malformed(tmp_path):
    text = "2\n" + "1 0 0 10\n0 1 0 0\n0 0 1 0\n0 0 0 1\n\n" * 2
    (tmp_path / "ok.txt").write_text(text)
    assert len(load_tabb_robot_cali(tmp_path / "ok.txt")) == 2
    (tmp_path / "short.txt").write_text(text.rsplit("0 0 0 1", 1)[0])
    with pytest.raises(RecordingFormatError, match=r"short.txt, line \d+: 7 matrix rows for 2 poses"):
        load_tabb_robot_cali(tmp_path / "short.txt")
    (tmp_path / "cols.txt").write_text(text.replace("0 1 0 0", "0 1 0", 1))
    with pytest.raises(RecordingFormatError, match=r"cols.txt, line 3: 3 columns"):
        load_tabb_robot_cali(tmp_path / "cols.txt")
    (tmp_path / "skew.txt").write_text(text.replace("1 0 0 10", "2 0 0 10", 1))
    with pytest.raises(RecordingFormatError, match=r"skew.txt, line 2: pose 0 is not a rigid transform"):
        load_tabb_robot_cali(tmp_path / "skew.txt")


def test_moveit_malformed(tmp_path):
    (tmp_path / "bad.json").write_text("[[[[1, 0], [0, 1]]]]")
    with pytest.raises(RecordingFormatError, match="bad.json: sample 0 has shape"):
        load_moveit_samples(tmp_path / "bad.json")
    (tmp_path / "cut.json").write_text("[[[[1, 0, 0, 0],")
    with pytest.raises(RecordingFormatError, match="cut.json, line 1: not valid JSON"):
        load_moveit_samples(tmp_path / "cut.json")


def test_unstamped_lengths_must_match():
    hand = PoseStream(motion(np.arange(3.0)), None, "base", "hand")
    target = PoseStream(motion(np.arange(4.0)), None, "cam", "target")
    with pytest.raises(ValidationError, match="3 unstamped hand poses but 4 target poses"):
        pose_recording(hand, CAMERA, target=target)
    assert translation_error(pose_recording(hand, CAMERA)[0].T_base_ecm, hand.T).max() == 0


def _hand_eye_spread_deg(T_base_hand, T_cam_target):
    """Mean angle between the per-sample ``T_hand_target = T_hand_base T_base_cam T_cam_target`` and their mean.

    Eye-to-hand (the target on the hand, the camera fixed): OpenCV's Park solver gets the hand poses
    inverted, as its documentation prescribes, and returns the camera in the base. It is solved on every
    tenth pair and checked on all.
    """
    import cv2

    from handeye_opt.geometry import project_to_so3

    T_hand_base = inverse(T_base_hand)
    every = np.arange(0, len(T_hand_base), 10)
    A, B = T_hand_base[every], T_cam_target[every]
    R, t = cv2.calibrateHandEye(A[:, :3, :3], A[:, :3, 3], B[:, :3, :3], B[:, :3, 3], method=cv2.CALIB_HAND_EYE_PARK)
    T_base_cam = make_transform(R, t.ravel())
    T_hand_target = T_hand_base @ T_base_cam @ T_cam_target  # constant if the data and the offset are right
    mean = make_transform(project_to_so3(T_hand_target[:, :3, :3].mean(axis=0)), np.zeros(3))
    return float(np.degrees(rotation_error(T_hand_target, mean).mean()))


@needs(HAND_CSV)
def test_ethz_estimated_offset_minimises_the_hand_eye_residual():
    """Independent check: with the estimated offset the hand-eye fits the data better than without it."""
    hand = load_ethz_csv(HAND_CSV, parent="base", child="hand")
    target = load_ethz_csv(TARGET_CSV, parent="cam", child="target")
    offset = estimate_time_offset(hand, target).offset_s

    def spread(o):
        _, T_base_hand, T_cam_target, _ = synchronise(hand, target, o)
        return _hand_eye_spread_deg(T_base_hand, T_cam_target)

    # measured: 0.511 deg at the estimate, 0.537 at 0, 0.537 and 0.530 at -15 and +15 ms from it: the data
    # are fixed, so these are deterministic; the residual is a smooth bowl with its bottom at the estimate
    at_estimate = spread(offset)
    assert at_estimate < spread(0.0)
    assert at_estimate < spread(offset - 0.015) and at_estimate < spread(offset + 0.015)


@pytest.mark.parametrize("separator, name", [(" ", "spaces"), ("\t", "tabs"), (";", "semicolons")])
def test_ethz_csv_with_another_separator_says_it_must_be_commas(tmp_path, separator, name):
    t = np.arange(0, 1, 0.05)
    save_ethz_csv(PoseStream(motion(t), t, "base", "hand"), tmp_path / "s.csv")
    (tmp_path / "sep.csv").write_text((tmp_path / "s.csv").read_text().replace(", ", separator))
    with pytest.raises(RecordingFormatError, match=rf"sep.csv, line 1: columns separated by {name}; .* by commas"):
        load_ethz_csv(tmp_path / "sep.csv")


def test_a_moveit_file_is_named_once(tmp_path):
    T = motion(np.arange(5.0))
    T[:, :3, 3] = [300.0, 200.0, 100.0]  # millimetres
    path = tmp_path / "mm.json"
    path.write_text(json.dumps([[T_i.tolist(), T_i.tolist()] for T_i in T]))
    hand, target = load_moveit_samples(path)
    with pytest.raises(ValidationError, match=rf"^{re.escape(str(path))}: the imported recording is invalid"):
        pose_recording(hand, CAMERA, target=target)
    T[:, :3, 3] *= 1e-3
    path.write_text(json.dumps([[T_i.tolist(), T_i.tolist()] for T_i in T]))
    hand, target = load_moveit_samples(path)
    assert len(pose_recording(hand, CAMERA, target=target)[0].meta["imports"]) == 1

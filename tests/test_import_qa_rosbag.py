"""QA of the dVRK bag importer: joint names as the dVRK publishes them, image sizes without images, alignment."""

from __future__ import annotations

import logging

import cv2
import numpy as np
import pytest

pytest.importorskip("rosbags")
from test_importers_rosbag import (  # noqa: E402
    CAMERA,
    FRAME_TIMES,
    KIN_TIMES,
    T0,
    BagWriter,
    frame_image,
    psm_pose,
    write_measured_bag,
)

from handeye_opt.camera import Camera  # noqa: E402
from handeye_opt.errors import RecordingFormatError, ValidationError  # noqa: E402
from handeye_opt.geometry import make_transform, so3_exp, translation_error  # noqa: E402
from handeye_opt.importers.rosbag import import_dvrk_bag  # noqa: E402
from handeye_opt.sim.kinematics import PSM_JOINT_NAMES, psm_fk  # noqa: E402

BIG = Camera(CAMERA.K * [[2], [2], [1]], np.zeros(5), (64, 48))  # the 32x24 images' calibration at twice the size
BASE = make_transform(so3_exp([0.1, 0.2, 0.3]), [0.05, 0.0, 0.1])
OUTER = [f"outer_{joint}" for joint in PSM_JOINT_NAMES]  # the names the dVRK console publishes on measured_js
SHUFFLE = [3, 0, 5, 1, 2, 4]


def joints_at(t):
    """PSM joints linear in time (so linear interpolation is exact), (N, 6) in PSM_JOINT_NAMES order."""
    q0, rate = np.array([0.1, -0.2, 0.12, 0.3, 0.1, -0.1]), np.array([0.05, 0.02, 0.01, -0.1, 0.05, 0.02])
    return q0 + rate * (np.atleast_1d(t)[:, None] - T0)


def psm1_pose_bag(path):
    """An open bag with ``/PSM1/measured_cp`` poses at the kinematics' times; the caller adds its frames."""
    bag = BagWriter(path, 1)
    for t in KIN_TIMES:
        bag.pose("/PSM1/measured_cp", t, psm_pose(t)[0])
    return bag


def write_joints_bag(path, names, layout, *, names_after=None):
    """``/PSM1/measured_js`` with joint ``names`` and positions ``layout(q)``, and camera_info for the frame times.

    ``names_after`` replaces the names from the second message on.
    """
    bag = BagWriter(path, 1)
    for k, t in enumerate(KIN_TIMES):
        position = np.asarray(layout(joints_at(t)[0]), float)
        msg = bag.ts.types["sensor_msgs/msg/JointState"](
            header=bag._header(t),
            name=list(names if k == 0 or names_after is None else names_after),
            position=position,
            velocity=np.zeros(0),
            effort=np.zeros(0),
        )
        bag.write("/PSM1/measured_js", "sensor_msgs/msg/JointState", t, msg)
    for t in FRAME_TIMES:
        bag.camera_info("/camera/camera_info", t, CAMERA)
    bag.close()
    return path


def import_joints(path):
    return import_dvrk_bag(path, psms=["PSM1"], kinematics="joints", psm_base={"PSM1": BASE})


def urdf14(q):
    """The URDF's 14 joint_states: mimic pitch joints after pitch, jaw and its mimics last."""
    return [q[0], q[1], -q[1], q[1], q[1], -q[1], q[1], q[2], q[3], q[4], q[5], 0.3, 0.15, 0.15]


URDF14_NAMES = [
    "outer_yaw",
    "outer_pitch",
    *(f"outer_pitch_{i}" for i in range(1, 6)),
    "outer_insertion",
    "outer_roll",
    "outer_wrist_pitch",
    "outer_wrist_yaw",
    "jaw",
    "jaw_mimic_1",
    "jaw_mimic_2",
]


# --------------------------------------------------------------------------- D2: joint names


@pytest.mark.parametrize(
    ("names", "layout"),
    [
        ([OUTER[i] for i in SHUFFLE], lambda q: q[SHUFFLE]),
        ([PSM_JOINT_NAMES[i] for i in SHUFFLE], lambda q: q[SHUFFLE]),
        (URDF14_NAMES, urdf14),
    ],
    ids=["outer-shuffled", "plain-shuffled", "urdf-14"],
)
def test_joint_states_are_reordered_by_their_dvrk_names(tmp_path, names, layout):
    rec, report = import_joints(write_joints_bag(tmp_path / "js.bag", names, layout))
    expected = BASE @ psm_fk(joints_at(rec.time))
    assert translation_error(rec.T_ecm_psm["psm1"], expected).max() < 1e-9
    assert "no joint names" not in report.line()


def test_joint_names_that_miss_psm_joints_are_refused_naming_missing_and_found(tmp_path):
    names = [*OUTER[:5], "jaw"]  # wrist_yaw absent: the sixth value is the jaw
    with pytest.raises(
        RecordingFormatError, match=r"measured_js: its joint names \(outer_yaw, .*, jaw\) lack .*wrist_yaw;"
    ):
        import_joints(write_joints_bag(tmp_path / "js.bag", names, lambda q: q))


def test_joint_names_that_change_between_messages_are_refused(tmp_path):
    path = write_joints_bag(tmp_path / "js.bag", OUTER, lambda q: q, names_after=[OUTER[i] for i in SHUFFLE])
    with pytest.raises(RecordingFormatError, match=r"measured_js changes its joint names at message 1"):
        import_joints(path)


def test_joint_states_without_names_take_the_documented_order_and_say_so(tmp_path):
    rec, report = import_joints(write_joints_bag(tmp_path / "js.bag", [], lambda q: q))
    assert translation_error(rec.T_ecm_psm["psm1"], BASE @ psm_fk(joints_at(rec.time))).max() < 1e-9
    assert "/PSM1/measured_js has no joint names: took its first 6 positions as yaw, pitch" in report.line()


# --------------------------------------------------------------------------- D8: image size without images


def test_no_images_still_checks_the_image_size_against_camera_info(tmp_path):
    bag = psm1_pose_bag(tmp_path / "small.bag")
    for k, t in enumerate(FRAME_TIMES):
        bag.camera_info("/left/camera_info", t, BIG)
        bag.image("/left/image_raw", t, frame_image(k))
    bag.close()
    for images in (True, False):
        with pytest.raises(ValidationError, match=r"/left/image_raw are 32x24 but the camera is calibrated at 64x48"):
            import_dvrk_bag(tmp_path / "small.bag", psms=["PSM1"], images=images)
    rec, _ = import_dvrk_bag(tmp_path / "small.bag", psms=["PSM1"], images=False, image_size=(32, 24))
    assert rec.images is None and rec.camera == BIG.resized((32, 24))


def test_no_images_checks_a_compressed_topic_against_a_camera_file(tmp_path):
    bag = psm1_pose_bag(tmp_path / "png.bag")
    for k, t in enumerate(FRAME_TIMES):
        ok, png = cv2.imencode(".png", frame_image(k))
        msg = bag.ts.types["sensor_msgs/msg/CompressedImage"](header=bag._header(t), format="png", data=png.reshape(-1))
        bag.write("/left/image_raw/compressed", "sensor_msgs/msg/CompressedImage", t, msg)
    bag.close()
    with pytest.raises(ValidationError, match=r"compressed are 32x24 but the camera is calibrated at 64x48; .*--size"):
        import_dvrk_bag(tmp_path / "png.bag", psms=["PSM1"], camera=BIG, images=False)
    rec, _ = import_dvrk_bag(tmp_path / "png.bag", psms=["PSM1"], camera=CAMERA, images=False)
    assert rec.camera == CAMERA and rec.time.size == FRAME_TIMES.size


def test_no_images_with_several_image_topics_says_the_size_was_not_checked(tmp_path):
    bag = psm1_pose_bag(tmp_path / "stereo.bag")
    for k, t in enumerate(FRAME_TIMES):
        bag.camera_info("/left/camera_info", t, CAMERA)
        for side in ("left", "right"):
            bag.image(f"/{side}/image_raw", t, frame_image(k))
    bag.close()
    _, report = import_dvrk_bag(tmp_path / "stereo.bag", psms=["PSM1"], images=False)
    assert "image size not checked against the camera: several image topics; name one (--image-topic)" in report.line()


# --------------------------------------------------------------------------- D13, D14: alignment


def test_a_gap_limit_that_removes_every_frame_is_named(tmp_path):
    path = write_measured_bag(tmp_path / "gap.bag", 1)
    with pytest.raises(ValidationError, match=r"longer than max_gap_s \(--max-gap\) 1e-06 s; .*median step is 0\.01 s"):
        import_dvrk_bag(path, psms=["PSM1"], max_gap_s=1e-6)
    with pytest.raises(ValidationError, match=r"no video frame .*--time-offset.*kinematics 1100\.000\.\.1101\.990 s"):
        import_dvrk_bag(path, psms=["PSM1"], time_offset_s=100.0)


def test_image_stamps_in_another_unit_are_refused_naming_both_spans(tmp_path):
    bag = psm1_pose_bag(tmp_path / "ms.bag")
    for k in range(FRAME_TIMES.size):
        bag.image("/left/image_raw", T0 + 1000 * k / 30.0, frame_image(k))  # ms stamps read as s
    bag.close()
    with pytest.raises(
        ValidationError,
        match=r"only 1 of 45 video frames .*\(video 1000\.000\.\.2466\.667 s, kinematics 1000\.000\.\.1001\.990 s\): "
        r"the video's \(/left/image_raw\) stamps span 737x",
    ):
        import_dvrk_bag(tmp_path / "ms.bag", psms=["PSM1"], camera=CAMERA)


def test_most_frames_without_kinematics_are_warned_about(tmp_path, caplog):
    path = write_measured_bag(tmp_path / "late.bag", 1)
    with caplog.at_level(logging.WARNING, logger="handeye_opt.importers.rosbag"):
        rec, report = import_dvrk_bag(path, psms=["PSM1"], time_offset_s=1.0)  # kinematics from T0 + 1 s
    assert rec.time.size == 18  # frames at T0 + 0.1 + k / 30 >= T0 + 1: k >= 27
    few = "only 18 of 45 video frames have kinematics (video 1000.100..1001.567 s, kinematics 1001.000..1002.990 s)"
    assert few in report.line()
    assert "check the clocks (--time-offset) and the gap limit (--max-gap)" in report.line()
    assert "only 18 of 45 video frames have kinematics" in caplog.text

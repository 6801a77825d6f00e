"""dVRK bags written with rosbags (ROS 1 and ROS 2), read back into recordings."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from handeye_opt.camera import Camera  # noqa: E402
from handeye_opt.errors import MissingStreamError, ParameterError, RecordingFormatError, ValidationError  # noqa: E402
from handeye_opt.geometry import inverse, make_transform, rotation_error, so3_exp, translation_error  # noqa: E402
from handeye_opt.importers.poses import xyz_quat_from_transforms  # noqa: E402
from handeye_opt.importers.rosbag import import_dvrk_bag  # noqa: E402
from handeye_opt.sim.kinematics import PSM_JOINT_NAMES, psm_fk  # noqa: E402

CAMERA = Camera(np.array([[40.0, 0, 15.5], [0, 40.0, 11.5], [0, 0, 1]]), np.zeros(5), (32, 24))
T0 = 1000.0  # bag clock start, s


def psm_pose(t):
    """A smooth instrument motion in the ECM frame, (N, 4, 4) at times t (s)."""
    t = np.atleast_1d(t) - T0
    rotvec = np.stack([0.3 * np.sin(2 * t), 0.2 * t, 0.1 + 0 * t], axis=1)
    xyz = np.stack([0.01 * np.sin(2 * t), 0.02 * np.cos(2 * t), 0.1 + 0.005 * t], axis=1)
    return make_transform(so3_exp(rotvec), xyz)


def ecm_pose(t):
    t = np.atleast_1d(t) - T0
    return make_transform(
        so3_exp(np.stack([0.1 * t, 0 * t, 0.05 + 0 * t], axis=1)), np.stack([0 * t, 0.01 * t, 0.4 + 0 * t], 1)
    )


class BagWriter:
    """Write dVRK-like messages with the typestore of the chosen ROS version."""

    def __init__(self, path: Path, ros: int):
        self.ros = ros
        self.ts = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
        self.writer = Writer1(path) if ros == 1 else Writer2(path, version=9)
        self.writer.open()
        self.connections = {}

    def _header(self, t: float):
        Time = self.ts.types["builtin_interfaces/msg/Time"]
        Header = self.ts.types["std_msgs/msg/Header"]
        stamp = Time(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))
        return Header(seq=0, stamp=stamp, frame_id="") if self.ros == 1 else Header(stamp=stamp, frame_id="")

    def write(self, topic: str, msgtype: str, t: float, msg) -> None:
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.ts)
        raw = self.ts.serialize_ros1(msg, msgtype) if self.ros == 1 else self.ts.serialize_cdr(msg, msgtype)
        self.writer.write(self.connections[topic], int(round(t * 1e9)), raw)

    def pose(self, topic: str, t: float, T, stamped: str = "PoseStamped") -> None:
        ty = self.ts.types
        xyz, q = xyz_quat_from_transforms(T[None])
        if stamped == "PoseStamped":
            pose = ty["geometry_msgs/msg/Pose"](
                position=ty["geometry_msgs/msg/Point"](*xyz[0]), orientation=ty["geometry_msgs/msg/Quaternion"](*q[0])
            )
            msg = ty["geometry_msgs/msg/PoseStamped"](header=self._header(t), pose=pose)
        else:
            tr = ty["geometry_msgs/msg/Transform"](
                translation=ty["geometry_msgs/msg/Vector3"](*xyz[0]), rotation=ty["geometry_msgs/msg/Quaternion"](*q[0])
            )
            msg = ty["geometry_msgs/msg/TransformStamped"](header=self._header(t), child_frame_id="", transform=tr)
        self.write(topic, f"geometry_msgs/msg/{stamped}", t, msg)

    def joints(self, topic: str, t: float, q) -> None:
        msg = self.ts.types["sensor_msgs/msg/JointState"](
            header=self._header(t),
            name=list(PSM_JOINT_NAMES),
            position=np.asarray(q, float),
            velocity=np.zeros(0),
            effort=np.zeros(0),
        )
        self.write(topic, "sensor_msgs/msg/JointState", t, msg)

    def camera_info(self, topic: str, t: float, camera: Camera, *, calibrated: bool = True) -> None:
        """CameraInfo of ``camera``; uncalibrated: D, K, R, P zero (as ROS leaves them), only the size."""
        ty = self.ts.types
        roi = ty["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        K, D = camera.K.reshape(-1), camera.dist
        P = np.hstack([camera.K, np.zeros((3, 1))]).reshape(-1)
        R = np.eye(3).reshape(-1)
        if not calibrated:
            K, D, R, P = 0 * K, np.zeros(0), 0 * R, 0 * P
        fields = dict(D=D, K=K, R=R, P=P) if self.ros == 1 else dict(d=D, k=K, r=R, p=P)
        msg = ty["sensor_msgs/msg/CameraInfo"](
            header=self._header(t),
            height=camera.height,
            width=camera.width,
            distortion_model="plumb_bob",
            binning_x=0,
            binning_y=0,
            roi=roi,
            **fields,
        )
        self.write(topic, "sensor_msgs/msg/CameraInfo", t, msg)

    def image(self, topic: str, t: float, rgb: np.ndarray) -> None:
        h, w, _ = rgb.shape
        msg = self.ts.types["sensor_msgs/msg/Image"](
            header=self._header(t),
            height=h,
            width=w,
            encoding="rgb8",
            is_bigendian=0,
            step=3 * w,
            data=rgb.reshape(-1).astype(np.uint8),
        )
        self.write(topic, "sensor_msgs/msg/Image", t, msg)

    def close(self) -> None:
        self.writer.close()


def frame_image(k: int) -> np.ndarray:
    rgb = np.zeros((24, 32, 3), np.uint8)
    rgb[..., 0] = (10 * k) % 250  # red ramps with the frame index, green and blue fixed
    rgb[..., 1] = 100
    rgb[..., 2] = 7
    return rgb


FRAME_TIMES = T0 + 0.1 + np.arange(45) / 30.0  # 1.5 s of video, starting 0.1 s after the kinematics
KIN_TIMES = T0 + np.arange(200) / 100.0  # 2 s of 100 Hz kinematics


def write_measured_bag(path: Path, ros: int, *, duplicate: bool = False, psm2: bool = False) -> Path:
    bag = BagWriter(path, ros)
    for t in KIN_TIMES:
        bag.pose("/PSM1/measured_cp", t, psm_pose(t)[0])
        if psm2:
            bag.pose("/PSM2/measured_cp", t, inverse(psm_pose(t)[0]))
        bag.pose("/ECM/measured_cp", t, ecm_pose(t)[0])
    for k, t in enumerate(FRAME_TIMES):
        bag.camera_info("/jhu_daVinci/left/camera_info", t, CAMERA)
        bag.image("/jhu_daVinci/left/image_raw", t, frame_image(k))
        if duplicate and k == 10:
            bag.image("/jhu_daVinci/left/image_raw", t, frame_image(k))
    bag.close()
    return path


def bag_path(tmp_path: Path, ros: int) -> Path:
    return tmp_path / ("run.bag" if ros == 1 else "run_ros2")


# Interpolation error bound: SLERP/linear between 100 Hz samples errs by at most dt^2/8 * max second
# derivative: translation accel <= 0.04 m/s^2 -> 5e-7 m; rotation accel <= 1.2 rad/s^2 plus the
# rotating-axis term -> below 2e-5 rad. The tolerances are these bounds with a factor of ~2.
TOL_M, TOL_RAD = 1e-6, 4e-5


@pytest.mark.parametrize("ros", [1, 2])
def test_measured_cp_round_trip(tmp_path, ros):
    path = write_measured_bag(bag_path(tmp_path, ros), ros, psm2=True)
    rec, report = import_dvrk_bag(path)
    np.testing.assert_allclose(rec.time, FRAME_TIMES, rtol=0, atol=1e-9)  # stamps are whole nanoseconds
    assert set(rec.T_ecm_psm) == {"psm1", "psm2"}
    assert translation_error(rec.T_ecm_psm["psm1"], psm_pose(FRAME_TIMES)).max() < TOL_M
    assert rotation_error(rec.T_ecm_psm["psm1"], psm_pose(FRAME_TIMES)).max() < TOL_RAD
    assert rotation_error(rec.T_base_ecm, ecm_pose(FRAME_TIMES)).max() < TOL_RAD
    assert rec.camera == CAMERA
    # rgb8 -> gray: 0.299 R + 0.587 G + 0.114 B, rounded (OpenCV), exact for these constant images
    expected = np.round(0.299 * (10 * np.arange(45) % 250) + 0.587 * 100 + 0.114 * 7)
    np.testing.assert_allclose(rec.images[:, 5, 5], expected, atol=1)
    assert report.frames_kept == 45 and report.dropped == {}
    assert "psm1: measured kinematics from /PSM1/measured_cp" in report.line()
    assert "setup joints" in report.line() and "psm_correction_mm=2" in report.line()


@pytest.mark.parametrize("ros", [1, 2])
def test_frames_without_kinematics_and_duplicates_are_dropped_and_reported(tmp_path, ros):
    path = write_measured_bag(bag_path(tmp_path, ros), ros, duplicate=True)
    # a +0.51 s offset moves the kinematics to [T0 + 0.51, T0 + 2.5]: frames before T0 + 0.51 have none
    rec, report = import_dvrk_bag(path, psms=["PSM1"], time_offset_s=0.51)
    kept = FRAME_TIMES[FRAME_TIMES >= T0 + 0.51]
    np.testing.assert_allclose(rec.time, kept, rtol=0, atol=1e-9)
    assert report.dropped == {"duplicate frame stamps": 1, "frames without kinematics": 45 - kept.size}
    assert translation_error(rec.T_ecm_psm["psm1"], psm_pose(kept - 0.51)).max() < TOL_M
    assert "1 duplicate frame stamps" in report.line() and "frames without kinematics" in report.line()


@pytest.mark.parametrize("ros", [1, 2])
def test_local_cp_with_suj_transform_stamped(tmp_path, ros):
    """dVRK 2.0-2.1 TransformStamped topics: T_ecm_psm = inv(T_cart_ecm) T_cart_rcm T_rcm_tip."""
    T_cart_rcm = make_transform(so3_exp([0.0, 0.0, 0.3]), [0.2, -0.1, 0.4])
    bag = BagWriter(bag_path(tmp_path, ros), ros)
    for t in KIN_TIMES:
        T_rcm_tip = inverse(T_cart_rcm) @ ecm_pose(t)[0] @ psm_pose(t)[0]
        bag.pose("/PSM1/local/measured_cp", t, T_rcm_tip, "TransformStamped")
        bag.pose("/SUJ/PSM1/measured_cp", t, T_cart_rcm, "TransformStamped")
        bag.pose("/ECM/measured_cp", t, ecm_pose(t)[0], "TransformStamped")
    for t in FRAME_TIMES:
        bag.camera_info("/camera/camera_info", t, CAMERA)
    bag.close()
    rec, report = import_dvrk_bag(bag_path(tmp_path, ros), psms=["PSM1"])
    assert rec.images is None
    # the local pose composes two interpolated streams: bound twice the single-stream one
    assert translation_error(rec.T_ecm_psm["psm1"], psm_pose(FRAME_TIMES)).max() < 2 * TOL_M
    assert rotation_error(rec.T_ecm_psm["psm1"], psm_pose(FRAME_TIMES)).max() < 2 * TOL_RAD
    assert "local kinematics" in report.line()


def test_joints_with_registration_and_missing_registration(tmp_path):
    """measured_js through the PSM forward kinematics; q linear in time, so interpolation is exact."""
    q0, rate = np.array([0.1, -0.2, 0.12, 0.3, 0.1, -0.1]), np.array([0.05, 0.02, 0.01, -0.1, 0.05, 0.02])
    bag = BagWriter(tmp_path / "js.bag", 1)
    for t in KIN_TIMES:
        bag.joints("/PSM1/measured_js", t, q0 + rate * (t - T0))
    for t in FRAME_TIMES:
        bag.camera_info("/camera/camera_info", t, CAMERA)
    bag.close()
    with pytest.raises(MissingStreamError, match=r"PSM1.*(SUJ|psm-base)"):
        import_dvrk_bag(tmp_path / "js.bag", psms=["PSM1"], kinematics="joints")
    base = make_transform(so3_exp([0.1, 0.2, 0.3]), [0.05, 0.0, 0.1])
    rec, _ = import_dvrk_bag(tmp_path / "js.bag", psms=["PSM1"], psm_base={"PSM1": base})
    expected = base @ psm_fk(q0 + rate[None] * (FRAME_TIMES - T0)[:, None])
    # q is linear in time, so linear joint interpolation is exact up to rounding of the stamps (1 ns)
    assert translation_error(rec.T_ecm_psm["psm1"], expected).max() < 1e-9


def test_camera_file_and_resize(tmp_path):
    path = write_measured_bag(tmp_path / "r.bag", 1)
    rec, _ = import_dvrk_bag(path, psms=["PSM1"], image_size=(16, 12))
    assert rec.images.shape == (45, 12, 16)
    assert rec.camera == CAMERA.resized((16, 12))
    big = Camera(CAMERA.K * [[2], [2], [1]], np.zeros(5), (64, 48))
    with pytest.raises(ValidationError, match="32x24 but the camera is calibrated at 64x48"):
        import_dvrk_bag(path, psms=["PSM1"], camera=big)


def test_missing_topic_is_named(tmp_path):
    path = write_measured_bag(tmp_path / "m.bag", 1)
    with pytest.raises(MissingStreamError, match="/PSM2/measured_cp"):
        import_dvrk_bag(path, psms=["PSM1", "PSM2"])
    with pytest.raises(MissingStreamError, match="/nope"):
        import_dvrk_bag(path, psms=["PSM1"], topics={"PSM1/measured": "/nope"})
    with pytest.raises(MissingStreamError, match="/left/image_rect"):
        import_dvrk_bag(path, psms=["PSM1"], image_topic="/left/image_rect")


def test_truncated_and_foreign_bags_are_rejected(tmp_path):
    path = write_measured_bag(tmp_path / "t.bag", 1)
    data = path.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingFormatError, match="cut.bag"):
        import_dvrk_bag(cut, psms=["PSM1"])
    junk = tmp_path / "junk.bag"
    junk.write_text("not a bag\n")
    with pytest.raises(RecordingFormatError, match="junk.bag"):
        import_dvrk_bag(junk)
    with pytest.raises(RecordingFormatError, match="no such bag"):
        import_dvrk_bag(tmp_path / "absent.bag")


def test_cli_ros2_local_with_registration_file_and_compressed_images(tmp_path, capsys):
    """`handeye-opt import rosbag` with --psm-base (a dVRK base-frame JSON) and CompressedImage frames."""
    import argparse

    import cv2

    from handeye_opt.camera import save_opencv_yaml
    from handeye_opt.exporters.formats import write_dvrk_json
    from handeye_opt.importers.cli import register
    from handeye_opt.recording_io import load_recording

    T_ecm_rcm = make_transform(so3_exp([0.0, 0.2, 0.0]), [0.1, 0.0, 0.05])
    bag = BagWriter(tmp_path / "ros2bag", 2)
    for t in KIN_TIMES:
        bag.pose("/PSM1/local/measured_cp", t, inverse(T_ecm_rcm) @ psm_pose(t)[0])
    for k, t in enumerate(FRAME_TIMES):
        ok, png = cv2.imencode(".png", cv2.cvtColor(frame_image(k), cv2.COLOR_RGB2BGR))
        msg = bag.ts.types["sensor_msgs/msg/CompressedImage"](header=bag._header(t), format="png", data=png.reshape(-1))
        bag.write("/left/image_raw/compressed", "sensor_msgs/msg/CompressedImage", t, msg)
    bag.close()
    write_dvrk_json(T_ecm_rcm, tmp_path / "psm1-base.json", reference_frame="ECM", convention="opencv")
    save_opencv_yaml(CAMERA, tmp_path / "cam.yaml")
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    argv = [
        "import",
        "rosbag",
        str(tmp_path / "ros2bag"),
        "--camera",
        str(tmp_path / "cam.yaml"),
        "--arm",
        "PSM1",
        "--psm-base",
        f"PSM1={tmp_path / 'psm1-base.json'}",
        "-o",
        str(tmp_path / "rec.h5"),
    ]
    args = parser.parse_args(argv)
    assert args.run(args) == 0
    out = capsys.readouterr().out
    assert "psm1: local kinematics from /PSM1/local/measured_cp" in out
    assert "setup joints" not in out  # through a registration, not the setup joints
    rec = load_recording(tmp_path / "rec.h5", lazy_images=False)
    assert translation_error(rec.T_ecm_psm["psm1"], psm_pose(rec.time)).max() < 2 * TOL_M
    # PNG is lossless: the gray levels are OpenCV's BGR->gray of the frames exactly
    expected = [cv2.cvtColor(frame_image(k), cv2.COLOR_RGB2GRAY)[0, 0] for k in range(45)]
    np.testing.assert_array_equal(rec.images[:, 0, 0], expected)


def test_local_only_without_registration_and_two_image_topics(tmp_path):
    bag = BagWriter(tmp_path / "l.bag", 1)
    for t in KIN_TIMES[:20]:
        bag.pose("/PSM1/local/measured_cp", t, psm_pose(t)[0])
    for k, t in enumerate(FRAME_TIMES[:3]):
        bag.image("/left/image_raw", t, frame_image(k))
        bag.image("/right/image_raw", t, frame_image(k))
    bag.close()
    with pytest.raises(ParameterError, match=r"several image topics.*--image-topic"):
        import_dvrk_bag(tmp_path / "l.bag", psms=["PSM1"], camera=CAMERA)
    with pytest.raises(MissingStreamError, match=r"only local kinematics .*/SUJ/PSM1/measured_cp.*--psm-base"):
        import_dvrk_bag(tmp_path / "l.bag", psms=["PSM1"], camera=CAMERA, image_topic="/left/image_raw")


def test_stereo_bag_with_camera_file_needs_no_camera_info_topic(tmp_path):
    """A camera file and an image topic: the two camera_info topics are neither needed nor ambiguous."""
    bag = BagWriter(tmp_path / "stereo.bag", 1)
    for t in KIN_TIMES:
        bag.pose("/PSM1/measured_cp", t, psm_pose(t)[0])
    for k, t in enumerate(FRAME_TIMES):
        for side in ("left", "right"):
            bag.camera_info(f"/jhu_daVinci/{side}/camera_info", t, CAMERA)
            bag.image(f"/jhu_daVinci/{side}/image_raw", t, frame_image(k))
    bag.close()
    rec, _ = import_dvrk_bag(
        tmp_path / "stereo.bag", psms=["PSM1"], camera=CAMERA, image_topic="/jhu_daVinci/left/image_raw"
    )
    assert rec.images.shape == (45, 24, 32) and rec.camera == CAMERA
    with pytest.raises(ParameterError, match=r"several camera_info topics.*--camera-info-topic"):
        import_dvrk_bag(tmp_path / "stereo.bag", psms=["PSM1"], image_topic="/jhu_daVinci/left/image_raw")


def test_resize_keeps_the_aspect_ratio(tmp_path):
    bag = BagWriter(tmp_path / "square.bag", 1)
    for t in KIN_TIMES:
        bag.pose("/PSM1/measured_cp", t, psm_pose(t)[0])
    for t in FRAME_TIMES:
        bag.image("/left/image_raw", t, np.zeros((32, 32, 3), np.uint8))
    bag.close()
    big = Camera(CAMERA.K * [[2], [2], [1]], np.zeros(5), (64, 48))
    for size in (None, (16, 12)):  # --size cannot make 32x32 images fit a 64x48 calibration
        with pytest.raises(ValidationError, match="32x32 but the camera is calibrated at 64x48, another aspect") as err:
            import_dvrk_bag(tmp_path / "square.bag", psms=["PSM1"], camera=big, image_size=size)
        assert "--size" not in str(err.value)
    path = write_measured_bag(tmp_path / "r.bag", 1)
    with pytest.raises(ValidationError, match=r"16x16 changes the aspect ratio of the 32x24 images.*e\.g\. 16x12"):
        import_dvrk_bag(path, psms=["PSM1"], image_size=(16, 16))
    with pytest.raises(ValidationError, match="16x16 changes the aspect ratio of the 32x24 camera"):
        import_dvrk_bag(path, psms=["PSM1"], images=False, image_size=(16, 16))
    rec, _ = import_dvrk_bag(path, psms=["PSM1"], camera=big, image_size=(16, 12))  # 64x48 and 32x24: one shape
    assert rec.images.shape == (45, 12, 16) and rec.camera == big.resized((16, 12))
    rec, _ = import_dvrk_bag(path, psms=["PSM1"], image_size=(21, 16))  # 32x24 scaled by 2/3, rounded
    assert rec.images.shape == (45, 16, 21)


@pytest.mark.parametrize("ros", [1, 2])
def test_uncalibrated_camera_info_names_bag_topic_and_fix(tmp_path, ros):
    bag = BagWriter(bag_path(tmp_path, ros), ros)
    for t in KIN_TIMES:
        bag.pose("/PSM1/measured_cp", t, psm_pose(t)[0])
    for t in FRAME_TIMES:
        bag.camera_info("/camera/camera_info", t, CAMERA, calibrated=False)
    bag.close()
    with pytest.raises(MissingStreamError, match=r"run.*/camera/camera_info is an uncalibrated camera_info.*--camera"):
        import_dvrk_bag(bag_path(tmp_path, ros), psms=["PSM1"])
    rec, _ = import_dvrk_bag(bag_path(tmp_path, ros), psms=["PSM1"], camera=CAMERA)
    assert rec.camera == CAMERA and rec.time.size == 45


def test_no_images_takes_frame_times_from_the_image_stamps(tmp_path):
    bag = BagWriter(tmp_path / "images.bag", 1)
    for t in KIN_TIMES:
        bag.pose("/PSM1/measured_cp", t, psm_pose(t)[0])
    for k, t in enumerate(FRAME_TIMES):
        bag.image("/left/image_raw", t, frame_image(k))
    bag.close()
    rec, _ = import_dvrk_bag(tmp_path / "images.bag", psms=["PSM1"], camera=CAMERA, images=False)
    assert rec.images is None and rec.meta["frame_topic"] == "/left/image_raw"
    np.testing.assert_allclose(rec.time, FRAME_TIMES, rtol=0, atol=1e-9)


def test_single_arm_bag_with_the_default_arms_suggests_arm(tmp_path):
    path = write_measured_bag(tmp_path / "one.bag", 1)
    with pytest.raises(MissingStreamError, match=r"--topic PSM2/measured=TOPIC, or .*--arm PSM1 \(psms=\['PSM1'\]\)"):
        import_dvrk_bag(path)


def test_a_topic_given_for_a_role_of_another_type_is_refused_naming_both_types(tmp_path):
    """One topic in two roles (a pose stream and the camera's topics) is a one-line error, not a crash."""
    path = write_measured_bag(tmp_path / "roles.bag", 1)
    info, image = "/jhu_daVinci/left/camera_info", "/jhu_daVinci/left/image_raw"
    pose = "expected geometry_msgs/msg/PoseStamped or geometry_msgs/msg/TransformStamped"
    cases = [
        ({"topics": {"PSM1/measured": info}}, rf"{info} \(--topic PSM1/measured\) has type .*CameraInfo, {pose}"),
        ({"topics": {"ECM/measured": image}}, rf"{image} \(--topic ECM/measured\) has type .*/Image, {pose}"),
        ({"camera_info_topic": image}, rf"{image} \(--camera-info-topic\) has type .*Image, expected .*CameraInfo"),
        (
            {"kinematics": "joints", "topics": {"PSM1/joints": "/PSM1/measured_cp"}},
            r"\(--topic PSM1/joints\) has type .*PoseStamped, expected .*JointState",
        ),
    ]
    for options, message in cases:
        with pytest.raises(RecordingFormatError, match=message):
            import_dvrk_bag(path, psms=["PSM1"], **options)


def test_topic_overrides_take_the_arm_in_any_case_and_unknown_keys_are_refused(tmp_path):
    path = write_measured_bag(tmp_path / "keys.bag", 1, psm2=True)
    _, report = import_dvrk_bag(path, psms=["psm1"], topics={"psm1/measured": "/PSM2/measured_cp"})
    assert "psm1: measured kinematics from /PSM2/measured_cp" in report.line()
    for key in ("PSM1/meas", "PSM3/measured", "ECM/local"):
        with pytest.raises(ParameterError, match=rf"override '{key}' .*not one of PSM1/measured, .*, ECM/measured"):
            import_dvrk_bag(path, psms=["PSM1"], topics={key: "/PSM2/measured_cp"})


def test_time_options_are_checked_and_a_missing_stream_hint_names_that_stream(tmp_path):
    path = write_measured_bag(tmp_path / "opts.bag", 1)
    for bad in ({"max_gap_s": -1.0}, {"max_gap_s": float("nan")}, {"time_offset_s": float("nan")}):
        with pytest.raises(ParameterError, match=r"(max_gap_s|time_offset_s) .* is (-1\.0|nan); expected a"):
            import_dvrk_bag(path, psms=["PSM1"], **bad)
    with pytest.raises(MissingStreamError, match=r"no local kinematics topic for PSM1 .*--topic PSM1/local=TOPIC$"):
        import_dvrk_bag(path, psms=["PSM1"], kinematics="local")


def test_a_bad_quaternion_on_a_topic_gets_no_file_column_advice(tmp_path):
    bag = BagWriter(tmp_path / "q.bag", 1)
    ty = bag.ts.types
    for t in KIN_TIMES:
        zero = ty["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 0.0)
        pose = ty["geometry_msgs/msg/Pose"](position=ty["geometry_msgs/msg/Point"](0.0, 0.0, 0.1), orientation=zero)
        msg = ty["geometry_msgs/msg/PoseStamped"](header=bag._header(t), pose=pose)
        bag.write("/PSM1/measured_cp", "geometry_msgs/msg/PoseStamped", t, msg)
    for t in FRAME_TIMES:
        bag.camera_info("/camera/camera_info", t, CAMERA)
    bag.close()
    with pytest.raises(RecordingFormatError, match=r"/PSM1/measured_cp: quaternion 0 has norm 0, expected 1") as err:
        import_dvrk_bag(tmp_path / "q.bag", psms=["PSM1"])
    assert "column" not in str(err.value)

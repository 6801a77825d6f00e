"""Camera model: projection and Jacobians against OpenCV, undistortion, calibration files."""

import cv2
import numpy as np
import pytest

from handeye_opt.camera import (
    Camera,
    load_camera,
    load_opencv_yaml,
    load_ros_yaml,
    save_opencv_yaml,
    save_ros_yaml,
)
from handeye_opt.errors import RecordingFormatError, ValidationError

K = np.array([[1643.55, 0.0, 833.84], [0.0, 1632.81, 657.99], [0.0, 0.0, 1.0]])
DIST5 = np.array([-0.4044, 0.5816, -0.00498, 0.00232, -0.2155])


def points(rng, n=200):
    """Points in front of the camera spanning the view (normalised coordinates up to ~0.6)."""
    z = rng.uniform(0.05, 0.4, n)
    return np.column_stack([rng.uniform(-0.55, 0.55, n) * z, rng.uniform(-0.4, 0.4, n) * z, z])


@pytest.mark.parametrize("n_coeffs", [0, 4, 5, 8, 12])
def test_projection_matches_opencv(n_coeffs):
    rng = np.random.default_rng(n_coeffs)
    dist = np.concatenate([DIST5, rng.normal(0, 0.01, 7)])[:n_coeffs]
    cam = Camera(K, dist, (1920, 1080))
    P = points(rng)
    ref, jac = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K, dist)
    uv, J = cam.project_with_jacobian(P)
    assert np.abs(uv - ref.reshape(-1, 2)).max() < 1e-9
    # with rvec = 0 and tvec = 0, OpenCV's d(uv)/d(tvec) is d(uv)/d(point): columns 3..5
    assert np.abs(J - jac[:, 3:6].reshape(-1, 2, 3)).max() < 1e-6 * np.abs(J).max()


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(1)
    cam = Camera(K, DIST5, (1920, 1080))
    P = points(rng, 50)
    _, J = cam.project_with_jacobian(P)
    h = 1e-7
    J_fd = np.stack([(cam.project(P + h * e) - cam.project(P - h * e)) / (2 * h) for e in np.eye(3)], axis=-1)
    assert np.abs(J - J_fd).max() < 1e-5 * np.abs(J).max()


def test_behind_camera_is_nan_and_shape_checked():
    cam = Camera(K, DIST5, (1920, 1080))
    uv = cam.project(np.array([[0.0, 0.0, -0.1], [0.0, 0.0, 0.0], [0.01, 0.0, 0.1]]))
    assert np.isnan(uv[:2]).all() and np.isfinite(uv[2]).all()
    with pytest.raises(ValidationError, match=r"points_cam: shape \(3,\)"):
        cam.project(np.zeros(3))


def test_undistort_inverts_projection():
    rng = np.random.default_rng(2)
    cam = Camera(K, DIST5, (1920, 1080))
    P = points(rng)
    normalised = cam.undistort_points(cam.project(P), normalized=True)
    assert np.abs(normalised - P[:, :2] / P[:, 2:]).max() < 1e-9


def test_whole_sizes_given_as_floats_are_accepted_and_fractional_resizes_refused():
    assert Camera(K, DIST5, (640.0, np.float32(480))).image_size == (640, 480)
    with pytest.raises(ValidationError, match="whole pixels"):
        Camera(K, DIST5, (1920, 1080)).resized((640.5, 360))


def test_resized_keeps_pixel_centres():
    cam = Camera(K, DIST5, (1920, 1080))
    small = cam.resized((640, 360))
    P = points(np.random.default_rng(3))
    expected = (cam.project(P) + 0.5) / 3.0 - 0.5
    assert np.abs(small.project(P) - expected).max() < 1e-9


@pytest.mark.parametrize(
    "K_bad, dist_bad, size_bad, message",
    [
        (np.eye(2), DIST5, (640, 480), "camera/K: shape"),
        (np.diag([-1.0, 1.0, 1.0]), DIST5, (640, 480), "focal lengths must be positive"),
        (K + np.array([[0, 1.0, 0], [0, 0, 0], [0, 0, 0]]), DIST5, (640, 480), "no skew"),
        (K, np.zeros(6), (640, 480), "camera/dist: 6 coefficients"),
        (K, DIST5, (0, 480), "camera/image_size"),
        # a fractional size was truncated to 640x479, shifting the image's border tests by a pixel row
        (K, DIST5, (640, 479.5), r"camera/image_size: \(640, 479.5\), expected \(width, height\) in whole pixels"),
        (K, DIST5, (640, np.nan), "camera/image_size"),
        (K, DIST5, (640,), "camera/image_size"),
        (K, DIST5, "640x480", "camera/image_size"),
        (K, [-0.4, np.nan, 0.0, 0.0, 0.0], (1920, 1080), r"camera/dist: \[-0.4, nan, .* is not finite"),
        # k1 = -2 folds back 447 px from the centre, well inside the image: undistortion came back 1100 px off
        (K, [-2.0, 0.0, 0.0, 0.0, 0.0], (1920, 1080), r"folds back at 447 px .* inside the 1920x1080 image"),
    ],
)
def test_bad_camera_rejected(K_bad, dist_bad, size_bad, message):
    with pytest.raises(ValidationError, match=message):
        Camera(K_bad, dist_bad, size_bad)


def test_yaml_round_trips(tmp_path):
    cam = Camera(K, DIST5, (1920, 1080))
    save_opencv_yaml(cam, tmp_path / "cv.yaml")
    assert load_opencv_yaml(tmp_path / "cv.yaml") == cam
    assert load_camera(tmp_path / "cv.yaml") == cam
    save_ros_yaml(cam, tmp_path / "ros.yaml", camera_name="left")
    assert load_ros_yaml(tmp_path / "ros.yaml") == cam
    assert load_camera(tmp_path / "ros.yaml") == cam


def test_ros_camera_info_message_dump(tmp_path):
    text = f"height: 1080\nwidth: 1920\ndistortion_model: plumb_bob\nd: {DIST5.tolist()}\nk: {K.reshape(-1).tolist()}\n"
    (tmp_path / "info.yaml").write_text(text)
    assert load_ros_yaml(tmp_path / "info.yaml") == Camera(K, DIST5, (1920, 1080))


def test_bad_camera_files(tmp_path):
    with pytest.raises(RecordingFormatError, match="no such camera file"):
        load_camera(tmp_path / "missing.yaml")
    (tmp_path / "a.yaml").write_text("image_width: 640\nimage_height: 480\n")
    with pytest.raises(RecordingFormatError, match="camera_matrix"):
        load_ros_yaml(tmp_path / "a.yaml")
    (tmp_path / "b.yaml").write_text("camera_matrix: {data: [1, 2, 3]}\nimage_width: 640\nimage_height: 480\n")
    with pytest.raises(RecordingFormatError, match=r"camera_matrix \(or K\) has 3 numbers, expected 9"):
        load_ros_yaml(tmp_path / "b.yaml")
    (tmp_path / "c.yaml").write_text("a: [1, 2\n")
    with pytest.raises(RecordingFormatError, match="not valid YAML"):
        load_ros_yaml(tmp_path / "c.yaml")
    (tmp_path / "d.yaml").write_text(
        "image_width: 640\nimage_height: 480\ndistortion_model: equidistant\n"
        "camera_matrix: {data: [500, 0, 320, 0, 500, 240, 0, 0, 1]}\n"
    )
    with pytest.raises(RecordingFormatError, match="equidistant"):
        load_ros_yaml(tmp_path / "d.yaml")
    (tmp_path / "e.yaml").write_text(  # K transposed: the principal point in the bottom row
        "image_width: 640\nimage_height: 480\ncamera_matrix: {data: [500, 0, 0, 0, 500, 0, 320, 240, 1]}\n"
    )
    with pytest.raises(ValidationError, match=r"e\.yaml: camera/K: expected \[\[fx, 0, cx\]"):
        load_ros_yaml(tmp_path / "e.yaml")
    save_opencv_yaml(Camera(K, DIST5, (1920, 1080)), tmp_path / "f.yaml")
    text = (tmp_path / "f.yaml").read_text()
    (tmp_path / "f.yaml").write_text(text.replace("1920", "0", 1))
    with pytest.raises(ValidationError, match=r"f\.yaml: camera/image_size"):
        load_camera(tmp_path / "f.yaml")


def test_opencv_xml_and_a_byte_order_mark(tmp_path):
    camera = Camera(K, DIST5, (1920, 1080))
    fs = cv2.FileStorage(str(tmp_path / "c.xml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 1920)
    fs.write("image_height", 1080)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", DIST5.reshape(1, -1))
    fs.release()
    assert load_camera(tmp_path / "c.xml") == camera
    save_opencv_yaml(camera, tmp_path / "c.yaml")
    (tmp_path / "bom.yaml").write_bytes(b"\xef\xbb\xbf" + (tmp_path / "c.yaml").read_bytes())
    try:
        assert load_camera(tmp_path / "bom.yaml") == camera  # an OpenCV that skips the mark
    except RecordingFormatError as exc:
        assert "bom.yaml: starts with a UTF-8 byte-order mark" in str(exc) and "remove it" in str(exc)


HAND_WRITTEN_OPENCV = """image_width: 1920
image_height: 1080
camera_matrix: !!opencv-matrix
  rows: 3
  cols: 3
  dt: d
  data: [1643.55, 0., 833.84, 0., 1632.81, 657.99, 0., 0., 1.]
distortion_coefficients: !!opencv-matrix
  rows: 1
  cols: 5
  dt: d
  data: [-0.4044, 0.5816, -0.00498, 0.00232, -0.2155]
"""


def test_an_opencv_yaml_without_its_header_line_is_told_to_add_it(tmp_path):
    camera = Camera(K, DIST5, (1920, 1080))
    save_opencv_yaml(camera, tmp_path / "c.yaml")
    written = (tmp_path / "c.yaml").read_text()
    assert written.startswith("%YAML")
    headerless = {"cut.yaml": written.split("\n", 1)[1], "hand.yaml": HAND_WRITTEN_OPENCV}  # cut: keeps its ---
    for name, text in headerless.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(RecordingFormatError) as exc:
            load_camera(tmp_path / name)
        message = str(exc.value)
        assert message.startswith(f"{tmp_path / name}: ") and "not valid YAML" not in message
        assert "!!opencv-matrix" in message and "lacks the %YAML:1.0 first line" in message
        assert message.endswith("add %YAML:1.0 as its first line")
        (tmp_path / f"fixed_{name}").write_text("%YAML:1.0\n" + text)  # the fix the message gives works
        assert load_camera(tmp_path / f"fixed_{name}") == camera
    # a ROS YAML has no header and is still read as one; a file PyYAML cannot parse is still "not valid YAML"
    save_ros_yaml(camera, tmp_path / "ros.yaml")
    assert load_camera(tmp_path / "ros.yaml") == camera
    (tmp_path / "bad.yaml").write_text(HAND_WRITTEN_OPENCV.replace("data: [1643.55", "data: [[1643.55"))
    with pytest.raises(RecordingFormatError, match=r"bad\.yaml: not valid YAML \("):
        load_camera(tmp_path / "bad.yaml")


@pytest.mark.parametrize(("save", "load"), [(save_ros_yaml, load_ros_yaml), (save_opencv_yaml, load_opencv_yaml)])
def test_image_sizes_are_whole_pixels_written_as_integers_or_floats(tmp_path, save, load):
    # OpenCV's FileStorage reads a number as a double: int() cut 1920.5 to 1920 silently
    camera = Camera(K, DIST5, (1920, 1080))
    save(camera, tmp_path / "c.yaml")
    text = (tmp_path / "c.yaml").read_text()
    (tmp_path / "f.yaml").write_text(text.replace("image_width: 1920", "image_width: 1920.0"))
    assert load(tmp_path / "f.yaml") == camera
    (tmp_path / "h.yaml").write_text(text.replace("image_width: 1920", "image_width: 1920.5"))
    with pytest.raises(RecordingFormatError, match=r"h\.yaml: image_width is 1920\.5, expected a whole number"):
        load(tmp_path / "h.yaml")


def test_a_camera_file_not_in_utf8_is_said_to_be_so(tmp_path):
    save_ros_yaml(Camera(K, DIST5, (1920, 1080)), tmp_path / "r.yaml")
    (tmp_path / "u.yaml").write_bytes((tmp_path / "r.yaml").read_text().encode("utf-16"))
    with pytest.raises(RecordingFormatError, match=r"u\.yaml: not UTF-8 text .*re-save it as UTF-8"):
        load_camera(tmp_path / "u.yaml")


def test_a_camera_file_with_its_principal_point_off_the_image_is_warned_of(tmp_path, caplog):
    # intrinsics of 1920x1080 frames under a 640x360 image size: accepted silently before
    save_opencv_yaml(Camera(np.array([[1400.0, 0, 834], [0, 1400, 658], [0, 0, 1]]), DIST5, (640, 360)),
                     tmp_path / "c.yaml")  # fmt: skip
    load_camera(tmp_path / "c.yaml")
    assert "principal point (834.0, 658.0) px lies outside its 640x360 image" in caplog.text
    caplog.clear()
    load_camera(save_opencv_yaml(Camera(K, DIST5, (1920, 1080)), tmp_path / "ok.yaml") or tmp_path / "ok.yaml")
    assert "principal point" not in caplog.text

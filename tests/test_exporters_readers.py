"""Reading exported files back: malformed files are one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handeye_opt.errors import RecordingFormatError, ValidationError
from handeye_opt.exporters import read_csv, read_dvrk_json, read_opencv_yaml, read_ros_static_yaml
from handeye_opt.exporters.formats import CSV_COLUMNS
from handeye_opt.exporters.readers import read_psm_base


def test_read_csv_of_a_header_without_rows_is_no_data(tmp_path):
    path = tmp_path / "h.csv"
    path.write_text("# T_cam_ecm per frame, opencv camera convention, metres\n" + ",".join(CSV_COLUMNS) + "\n")
    with pytest.raises(RecordingFormatError, match=r"h\.csv: no data rows after the header \(line 2\)"):
        read_csv(path)


@pytest.mark.parametrize(
    "rows, message",
    [
        (["0,0.0,nan,0,0,0,0,0,1"], r"line 3: translation is not finite"),
        (["0,0.0,0,0,0,0,0,0,1", "0,0.1,0,0,0,0,0,0,1"], r"line 4: frame number does not follow"),
        (["-1,0.0,0,0,0,0,0,0,1"], r"line 3: frame number is negative"),
        (["0,0.5,0,0,0,0,0,0,1", "1,,0,0,0,0,0,0,1", "2,0.5,0,0,0,0,0,0,1"], r"line 5: time does not follow"),
    ],
)
def test_read_csv_refuses_rows_no_export_writes(tmp_path, rows, message):
    path = tmp_path / "bad.csv"
    path.write_text("# T_cam_ecm\n" + ",".join(CSV_COLUMNS) + "\n" + "\n".join(rows) + "\n")
    with pytest.raises(RecordingFormatError, match=message):
        read_csv(path)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("x", ".nan", r"transform/translation/x is nan, expected a finite number"),
        ("x", "true", r"transform/translation/x is True, expected a finite number"),
        ("frame_id", "null", r"header/frame_id is None, expected a frame name"),
        ("frame_id", "[a, b]", r"header/frame_id is \['a', 'b'\], expected a frame name"),
    ],
)
def test_read_ros_static_yaml_refuses_values_that_are_not_a_transform(tmp_path, field, value, message):
    fields = {"x": "0.1", "frame_id": "ECM"} | {field: value}
    path = tmp_path / "tf.yaml"
    path.write_text(
        f"header: {{frame_id: {fields['frame_id']}}}\nchild_frame_id: camera_optical\n"
        f"transform:\n  translation: {{x: {fields['x']}, y: 0.0, z: 0.0}}\n"
        "  rotation: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}\n"
    )
    with pytest.raises(RecordingFormatError, match=message):
        read_ros_static_yaml(path)


@pytest.mark.parametrize("entry", ["true", '"1"'])
def test_read_dvrk_json_refuses_entries_that_are_not_numbers(tmp_path, entry):
    rows = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    text = json.dumps({"base-frame": {"reference-frame": "ECM", "transform": rows}}).replace("1]", f"{entry}]", 1)
    (tmp_path / "b.json").write_text(text)
    with pytest.raises(RecordingFormatError, match=r"b\.json: base-frame/transform is not a 4x4 matrix of numbers"):
        read_dvrk_json(tmp_path / "b.json")


def test_a_psm_base_in_millimetres_or_in_the_camera_is_refused(tmp_path):
    T = np.eye(4)
    T[:3, 3] = [150.0, 20.0, -80.0]  # mm: used as metres it put the base 172 m away
    (tmp_path / "mm.json").write_text(json.dumps({"base-frame": {"reference-frame": "ECM", "transform": T.tolist()}}))
    with pytest.raises(ValidationError, match=r"mm\.json: base-frame/transform: median translation 171\.2 m"):
        read_psm_base(tmp_path / "mm.json")
    T[:3, 3] *= 1e-3
    (tmp_path / "reg.json").write_text(
        json.dumps({"base-frame": {"reference-frame": "camera", "transform": T.tolist()}})
    )
    with pytest.raises(ValidationError, match=r"reference-frame is 'camera': this base-frame is in the camera"):
        read_psm_base(tmp_path / "reg.json")
    (tmp_path / "ok.json").write_text(json.dumps({"base-frame": {"reference-frame": "ECM", "transform": T.tolist()}}))
    np.testing.assert_array_equal(read_psm_base(tmp_path / "ok.json"), T)


def test_deeply_nested_json_is_a_format_error_not_a_recursion_traceback(tmp_path):
    (tmp_path / "deep.json").write_text("[" * 100_000)
    with pytest.raises(RecordingFormatError, match="nested too deeply"):
        read_dvrk_json(tmp_path / "deep.json")


@pytest.mark.parametrize("text", ["", "garbage: [", "%YAML:1.0\n---\nT_cam_ecm: 3\n"])
def test_read_opencv_yaml_of_bad_text_is_a_format_error(tmp_path, text):
    (tmp_path / "c.yaml").write_text(text)
    with pytest.raises(RecordingFormatError, match=r"c\.yaml: (not a readable OpenCV FileStorage|no 4x4 matrix)"):
        read_opencv_yaml(tmp_path / "c.yaml")

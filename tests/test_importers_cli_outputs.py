"""The import commands' outputs: refused before the import when they name a file it reads; options that
would be ignored are refused."""

from __future__ import annotations

import numpy as np
import pytest
from test_importers_jigsaws_video_cameras import cli, write_jigsaws, write_video

from handeye_opt.camera import Camera, save_opencv_yaml
from handeye_opt.errors import OutputError, ParameterError, ValidationError


@pytest.fixture()
def camera_file(tmp_path):
    camera = Camera(np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]]), np.zeros(5), (64, 48))
    save_opencv_yaml(camera, tmp_path / "cam.yaml")
    return tmp_path / "cam.yaml"


def test_an_import_refuses_to_write_over_what_it_reads(tmp_path, camera_file):
    write_jigsaws(tmp_path / "k.txt", "row", lines=12)
    before = (tmp_path / "k.txt").read_bytes()
    with pytest.raises(OutputError, match="is the input"):
        cli(["import", "jigsaws", str(tmp_path / "k.txt"), "--camera", str(camera_file), "-o", str(tmp_path / "k.txt")])
    assert (tmp_path / "k.txt").read_bytes() == before
    camera = camera_file.read_bytes()
    with pytest.raises(OutputError, match="is the input"):
        cli(["import", "camera", str(camera_file), "--to", "ros", "-o", str(camera_file)])
    assert camera_file.read_bytes() == camera


def test_video_into_a_recording_refuses_a_camera_it_would_ignore(tmp_path, camera_file):
    # the frames take the recording's camera; --camera was ignored and the size error then advised it
    write_video(tmp_path / "v.avi")
    write_jigsaws(tmp_path / "k.txt", "row", lines=12)
    recording = str(tmp_path / "k.h5")
    assert cli(["import", "jigsaws", str(tmp_path / "k.txt"), "--camera", str(camera_file), "-o", recording]) == 0
    with pytest.raises(ParameterError, match="--camera is for a new recording"):
        cli(["import", "video", str(tmp_path / "v.avi"), "--into", recording, "--camera", str(camera_file)])


def test_a_camera_is_written_only_under_a_name_it_is_read_back_by(tmp_path, camera_file):
    # -o cam.ini wrote ROS YAML that every reader then took for an INI file ("not an INI file")
    with pytest.raises(ValidationError, match=r"-o .*cam.ini: the camera is written as ros YAML.*\.yaml or \.yml"):
        cli(["import", "camera", str(camera_file), "--to", "ros", "-o", str(tmp_path / "cam.ini")])
    assert not (tmp_path / "cam.ini").exists()
    assert cli(["import", "camera", str(camera_file), "--to", "ros", "-o", str(tmp_path / "ros.YML")]) == 0


def test_an_image_size_beyond_any_camera_is_refused_before_opencv_allocates_it(tmp_path, capsys):
    write_video(tmp_path / "v.avi")
    with pytest.raises(SystemExit):  # argparse: the usage line and the reason, status 2
        cli(["import", "video", str(tmp_path / "v.avi"), "--size", "99999999x99999999", "-o", str(tmp_path / "r.h5")])
    assert "at most 16384 px a side" in capsys.readouterr().err

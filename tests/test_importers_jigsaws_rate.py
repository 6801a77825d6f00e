"""A JIGSAWS import pairs kinematics line i with video frame i at 30 Hz: a video at another rate is refused."""

from __future__ import annotations

import numpy as np
import pytest
from test_importers_jigsaws_video_cameras import write_jigsaws, write_video

from handeye_opt.camera import Camera
from handeye_opt.errors import ValidationError
from handeye_opt.importers.jigsaws import jigsaws_recording, read_jigsaws_kinematics
from handeye_opt.importers.video import read_video

CAMERA = Camera(np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]]), np.zeros(5), (64, 48))


def test_a_video_at_another_frame_rate_is_refused(tmp_path):
    # 60 fps frames were paired one to one with the 30 Hz kinematics, and the import said "dropped nothing"
    kinematics = read_jigsaws_kinematics(write_jigsaws(tmp_path / "k.txt", "row", lines=12))
    fast = read_video(write_video(tmp_path / "v.avi"), fps=60.0)
    with pytest.raises(ValidationError, match=r"v.avi: 60 fps, but JIGSAWS kinematics are 30 Hz"):
        jigsaws_recording(kinematics, CAMERA, video=fast)
    ntsc = read_video(tmp_path / "v.avi", fps=29.97)  # within 2 %: the same video
    assert jigsaws_recording(kinematics, CAMERA, video=ntsc)[0].n_frames == 12

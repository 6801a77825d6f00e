"""The recording: validation of every field, the HDF5 file (round trip, versions, atomic writes), slicing."""

import dataclasses
import os
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest
from synthetic import synthetic_recording

from handeye_opt import Target, Truth, load_recording, save_recording, solve
from handeye_opt.errors import MissingStreamError, RecordingFormatError, ValidationError
from handeye_opt.geometry import transform_points
from handeye_opt.h5file import USERBLOCK_BYTES
from handeye_opt.methods import get_method
from handeye_opt.recording_io import ImageStack


@pytest.fixture()
def rec():
    return synthetic_recording(40, seed=1, miss_rate=0.2)


def with_keypoint(rec, name, **changes):
    kp = dataclasses.replace(rec.keypoints[name], **changes)
    return dataclasses.replace(rec, keypoints={**rec.keypoints, name: kp})


def test_round_trip_is_exact(rec, tmp_path):
    rng = np.random.default_rng(0)
    full = dataclasses.replace(
        rec,
        T_base_ecm=rec.T_ecm_psm["psm1"],
        images=rng.integers(0, 256, (40, 18, 32), dtype=np.uint8),
        target=Target(rec.T_ecm_psm["psm2"], np.arange(40) % 3 != 0),
        scope_axis_ecm=[0.0, np.sin(np.radians(30)), np.cos(np.radians(30))],
        meta={"note": "x", "n": [1, 2]},
    )
    path = save_recording(full, tmp_path / "rec.h5")
    back = load_recording(path)
    assert back.name == full.name and dict(back.meta) == {"note": "x", "n": [1, 2]}
    assert np.array_equal(back.time, full.time) and back.camera == full.camera
    for psm in full.T_ecm_psm:
        assert np.array_equal(back.T_ecm_psm[psm], full.T_ecm_psm[psm])
    for name, kp in full.keypoints.items():
        b = back.keypoints[name]
        assert np.array_equal(b.pixels, kp.pixels, equal_nan=True)
        assert np.array_equal(b.confidence, kp.confidence) and b.psm == kp.psm
        assert np.array_equal(b.offset, kp.offset)
        assert np.array_equal(back.truth.keypoints[name], full.truth.keypoints[name], equal_nan=True)
    assert np.array_equal(back.T_base_ecm, full.T_base_ecm)
    assert np.array_equal(back.target.valid, full.target.valid)
    assert np.array_equal(back.target.T_cam_target, full.target.T_cam_target, equal_nan=True)
    assert np.array_equal(back.truth.T_cam_ecm, full.truth.T_cam_ecm)
    assert np.allclose(back.scope_axis_ecm, full.scope_axis_ecm)
    assert isinstance(back.images, ImageStack)
    assert np.array_equal(np.asarray(back.images), full.images)
    assert np.array_equal(back.images[7], full.images[7])
    with h5py.File(path) as fh:
        assert fh.attrs["schema_version"] == 1
        assert fh["images"].chunks == (1, 18, 32) and fh["images"].compression == "gzip"


def test_slicing_and_frames(rec, tmp_path):
    part = rec[10:20]
    assert part.n_frames == 10 and np.array_equal(part.time, rec.time[10:20])
    assert np.array_equal(part.truth.T_cam_ecm, rec.truth.T_cam_ecm[10:20])
    part.validate()
    frames = list(rec.frames())
    assert [f.index for f in frames] == list(range(40))
    f = frames[5]
    assert f.keypoint_names == ("psm1_tip", "psm2_tip")
    assert np.allclose(f.points_ecm[0], transform_points(rec.T_ecm_psm["psm1"][5], rec.keypoints["psm1_tip"].offset))
    assert np.array_equal(f.pixels[1], rec.keypoints["psm2_tip"].pixels[5], equal_nan=True)
    with pytest.raises(TypeError, match="slice"):
        rec[3]
    images = np.random.default_rng(1).integers(0, 256, (40, 6, 8), dtype=np.uint8)
    path = save_recording(dataclasses.replace(rec, images=images), tmp_path / "r.h5")
    lazy = load_recording(path)[5:30:5]
    assert np.array_equal(np.asarray(lazy.images), images[5:30:5])
    assert np.array_equal(lazy.frame(2, images=True).image, images[15])


def test_require_names_the_stream(rec):
    rec.require("kinematics", "keypoints", "truth")
    with pytest.raises(MissingStreamError, match="method x needs stream 'T_base_ecm'"):
        rec.require("T_base_ecm", by="method x")


# --------------------------------------------------------------------------- validation errors


def test_validation_errors(rec):
    n = rec.n_frames
    T = rec.T_ecm_psm["psm1"]
    cases = []
    cases.append(
        (
            dataclasses.replace(rec, T_ecm_psm={**rec.T_ecm_psm, "psm1": T[:, :3]}),
            r"kinematics/T_ecm_psm/psm1: shape \(40, 3, 4\)",
        )
    )
    bad = T.copy()
    bad[7, 1, 3] = np.nan
    cases.append(
        (dataclasses.replace(rec, T_ecm_psm={**rec.T_ecm_psm, "psm1": bad}), "T_ecm_psm/psm1 at frame 7: contains NaN")
    )
    bad = T.copy()
    bad[9, :3, :3] = bad[9, :3, :3] @ np.diag([1.0, 1.0 + 1e-5, 1.0])
    cases.append(
        (
            dataclasses.replace(rec, T_ecm_psm={**rec.T_ecm_psm, "psm1": bad}),
            "psm1 at frame 9: rotation is not orthonormal",
        )
    )
    time_bad = rec.time.copy()
    time_bad[12] = time_bad[11]
    cases.append((dataclasses.replace(rec, time=time_bad), "time at frame 12: .* does not increase"))
    cases.append(
        (dataclasses.replace(rec, time=rec.time * 1e3), r"time: median frame interval 33.33 s, .* milliseconds")
    )
    conf = rec.keypoints["psm1_tip"].confidence.copy()
    conf[4] = 1.5
    cases.append(
        (with_keypoint(rec, "psm1_tip", confidence=conf), "keypoints/psm1_tip/confidence at frame 4: 1.5 is outside")
    )
    cases.append((with_keypoint(rec, "psm1_tip", psm="psm3"), "names PSM 'psm3', which has no kinematics"))
    cases.append(
        (
            with_keypoint(rec, "psm2_tip", pixels=rec.keypoints["psm2_tip"].pixels[:-1]),
            r"psm2_tip/pixels: shape \(39, 2\), expected \(40, 2\)",
        )
    )
    px = rec.keypoints["psm2_tip"].pixels.copy()
    px[3] = [np.inf, 1.0]
    cases.append((with_keypoint(rec, "psm2_tip", pixels=px), "psm2_tip/pixels at frame 3: inf"))
    cases.append((dataclasses.replace(rec, T_base_ecm=T[:-2]), r"kinematics/T_base_ecm: shape \(38, 4, 4\)"))
    cases.append(
        (dataclasses.replace(rec, truth=Truth(rec.truth.T_cam_ecm[:5])), r"truth/T_cam_ecm: shape \(5, 4, 4\)")
    )
    # truth the scorer would use wrongly: a hand-eye in mm, clean pixels normalised, arms or keypoints renamed
    he_mm = rec.truth.T_cam_ecm.copy()
    he_mm[:, :3, 3] = [3.0, -2.0, 1.5]  # mm
    cases.append((dataclasses.replace(rec, truth=dataclasses.replace(rec.truth, T_cam_ecm=he_mm)),
                  r"truth/T_cam_ecm: median translation 3\.905 m, beyond the 1 m .* millimetres"))  # fmt: skip
    clean = {name: px / np.array([1920.0, 1080.0]) for name, px in rec.truth.keypoints.items()}
    cases.append((dataclasses.replace(rec, truth=dataclasses.replace(rec.truth, keypoints=clean)),
                  r"truth/keypoints/psm1_tip: every detection within 1\.5 px of the origin .* normalised"))  # fmt: skip
    renamed = {"psm7" if psm == "psm2" else psm: T_psm for psm, T_psm in rec.truth.T_ecm_psm.items()}
    cases.append((dataclasses.replace(rec, truth=dataclasses.replace(rec.truth, T_ecm_psm=renamed)),
                  r"truth/T_ecm_psm: no truth for arm 'psm2' of the recording \(truth has "))  # fmt: skip
    renamed = {"psm9_tip" if name == "psm1_tip" else name: px for name, px in rec.truth.keypoints.items()}
    cases.append((dataclasses.replace(rec, truth=dataclasses.replace(rec.truth, keypoints=renamed)),
                  r"truth/keypoints: no truth for keypoint 'psm1_tip' of the recording"))  # fmt: skip
    cases.append((dataclasses.replace(rec, images=np.zeros((n, 4, 4), np.float32)), "images: .* uint8"))
    tgt = T.copy()
    tgt[6, :3, :3] *= 1.01
    cases.append((dataclasses.replace(rec, target=Target(tgt, np.ones(n, bool))), "target/T_cam_target at frame 6"))
    cases.append((dataclasses.replace(rec, scope_axis_ecm=[0.0, 0.0, 2.0]), "rig/scope_axis_ecm"))
    in_mm = T.copy()
    in_mm[:, :3, 3] *= 1000.0
    cases.append(
        (
            dataclasses.replace(rec, T_ecm_psm={**rec.T_ecm_psm, "psm1": in_mm}),
            r"T_ecm_psm/psm1: median translation .* m, beyond the 2 m .* look like millimetres: .*divide by 1000",
        )
    )
    base_mm = T.copy()
    base_mm[:, :3, 3] = [400.0, 0.0, 0.0]
    cases.append((dataclasses.replace(rec, T_base_ecm=base_mm), "T_base_ecm: median translation 400 m"))
    target_mm = np.repeat(np.eye(4)[None], n, axis=0)
    target_mm[:, 2, 3] = 150.0
    cases.append(
        (dataclasses.replace(rec, target=Target(target_mm, np.ones(n, bool))),
         r"T_cam_target: median translation 150 m.* look like millimetres: .*\(divide by 1000\)")
    )  # fmt: skip
    target_cm = target_mm.copy()
    target_cm[:, 2, 3] = 15.0  # a board at 15 cm: the hint named millimetres alone
    cases.append(
        (dataclasses.replace(rec, target=Target(target_cm, np.ones(n, bool))),
         r"T_cam_target: median translation 15 m.* millimetres or centimetres: .*divide by 1000, or by 100")
    )  # fmt: skip
    cases.append((with_keypoint(rec, "psm1_tip", offset=np.array([0.0, 0.0, 10.2])), "psm1_tip/offset: .*millimetres"))
    size = np.array(rec.camera.image_size, dtype=float)
    px = rec.keypoints["psm1_tip"].pixels
    cases.append((with_keypoint(rec, "psm1_tip", pixels=px / size), "psm1_tip/pixels: .* look like normalised"))
    cases.append(
        (with_keypoint(rec, "psm1_tip", pixels=px + 5 * size), r"psm1_tip/pixels: median detection at .*image")
    )
    for bad_rec, message in cases:
        with pytest.raises(ValidationError, match=message):
            bad_rec.validate()


def test_invalid_target_rows_are_ignored(rec):
    tgt = rec.T_ecm_psm["psm1"].copy()
    tgt[6, :3, :3] *= 1.01  # garbage where the board was not seen
    valid = np.ones(rec.n_frames, bool)
    valid[6] = False
    dataclasses.replace(rec, target=Target(tgt, valid)).validate()


def edit(path):
    """Open a sealed file for editing as another tool would: the seal is dropped (the file is foreign)."""
    with open(path, "r+b") as fh:
        fh.write(b"\0" * USERBLOCK_BYTES)
    return h5py.File(path, "a")


def test_modified_sealed_file_is_rejected(rec, tmp_path):
    path = save_recording(rec, tmp_path / "r.h5")
    data = bytearray(path.read_bytes())
    data[-100] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingFormatError, match="checksum mismatch"):
        load_recording(path)


def test_foreign_file_that_crashes_hdf5_is_rejected(rec, tmp_path, monkeypatch):
    """A file without a seal is looked at in a subprocess first; if that dies, loading is refused."""
    from handeye_opt import h5file

    path = save_recording(rec, tmp_path / "r.h5")
    edit(path).close()
    monkeypatch.setattr(h5file, "_PROBE", "import os, signal; os.kill(os.getpid(), signal.SIGSEGV)  # {mem}")
    with pytest.raises(RecordingFormatError, match="crashes the HDF5 library"):
        load_recording(path)


def test_load_errors(rec, tmp_path):
    with pytest.raises(RecordingFormatError, match="no such file"):
        load_recording(tmp_path / "nothing.h5")
    (tmp_path / "text.h5").write_text("not hdf5")
    with pytest.raises(RecordingFormatError, match="not a readable HDF5"):
        load_recording(tmp_path / "text.h5")
    path = save_recording(rec, tmp_path / "r.h5")
    with edit(path) as fh:
        fh.attrs["schema_version"] = 99
    with pytest.raises(RecordingFormatError, match="schema_version 99 is not supported"):
        load_recording(path)
    path = save_recording(rec, tmp_path / "r2.h5")
    with edit(path) as fh:
        fh.attrs["format"] = "something else"
    with pytest.raises(RecordingFormatError, match="format attribute"):
        load_recording(path)
    path = save_recording(rec, tmp_path / "r3.h5")
    with edit(path) as fh:
        del fh["time"]
    with pytest.raises(RecordingFormatError, match="dataset 'time' is missing"):
        load_recording(path)
    path = save_recording(rec, tmp_path / "r4.h5")
    with edit(path) as fh:
        column = fh["time"][()][:, None]
        del fh["time"]
        fh["time"] = column
    with pytest.raises(RecordingFormatError, match=r"dataset 'time' has shape \(40, 1\), expected \(N,\)"):
        load_recording(path, validate=False)  # as `handeye-opt info` reads it


def test_target_flags_written_as_integers_read_as_flags(rec, tmp_path):
    n = rec.n_frames
    valid = np.arange(n) % 3 != 0
    with_target = dataclasses.replace(rec, target=Target(np.repeat(np.eye(4)[None], n, axis=0), valid))
    path = save_recording(with_target, tmp_path / "t.h5")
    with edit(path) as fh:
        del fh["target/valid"]
        fh["target/valid"] = valid.astype(np.int64)  # as another tool writes a mask
    np.testing.assert_array_equal(load_recording(path).target.valid, valid)
    with edit(path) as fh:
        fh["target/valid"][0] = 2
    with pytest.raises(RecordingFormatError, match="'target/valid' holds values other than 0 and 1"):
        load_recording(path)


def test_object_and_string_datasets_are_refused(rec, tmp_path):
    path = save_recording(rec, tmp_path / "r.h5")
    with edit(path) as fh:
        del fh["time"]
        fh.create_dataset("time", data=np.array([b"a"] * rec.n_frames, dtype=h5py.string_dtype()))
    with pytest.raises(RecordingFormatError, match="dataset 'time' has dtype"):
        load_recording(path)


def test_load_reports_invalid_content_with_the_path(rec, tmp_path):
    path = save_recording(rec, tmp_path / "r.h5")
    with edit(path) as fh:
        fh["keypoints/psm1_tip/confidence"][2] = -0.5
    with pytest.raises(ValidationError, match=r"r\.h5: keypoints/psm1_tip/confidence at frame 2"):
        load_recording(path)
    assert load_recording(path, validate=False).n_frames == rec.n_frames


def test_save_refuses_invalid_recording_and_keeps_old_file(rec, tmp_path):
    path = save_recording(rec, tmp_path / "r.h5")
    before = path.read_bytes()
    conf = rec.keypoints["psm1_tip"].confidence.copy()
    conf[0] = 2.0
    with pytest.raises(ValidationError):
        save_recording(with_keypoint(rec, "psm1_tip", confidence=conf), path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.h5"]


def test_killed_write_leaves_no_half_file(tmp_path):
    """SIGKILL a process in the middle of writing a large recording: the target never exists half-written."""
    target = tmp_path / "big.h5"
    script = textwrap.dedent(
        f"""
        import sys, numpy as np
        sys.path.insert(0, {str(os.path.dirname(__file__))!r})
        from synthetic import synthetic_recording
        import dataclasses
        from handeye_opt import save_recording
        rec = synthetic_recording(400, seed=0)
        rng = np.random.default_rng(0)
        rec = dataclasses.replace(rec, images=rng.integers(0, 256, (400, 540, 960), dtype=np.uint8))
        print("writing", flush=True)
        save_recording(rec, {str(target)!r})
        print("done", flush=True)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    deadline = time.time() + 60
    while time.time() < deadline and not any(p.name.endswith(".tmp") for p in tmp_path.iterdir()):
        time.sleep(0.01)
    time.sleep(0.3)  # let it write part of the image stack
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not target.exists(), "a killed write left a file under the target name"
    leftovers = [p for p in tmp_path.iterdir() if p.name.startswith(".big.h5.")]
    assert leftovers, "the temporary file should be where the write was interrupted"


def test_atomic_replace_of_existing_file(rec, tmp_path):
    path = save_recording(rec, tmp_path / "r.h5")
    save_recording(rec[:10], path)
    assert load_recording(path).n_frames == 10


@pytest.mark.parametrize("method", ["pnp", "gtsam-batch", "gtsam-window"])
def test_solve_validates_an_in_memory_recording_first(rec, method):
    kinematics_mm = {psm: T.copy() for psm, T in rec.T_ecm_psm.items()}
    for T in kinematics_mm.values():
        T[:, :3, 3] *= 1000.0
    in_mm = dataclasses.replace(rec, T_ecm_psm=kinematics_mm)
    with pytest.raises(ValidationError, match="T_ecm_psm/psm1: median translation .* look like millimetres"):
        solve(in_mm, method)
    with pytest.raises(ValidationError, match="expected a Recording, got str; load a file with"):
        get_method(method).solve("recording.h5")


def test_a_bad_camera_in_a_file_is_named_with_the_file(tmp_path):
    path = save_recording(synthetic_recording(20, seed=0), tmp_path / "r.h5")
    with open(path, "r+b") as fh:  # drop the seal, as an editing tool would
        fh.write(b"\0" * 512)
    with h5py.File(path, "a") as fh:
        fh["camera/K"][0, 0] = -1.0
    with pytest.raises(ValidationError, match=rf"^{path}: camera"):
        load_recording(path)

"""DeepLabCut CSV and HDF5 (single- and multi-animal headers) into a recording's keypoint tracks."""

from __future__ import annotations

import numpy as np
import pytest

from handeye_opt.camera import Camera
from handeye_opt.errors import ParameterError, RecordingFormatError, ValidationError
from handeye_opt.geometry import make_transform
from handeye_opt.importers.dlc import add_dlc_tracks, parse_offset, parse_pairs, read_dlc
from handeye_opt.recording import Keypoint, Recording
from handeye_opt.recording_io import load_recording, save_recording

N = 6
RNG = np.random.default_rng(8)
PIXELS = RNG.uniform(0, 480, size=(N, 2, 2))  # frame, bodypart (tip, shaft), xy: inside the 640x480 image
LIKELIHOOD = RNG.uniform(0, 1, size=(N, 2))
PIXELS[3, 0] = np.nan  # DeepLabCut writes NaN where a part was not found
SCORER = "DLC_resnet50_psmMar1shuffle1_1000"


def base_recording(n: int = N) -> Recording:
    camera = Camera(np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]]), np.zeros(5), (640, 480))
    T = np.repeat(make_transform(np.eye(3), [0.0, 0.0, 0.1])[None], n, axis=0)
    return Recording(time=np.arange(n) / 30.0, camera=camera, T_ecm_psm={"psm1": T, "psm2": T}, name="base")


def _write_csv(path, header, rows):
    """A DeepLabCut CSV: ``header`` rows, then one row per frame with two bodyparts' x, y, likelihood."""
    lines = list(header)
    for i in range(rows):
        values = []
        for b in range(2):
            x, y = PIXELS[i, b]
            values += [
                "" if np.isnan(x) else repr(float(x)),
                "" if np.isnan(y) else repr(float(y)),
                repr(float(LIKELIHOOD[i, b])),
            ]
        lines.append(f"{i}," + ",".join(values))
    path.write_text("\n".join(lines) + "\n")
    return path


def single_csv(path, rows=N):
    header = (
        "scorer," + ",".join([SCORER] * 6),
        "bodyparts,tip,tip,tip,shaft,shaft,shaft",
        "coords,x,y,likelihood,x,y,likelihood",
    )
    return _write_csv(path, header, rows)


def multi_csv(path):
    header = (
        "scorer," + ",".join([SCORER] * 6),
        "individuals,left,left,left,right,right,right",
        "bodyparts,tip,tip,tip,tip,tip,tip",
        "coords,x,y,likelihood,x,y,likelihood",
    )
    return _write_csv(path, header, N)


def check_tracks(tracks, names):
    assert tracks.n_frames == N and tracks.bodyparts == names
    for b, name in enumerate(names):
        np.testing.assert_array_equal(tracks.pixels[name], PIXELS[:, b])  # repr text round-trips exactly
        expected = np.where(np.isnan(PIXELS[:, b, 0]), 0.0, LIKELIHOOD[:, b])
        np.testing.assert_array_equal(tracks.likelihood[name], expected)


def test_csv_single_and_multi_animal(tmp_path):
    check_tracks(read_dlc(single_csv(tmp_path / "s.csv")), ("tip", "shaft"))
    check_tracks(read_dlc(multi_csv(tmp_path / "m.csv")), ("left/tip", "right/tip"))
    bom = tmp_path / "bom.csv"  # as Excel saves a CSV: a UTF-8 byte-order mark first
    bom.write_bytes(b"\xef\xbb\xbf" + (tmp_path / "s.csv").read_bytes())
    check_tracks(read_dlc(bom), ("tip", "shaft"))


@pytest.mark.parametrize("multi", [False, True])
@pytest.mark.parametrize("table", [True, False])
def test_h5_as_deeplabcut_writes_it(tmp_path, multi, table):
    """DeepLabCut writes ``df.to_hdf(path, key="df_with_missing", format="table")``; read with h5py only."""
    pd = pytest.importorskip("pandas")
    pytest.importorskip("tables")
    if multi:
        levels = [[SCORER], ["left", "right"], ["tip"], ["x", "y", "likelihood"]]
        names = ["scorer", "individuals", "bodyparts", "coords"]
    else:
        levels = [[SCORER], ["tip", "shaft"], ["x", "y", "likelihood"]]
        names = ["scorer", "bodyparts", "coords"]
    columns = pd.MultiIndex.from_product(levels, names=names)
    values = np.concatenate([PIXELS[:, 0], LIKELIHOOD[:, :1], PIXELS[:, 1], LIKELIHOOD[:, 1:]], axis=1)
    frame = pd.DataFrame(values, columns=columns)
    path = tmp_path / f"videoDLC_{'multi' if multi else 'single'}.h5"
    frame.to_hdf(path, key="df_with_missing", format="table" if table else "fixed", mode="w")
    check_tracks(read_dlc(path), ("left/tip", "right/tip") if multi else ("tip", "shaft"))
    # the same frame through pandas' CSV writer (DeepLabCut's save_as_csv) reads the same
    frame.to_csv(tmp_path / "pd.csv")
    check_tracks(read_dlc(tmp_path / "pd.csv"), ("left/tip", "right/tip") if multi else ("tip", "shaft"))


def test_add_tracks_to_recording(tmp_path):
    rec = base_recording()
    tracks = read_dlc(single_csv(tmp_path / "s.csv"))
    out, report = add_dlc_tracks(
        rec,
        tracks,
        {"tip": "psm1_tip", "shaft": "shaft_mark"},
        psm={"shaft_mark": "psm2"},
        offsets={"psm1_tip": [0, 0, 0.01]},
        min_likelihood=0.2,
    )
    tip = out.keypoints["psm1_tip"]
    assert tip.psm == "psm1" and out.keypoints["shaft_mark"].psm == "psm2"
    np.testing.assert_array_equal(tip.offset, [0, 0, 0.01])
    low = LIKELIHOOD[:, 0] < 0.2
    missing = np.isnan(PIXELS[:, 0, 0]) | low
    np.testing.assert_array_equal(np.isnan(tip.pixels[:, 0]), missing)
    np.testing.assert_array_equal(tip.confidence[~missing], LIKELIHOOD[~missing, 0])
    assert "tip -> psm1_tip (psm1" in report.line()
    assert out.meta["imports"][0]["kind"] == "dlc"
    # the recording file keeps the tracks
    save_recording(out, tmp_path / "rec.h5")
    back = load_recording(tmp_path / "rec.h5")
    np.testing.assert_array_equal(back.keypoints["psm1_tip"].pixels, tip.pixels)


def test_replace_keeps_psm_and_offset_and_requires_flag(tmp_path):
    rec = base_recording()
    old = Keypoint(np.zeros((N, 2)), np.ones(N), "psm2", np.array([0.0, 0.001, 0.002]))
    rec = Recording(time=rec.time, camera=rec.camera, T_ecm_psm=rec.T_ecm_psm, keypoints={"psm1_tip": old})
    tracks = read_dlc(single_csv(tmp_path / "s.csv"))
    with pytest.raises(ValidationError, match="psm1_tip.*already exists.*--replace"):
        add_dlc_tracks(rec, tracks, {"tip": "psm1_tip"})
    out, _ = add_dlc_tracks(rec, tracks, {"tip": "psm1_tip"}, replace=True)
    assert out.keypoints["psm1_tip"].psm == "psm2"
    np.testing.assert_array_equal(out.keypoints["psm1_tip"].offset, old.offset)


def test_length_mismatch_offset_and_truncate(tmp_path):
    tracks = read_dlc(single_csv(tmp_path / "s.csv"))
    with pytest.raises(ValidationError, match="6 frames.*has 8 frames.*--truncate"):
        add_dlc_tracks(base_recording(8), tracks, {"tip": "psm1_tip"})
    out, report = add_dlc_tracks(base_recording(8), tracks, {"tip": "psm1_tip"}, frame_offset=4, truncate=True)
    px = out.keypoints["psm1_tip"].pixels
    assert np.isnan(px[:4]).all()
    np.testing.assert_array_equal(px[4:], PIXELS[:4, 0])  # file frames 0..3 land on recording frames 4..7
    assert report.dropped == {"file frames outside the recording": 2, "recording frames without detections": 4}


def test_a_frame_offset_beyond_any_video_is_refused(tmp_path):
    # --frame-offset 99999999999999999999 ended in numpy's OverflowError
    tracks = read_dlc(single_csv(tmp_path / "s.csv"))
    for offset in (10**20, 1.5, True):
        with pytest.raises(ParameterError, match=r"frame_offset \(--frame-offset\) .*: expected a whole number"):
            add_dlc_tracks(base_recording(8), tracks, {"tip": "psm1_tip"}, frame_offset=offset, truncate=True)


def test_bad_mappings(tmp_path):
    rec = base_recording()
    with pytest.raises(ParameterError, match="--map 'tip'"):
        parse_pairs(["tip"], "--map")
    with pytest.raises(ParameterError, match="three numbers"):
        parse_offset("0,0", "psm1_tip")
    tracks = read_dlc(single_csv(tmp_path / "s.csv"))
    with pytest.raises(ParameterError, match="'nose' is not in the file"):
        add_dlc_tracks(rec, tracks, {"nose": "psm1_tip"})
    with pytest.raises(ParameterError, match="PSM 'tool' has no kinematics.*--psm"):
        add_dlc_tracks(rec, tracks, {"tip": "tool_tip"})
    for likelihood in (2.0, -0.5):
        with pytest.raises(ParameterError, match=r"min_likelihood=.*in \[0, 1\]"):
            add_dlc_tracks(rec, tracks, {"tip": "psm1_tip"}, min_likelihood=likelihood)


def test_malformed_files_name_the_line(tmp_path):
    good = single_csv(tmp_path / "good.csv").read_text().splitlines()
    truncated = tmp_path / "truncated.csv"
    truncated.write_text("\n".join(good[:-1] + [good[-1][: len(good[-1]) // 2]]) + "\n")
    with pytest.raises(RecordingFormatError, match=r"truncated.csv, line 9: .* columns"):
        read_dlc(truncated)
    header = tmp_path / "header.csv"
    header.write_text("\n".join([good[0], good[2]] + good[3:]) + "\n")
    with pytest.raises(RecordingFormatError, match=r"header.csv.*header rows are \['scorer', 'coords'\]"):
        read_dlc(header)
    word = tmp_path / "word.csv"
    word.write_text("\n".join(good[:4] + [good[4].replace(good[4].split(",")[1], "abc", 1)] + good[5:]) + "\n")
    with pytest.raises(RecordingFormatError, match=r"word.csv, line 5, column 2: 'abc' is not a number"):
        read_dlc(word)
    coords = tmp_path / "coords.csv"
    coords.write_text("\n".join(good[:2] + [good[2].replace("likelihood", "z")] + good[3:]) + "\n")
    with pytest.raises(RecordingFormatError, match="coord 'z'"):
        read_dlc(coords)


def test_h5_that_is_not_deeplabcut(tmp_path):
    import h5py

    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as fh:
        fh["x"] = np.zeros(3)
    with pytest.raises(RecordingFormatError, match="other.h5: no pandas table 'df_with_missing'"):
        read_dlc(path)
    (tmp_path / "broken.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 20)
    with pytest.raises(RecordingFormatError, match="broken.h5"):
        read_dlc(tmp_path / "broken.h5")


def test_pickled_labels_cannot_run_code(tmp_path):
    """A table whose column-label attribute pickles a callable is refused, not executed."""
    import pickle

    import h5py

    path = tmp_path / "evil.h5"
    with h5py.File(path, "w") as fh:
        group = fh.create_group("df_with_missing")
        group.attrs["pandas_type"] = np.bytes_(b"frame_table")
        table = group.create_dataset(
            "table", data=np.zeros(2, dtype=[("index", "<i8"), ("values_block_0", "<f8", (3,))])
        )
        table.attrs["values_block_0_kind"] = np.bytes_(pickle.dumps(print, protocol=0))
    with pytest.raises(RecordingFormatError, match=r"refusing to load \w+\.print"):
        read_dlc(path)


def test_labelled_data_csv_and_trailing_blank_lines(tmp_path):
    """Human labels: three index columns (folder, video, image), x and y only (confidence 1)."""
    path = tmp_path / "CollectedData_me.csv"
    path.write_text(
        "scorer,,,me,me\nbodyparts,,,tip,tip\ncoords,,,x,y\n"
        "labeled-data,vid,img000.png,10.5,20.25\nlabeled-data,vid,img001.png,,\n\n\n"
    )
    tracks = read_dlc(path)
    np.testing.assert_array_equal(tracks.pixels["tip"][0], [10.5, 20.25])
    assert np.isnan(tracks.pixels["tip"][1]).all()
    np.testing.assert_array_equal(tracks.likelihood["tip"], [1.0, 0.0])


@pytest.mark.parametrize("kind", ["csv", "fixed", "table", "fixed-paths"])
def test_rows_land_on_the_video_frames_their_index_names(tmp_path, kind):
    """Labelled frames (``labeled-data/vid/img0012.png``) and a video analysed every other frame are not
    rows 0, 1, 2 of the video: each row goes to the frame its index names."""
    pd = pytest.importorskip("pandas")
    pytest.importorskip("tables")
    columns = pd.MultiIndex.from_product([["me"], ["tip"], ["x", "y"]], names=["scorer", "bodyparts", "coords"])
    values = np.array([[10.0, 20.0], [30.0, 40.0], [50.0, 60.0]])
    frames = [12, 47, 80]
    images = [f"img{f:04d}.png" for f in frames]
    if kind == "table":  # a video analysed at a step of 2 (DeepLabCut's video output is a table)
        frames = [0, 2, 4]
        index = pd.Index(frames)
    elif kind == "fixed-paths":  # older labelled data: one index column of paths
        index = pd.Index([f"labeled-data/vid/{image}" for image in images])
    else:
        index = pd.MultiIndex.from_tuples([("labeled-data", "vid", image) for image in images])
    frame = pd.DataFrame(values, index=index, columns=columns)
    path = tmp_path / ("CollectedData_me.csv" if kind == "csv" else "CollectedData_me.h5")
    if kind == "csv":
        frame.to_csv(path)
    else:
        frame.to_hdf(path, key="df_with_missing", format="table" if kind == "table" else "fixed", mode="w")
    tracks = read_dlc(path)
    np.testing.assert_array_equal(tracks.frames, frames)
    with pytest.raises(ValidationError, match=f"by its index {frames[0]}, {frames[1]}, {frames[2]}.*--truncate"):
        add_dlc_tracks(base_recording(90), tracks, {"tip": "psm1_tip"})
    out, report = add_dlc_tracks(base_recording(90), tracks, {"tip": "psm1_tip"}, truncate=True)
    pixels = out.keypoints["psm1_tip"].pixels
    np.testing.assert_array_equal(np.flatnonzero(np.isfinite(pixels).all(axis=1)), frames)
    np.testing.assert_array_equal(pixels[frames], values)
    assert report.frames_kept == 3 and report.dropped["recording frames without detections"] == 87
    out, _ = add_dlc_tracks(base_recording(90), tracks, {"tip": "psm1_tip"}, truncate=True, frame_offset=-frames[1])
    shifted = np.flatnonzero(np.isfinite(out.keypoints["psm1_tip"].pixels).all(axis=1))
    np.testing.assert_array_equal(shifted, [0, frames[2] - frames[1]])  # the first row falls before the recording


def test_frame_lists_in_messages_name_every_frame_of_a_short_list():
    from handeye_opt.importers.dlc import _spans

    assert _spans(np.arange(3, 45)) == "3..44"
    assert _spans(np.array([12, 47, 80, 95])) == "12, 47, 80, 95"
    assert _spans(np.array([0, 2, 4, 6, 88])) == "0, 2, 4, .., 88"


def test_an_index_that_names_no_frame_or_one_twice_is_refused(tmp_path):
    header = "scorer,,,me,me\nbodyparts,,,tip,tip\ncoords,,,x,y\n"
    path = tmp_path / "CollectedData_me.csv"
    path.write_text(header + "labeled-data,vid,left.png,1,2\n")
    with pytest.raises(RecordingFormatError, match="row 0 is indexed 'labeled-data/vid/left.png', which names no"):
        read_dlc(path)
    path.write_text(header + "labeled-data,vid,img0003.png,1,2\nlabeled-data,vid,img003.png,1,2\n")
    with pytest.raises(RecordingFormatError, match="two rows are video frame 3"):
        read_dlc(path)


def test_detections_off_the_recordings_image_are_refused(tmp_path):
    """Pixels from a 1280x960 analysis into a 640x480 recording (e.g. a bag imported at a smaller size)."""
    header = "scorer,s,s,s\nbodyparts,tip,tip,tip\ncoords,x,y,likelihood\n"
    path = tmp_path / "v.csv"
    path.write_text(header + "".join(f"{i},{2 * (150 + 60 * i)},{2 * (120 + 30 * i)},0.9\n" for i in range(N)))
    with pytest.raises(ValidationError, match=r"3 of 6 detections lie off recording 'base''s 640x480 image"):
        add_dlc_tracks(base_recording(), read_dlc(path), {"tip": "psm1_tip"})
    # a part found a pixel past the edge (within 2 px) is a detection, not a size mismatch
    path.write_text(header + "".join(f"{i},{639.5 + i / 3},{-0.5 - i / 3},0.9\n" for i in range(N)))
    out, _ = add_dlc_tracks(base_recording(), read_dlc(path), {"tip": "psm1_tip"})
    assert np.isfinite(out.keypoints["psm1_tip"].pixels).all()


def test_truncated_h5(tmp_path):
    pd = pytest.importorskip("pandas")
    pytest.importorskip("tables")
    columns = pd.MultiIndex.from_product([[SCORER], ["tip"], ["x", "y", "likelihood"]])
    pd.DataFrame(np.zeros((500, 3)), columns=columns).to_hdf(tmp_path / "a.h5", key="df_with_missing", format="table")
    data = (tmp_path / "a.h5").read_bytes()
    (tmp_path / "cut.h5").write_bytes(data[: len(data) // 3])
    with pytest.raises(RecordingFormatError, match="cut.h5"):
        read_dlc(tmp_path / "cut.h5")


def test_surgpose_keypoint_yaml(tmp_path):
    from handeye_opt.importers.surgpose import read_surgpose_keypoints

    path = tmp_path / "keypoints_left.yaml"
    path.write_text("0: {1: [100.5, 200.0], 2: null}\n1: {1: [101.0, 201.0], 2: [50, 60]}\n2: {}\n")
    tracks = read_surgpose_keypoints(path)
    assert tracks.n_frames == 3 and tracks.bodyparts == ("1", "2")
    np.testing.assert_array_equal(tracks.pixels["1"][:2], [[100.5, 200.0], [101.0, 201.0]])
    assert np.isnan(tracks.pixels["2"][0]).all() and np.isnan(tracks.pixels["1"][2]).all()
    np.testing.assert_array_equal(tracks.likelihood["2"], [0.0, 1.0, 0.0])
    rec, _ = add_dlc_tracks(base_recording(3), tracks, {"1": "psm1_kp1"})
    np.testing.assert_array_equal(rec.keypoints["psm1_kp1"].confidence, [1.0, 1.0, 0.0])
    # through the CLI as the docs say: `import dlc keypoints_left.yaml`
    from handeye_opt.cli.main import main

    save_recording(base_recording(3), tmp_path / "rec.h5")
    assert main(["import", "dlc", str(path), "--into", str(tmp_path / "rec.h5"), "--map", "1=psm1_kp1"]) == 0
    np.testing.assert_array_equal(
        load_recording(tmp_path / "rec.h5").keypoints["psm1_kp1"].pixels, rec.keypoints["psm1_kp1"].pixels
    )
    (tmp_path / "gap.yaml").write_text("0: {1: [1, 2]}\n2: {1: [1, 2]}\n")
    with pytest.raises(RecordingFormatError, match="gap.yaml: frames are not 0..1 .first missing: 1"):
        read_surgpose_keypoints(tmp_path / "gap.yaml")
    (tmp_path / "bad.yaml").write_text("0: {1: [1, 2, 3]}\n")
    with pytest.raises(RecordingFormatError, match=r"bad.yaml: frame 0, keypoint 1: \[1, 2, 3\] is not \[x, y\]"):
        read_surgpose_keypoints(tmp_path / "bad.yaml")


def test_two_bodyparts_mapped_to_one_keypoint_are_refused(tmp_path):
    tracks = read_dlc(single_csv(tmp_path / "d.csv"))
    for replace in (False, True):
        with pytest.raises(ParameterError, match=r"two --map entries target keypoint psm1_tip \(tip, shaft\)"):
            add_dlc_tracks(base_recording(), tracks, {"tip": "psm1_tip", "shaft": "psm1_tip"}, replace=replace)


def test_rows_out_of_order_are_placed_by_their_index(tmp_path):
    lines = single_csv(tmp_path / "d.csv").read_text().splitlines()
    lines[3], lines[4] = lines[4], lines[3]  # the rows of frames 1, 0, 2, ..
    (tmp_path / "swapped.csv").write_text("\n".join(lines) + "\n")
    rec, _ = add_dlc_tracks(base_recording(), read_dlc(tmp_path / "swapped.csv"), {"tip": "psm1_tip"})
    np.testing.assert_array_equal(rec.keypoints["psm1_tip"].pixels, PIXELS[:, 0])


def test_a_header_without_rows_and_a_file_not_in_utf8_are_named(tmp_path):
    with pytest.raises(RecordingFormatError, match=r"h.csv: no data rows"):
        read_dlc(single_csv(tmp_path / "h.csv", rows=0))
    text = single_csv(tmp_path / "d.csv").read_text()
    (tmp_path / "latin1.csv").write_bytes(text.replace("shaft", "tête").encode("latin-1"))
    (tmp_path / "utf16.csv").write_bytes(text.encode("utf-16"))
    for name in ("latin1.csv", "utf16.csv"):
        with pytest.raises(RecordingFormatError, match=rf"{name}: not UTF-8 text .*re-save it as UTF-8"):
            read_dlc(tmp_path / name)

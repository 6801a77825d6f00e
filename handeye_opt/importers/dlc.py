"""DeepLabCut detections (CSV or pandas HDF5, single- or multi-animal) as keypoint tracks of a recording.

DeepLabCut writes one row per video frame and a column MultiIndex ``scorer / [individuals /] bodyparts /
coords`` with coords ``x, y, likelihood`` (pixels, OpenCV convention: (0, 0) is the centre of the
top-left pixel; human-labelled files have only ``x, y``). The HDF5 file is a pandas table under key
``df_with_missing`` (napari-deeplabcut's labels: ``keypoints``); it is read here with h5py alone:
values from the PyTables ``table`` dataset (or the ``fixed`` format's ``block0_values``), column labels
from the level arrays or from the PyTables attribute that pickles them, decoded by an unpickler that
refuses every object but lists, tuples and strings.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os
import pickle
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import NoReturn

import h5py
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError, RecordingFormatError, ValidationError
from ..h5file import open_h5, reading
from ..recording import Keypoint, Recording
from ._text import read_text
from .summary import ImportReport, finish

DLC_H5_KEYS = ("df_with_missing", "keypoints")
"""The pandas keys of DeepLabCut's HDF5 files: its analyses and labels, and napari-deeplabcut's labels."""
OFF_IMAGE_MARGIN_PX = 2.0
OFF_IMAGE_FRACTION = 0.01
"""Detections more than the margin outside the image; more than this fraction of them is refused."""


@dataclass(frozen=True, eq=False)
class DlcTracks:
    """Tracks by body part: ``pixels (N, 2)`` px (NaN where not detected), ``likelihood (N,)`` in [0, 1].

    Multi-animal body parts are named ``individual/bodypart`` (``single/bodypart`` for unique parts).
    ``n_frames`` counts the rows; ``frames (n_frames,)`` is the video frame of each row, from the file's
    index (None: row i is frame i).
    """

    pixels: Mapping[str, NDArray[np.float64]]
    likelihood: Mapping[str, NDArray[np.float64]]
    scorer: str
    n_frames: int
    source: str
    frames: NDArray[np.intp] | None = None

    @property
    def bodyparts(self) -> tuple[str, ...]:
        return tuple(self.pixels)


# --------------------------------------------------------------------------- reading


def read_dlc(path: str | os.PathLike) -> DlcTracks:
    """Read a DeepLabCut ``.csv`` or ``.h5`` file (chosen by suffix)."""
    p = Path(path)
    if p.suffix.lower() in (".h5", ".hdf5", ".hdf"):
        return _read_h5(p)
    if p.suffix.lower() == ".csv":
        return _read_csv(p)
    raise RecordingFormatError(f"{p}: unknown DeepLabCut file type {p.suffix!r}; expected .csv or .h5")


def _frame_numbers(index: Sequence[object], path: Path, where: str) -> NDArray[np.intp] | None:
    """The video frame of each row from its index entry, or None when the rows are frames 0..N-1.

    An entry is a frame number (analysed videos: ``0, 1, ..``) or an image file name ending in one
    (labelled frames: ``labeled-data/<video>/img0012.png`` is frame 12); images in the folders of two
    videos are refused.
    """
    texts = [_index_path(entry) for entry in index]
    _check_one_video(texts, path, where)
    frames = np.empty(len(texts), dtype=np.intp)
    for row, text in enumerate(texts):
        found = re.search(r"(\d+)\D*$", PurePosixPath(text).stem)
        if found is None:
            raise RecordingFormatError(
                f"{path}: {where}: row {row} is indexed {text!r}, which names no video frame; DeepLabCut "
                "indexes analysed videos by frame number and labelled frames by image (img0012.png is frame 12)"
            )
        frames[row] = int(found.group(1))
    unique, counts = np.unique(frames, return_counts=True)
    if (counts > 1).any():
        raise RecordingFormatError(f"{path}: {where}: two rows are video frame {int(unique[counts > 1][0])}")
    if np.array_equal(frames, np.arange(len(frames))):
        return None
    return frames


def _index_path(entry: object) -> str:
    """A row's index entry (a frame number, an image path, or the cells of a MultiIndex) as one ``/`` path."""
    cells = entry if isinstance(entry, tuple) else (entry,)
    texts = [cell.decode("utf-8") if isinstance(cell, bytes) else str(cell) for cell in cells]
    return "/".join(t.strip().replace("\\", "/") for t in texts if t.strip())


def _check_one_video(texts: Sequence[str], path: Path, where: str) -> None:
    """Refuse labelled images from the folders of two videos (``labeled-data/vidA``, ``labeled-data/vidB``)."""
    first_row: dict[str, int] = {}
    for row, text in enumerate(texts):
        first_row.setdefault(str(PurePosixPath(text).parent), row)
    if len(first_row) > 1:
        (a, row_a), (b, row_b) = list(first_row.items())[:2]
        raise RecordingFormatError(
            f"{path}: {where}: rows come from two videos, {a!r} (row {row_a}) and {b!r} (row {row_b}); a recording "
            "is one video: keep one video's rows in the file"
        )


def _assemble(
    labels: Sequence[tuple[str, ...]],
    values: NDArray,
    path: Path,
    where: str,
    frames: NDArray[np.intp] | None = None,
) -> DlcTracks:
    """Group columns ``(scorer, [individual,] bodypart, coord)`` of ``values (N, C)`` into tracks."""
    if values.shape[0] == 0:
        raise RecordingFormatError(f"{path}: no data rows ({where} only); DeepLabCut writes one row per video frame")
    depth = {len(label) for label in labels}
    if depth not in ({3}, {4}):
        raise RecordingFormatError(
            f"{path}: {where} has {sorted(depth)} header levels, expected 3 (scorer/bodyparts/coords) "
            "or 4 (scorer/individuals/bodyparts/coords)"
        )
    columns: dict[str, dict[str, int]] = {}
    scorers = set()
    for c, label in enumerate(labels):
        scorers.add(label[0])
        name = "/".join(label[1:-1])
        coord = label[-1]
        if coord not in ("x", "y", "likelihood"):
            raise RecordingFormatError(
                f"{path}: {where} column {c + 1} has coord {coord!r}, expected x, y or likelihood"
            )
        if coord in columns.setdefault(name, {}):
            raise RecordingFormatError(f"{path}: {where}: body part {name!r} has two {coord!r} columns")
        columns[name][coord] = c
    pixels, likelihood = {}, {}
    for name, cols in columns.items():
        if "x" not in cols or "y" not in cols:
            raise RecordingFormatError(f"{path}: {where}: body part {name!r} lacks an x or y column")
        px = values[:, [cols["x"], cols["y"]]].astype(np.float64)
        lk = values[:, cols["likelihood"]].astype(np.float64) if "likelihood" in cols else np.ones(values.shape[0])
        missed = ~np.isfinite(px).all(axis=1)
        px[missed] = np.nan
        lk = np.where(missed | ~np.isfinite(lk), 0.0, lk)
        if ((lk < 0) | (lk > 1)).any():
            row = int(np.flatnonzero((lk < 0) | (lk > 1))[0])
            raise RecordingFormatError(
                f"{path}: {where}: {name!r} likelihood {float(lk[row])!r} at frame {row} is outside [0, 1]"
            )
        pixels[name], likelihood[name] = px, lk
    scorer = ",".join(sorted(scorers))
    return DlcTracks(pixels, likelihood, scorer, int(values.shape[0]), str(path), frames)


def _read_csv(path: Path) -> DlcTracks:
    text = read_text(path, "DeepLabCut CSV")
    rows = list(csv.reader(io.StringIO(text)))
    header: list[list[str]] = []
    for row in rows:
        if row and row[0].strip() in ("scorer", "individuals", "bodyparts", "coords"):
            header.append(row)
            if row[0].strip() == "coords":
                break
        else:
            break
    names = [r[0].strip() for r in header]
    if names not in (["scorer", "bodyparts", "coords"], ["scorer", "individuals", "bodyparts", "coords"]):
        raise RecordingFormatError(
            f"{path}, line {len(header) + 1}: header rows are {names or 'missing'}, expected scorer, bodyparts, coords "
            "(single animal) or scorer, individuals, bodyparts, coords (multi-animal)"
        )
    width = len(header[0])
    for k, row in enumerate(header):
        if len(row) != width:
            raise RecordingFormatError(f"{path}, line {k + 1}: {len(row)} columns, expected {width} like line 1")
    n_index = 1
    while n_index < width and header[0][n_index].strip() == "":
        n_index += 1  # labelled-data files index rows by (folder, video, image)
    labels = [tuple(r[c].strip() for r in header) for c in range(n_index, width)]
    data_rows = rows[len(header) :]
    while data_rows and not any(cell.strip() for cell in data_rows[-1]):
        data_rows.pop()  # blank lines at the end of the file
    values = np.full((len(data_rows), width - n_index), np.nan)
    index = []
    for i, row in enumerate(data_rows):
        line = len(header) + i + 1
        if not row:
            raise RecordingFormatError(f"{path}, line {line}: empty row inside the data")
        if len(row) != width:
            raise RecordingFormatError(
                f"{path}, line {line}: {len(row)} columns, expected {width}; the file is truncated or malformed"
            )
        index.append(tuple(row[:n_index]))
        for c, token in enumerate(row[n_index:]):
            token = token.strip()
            if token:
                try:
                    values[i, c] = float(token)
                except ValueError:
                    raise RecordingFormatError(
                        f"{path}, line {line}, column {c + n_index + 1}: {token!r} is not a number"
                    ) from None
    return _assemble(labels, values, path, "header", _frame_numbers(index, path, "index column"))


class _LabelUnpickler(pickle.Unpickler):
    """Decodes only plain containers and strings; any class or function reference is refused."""

    def find_class(self, module: str, name: str) -> NoReturn:
        raise pickle.UnpicklingError(f"refusing to load {module}.{name} from a DeepLabCut file")


def _safe_labels(raw: object, path: Path, where: str) -> list[tuple[str, ...]]:
    data = raw.tobytes() if isinstance(raw, np.ndarray) else raw
    if isinstance(data, np.bytes_):
        data = bytes(data)
    if not isinstance(data, bytes):
        raise RecordingFormatError(f"{path}: {where} is not a pickled column list")
    try:
        labels = _LabelUnpickler(io.BytesIO(data)).load()
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError) as exc:
        raise RecordingFormatError(f"{path}: {where}: cannot decode column labels ({exc})") from None
    if not isinstance(labels, list) or not all(
        isinstance(t, tuple) and all(isinstance(s, str) for s in t) for t in labels
    ):
        raise RecordingFormatError(f"{path}: {where}: column labels are not tuples of strings")
    return labels


def _decode(values: NDArray) -> list[str]:
    return [v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in values.tolist()]


def _read_h5(path: Path) -> DlcTracks:
    with reading(path, "DeepLabCut"), open_h5(path, "DeepLabCut") as fh:
        key = next((k for k in DLC_H5_KEYS if isinstance(fh.get(k), h5py.Group)), None)
        if key is None:
            keys = ", ".join(fh.keys()) or "none"
            expected = " or ".join(repr(k) for k in DLC_H5_KEYS)
            raise RecordingFormatError(f"{path}: no pandas table {expected} (keys: {keys}); not a DeepLabCut file")
        group = fh[key]
        kind = group.attrs.get("pandas_type", b"")
        kind = kind.decode() if isinstance(kind, bytes) else str(kind)
        try:
            if kind == "frame_table":
                return _read_table(group, path, key)
            if kind == "frame":
                return _read_fixed(group, path, key)
        except (KeyError, ValueError, OSError) as exc:
            raise RecordingFormatError(f"{path}: malformed pandas {kind} {key!r} ({exc})") from None
        raise RecordingFormatError(f"{path}: {key!r} has pandas_type {kind!r}, expected a DataFrame")


def _read_table(group: h5py.Group, path: Path, key: str) -> DlcTracks:
    """A pandas ``format="table"`` DataFrame under ``key``."""
    table = group.get("table")
    if not isinstance(table, h5py.Dataset) or table.dtype.names is None:
        raise RecordingFormatError(f"{path}: {key}/table is missing or not a PyTables table")
    data = table[()]
    blocks = [name for name in table.dtype.names if name.startswith("values_block_")]
    labels: list[tuple[str, ...]] = []
    columns = []
    for block in blocks:
        block_labels = _safe_labels(table.attrs[f"{block}_kind"], path, f"{key}/table {block}_kind")
        values = np.asarray(data[block], dtype=np.float64).reshape(data.shape[0], -1)
        if values.shape[1] != len(block_labels):
            raise RecordingFormatError(f"{path}: {block} has {values.shape[1]} columns for {len(block_labels)} labels")
        labels += block_labels
        columns.append(values)
    if not columns:
        raise RecordingFormatError(f"{path}: {key}/table holds no value columns")
    where = f"{key}/table"
    frames = _frame_numbers(data["index"].tolist(), path, f"{where} index") if "index" in table.dtype.names else None
    return _assemble(labels, np.hstack(columns), path, where, frames)


def _read_fixed(group: h5py.Group, path: Path, key: str) -> DlcTracks:
    """A pandas ``format="fixed"`` DataFrame under ``key``."""
    nblocks = int(group.attrs.get("nblocks", 0))
    labels: list[tuple[str, ...]] = []
    columns = []
    for b in range(nblocks):
        prefix = f"block{b}_items"
        nlevels = int(group.attrs.get(f"{prefix}_nlevels", 0))
        if nlevels == 0:
            raise RecordingFormatError(f"{path}: {key} block {b} has no MultiIndex columns")
        levels = [_decode(group[f"{prefix}_level{k}"][()]) for k in range(nlevels)]
        codes = [group[f"{prefix}_label{k}"][()].astype(np.intp) for k in range(nlevels)]
        labels += [tuple(levels[k][codes[k][c]] for k in range(nlevels)) for c in range(codes[0].size)]
        values = np.asarray(group[f"block{b}_values"][()], dtype=np.float64)
        columns.append(values)
    if not columns:
        raise RecordingFormatError(f"{path}: {key} holds no value blocks")
    return _assemble(labels, np.hstack(columns), path, key, _fixed_frames(group, path, key))


def _fixed_frames(group: h5py.Group, path: Path, key: str) -> NDArray[np.intp] | None:
    """The rows' video frames from a ``fixed`` frame's row index ``axis1`` (plain, or a MultiIndex's levels:
    folder, video, image)."""
    where = f"{key} row index"
    if "axis1" in group:
        return _frame_numbers(group["axis1"][()].tolist(), path, where)
    nlevels = int(group.attrs.get("axis1_nlevels", 0))
    if nlevels == 0:
        return None
    levels = [_decode(group[f"axis1_level{k}"][()]) for k in range(nlevels)]
    codes = [group[f"axis1_label{k}"][()].astype(np.intp) for k in range(nlevels)]
    rows = zip(*(np.asarray(level, dtype=object)[code] for level, code in zip(levels, codes, strict=True)), strict=True)
    return _frame_numbers(list(rows), path, where)


# --------------------------------------------------------------------------- into a recording


def parse_pairs(specs: Sequence[str], option: str) -> dict[str, str]:
    """``["A=B", ...]`` as a dict; a malformed item or a key given twice raises :class:`ParameterError`
    naming ``option``."""
    out: dict[str, str] = {}
    for spec in specs:
        key, sep, value = (part.strip() for part in spec.partition("="))
        if not sep or not key or not value:
            raise ParameterError(f"{option} {spec!r}: expected NAME=VALUE")
        if key in out:
            raise ParameterError(f"{option} {key}= is given twice ({out[key]!r} and {value!r}); give each {key!r} once")
        out[key] = value
    return out


def parse_offset(text: str, keypoint: str) -> NDArray[np.float64]:
    """``"x,y,z"`` metres in the PSM frame as ``(3,)``."""
    try:
        offset = np.array([float(v) for v in text.split(",")])
    except ValueError:
        offset = np.zeros(0)
    if offset.shape != (3,) or not np.isfinite(offset).all():
        raise ParameterError(f"--offset {keypoint}={text!r}: expected three numbers x,y,z in metres (PSM frame)")
    return offset


def add_dlc_tracks(
    recording: Recording,
    tracks: DlcTracks,
    mapping: Mapping[str, str],
    *,
    psm: Mapping[str, str] | None = None,
    offsets: Mapping[str, ArrayLike] | None = None,
    frame_offset: int = 0,
    truncate: bool = False,
    replace: bool = False,
    min_likelihood: float = 0.0,
) -> tuple[Recording, ImportReport]:
    """Add (or with ``replace`` overwrite) keypoint tracks from DeepLabCut body parts.

    Parameters
    ----------
    recording : Recording
        The recording to extend; its frames and kinematics are kept.
    tracks : DlcTracks
        From :func:`read_dlc`.
    mapping : mapping of str to str
        Body part -> keypoint name (``{"tip": "psm1_tip"}``).
    psm : mapping of str to str, optional
        Keypoint -> PSM. By default the keypoint's name prefix before ``_`` names the PSM
        (``psm1_tip`` -> ``psm1``); a keypoint being replaced keeps its PSM and offset.
    offsets : mapping of str to array-like (3,), optional
        Keypoint -> point in the PSM frame, m (default the PSM frame's origin).
    frame_offset : int
        File frame i (a row's index: its frame number, or the number in a labelled image's name) is
        video frame ``i + frame_offset``. Video frame v is recording frame v, or, for a recording whose
        video ``import video`` added from a start or at a step, the recording frame ``meta["video"]``
        places it on (``(v - first_frame) / step``; rows between its frames are dropped, counted).
    truncate : bool
        Allow the file and the recording to cover different frames (e.g. a few labelled frames): file
        frames outside the recording are dropped, recording frames the file lacks get no detection.
        Otherwise a mismatch is an error.
    replace : bool
        Overwrite existing keypoints of the same name (otherwise an error).
    min_likelihood : float
        Detections below this likelihood are dropped (pixels NaN); the likelihood is the confidence.
    """
    source = tracks.source
    report = ImportReport("dlc", source, frames_read=tracks.n_frames)
    psm = dict(psm or {})
    offsets = dict(offsets or {})
    _check_options_name_mapped_keypoints(mapping, psm, offsets)
    if isinstance(frame_offset, bool) or not isinstance(frame_offset, (int, np.integer)) or abs(frame_offset) > 2**31:
        raise ParameterError(
            f"frame_offset (--frame-offset) {frame_offset!r}: expected a whole number of frames within 2**31"
        )
    n = recording.n_frames
    rows = np.arange(tracks.n_frames) if tracks.frames is None else tracks.frames
    first, step = _video_frames_of(recording)
    video_frames = rows + frame_offset
    on_grid = (video_frames - first) % step == 0
    target = np.where(on_grid, (video_frames - first) // step, -1)
    placed = f" (recording frames are video frames {first}::{step})" if (first, step) != (0, 1) else ""
    if not np.array_equal(np.sort(target[on_grid]), np.arange(n)) and not truncate:  # rows placed by index
        which = "" if tracks.frames is None else f", by its index {_spans(rows)}"
        raise ValidationError(
            f"{source}: {tracks.n_frames} frames{which} (as recording frames {_spans(target[on_grid])}) but "
            f"recording {recording.name!r} has {n} frames (0..{n - 1}){placed}; pass truncate (--truncate) to "
            "import the overlap, or fix the frame offset (--frame-offset)"
        )
    inside = on_grid & (target >= 0) & (target < n)
    if not inside.any():
        raise ValidationError(
            f"{source}: no frame of the file falls inside the recording (frame offset {frame_offset}){placed}"
        )
    kept = int(inside.sum())
    if tracks.frames is not None:
        report.note(f"rows placed by the file's index: video frames {_spans(rows)}")
    if placed:
        report.note(f"rows placed on the recording's video frames {first}::{step}")
    report.drop(f"file frames between the recording's video frames ({first}::{step})", int((~on_grid).sum()))
    report.drop("file frames outside the recording", int(on_grid.sum()) - kept)
    report.drop("recording frames without detections", n - kept)
    if not 0.0 <= min_likelihood <= 1.0:
        raise ParameterError(f"min_likelihood={min_likelihood!r}: a DeepLabCut likelihood, in [0, 1]")
    keypoints = dict(recording.keypoints)
    unknown = [b for b in mapping if b not in tracks.pixels]
    if unknown:
        raise ParameterError(
            f"{source}: body part {unknown[0]!r} is not in the file; it has {', '.join(tracks.bodyparts)}"
        )
    if not mapping:
        raise ParameterError(f"{source}: map at least one body part to a keypoint (--map BODYPART=KEYPOINT)")
    _check_one_bodypart_per_keypoint(mapping)
    for bodypart, name in mapping.items():
        if name in keypoints and not replace:
            raise ValidationError(f"keypoint {name!r} already exists in recording {recording.name!r}; pass --replace")
        previous = keypoints.get(name)
        which = psm.get(name) or (previous.psm if previous is not None else name.split("_", 1)[0])
        if which not in recording.T_ecm_psm:
            known = ", ".join(recording.psms) or "none"
            raise ParameterError(
                f"keypoint {name!r}: PSM {which!r} has no kinematics in recording {recording.name!r} (known: {known}); "
                "name the keypoint <psm>_<part> or pass --psm KEYPOINT=PSM"
            )
        if name in offsets:
            offset = np.asarray(offsets[name], dtype=np.float64)
        elif previous is not None:
            offset = previous.offset
        else:
            offset = np.zeros(3)
            report.note(f"{name}: offset 0 (the {which} frame origin)")
        pixels = np.full((n, 2), np.nan)
        confidence = np.zeros(n)
        pixels[target[inside]] = tracks.pixels[bodypart][inside]
        confidence[target[inside]] = tracks.likelihood[bodypart][inside]
        _check_in_image(pixels, recording, f"{source}: {bodypart!r}")
        low = np.isfinite(pixels).all(axis=1) & (confidence < min_likelihood)
        report.drop(f"{bodypart} detections below likelihood {min_likelihood}", int(low.sum()))
        pixels[low] = np.nan
        confidence[low] = 0.0
        keypoints[name] = Keypoint(pixels, confidence, which, offset)
        detected = int(np.isfinite(pixels).all(axis=1).sum())
        report.note(f"{bodypart} -> {name} ({which}, {detected} detections)")
    report.frames_kept = kept
    out = dataclasses.replace(recording, keypoints=keypoints)
    return finish(out, [report]), report


def _video_frames_of(recording: Recording) -> tuple[int, int]:
    """``(first, step)``: recording frame k is video frame ``first + k * step``, from ``meta["video"]``
    (written by ``import video``; ``(0, 1)`` without it)."""
    video = recording.meta.get("video")
    if not video:
        return 0, 1
    if video["n_frames"] != recording.n_frames:
        raise ValidationError(
            f"recording {recording.name!r} has {recording.n_frames} frames but its video {video['source']!r} was "
            f"placed on {video['n_frames']} (meta['video']): it was cut since, so which video frame each frame is "
            "is unknown; add the detections before cutting it, or add the video again (import video --into REC "
            "--replace)"
        )
    return int(video["first_frame"]), int(video["step"])


def _check_options_name_mapped_keypoints(
    mapping: Mapping[str, str], psm: Mapping[str, str], offsets: Mapping[str, object]
) -> None:
    """Refuse a PSM or offset given for a keypoint no body part is mapped to (a misspelt name)."""
    mapped = set(mapping.values())
    for option, given in (("--psm", psm), ("--offset", offsets)):
        unknown = next((key for key in given if key not in mapped), None)
        if unknown is not None:
            raise ParameterError(
                f"{option} {unknown}=: no body part is mapped to keypoint {unknown!r} (--map gives "
                f"{', '.join(sorted(mapped)) or 'none'}); check its spelling"
            )


def _check_one_bodypart_per_keypoint(mapping: Mapping[str, str]) -> None:
    """Refuse two body parts mapped to one keypoint (the second would overwrite the first)."""
    by_keypoint: dict[str, list[str]] = {}
    for bodypart, name in mapping.items():
        by_keypoint.setdefault(name, []).append(bodypart)
    shared = next(((k, b) for k, b in by_keypoint.items() if len(b) > 1), None)
    if shared is not None:
        raise ParameterError(
            f"two --map entries target keypoint {shared[0]} ({', '.join(shared[1])}); map each body part to its own "
            "keypoint"
        )


def _check_in_image(pixels: NDArray[np.float64], recording: Recording, what: str) -> None:
    """Refuse detections ``(N, 2)`` px of which more than :data:`OFF_IMAGE_FRACTION` lie off the image."""
    width, height = recording.camera.image_size
    found = np.isfinite(pixels).all(axis=1)
    u, v = pixels[found, 0], pixels[found, 1]
    margin = OFF_IMAGE_MARGIN_PX
    off = (u < -0.5 - margin) | (u > width - 0.5 + margin) | (v < -0.5 - margin) | (v > height - 0.5 + margin)
    if found.any() and off.mean() > OFF_IMAGE_FRACTION:
        raise ValidationError(
            f"{what}: {int(off.sum())} of {int(found.sum())} detections lie off recording {recording.name!r}'s "
            f"{width}x{height} image (they reach {np.nanmax(u):.0f}, {np.nanmax(v):.0f} px): DeepLabCut ran on "
            "frames of another size; analyse the recording's video, or scale the pixels to its camera"
        )


def _spans(frames: NDArray[np.intp]) -> str:
    """``0..44`` for consecutive frames, up to four listed (``12, 47, 80``), else the first three and the last."""
    if len(frames) > 1 and np.array_equal(frames, np.arange(frames[0], frames[0] + len(frames))):
        return f"{frames[0]}..{frames[-1]}"
    if len(frames) <= 4:
        return ", ".join(str(f) for f in frames)
    return ", ".join(str(f) for f in frames[:3]) + f", .., {frames[-1]}"

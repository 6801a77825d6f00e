"""The recording file: HDF5 via h5py, versioned, written atomically, read without unpickling.

Layout (``docs/recording-format.md`` documents every field)::

    /                      attrs: format, schema_version, name, meta (JSON)
    time                   (N,) float64 s
    camera/K (3,3), camera/dist (D,), camera/image_size (2,) int
    kinematics/T_ecm_psm/<psm> (N,4,4), kinematics/T_base_ecm (N,4,4)
    keypoints/<name>/pixels (N,2), keypoints/<name>/confidence (N,), keypoints/<name>/offset (3,) attr psm
    images                 (N,H,W) uint8, chunked per frame, gzip
    target/T_cam_target (N,4,4), target/valid (N,) bool
    truth/T_cam_ecm (N,4,4), truth/T_ecm_psm/<psm> (N,4,4), truth/keypoints/<name> (N,2)
    rig/scope_axis_ecm     (3,)
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from .camera import Camera
from .errors import RecordingFormatError, ValidationError
from .h5file import attr_str, check_header, group, open_h5, put, read_array, reading, write_h5
from .recording import Keypoint, Recording, Target, Truth

FORMAT = "handeye-opt recording"
SCHEMA_VERSION = 1
_IMAGE_CHUNK_FRAMES = 1


class ImageStack:
    """Frames ``(N, H, W)`` uint8 in an HDF5 dataset, read on demand (picklable: reopens by path)."""

    def __init__(
        self, path: str | os.PathLike, frame_shape: tuple[int, int], frames: range, dataset: str = "images"
    ) -> None:
        self.path = Path(path)
        self.dataset = dataset
        self.frames = frames
        self._frame_shape = tuple(int(v) for v in frame_shape)
        self.dtype = np.dtype(np.uint8)
        self._file: h5py.File | None = None
        self._pid = -1

    @property
    def shape(self) -> tuple[int, int, int]:
        return (len(self.frames), *self._frame_shape)  # type: ignore[return-value]

    def __len__(self) -> int:
        return len(self.frames)

    def _ds(self) -> h5py.Dataset:
        if self._file is None or self._pid != os.getpid():
            self._file = h5py.File(self.path, "r")
            self._pid = os.getpid()
        return self._file[self.dataset]

    def __getitem__(self, index: Any) -> Any:
        if isinstance(index, slice):
            return ImageStack._view(self, self.frames[index])
        i = self.frames[int(index)]
        with reading(self.path, "recording"):
            return self._ds()[i]

    def read(self) -> NDArray[np.uint8]:
        """All frames of this view as one array (memory: N*H*W bytes)."""
        if len(self.frames) == 0:
            return np.zeros(self.shape, np.uint8)
        with reading(self.path, "recording"):
            ds = self._ds()
            if self.frames.step > 0:
                return ds[self.frames.start : self.frames.stop : self.frames.step]
            return np.stack([ds[i] for i in self.frames])

    def __array__(self, dtype: Any = None, copy: Any = None) -> NDArray:
        out = self.read()
        return out if dtype is None else out.astype(dtype)

    @classmethod
    def _view(cls, parent: ImageStack, frames: range) -> ImageStack:
        view = cls.__new__(cls)
        view.path, view.dataset, view.frames = parent.path, parent.dataset, frames
        view._frame_shape, view.dtype = parent._frame_shape, parent.dtype
        view._file, view._pid = None, -1
        return view

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_file"], state["_pid"] = None, -1
        return state

    def __repr__(self) -> str:
        return f"ImageStack({str(self.path)!r}, shape={self.shape})"


# --------------------------------------------------------------------------- writing


def save_recording(recording: Recording, path: str | os.PathLike, *, validate: bool = True) -> Path:
    """Write ``recording`` to ``path`` atomically (a temporary file, then one rename). Returns the path."""
    if validate:
        recording.validate()
    target = Path(path)
    with write_h5(target) as fh:
        _write(fh, recording)
    return target


def _write(fh: h5py.File, rec: Recording) -> None:
    fh.attrs["format"] = FORMAT
    fh.attrs["schema_version"] = SCHEMA_VERSION
    fh.attrs["name"] = rec.name
    fh.attrs["meta"] = json.dumps(dict(rec.meta))
    put(fh, "time", rec.time)
    cam = fh.create_group("camera")
    put(cam, "K", rec.camera.K)
    put(cam, "dist", rec.camera.dist)
    cam.create_dataset("image_size", data=np.asarray(rec.camera.image_size, dtype=np.int64))
    kin = fh.create_group("kinematics")
    psm_group = kin.create_group("T_ecm_psm")
    for psm, T in rec.T_ecm_psm.items():
        put(psm_group, psm, T)
    if rec.T_base_ecm is not None:
        put(kin, "T_base_ecm", rec.T_base_ecm)
    kps = fh.create_group("keypoints")
    for name, kp in rec.keypoints.items():
        g = kps.create_group(name)
        g.attrs["psm"] = kp.psm
        put(g, "pixels", kp.pixels)
        put(g, "confidence", kp.confidence)
        put(g, "offset", kp.offset)
    if rec.images is not None:
        n, h, w = rec.images.shape
        ds = fh.create_dataset(
            "images",
            shape=(n, h, w),
            dtype=np.uint8,
            chunks=(_IMAGE_CHUNK_FRAMES, h, w),
            compression="gzip",
            compression_opts=4,
            shuffle=True,
            fletcher32=True,
        )
        block = 64
        for start in range(0, n, block):
            stop = min(n, start + block)
            ds[start:stop] = np.asarray(rec.images[start:stop], dtype=np.uint8)
    if rec.target is not None:
        tg = fh.create_group("target")
        put(tg, "T_cam_target", rec.target.T_cam_target)
        put(tg, "valid", rec.target.valid)
    if rec.truth is not None:
        tr = fh.create_group("truth")
        if rec.truth.T_cam_ecm is not None:
            put(tr, "T_cam_ecm", rec.truth.T_cam_ecm)
        g = tr.create_group("T_ecm_psm")
        for psm, T in rec.truth.T_ecm_psm.items():
            put(g, psm, T)
        g = tr.create_group("keypoints")
        for name, px in rec.truth.keypoints.items():
            put(g, name, px)
    rig = fh.create_group("rig")
    put(rig, "scope_axis_ecm", rec.scope_axis_ecm)


# --------------------------------------------------------------------------- reading


def load_recording(path: str | os.PathLike, *, validate: bool = True, lazy_images: bool = True) -> Recording:
    """Read a recording file; images stay on disk (read per frame) unless ``lazy_images=False``.

    The file's seal (checksum) is verified first; a file another tool wrote is first opened in a
    sandboxed subprocess, so a corrupt file is rejected with RecordingFormatError and never crashes.
    """
    p = Path(path)
    with reading(p, "recording"), open_h5(p, "recording") as fh:
        check_header(fh, p, FORMAT, SCHEMA_VERSION)
        rec = _read(fh, p, lazy_images)
    if validate:
        try:
            rec.validate()
        except ValidationError as exc:
            raise ValidationError(f"{p}: {exc}") from None
    return rec


def _read_flags(fh: h5py.File, name: str, p: Path) -> NDArray[np.bool_]:
    """A boolean dataset, also as integers 0/1 (as other tools write flags)."""
    flags = read_array(fh, name, p, kinds="biu")
    if flags.dtype.kind != "b" and not np.isin(flags, (0, 1)).all():
        raise RecordingFormatError(f"{p}: dataset {name!r} holds values other than 0 and 1; expected flags")
    return flags.astype(bool)


def _read(fh: h5py.File, p: Path, lazy_images: bool) -> Recording:
    try:
        meta = json.loads(attr_str(fh, "meta", p, "{}"))
    except json.JSONDecodeError:
        raise RecordingFormatError(f"{p}: attribute 'meta' is not valid JSON") from None
    if not isinstance(meta, dict):
        raise RecordingFormatError(f"{p}: attribute 'meta' must be a JSON object")
    size = read_array(fh, "camera/image_size", p, kinds="iu")
    if size.shape != (2,):
        raise RecordingFormatError(f"{p}: camera/image_size has shape {size.shape}, expected (2,)")
    try:
        camera = Camera(read_array(fh, "camera/K", p), read_array(fh, "camera/dist", p), tuple(int(v) for v in size))
    except ValidationError as exc:
        raise ValidationError(f"{p}: {exc}") from None
    T_ecm_psm: dict[str, NDArray] = {}
    for psm in group(fh, "kinematics/T_ecm_psm", p) or {}:
        T_ecm_psm[psm] = read_array(fh, f"kinematics/T_ecm_psm/{psm}", p)
    T_base_ecm = read_array(fh, "kinematics/T_base_ecm", p) if "kinematics/T_base_ecm" in fh else None
    keypoints: dict[str, Keypoint] = {}
    for name in group(fh, "keypoints", p) or {}:
        g = fh[f"keypoints/{name}"]
        keypoints[name] = Keypoint(
            read_array(fh, f"keypoints/{name}/pixels", p),
            read_array(fh, f"keypoints/{name}/confidence", p),
            attr_str(g, "psm", p),
            read_array(fh, f"keypoints/{name}/offset", p),
        )
    images: Any = None
    if "images" in fh:
        ds = fh["images"]
        if not isinstance(ds, h5py.Dataset) or ds.dtype != np.uint8 or ds.ndim != 3:
            raise RecordingFormatError(f"{p}: images must be an (N, H, W) uint8 dataset")
        images = (
            ImageStack(p, ds.shape[1:], range(ds.shape[0])) if lazy_images else read_array(fh, "images", p, kinds="u")
        )
    target = None
    if group(fh, "target", p) is not None:
        target = Target(read_array(fh, "target/T_cam_target", p), _read_flags(fh, "target/valid", p))
    truth = None
    if group(fh, "truth", p) is not None:
        truth = Truth(
            read_array(fh, "truth/T_cam_ecm", p) if "truth/T_cam_ecm" in fh else None,
            {k: read_array(fh, f"truth/T_ecm_psm/{k}", p) for k in (group(fh, "truth/T_ecm_psm", p) or {})},
            {k: read_array(fh, f"truth/keypoints/{k}", p) for k in (group(fh, "truth/keypoints", p) or {})},
        )
    axis = read_array(fh, "rig/scope_axis_ecm", p) if "rig/scope_axis_ecm" in fh else np.array([0.0, 0.0, 1.0])
    time = read_array(fh, "time", p)
    if time.ndim != 1:
        raise RecordingFormatError(f"{p}: dataset 'time' has shape {time.shape}, expected (N,): one stamp per frame")
    return Recording(
        time=time,
        camera=camera,
        T_ecm_psm=T_ecm_psm,
        keypoints=keypoints,
        T_base_ecm=T_base_ecm,
        images=images,
        target=target,
        truth=truth,
        scope_axis_ecm=axis,
        name=attr_str(fh, "name", p, "") or p.stem,
        meta=meta,
    )

"""Safe HDF5 files: sealed atomic writes, checked reads, and a sandboxed first look at foreign files.

libhdf5 can crash or hang on a corrupt file, which no Python ``except`` catches. So every file
handeye-opt writes is *sealed*: a SHA-256 of its content sits in the HDF5 user block (the first 512
bytes, which HDF5 itself ignores), and a reader checks it before libhdf5 sees a byte. A file without
a seal (written by another tool) is first opened in a throw-away subprocess with memory and time
limits; only if that survives is it opened here. Datasets carry fletcher32 checksums as well.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .atomic import atomic_write
from .errors import HandEyeError, RecordingFormatError, with_article

USERBLOCK_BYTES = 512
SEAL_MAGIC = b"handeye-opt sha256 "
FILTERS = {"compression": "gzip", "compression_opts": 1, "fletcher32": True, "shuffle": True}
H5_ERRORS = (OSError, RuntimeError, KeyError, ValueError, TypeError, IndexError, AttributeError, OverflowError)
"""What h5py and libhdf5 raise on a corrupt file; readers turn these into RecordingFormatError."""

_MAX_EXPANSION = 2000.0  # a compressed dataset may decompress to at most this many times its stored bytes
PROBE_TIMEOUT_S = 60.0
PROBE_MEMORY_BYTES = 4 << 30

_PROBE = r"""
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, ({mem}, {mem}))
import h5py
def visit(name, obj):
    for key in list(obj.attrs):
        obj.attrs[key]
    if isinstance(obj, h5py.Dataset) and obj.dtype.kind in "fiub":
        stored = obj.id.get_storage_size()
        if obj.size * obj.dtype.itemsize <= max(1 << 20, 2000 * stored):
            obj[()]
try:
    with h5py.File(sys.argv[1], "r") as fh:
        visit("/", fh)
        fh.visititems(visit)
except Exception:
    pass
"""


def _digest(path: Path) -> bytes:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        fh.seek(USERBLOCK_BYTES)
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest().encode()


def _seal(path: Path) -> None:
    header = SEAL_MAGIC + _digest(path) + b"\n"
    with open(path, "r+b") as fh:
        fh.write(header.ljust(USERBLOCK_BYTES, b"\0"))


@contextlib.contextmanager
def write_h5(path: str | os.PathLike) -> Iterator[h5py.File]:
    """Yield a new HDF5 file that, on success, is sealed and renamed onto ``path`` in one step."""
    with atomic_write(path, suffix=".h5") as tmp:
        with h5py.File(tmp, "w", libver="latest", userblock_size=USERBLOCK_BYTES) as fh:
            yield fh
        _seal(tmp)


def put(group: h5py.Group, name: str, data: ArrayLike) -> h5py.Dataset:
    """Write a dataset with the checksum and compression filters (empty arrays unfiltered)."""
    array = np.asarray(data)
    return group.create_dataset(name, data=array, **(FILTERS if array.size else {}))


def check_integrity(path: Path, kind: str) -> None:
    """Verify a sealed file's checksum, or look at an unsealed one in a sandboxed subprocess first."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(USERBLOCK_BYTES)
    except OSError as exc:
        raise RecordingFormatError(f"{path}: cannot read ({exc.strerror})") from None
    if not head.startswith(SEAL_MAGIC):
        _probe(path, kind)
        return
    digest = head[len(SEAL_MAGIC) : len(SEAL_MAGIC) + 64]
    if _digest(path) != digest:
        raise RecordingFormatError(
            f"{path}: checksum mismatch: the {kind} file was modified or damaged after handeye-opt wrote it; "
            f"to change {with_article(kind)}, load it, edit the object and save it again (a file edited in place "
            "cannot be told from a damaged one)"
        )


def _probe(path: Path, kind: str) -> None:
    code = _PROBE.format(mem=PROBE_MEMORY_BYTES)
    try:
        proc = subprocess.run(
            [sys.executable, "-I", "-c", code, str(path)], capture_output=True, timeout=PROBE_TIMEOUT_S, check=False
        )
    except subprocess.TimeoutExpired:
        raise RecordingFormatError(
            f"{path}: reading it hangs the HDF5 library (> {PROBE_TIMEOUT_S:.0f} s); the {kind} file is corrupt"
        ) from None
    if proc.returncode != 0:
        raise RecordingFormatError(
            f"{path}: reading it crashes the HDF5 library (exit {proc.returncode}); the {kind} file is corrupt"
        )


@contextlib.contextmanager
def reading(path: Path, kind: str) -> Iterator[None]:
    """Turn any low-level failure while reading ``path`` into one RecordingFormatError."""
    try:
        yield
    except HandEyeError:
        raise
    except MemoryError:
        raise RecordingFormatError(
            f"{path}: the {kind} file claims more data than fits in memory; it is corrupt"
        ) from None
    except H5_ERRORS as exc:
        raise RecordingFormatError(f"{path}: corrupt or malformed {kind} file ({type(exc).__name__}: {exc})") from None


def open_h5(path: str | os.PathLike, kind: str, *, verify: bool = True) -> h5py.File:
    """Open an HDF5 file read-only after :func:`check_integrity`, with one clear error on failure."""
    p = Path(path)
    if not p.exists():
        raise RecordingFormatError(f"{p}: no such file")
    if p.is_dir():
        raise RecordingFormatError(f"{p}: is a folder, expected {with_article(kind)} file (.h5)")
    if verify:
        check_integrity(p, kind)
    try:
        return h5py.File(p, "r")
    except H5_ERRORS as exc:
        raise RecordingFormatError(f"{p}: not a readable HDF5 {kind} file ({exc})") from None


def attr_str(node: h5py.HLObject, key: str, path: Path, default: str | None = None) -> str:
    """A string attribute (bytes decoded); missing without a default, or not a string, is an error."""
    value = node.attrs.get(key, default)
    if value is None:
        raise RecordingFormatError(f"{path}: attribute {key!r} is missing on {node.name}")
    if isinstance(value, bytes):
        value = value.decode("utf-8", errors="replace")
    if not isinstance(value, str):
        raise RecordingFormatError(f"{path}: attribute {key!r} on {node.name} is not a string")
    return value


def check_header(fh: h5py.File, path: Path, fmt: str, supported: int) -> int:
    """Check the ``format`` and ``schema_version`` attributes; return the version."""
    found = attr_str(fh, "format", path)
    if found != fmt:
        raise RecordingFormatError(f"{path}: format attribute is {found!r}, expected {fmt!r}; not a {fmt} file")
    version = fh.attrs.get("schema_version")
    if not isinstance(version, (int, np.integer)):
        raise RecordingFormatError(f"{path}: schema_version attribute is missing or not an integer")
    if int(version) > supported or int(version) < 1:
        raise RecordingFormatError(
            f"{path}: schema_version {int(version)} is not supported (this handeye-opt reads 1..{supported}); "
            "upgrade handeye-opt or re-export the file"
        )
    return int(version)


def read_array(fh: h5py.File, name: str, path: Path, *, kinds: str = "fiub") -> NDArray:
    """Read a numeric dataset, refusing object/string dtypes and implausible decompressed sizes."""
    node = fh.get(name)
    if node is None:
        raise RecordingFormatError(f"{path}: dataset {name!r} is missing")
    if not isinstance(node, h5py.Dataset):
        raise RecordingFormatError(f"{path}: {name!r} is a group, expected a dataset")
    if node.dtype.kind not in kinds:
        expected = "integers" if set(kinds) <= set("iu") else "numbers"
        raise RecordingFormatError(f"{path}: dataset {name!r} has dtype {node.dtype}, expected {expected}")
    stored = node.id.get_storage_size()
    nbytes = node.size * node.dtype.itemsize
    limit = max(1 << 20, _MAX_EXPANSION * stored) if node.compression else max(1 << 20, 2 * os.path.getsize(path))
    if nbytes > limit:
        raise RecordingFormatError(
            f"{path}: dataset {name!r} claims shape {node.shape} ({nbytes} bytes) but stores {stored} bytes; "
            "the file is corrupt or truncated"
        )
    try:
        return node[()]
    except H5_ERRORS as exc:
        raise RecordingFormatError(f"{path}: dataset {name!r} cannot be read ({exc})") from None


def group(fh: h5py.File, name: str, path: Path) -> h5py.Group | None:
    """The group ``name`` or None; a dataset in its place is an error."""
    node = fh.get(name)
    if node is None:
        return None
    if not isinstance(node, h5py.Group):
        raise RecordingFormatError(f"{path}: {name!r} is a dataset, expected a group")
    return node

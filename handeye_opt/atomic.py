"""Atomic file writes: write to a temporary file beside the target, then rename over it."""

from __future__ import annotations

import contextlib
import os
import signal
import stat
import tempfile
import threading
import types
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import OutputError


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, *, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path in ``path``'s folder; on success it replaces ``path`` in one rename.

    If the body raises (or the process dies), ``path`` keeps its old content or stays absent and the
    temporary file is removed (a killed process may leave a ``.<name>.*.tmp`` file, never a half target).
    The file gets the permissions of any new file (``0o666`` less the umask). A path that cannot be
    written raises :class:`OutputError` naming it.
    """
    target, tmp = _temporary(path, suffix)
    try:
        with _interrupts_noted() as interrupted:
            yield tmp
        if interrupted:  # a Ctrl-C that a library swallowed while writing: the write is not finished
            raise KeyboardInterrupt
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        try:
            os.replace(tmp, target)
        except OSError as exc:
            raise _cannot_write(target, exc) from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def _interrupts_noted() -> Iterator[list[int]]:
    """Note every SIGINT during the block (and raise it as usual). h5py's cleanup callbacks swallow a
    KeyboardInterrupt raised inside them: a write interrupted there went on, replaced the target and the
    command exited 0. Only the main thread handles signals; elsewhere nothing is noted."""
    noted: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield noted
        return
    previous = signal.getsignal(signal.SIGINT)

    def note(signum: int, frame: types.FrameType | None) -> None:
        if previous == signal.SIG_IGN:
            return
        noted.append(signum)
        (previous if callable(previous) else signal.default_int_handler)(signum, frame)

    signal.signal(signal.SIGINT, note)
    try:
        yield noted
    finally:
        signal.signal(signal.SIGINT, previous)


def check_writable(path: str | os.PathLike, *, inputs: Iterable[str | os.PathLike | None] = ()) -> None:
    """Raise :class:`OutputError` now if :func:`atomic_write` could not write ``path`` (before long work), or
    if ``path`` is one of the files ``inputs`` the command reads (writing would replace it)."""
    for source in inputs:
        if source is not None and _same_file(path, source):
            raise OutputError(
                f"output {str(path)!r} is the input {str(source)!r}: writing it would replace what is read; "
                "choose another output path"
            )
    target = _target(path)
    if target.parent.exists():
        _, tmp = _temporary(path, "")
        tmp.unlink()
        return
    # the folders are made when the file is written, not now: a command that fails first leaves none
    existing = next(folder for folder in target.parents if folder.exists())
    if not existing.is_dir():
        raise _cannot_write(target, OSError("not a folder"))
    if not os.access(existing, os.W_OK | os.X_OK):
        raise _cannot_write(target, PermissionError(13, f"{str(existing)!r} is not writable"))


def _same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:  # either is missing: not the same file
        return False


def _target(path: str | os.PathLike) -> Path:
    """The file to replace for ``path``: the file a symbolic link points to (the link is kept), else ``path``;
    :class:`OutputError` for a folder, or for anything else that is not a regular file (a device such as
    ``/dev/null``, a named pipe, a socket), which the rename would replace by a regular file."""
    target = Path(path)
    if not str(path) or target.is_dir():
        raise OutputError(f"output {str(path)!r}: is a folder, not a file; name the file to write")
    target = Path(os.path.realpath(target)) if target.is_symlink() else target
    try:
        mode = target.stat().st_mode
    except OSError:  # absent (or unreadable, which writing it reports): nothing to replace
        return target
    if not stat.S_ISREG(mode):
        kind = _FILE_KINDS.get(stat.S_IFMT(mode), "not a regular file")
        raise OutputError(
            f"output {str(path)!r}: is {kind}, not a regular file; the output is written beside it and renamed "
            "over its path, which would replace it: name a regular file to write"
        )
    return target


_FILE_KINDS = {
    stat.S_IFCHR: "a character device",
    stat.S_IFBLK: "a block device",
    stat.S_IFIFO: "a named pipe (FIFO)",
    stat.S_IFSOCK: "a socket",
}


def _temporary(path: str | os.PathLike, suffix: str) -> tuple[Path, Path]:
    """The target and a new empty temporary file beside it (its folder made), or :class:`OutputError`."""
    target = _target(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=f"{suffix}.tmp", dir=target.parent)
        os.fchmod(fd, 0o666 & ~_umask())
        os.close(fd)
    except OSError as exc:
        raise _cannot_write(target, exc) from None
    return target, Path(tmp_name)


def output_folder(path: str | os.PathLike) -> Path:
    """``path`` as a folder that exists (made with its parents); :class:`OutputError` if it cannot be."""
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        if folder.exists() and not folder.is_dir():
            raise OutputError(f"output folder {str(folder)!r}: is a file; choose a folder") from None
        raise _cannot_write(folder, exc) from None
    return folder


def _cannot_write(target: Path, exc: OSError) -> OutputError:
    blocking = next((p for p in target.parents if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        return OutputError(f"output {str(target)!r}: {str(blocking)!r} is a file, not a folder; choose another path")
    return OutputError(f"output {str(target)!r}: cannot be written ({exc.strerror or exc}); choose a writable path")


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask

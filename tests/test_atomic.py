"""Atomic writes: unwritable outputs raise OutputError naming the path; new files get the umask's mode."""

from __future__ import annotations

import os

import pytest

from handeye_opt.atomic import atomic_write, output_folder
from handeye_opt.errors import OutputError


def write(path, text="x"):
    with atomic_write(path) as tmp:
        tmp.write_text(text)


def test_unwritable_outputs_name_the_path_and_leave_nothing(tmp_path):
    (tmp_path / "a.h5").write_text("old")
    with pytest.raises(OutputError, match="is a folder, not a file; name the file"):
        write(tmp_path)
    with pytest.raises(OutputError, match=r"'.*a\.h5' is a file, not a folder"):
        write(tmp_path / "a.h5" / "x.h5")
    with pytest.raises(OutputError, match="output folder .*a.h5': is a file"):
        output_folder(tmp_path / "a.h5")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.h5"] and (tmp_path / "a.h5").read_text() == "old"


def test_new_files_get_the_umask_mode_not_the_temporary_files(tmp_path):
    old = os.umask(0o027)
    try:
        write(tmp_path / "deep" / "r.json")
    finally:
        os.umask(old)
    assert (tmp_path / "deep" / "r.json").stat().st_mode & 0o777 == 0o640
    assert output_folder(tmp_path / "new" / "folder").is_dir()


def test_an_interrupt_a_library_swallowed_during_the_write_still_stops_it(tmp_path):
    # h5py's cleanup callbacks swallow a KeyboardInterrupt raised inside them ("Exception ignored in ..."):
    # the save went on, replaced the file and the command exited 0
    import signal

    (tmp_path / "a.h5").write_text("old")
    # Python's own handler, as in a terminal (a shell starts background jobs with SIGINT ignored)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt), atomic_write(tmp_path / "a.h5") as tmp:
            tmp.write_text("half")
            try:
                signal.raise_signal(signal.SIGINT)
            except KeyboardInterrupt:
                pass  # as the library's callback does
            tmp.write_text("new")
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)
    assert (tmp_path / "a.h5").read_text() == "old" and os.listdir(tmp_path) == ["a.h5"]
    write(tmp_path / "a.h5", "new")  # an uninterrupted write is unaffected
    assert (tmp_path / "a.h5").read_text() == "new"

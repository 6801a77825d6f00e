"""Atomic writes: unwritable outputs raise OutputError naming the path; new files get the umask's mode."""

from __future__ import annotations

import os

import pytest

from handeye_opt.atomic import atomic_write, check_writable, output_folder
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


def test_a_symbolic_link_keeps_pointing_at_the_file_it_names_which_is_replaced(tmp_path):
    # the link used to be replaced by a regular file, leaving the file it pointed to (a dVRK config) stale
    (tmp_path / "real").mkdir()
    (tmp_path / "real" / "console.json").write_text("old")
    (tmp_path / "link.json").symlink_to("real/console.json")
    write(tmp_path / "link.json", "new")
    assert (tmp_path / "link.json").is_symlink() and (tmp_path / "real" / "console.json").read_text() == "new"
    assert sorted(p.name for p in (tmp_path / "real").iterdir()) == ["console.json"]


def test_checking_an_output_in_new_folders_makes_none_and_names_a_file_in_the_way(tmp_path):
    # a command that failed after the check (a missing input) left the empty folders behind
    check_writable(tmp_path / "a" / "b" / "out.csv")
    assert not (tmp_path / "a").exists()
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputError, match=r"'.*f' is a file, not a folder"):
        check_writable(tmp_path / "f" / "b" / "out.csv")
    write(tmp_path / "a" / "b" / "out.csv")  # the write itself makes them
    assert (tmp_path / "a" / "b" / "out.csv").read_text() == "x"


def test_an_output_that_is_a_device_or_a_pipe_is_refused_not_replaced(tmp_path):
    # the rename replaced them with a regular file: `-o /dev/null` run as root left no /dev/null
    fifo = tmp_path / "out.fifo"
    os.mkfifo(fifo)
    (tmp_path / "link.h5").symlink_to(fifo)
    for path in (fifo, tmp_path / "link.h5"):
        with pytest.raises(OutputError, match=r"is a named pipe \(FIFO\), not a regular file"):
            check_writable(path)
        with pytest.raises(OutputError, match="name a regular file to write"):
            write(path)
    assert fifo.is_fifo() and sorted(p.name for p in tmp_path.iterdir()) == ["link.h5", "out.fifo"]
    with pytest.raises(OutputError, match="'/dev/null': is a character device"):
        check_writable("/dev/null")

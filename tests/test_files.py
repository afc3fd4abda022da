"""mvp.files: the atomic writes of checkpoints, encoders, run logs, records and mesh caches."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from mvp.files import write_atomic, write_text_atomic


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path) -> None:
    path = tmp_path / "log.csv"
    write_text_atomic(path, "a,b\r\n1,2\r\n")

    def broken(f):
        f.write(b"half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_atomic(path, broken)
    assert path.read_bytes() == b"a,b\r\n1,2\r\n"  # newlines as given (CSV rows end in \r\n)
    assert [p.name for p in tmp_path.iterdir()] == ["log.csv"]


def test_writes_make_the_folder_and_replace_the_file(tmp_path) -> None:
    path = tmp_path / "new" / "record.json"
    write_text_atomic(str(path), "{}\n")
    write_atomic(path, lambda f: f.write(b'{"x": 1}\n'))
    assert path.read_text() == '{"x": 1}\n'
    # The mode of a plain open(), not mkstemp's 0600: records and caches are read by others.
    plain = tmp_path / "plain"
    plain.write_text("")
    assert path.stat().st_mode == plain.stat().st_mode


def test_a_writer_killed_mid_write_leaves_no_temporary_after_the_next_write(tmp_path) -> None:
    path = tmp_path / "checkpoint.pt"
    # A writer killed mid-write: its process is gone, its temporary file stays behind.
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        text=True,
        capture_output=True,
        check=True,
    ).stdout.strip()
    stale = tmp_path / f".checkpoint.pt.{dead}.0123abcd.tmp"
    stale.write_bytes(b"half")
    live = tmp_path / f".checkpoint.pt.{os.getpid()}.4567ef00.tmp"  # a writer still at work
    live.write_bytes(b"busy")
    other = tmp_path / f".config.json.{dead}.89ab.tmp"  # another file's: not this write's
    other.write_bytes(b"x")
    write_text_atomic(path, "whole")
    assert path.read_text() == "whole"
    assert not stale.exists() and live.exists() and other.exists()

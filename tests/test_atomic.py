"""Files written whole or not at all: a failed write leaves what was there, no temporary file, and
one line naming the file and why."""

from __future__ import annotations

import pytest

from swarmcore.atomic import write_atomic, write_text_atomic
from swarmcore.errors import OutputError


def test_a_text_is_written_whole_as_utf8_and_replaces_the_old_file(tmp_path):
    path = tmp_path / "metrics.json"
    path.write_text("old", encoding="utf-8")
    write_text_atomic(path, "é\n")
    assert path.read_bytes() == b"\xc3\xa9\n" and [p.name for p in tmp_path.iterdir()] == ["metrics.json"]


def test_a_directory_that_does_not_exist_is_one_line_naming_the_file(tmp_path):
    path = tmp_path / "missing" / "metrics.json"
    with pytest.raises(OutputError) as err:
        write_text_atomic(path, "x")
    assert str(err.value) == f"cannot write {path}: No such file or directory"


def test_a_writer_that_fails_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "trace.npz"
    path.write_bytes(b"old")

    def half_then_fail(f):
        f.write(b"half")
        raise ValueError("the writer's own bug")

    with pytest.raises(ValueError, match="the writer's own bug"):
        write_atomic(path, half_then_fail)
    assert path.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["trace.npz"]

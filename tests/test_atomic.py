"""atomic.py: the one atomic file write (reports, caches): whole or untouched, hidden temporaries, normal modes."""

import os
import stat

import pytest

from bumplab.atomic import atomic_write, write_text


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "report.md"
    target.write_text("old")

    def explode(tmp):
        open(tmp, "w").write("partial")
        raise RuntimeError("disk full")
    with pytest.raises(RuntimeError):
        atomic_write(str(target), explode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.md"]
    assert target.read_text() == "old"


def test_the_temporary_is_hidden_beside_the_target_and_keeps_its_extension(tmp_path):
    seen = []

    def write(tmp):
        seen.append(tmp)
        open(tmp, "w").write("x")
    atomic_write(tmp_path / "plot.png", write)
    folder, name = os.path.split(seen[0])
    assert folder == str(tmp_path) and name.startswith(".plot.") and name.endswith(".tmp.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plot.png"]


def test_a_written_file_has_the_modes_of_any_new_file(tmp_path):
    """Regression: the report wrote 0600 files through mkstemp."""
    old = os.umask(0o022)
    try:
        write_text(tmp_path / "report.md", "text")
        open(tmp_path / "plain.txt", "w").close()
    finally:
        os.umask(old)
    mode = stat.S_IMODE((tmp_path / "report.md").stat().st_mode)
    assert mode == stat.S_IMODE((tmp_path / "plain.txt").stat().st_mode) == 0o644
    assert (tmp_path / "report.md").read_text() == "text"

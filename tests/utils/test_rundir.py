"""A run directory is one unit (rctad/utils/rundir.py): staged, moved into place whole, one writer."""
import os
import subprocess
import sys

import pytest

from rctad.errors import UserError
from rctad.utils.rundir import check_run_target, remove_leftovers, run_directory


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_run_appears_only_when_complete(tmp_path):
    out = tmp_path / "run"
    with run_directory(out) as staged:
        (staged / "metrics.json").write_text("{}")
        assert not out.exists() and staged.name.startswith(".run.partial-")
        assert (tmp_path / ".run.lock").read_text() == str(os.getpid())
    assert (out / "metrics.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]          # no lock, no staging left


def test_a_failed_run_leaves_the_old_one_untouched(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "metrics.json").write_text("old")
    with pytest.raises(RuntimeError):
        with run_directory(out, overwrite=True) as staged:
            (staged / "metrics.json").write_text("new")
            raise RuntimeError("killed mid-way")
    assert (out / "metrics.json").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_an_existing_run_is_refused_unless_overwrite_which_replaces_it_whole(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "metrics.json").write_text("old")
    (out / "grid.json").write_text("old")                                 # a file the new run does not write
    with pytest.raises(UserError, match="already holds a run; pass --overwrite"):
        check_run_target(out, overwrite=False)
    with run_directory(out, overwrite=True) as staged:
        (staged / "metrics.json").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json"]      # never a mix of two runs
    assert (out / "metrics.json").read_text() == "new"


def test_an_empty_folder_or_a_file(tmp_path):
    (tmp_path / "empty").mkdir()
    check_run_target(tmp_path / "empty", overwrite=False)                 # nothing to lose
    with run_directory(tmp_path / "empty") as staged:
        (staged / "x").write_text("1")
    assert (tmp_path / "empty" / "x").exists()
    (tmp_path / "f").write_text("")
    with pytest.raises(UserError, match="is a file"):
        check_run_target(tmp_path / "f", overwrite=True)


def test_a_second_writer_is_refused_naming_the_holder(tmp_path):
    out = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        (tmp_path / ".run.lock").write_text(str(holder.pid))
        with pytest.raises(UserError, match=f"another rctad process \\(pid {holder.pid}\\)"):
            check_run_target(out, overwrite=True)
        with pytest.raises(UserError, match=f"pid {holder.pid}"):
            with run_directory(out, overwrite=True):
                pass
    finally:
        holder.kill()
        holder.wait()
    assert not out.exists()


def test_leftovers_of_a_killed_writer_are_cleared(tmp_path):
    out = tmp_path / "run"
    dead = _dead_pid()
    (tmp_path / ".run.lock").write_text(str(dead))
    (tmp_path / f".run.partial-{dead}").mkdir()
    (tmp_path / f".run.old-{dead}").mkdir()                               # killed between the two renames
    (tmp_path / f".run.old-{dead}" / "metrics.json").write_text("old")
    (tmp_path / f".run.partial-{os.getpid()}x").mkdir()                   # not a writer's name: kept
    removed = remove_leftovers(out)
    assert {p.name for p in removed} == {".run.lock", f".run.partial-{dead}"}
    assert (out / "metrics.json").read_text() == "old"                    # the old run is put back
    with run_directory(out, overwrite=True) as staged:                    # and the next writer proceeds
        (staged / "metrics.json").write_text("new")
    assert (out / "metrics.json").read_text() == "new"


def test_a_disabled_directory_is_the_target_itself(tmp_path):
    with run_directory(tmp_path / "run", enabled=False) as staged:
        assert staged == tmp_path / "run"
    assert not (tmp_path / "run").exists()


def test_an_output_under_a_file_is_one_line(tmp_path):
    from rctad.errors import UserError
    from rctad.utils.rundir import exclusive_writer
    (tmp_path / "afile").write_text("x")
    with pytest.raises(UserError, match="cannot be written"):
        with exclusive_writer(tmp_path / "afile" / "run"):
            pass

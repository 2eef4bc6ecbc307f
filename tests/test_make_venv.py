"""The environment builder: clear reasons for failures, and broken venvs detected (standard library only)."""

import importlib.util
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "tools" / "make_venv.py"
spec = importlib.util.spec_from_file_location("make_venv", SCRIPT)
make_venv = importlib.util.module_from_spec(spec)
spec.loader.exec_module(make_venv)


def test_an_unreachable_registry_is_named_as_such():
    log = "WARNING: Retrying ... NewConnectionError('...: Failed to establish a new connection: [Errno 101] Network is unreachable')"
    assert make_venv.pip_failure_reason(log) == "the package registry could not be reached"


def test_a_missing_version_gives_pips_own_error_line():
    log = "Collecting bpy==9.9\nERROR: Could not find a version that satisfies the requirement bpy==9.9\nERROR: No matching distribution found for bpy==9.9\n"
    assert make_venv.pip_failure_reason(log) == "No matching distribution found for bpy==9.9"


def test_a_venv_without_stamp_or_interpreter_is_not_healthy(tmp_path):
    lock = tmp_path / "lock.txt"
    lock.write_text("numpy==1.26.4\n")
    venv = tmp_path / "venv"
    assert not make_venv.is_healthy(venv, lock)
    (venv / "bin").mkdir(parents=True)
    (venv / make_venv.STAMP).write_text(make_venv.lock_digest(lock))
    assert not make_venv.is_healthy(venv, lock), "a stamp without a working interpreter is broken"


def test_the_running_venv_is_healthy_for_its_lock_and_stale_for_another(tmp_path):
    venv = Path(sys.prefix)
    stamp = venv / make_venv.STAMP
    if not stamp.is_file():
        pytest.skip("this interpreter was not built by tools/make_venv.py")
    locks = [p for p in (SCRIPT.parent.parent / "locks").glob("*.txt")
             if make_venv.lock_digest(p) == stamp.read_text().strip()]
    assert len(locks) == 1
    assert make_venv.is_healthy(venv, locks[0])
    other = tmp_path / "lock.txt"
    other.write_text("something else\n")
    assert not make_venv.is_healthy(venv, other)

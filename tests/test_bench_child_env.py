"""benchmarks/child_env.py: the processes a benchmark times cache their bytecode, whatever this process's
environment says, and find the given checkout first."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.fixture
def child_env(monkeypatch):
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    import child_env

    return child_env


def _import_in_child(env: dict[str, str], where: Path) -> list[Path]:
    """Import the module ``probe_mod`` from ``where`` in a new process; the bytecode files written for it."""
    subprocess.run([sys.executable, "-c", "import probe_mod"], env=env, cwd=where, check=True)
    return sorted((where / "__pycache__").glob("probe_mod.*.pyc"))


def test_a_timed_child_writes_bytecode_that_this_environment_would_not(child_env, monkeypatch, tmp_path):
    monkeypatch.setenv("PYTHONDONTWRITEBYTECODE", "1")
    monkeypatch.delenv("PYTHONPYCACHEPREFIX", raising=False)
    (tmp_path / "probe_mod.py").write_text("VALUE = 1\n")
    env = child_env.child_env(str(tmp_path))
    assert _import_in_child(dict(os.environ, PYTHONPATH=str(tmp_path)), tmp_path) == []  # the host's setting
    assert "PYTHONDONTWRITEBYTECODE" not in env
    assert len(_import_in_child(env, tmp_path)) == 1


def test_the_given_directories_come_first_on_the_path_and_none_is_skipped(child_env, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", "/elsewhere")
    assert child_env.child_env("/a", None, "/b")["PYTHONPATH"].split(":") == ["/a", "/b", "/elsewhere"]
    monkeypatch.delenv("PYTHONPATH")
    assert "PYTHONPATH" not in child_env.child_env(None)

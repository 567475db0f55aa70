"""The helper that compiles a command's kernels beside it on a fresh clone (controllers/precompile.py).

The manifest must name every kernel a run of each criterion calls, with the one signature it calls
it with: otherwise the helper compiles versions nobody uses and the run compiles its own.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numba
import pytest

from arm4dof.controllers import CONTROLLERS, precompile

#: Runs every criterion for two steps in a fresh process and prints each arm4dof kernel's signatures.
_SIGNATURES = """
import json, sys, contextlib, io
from numba.core.registry import CPUDispatcher
from arm4dof.controllers import CONTROLLERS, precompile
from arm4dof.experiments.cli import main
for name in CONTROLLERS:
    with contextlib.redirect_stdout(io.StringIO()):
        main(["run", "--controller", name, "--duration-s", "0.002"])
out = {}
for modname, mod in list(sys.modules.items()):
    for attr, value in vars(mod).items() if modname.startswith("arm4dof.") else ():
        if isinstance(value, CPUDispatcher) and value.py_func.__module__ == modname and value.signatures:
            out[modname + ":" + attr] = [[precompile.argument_spec(t) for t in sig] for sig in value.signatures]
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def compiled() -> dict[str, list]:
    """``{module:kernel: [signature specs]}`` after a short run of every criterion, in a fresh process."""
    out = subprocess.run([sys.executable, "-c", _SIGNATURES], check=True, capture_output=True, text=True,
                         env={**os.environ, precompile.SWITCH: "0"}).stdout
    return json.loads(out.splitlines()[-1])


def test_every_kernel_a_run_calls_has_one_signature_and_it_is_the_manifests(compiled):
    manifest = precompile.load_manifest()
    assert set(manifest) == set(CONTROLLERS)
    listed: dict[str, list] = {}
    for entries in manifest.values():
        for module, name, spec in entries:
            listed.setdefault(f"{module}:{name}", [])
            if spec not in listed[f"{module}:{name}"]:
                listed[f"{module}:{name}"].append(spec)
    many = {k: v for k, v in compiled.items() if len(v) > 1}
    assert not many, f"kernels compiled more than once: {sorted(many)}"
    # Regenerate with: python -m arm4dof.experiments.kernel_manifest. (A kernel only kernels call, such as
    # motor._apply, is listed from a cold run; loaded from the cache with its caller, it shows no signature.)
    assert {k: listed.get(k) for k in compiled} == compiled
    assert all(len(v) == 1 for v in listed.values())


def test_a_sample_has_the_type_its_spec_describes():
    for entries in precompile.load_manifest().values():
        for module, name, specs in entries:
            assert isinstance(getattr(__import__(module, fromlist=[name]), name), numba.core.registry.CPUDispatcher)
            for spec in specs:
                assert precompile.argument_spec(numba.typeof(precompile.sample(spec))) == spec


def test_an_unknown_argument_type_is_refused_by_name():
    with pytest.raises(TypeError, match="complex128"):
        precompile.argument_spec(numba.complex128)


def test_no_helper_when_everything_is_cached_or_when_switched_off(monkeypatch):
    monkeypatch.setattr(precompile, "is_cached", lambda entry: True)
    with precompile.background(["velocity"]) as proc:
        assert proc is None
    monkeypatch.setattr(precompile, "is_cached", lambda entry: False)
    monkeypatch.setenv(precompile.SWITCH, "0")
    with precompile.background(["velocity"]) as proc:
        assert proc is None
    with precompile.background(["no_such_criterion"]) as proc:
        assert proc is None


def test_no_helper_when_no_cpu_is_free(monkeypatch):
    monkeypatch.setattr(precompile, "is_cached", lambda entry: False)
    monkeypatch.delenv(precompile.SWITCH, raising=False)
    monkeypatch.setattr(precompile.os, "getloadavg", lambda: (float(precompile.os.cpu_count()), 0.0, 0.0))
    assert not precompile.core_free()
    with precompile.background(["velocity"]) as proc:
        assert proc is None
    monkeypatch.setenv(precompile.SWITCH, "1")  # whatever the load
    with precompile.background(["velocity"]) as proc:
        assert proc is not None
    monkeypatch.setattr(precompile.os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    assert precompile.core_free() == (precompile.os.cpu_count() > 1)


def test_a_cold_cache_starts_the_helper_and_leaving_the_block_stops_it(monkeypatch):
    monkeypatch.setattr(precompile, "core_free", lambda: True)
    monkeypatch.setattr(precompile, "is_cached", lambda entry: False)
    monkeypatch.delenv(precompile.SWITCH, raising=False)
    with precompile.background(["velocity"]) as proc:
        assert proc is not None
    assert proc.poll() is not None  # stopped (or already done: every kernel was in the cache)


def test_the_helper_loads_or_compiles_every_entry_it_is_given():
    entries = precompile.needed(["velocity"])
    assert [e[1] for e in entries][:1] == ["_batch_state"]  # the first kernel a step calls
    precompile.compile_entries(entries[-2:])  # cached by the runs above: a load each
    for module, name, specs in entries[-2:]:
        dispatcher = getattr(__import__(module, fromlist=[name]), name)
        assert tuple(numba.typeof(precompile.sample(s)) for s in specs) in dispatcher.signatures


def test_a_missing_or_malformed_manifest_starts_nothing(monkeypatch, tmp_path):
    bad = tmp_path / "kernels.json"
    for text in (None, "not json", '{"order": {"velocity": ["x:y"]}}', '{"kernels": {}, "order": {"velocity": ["x:y"]}}'):
        if text is not None:
            bad.write_text(text)
        monkeypatch.setattr(precompile, "MANIFEST", bad)
        assert precompile.needed(["velocity"]) == []
        with precompile.background(["velocity"]) as proc:
            assert proc is None

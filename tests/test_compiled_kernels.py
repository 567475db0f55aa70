"""The compiled kernels (Cython, built at install) check every array argument at the call.

A kernel reads its arrays through raw pointers, so an array of the wrong dtype, layout or number
of dimensions, or a read-only output, must raise a TypeError that names the argument instead of
reading or writing the wrong memory.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path

import numpy as np
import pytest

import arm4dof
from arm4dof.controllers import _linalg

ROOT = Path(arm4dof.__file__).parent


def test_every_kernel_module_is_compiled():
    """Every *.pyx beside the package's modules imports as an extension (built at install), not as source."""
    sources = sorted(p for d in ("controllers", "envs/core", "envs/gym") for p in (ROOT / d).glob("*.pyx"))
    assert sources, "no kernel sources found"
    for pyx in sources:
        name = "arm4dof." + ".".join(pyx.relative_to(ROOT).with_suffix("").parts)
        module = importlib.import_module(name)
        assert Path(module.__file__).suffix == ".so", f"{name} loaded from {module.__file__}"


@pytest.mark.parametrize("bad, message", [
    (np.zeros((2, 3, 4), dtype=np.float32), "a must be a C-contiguous float64 array of 3 dimensions"),
    (np.zeros((2, 4, 3)).transpose(0, 2, 1), "C-contiguous: False"),
    (np.zeros((3, 4)), "of 3 dimensions, got float64 of shape (3, 4)"),
    ([[[0.0] * 4] * 3], "a must be a numpy array, got list"),
])
def test_a_bad_array_argument_is_named(bad, message):
    jac = np.zeros((2, 3, 4))
    with pytest.raises(TypeError) as err:
        _linalg.gram3_inverse(bad, jac, 1.0)
    assert message in str(err.value)


def test_the_second_argument_is_named_too():
    with pytest.raises(TypeError, match="^jac must be"):
        _linalg.gram3_inverse(np.zeros((2, 3, 4)), np.zeros((2, 3, 4), dtype=np.int64), 1.0)


def test_results_are_new_c_ordered_arrays():
    """The kernels return fresh arrays: writing into one leaves the inputs and later results alone."""
    rng = np.random.default_rng(0)
    jac = rng.normal(size=(5, 3, 4))
    gram, inv, trace, outside = _linalg.gram3_inverse(jac, jac, 1e-3)
    np.testing.assert_allclose(gram, jac @ np.swapaxes(jac, 1, 2), rtol=1e-13)
    np.testing.assert_allclose(inv, np.linalg.inv(gram), rtol=1e-9)
    np.testing.assert_allclose(trace, np.trace(np.linalg.inv(gram), axis1=1, axis2=2), rtol=1e-9)
    assert outside.dtype == np.bool_ and outside.shape == (5,)
    for out in (gram, inv, trace, outside):
        assert out.flags.c_contiguous and out.flags.writeable and out.flags.owndata
    gram[:] = 0.0
    again = _linalg.gram3_inverse(jac, jac, 1e-3)[0]
    assert np.abs(again).max() > 0


def test_a_stale_build_is_refused(monkeypatch):
    """A build whose recorded source hash differs from the .pyx beside it (edited since) is not used."""
    from arm4dof.controllers import compiled
    from arm4dof.errors import KernelBuildError

    assert compiled.kernels("controllers._linalg") is _linalg
    monkeypatch.setattr(compiled, "source_sha256", lambda pyx: "0" * 64)
    with pytest.raises(KernelBuildError, match="built from other sources than .*_linalg.pyx"):
        compiled.kernels("controllers._linalg")


def test_a_missing_build_names_the_remedy():
    from arm4dof.controllers import compiled
    from arm4dof.errors import KernelBuildError

    with pytest.raises(KernelBuildError, match="are not built .*pip install -e .*gcc python3-dev"):
        compiled.kernels("controllers._no_such_kernels")


def test_the_recorded_hash_is_the_hash_of_the_sources():
    from arm4dof.controllers.source_hash import source_sha256

    assert _linalg.SOURCE_SHA256 == source_sha256(ROOT / "controllers" / "_linalg.pyx")


@pytest.mark.skipif(not (ROOT / "setup.py").is_file(), reason="an installed wheel: no build step")
def test_an_install_without_a_compiler_says_what_to_install():
    import os
    import subprocess
    import sys

    env = {**os.environ, "CC": "/nonexistent/cc"}
    out = subprocess.run([sys.executable, "setup.py", "build_ext", "--inplace"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode != 0
    assert "needs a C compiler ('/nonexistent/cc' is not on PATH)" in out.stderr
    assert "apt-get install gcc python3-dev" in out.stderr


def _sources_hash_of(module_file: Path, name: str) -> str:
    """``SOURCE_SHA256`` of the module file, loaded in a new interpreter."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", "import importlib.util as u, sys; s = u.spec_from_file_location("
                          f"{name!r}, sys.argv[1]); m = u.module_from_spec(s); s.loader.exec_module(m); "
                          "print(m.SOURCE_SHA256)", str(module_file)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


#: Runs setup.py with every read of the files named in ARM4DOF_TEST_UNREADABLE failing as an unreadable file's
#: does for a user who is not root (the tests may run as root, who reads any file).
_UNREADABLE_SETUP = """
import os, pathlib, runpy, sys
unreadable, read = set(os.environ["ARM4DOF_TEST_UNREADABLE"].split(os.pathsep)), pathlib.Path.read_bytes
def read_bytes(self):
    if str(self) in unreadable:
        raise PermissionError(13, "Permission denied", str(self))
    return read(self)
pathlib.Path.read_bytes = read_bytes
sys.argv = ["setup.py", *sys.argv[1:]]
runpy.run_path("setup.py", run_name="__main__")
"""


def _copy_built_tree(tmp_path: Path) -> Path:
    """A copy of the repository whose in-place modules carry their stamps (built once here if they do not)."""
    import shutil
    import subprocess
    import sys

    tree = tmp_path / "tree"
    shutil.copytree(ROOT, tree, ignore=shutil.ignore_patterns(".git", ".venv", "build", "results", "__pycache__",
                                                              "*.egg-info", "*.mcap", "*.mp4"))
    if not all(p.with_name(p.name + ".build").is_file() for p in _in_place(tree)):
        out = subprocess.run([sys.executable, "setup.py", "build_ext", "--inplace", "--build-lib", str(tmp_path / "l0"),
                              "--build-temp", str(tmp_path / "t0")], cwd=tree, capture_output=True, text=True,
                             timeout=600)
        assert out.returncode == 0, out.stderr
    return tree


def _in_place(tree: Path) -> list[Path]:
    """The kernel modules built in place in ``tree``, sorted."""
    return sorted(p for d in ("controllers", "envs/core", "envs/gym") for p in (tree / d).glob("_*.so"))


@pytest.mark.skipif(not (ROOT / "setup.py").is_file(), reason="an installed wheel: no build step")
def test_a_build_takes_the_modules_already_built_with_the_same_sources_and_compiles_a_damaged_one(tmp_path):
    """A second build (pip builds each install in a new directory) copies each in-place module whose stamp
    names its sources' hash, the build's flags and the file's bytes, byte for byte, and leaves its file alone (the same
    inode: setuptools would delete and write it again). A module cut short, one with a byte changed where the
    loader never looks, one built with other compiler flags (its stamp says so) and one this user cannot read
    are compiled again and put in place."""
    import json
    import subprocess
    import sys

    from arm4dof.controllers.source_hash import source_sha256

    tree = _copy_built_tree(tmp_path)
    in_place = _in_place(tree)
    assert len(in_place) == sum(len(list((tree / d).glob("*.pyx"))) for d in ("controllers", "envs/core", "envs/gym"))
    whole = {p.relative_to(tree): (p.read_bytes(), p.stat().st_ino) for p in in_place}  # two are named _energy
    damaged = {stem: next(p for p in in_place if p.name.startswith(f"{stem}.") and "controllers" in p.parts)
               for stem in ("_limits", "_pinv", "_feedback", "_state")}
    data = whole[damaged["_limits"].relative_to(tree)][0]
    damaged["_limits"].write_bytes(data[: len(data) // 2])  # the source hash is in the first half
    data = bytearray(whole[damaged["_pinv"].relative_to(tree)][0])
    data[data.index(b"GCC: (") + 1] ^= 0x20  # in .comment: the module still loads, with its hash
    damaged["_pinv"].write_bytes(bytes(data))
    stamp = damaged["_feedback"].with_name(damaged["_feedback"].name + ".build")
    record = json.loads(stamp.read_text())
    record["build"]["commands"][0].append("-O0")  # as if built with CFLAGS=-O0
    stamp.write_text(json.dumps(record))
    env = {**os.environ, "ARM4DOF_TEST_UNREADABLE": str(damaged["_state"])}
    out = subprocess.run([sys.executable, "-c", _UNREADABLE_SETUP, "build_ext", "--inplace", "--build-lib",
                          str(tmp_path / "lib"), "--build-temp", str(tmp_path / "temp")], cwd=tree, env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    compiled = sorted(Path(line.split(" -c ")[1].split()[0]).stem for line in (out.stdout + out.stderr).splitlines()
                      if " -c " in line and "gcc" in line)
    assert compiled == sorted(damaged), compiled
    built = {p.relative_to(tmp_path / "lib" / "arm4dof"): p for p in (tmp_path / "lib" / "arm4dof").rglob("_*.so")}
    assert sorted(built) == sorted(whole)
    for path in in_place:
        rel = path.relative_to(tree)
        data, inode = whole[rel]
        if path in damaged.values():
            assert path.read_bytes() == built[rel].read_bytes(), f"{rel} is not the one compiled"
            assert json.loads(path.with_name(path.name + ".build").read_text())["build"]["commands"][0][-1] != "-O0"
        else:
            assert built[rel].read_bytes() == data == path.read_bytes(), f"{rel} is not the one in place"
            assert path.stat().st_ino == inode, f"{rel} was written again"
    limits = damaged["_limits"]
    assert _sources_hash_of(limits, "arm4dof.controllers._limits") == source_sha256(tree / "controllers" / "_limits.pyx")
    assert not list(tree.rglob(".*.tmp")), "a staged module was left"


@pytest.mark.parametrize("call, message", [
    (lambda: _linalg.gram3_inverse(np.zeros((2, 3, 4)), np.zeros((2, 3, 5)), 1.0), "jac (as a) must have 4 entries along axis 2"),
    (lambda: _linalg.solve_lower(np.zeros((3, 3)), np.zeros((2, 4, 1)), True), "chol (as rhs) must have 4 entries"),
    (lambda: _linalg.solve_lower_t(np.zeros((1, 4, 4)), np.zeros((2, 4, 1)), False), "must have 2 entries along axis 0"),
    (lambda: _linalg.half_quadratic(np.zeros((2, 4)), np.zeros((3, 3))), "weight must have 4 entries"),
    (lambda: _linalg.right_mul(np.zeros((2, 3, 4)), np.zeros((3, 4))), "w must have 4 entries along axis 0"),
    (lambda: _linalg.cholesky(np.zeros((2, 3, 4))), "a must have 3 entries along axis 2"),
])
def test_extents_that_do_not_match_are_refused_before_any_read(call, message):
    """The kernels read through pointers: one array's extents implied by another's are checked first."""
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        call()


def test_public_motor_functions_name_a_wrong_batch():
    """The motor model's public functions check the arrays a user passes against the state's shape."""
    import mujoco

    from arm4dof.assets import load_model
    from arm4dof.controllers.motor import torque_to_voltage, voltage_to_torque
    from arm4dof.controllers.robot import Robot
    from arm4dof.controllers.state import State
    from arm4dof.errors import ControllerInputError

    model = load_model()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    robot = Robot(model)
    state = State.from_data(robot, data)
    with pytest.raises(ControllerInputError, match=r"voltage_v must have shape \(1, 4\) for this state, got \(1, 4000\)"):
        voltage_to_torque(robot, state, np.ones((1, 4000)))
    with pytest.raises(ControllerInputError, match=r"torque_nm must have shape \(1, 4\) for this state, got \(1000000, 4\)"):
        torque_to_voltage(robot, state, np.ones((10**6, 4)))


def test_a_state_from_other_arrays_is_kept_as_c_ordered_float64():
    """A state built from int, float32 or Fortran-ordered arrays holds what the kernels read."""
    from arm4dof.controllers.state import State

    q = np.asfortranarray(np.zeros((4, 2), dtype=np.float32)).T  # (2, 4), not C-ordered
    state = State(np.zeros(2), q, np.zeros((2, 4), dtype=int), np.zeros((2, 4)), np.zeros((2, 4, 4)),
                  np.zeros((2, 3, 4)), np.zeros((2, 3, 4)), np.zeros((2, 4)), np.zeros((2, 4)), np.zeros((2, 3)))
    for value in (state.q, state.qd):
        assert value.dtype == np.float64 and value.flags.c_contiguous


def test_the_command_line_names_a_missing_build_in_one_line(monkeypatch, capsys):
    """A command module whose kernels cannot load stops the CLI with one error line, not a traceback."""
    from arm4dof.errors import KernelBuildError
    from arm4dof.experiments import cli

    def unbuilt(command=None):
        raise KernelBuildError("the compiled kernels arm4dof.envs.core._metrics are not built")

    monkeypatch.setattr(cli, "build_parser", unbuilt)
    assert cli.main(["--help"]) == 1
    err = capsys.readouterr().err
    assert err == "arm4dof: error: the compiled kernels arm4dof.envs.core._metrics are not built\n"


def _fused_inputs(batch: int = 2):
    """A live state of ``batch`` paper arms and the arguments every fused criterion kernel shares."""
    from arm4dof.assets import load_model
    from arm4dof.controllers.robot import Robot
    from arm4dof.envs.core import BatchStepper

    robot = Robot(load_model())
    state = BatchStepper(robot.model, batch, nthread=1, robot=robot).state()
    rows = [np.full((batch, 3), v) for v in (1.0, 0.1, 0.01)]
    return state, rows, np.eye(robot.nv)


@pytest.mark.parametrize("change, message", [
    ({"buffer": lambda s: s.buffer[:-1]}, "buffer has"),
    ({"at": lambda s: s.layout.offsets(1)}, "offsets are for"),
    ({"winv": lambda s: np.eye(5), "weight": lambda s: np.eye(5)}, "offsets are for 4 joints of 2 simulations, the kernel's arrays for 5"),
    ({"limit_cost": lambda s: np.zeros((3, 4))}, "limit_cost must have 2 entries along axis 0"),
    ({"weight": lambda s: np.eye(3)}, "weight must have 4 entries along axis 0"),
    ({"x_ref": lambda s: np.zeros((2, 4))}, "x_ref must have 3 entries along axis 1"),
])
def test_a_fused_criterion_kernel_refuses_a_state_or_array_that_does_not_fit(change, message):
    """The velocity step reads the state buffer through pointers at the Offsets it is given: a buffer too short,
    offsets of another batch or joint count, or an array of other extents is refused before any read."""
    from arm4dof.controllers.compiled import kernels

    state, (x, xd, xdd), w = _fused_inputs()
    args = {"buffer": state.buffer, "at": state.layout.offsets(2), "x_ref": x, "xd_ref": xd, "xdd_ref": xdd, "winv": w,
            "weight": w, "limit_cost": np.empty((0, 0))}
    args.update({k: f(state) for k, f in change.items()})
    with pytest.raises(ValueError, match=message):
        kernels("controllers._velocity").resolve(*args.values(), 5e-4, 50.0, 0.04, 0.04)

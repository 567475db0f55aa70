"""OpenGL only when something renders: MUJOCO_GL=osmesa without libOSMesa breaks nothing else.

Each test runs a fresh interpreter with ``MUJOCO_GL=osmesa`` and libOSMesa hidden: a
prelude makes ``ctypes.CDLL`` refuse any library whose name contains "osmesa" before
anything is imported, so the machine's own libraries do not matter (PyOpenGL and
:mod:`arm4dof.envs.render.gl_check` both load through ``ctypes.CDLL``). Under that
misconfiguration ``import mujoco``, ``arm4dof model``, ``arm4dof run`` without video or
camera images and an environment without ``render_mode`` work, and a render fails with
``GLBackendError`` naming the Debian package to install.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

HIDE_OSMESA = textwrap.dedent("""
    import ctypes
    _load = ctypes.CDLL.__init__
    def _refuse_osmesa(self, name, *args, **kwargs):
        if name is not None and "osmesa" in str(name).lower():
            raise OSError(f"{name}: cannot open shared object file (hidden by the test)")
        _load(self, name, *args, **kwargs)
    ctypes.CDLL.__init__ = _refuse_osmesa
""")

CLI = HIDE_OSMESA + "import sys\nfrom arm4dof.experiments.cli import main\nsys.exit(main(sys.argv[1:]))\n"


def _python(code: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["MUJOCO_GL"] = "osmesa"
    return subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def test_import_mujoco_survives_the_missing_library(tmp_path) -> None:
    out = _python(HIDE_OSMESA + "import mujoco, ctypes\n"
                  "try:\n    ctypes.CDLL('libOSMesa.so.8')\nexcept OSError:\n    print('hidden', mujoco.__version__)\n",
                  cwd=tmp_path)
    assert out.returncode == 0 and out.stdout.startswith("hidden"), out.stderr


def test_model_and_run_without_images_work(tmp_path) -> None:
    out = _python(CLI, "model", "--json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert len(json.loads(out.stdout)["S_model_kg_m2"]) == 4
    log = tmp_path / "run.mcap"
    out = _python(CLI, "run", "--controller", "velocity", "--duration-s", "0.05", "--json",
                  "--mcap", str(log), "--image-hz", "0", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["controller"] == "velocity" and log.stat().st_size > 0


def test_rendering_commands_exit_1_naming_the_package(tmp_path) -> None:
    for argv in (["--video", str(tmp_path / "run.mp4")], ["--mcap", str(tmp_path / "run.mcap")]):
        out = _python(CLI, "run", "--controller", "velocity", "--duration-s", "0.05", *argv, cwd=tmp_path)
        assert out.returncode == 1, out.stderr
        assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr
        assert "GL" in out.stderr and "apt-get install libosmesa6" in out.stderr


GYM = HIDE_OSMESA + textwrap.dedent("""
    import gymnasium, numpy as np
    import arm4dof.envs.render.gl_check as gl_check
    probes = []
    _loads = gl_check.library_loads
    gl_check.library_loads = lambda backend: probes.append(backend) or _loads(backend)
    import arm4dof
    from arm4dof.experiments.cli import build_parser
    import arm4dof.envs.render.offscreen, arm4dof.envs.render.video
    build_parser()
    env = gymnasium.make("arm4dof:Arm4DOF-v0")
    env.reset(seed=0)
    _, reward, *_ = env.step(np.zeros(4))
    env.close()
    print("simulated", np.isfinite(reward), probes)
    env = gymnasium.make("arm4dof:Arm4DOF-v0", render_mode="rgb_array", width=32, height=32)
    env.reset(seed=0)
    try:
        env.render()
    except arm4dof.Arm4dofError as exc:
        print("render", type(exc).__name__, probes, exc)
""")


def test_env_without_render_mode_works_and_rendering_raises_gl_backend_error(tmp_path) -> None:
    out = _python(GYM, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    simulated, rendered = out.stdout.strip().splitlines()
    assert simulated == "simulated True []"  # nothing probed GL on import, make, reset or step
    assert rendered.startswith("render GLBackendError ['osmesa']"), rendered
    assert "MUJOCO_GL=osmesa" in rendered and "apt-get install libosmesa6" in rendered


def test_a_backend_name_mujoco_refuses_is_one_line_not_an_import_traceback() -> None:
    env = {**os.environ, "MUJOCO_GL": "bogus"}
    for argv in (["model"], ["paper", "--no-video", "--out", "/nonexistent/x"], ["--version"]):
        done = subprocess.run([sys.executable, "-m", "arm4dof.experiments", *argv], env=env,
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 1, (argv, done.stderr)
        assert "Traceback" not in done.stderr
        assert done.stderr.strip() == ("arm4dof: error: MUJOCO_GL='bogus' is not a backend MuJoCo knows; "
                                       "use egl or osmesa (headless) or glfw, or unset it")


def test_glfw_without_a_display_is_one_line_naming_the_headless_backends(tmp_path) -> None:
    """MUJOCO_GL=glfw on a headless host: GLFW makes no window (it only warns), so the failure must come from
    the backend's probe, not as MuJoCo's FatalError traceback from the first MjrContext."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "PYOPENGL_PLATFORM")}
    done = subprocess.run([sys.executable, "-m", "arm4dof.experiments", "run", "--controller", "velocity",
                           "--duration-s", "0.05", "--video", str(tmp_path / "run.mp4")], cwd=tmp_path,
                          env={**env, "MUJOCO_GL": "glfw"}, capture_output=True, text=True, timeout=300)
    assert done.returncode == 1, done.stderr
    assert "Traceback" not in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "glfw" in done.stderr and "MUJOCO_GL=egl" in done.stderr and "osmesa" in done.stderr
    assert not (tmp_path / "run.mp4").exists()

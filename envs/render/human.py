"""``render_mode="human"``: MuJoCo's passive viewer window, where a display exists.

A ``DISPLAY`` that is set is not enough (a stale one over SSH is the usual case): MuJoCo's viewer
exits the whole interpreter when GLFW cannot initialise. So :func:`has_display` first initialises
GLFW in a short child process (:data:`PROBE_TIMEOUT_S` at most), once per process and display.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys

import mujoco

from arm4dof.errors import UsageError

__all__ = ["NoDisplayError", "HumanViewer", "PROBE_TIMEOUT_S", "display_problem", "has_display", "require_display"]

#: Longest wait for the child process that initialises GLFW [s].
PROBE_TIMEOUT_S = 10.0
_PROBE = "import sys, glfw\nok = glfw.init()\nglfw.terminate()\nsys.exit(0 if ok else 3)"


class NoDisplayError(UsageError):
    """``render_mode="human"`` without a display to open a window on."""


@functools.lru_cache(maxsize=None)
def _probe(display: str, wayland: str) -> str | None:
    """None when GLFW initialises in a child process on this ``DISPLAY`` / ``WAYLAND_DISPLAY``, else why not."""
    try:
        done = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                              timeout=PROBE_TIMEOUT_S, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return f"GLFW did not initialise within {PROBE_TIMEOUT_S:g} s"
    except OSError as exc:
        return f"the display probe could not start: {exc}"
    if done.returncode == 0:
        return None
    lines = [line.split("Error:", 1)[-1].strip() for line in done.stderr.splitlines() if "Error" in line]
    return f"GLFW cannot initialise: {lines[0] if lines else f'exit status {done.returncode}'}"


def display_problem() -> str | None:
    """None where a window can be opened (macOS and Windows always), else why not: neither ``DISPLAY`` nor
    ``WAYLAND_DISPLAY`` is set, or GLFW cannot initialise on it (:func:`_probe`, cached per display)."""
    if sys.platform in ("darwin", "win32"):
        return None
    display, wayland = os.environ.get("DISPLAY", ""), os.environ.get("WAYLAND_DISPLAY", "")
    if not (display or wayland):
        return "DISPLAY or WAYLAND_DISPLAY is not set"
    why = _probe(display, wayland)
    return None if why is None else f"DISPLAY={display!r} WAYLAND_DISPLAY={wayland!r}: {why}"


def has_display() -> bool:
    """Whether a window can be opened (:func:`display_problem` is None)."""
    return display_problem() is None


def require_display() -> None:
    """Raise :class:`NoDisplayError` unless :func:`has_display`, with the reason."""
    why = display_problem()
    if why is not None:
        raise NoDisplayError(f"render_mode='human' needs a display ({why}); "
                             "use render_mode='rgb_array' and RecordVideo on a headless machine")


class HumanViewer:
    """A window on one ``MjData`` (``mujoco.viewer.launch_passive``), refreshed by :meth:`sync`.

    Raises:
        NoDisplayError: Where there is no display; use ``render_mode="rgb_array"`` there.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, camera_id: int) -> None:
        require_display()
        import mujoco.viewer

        self._handle = mujoco.viewer.launch_passive(model, data, show_left_ui=False, show_right_ui=False)
        if camera_id >= 0:
            with self._handle.lock():
                self._handle.cam.type, self._handle.cam.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, camera_id

    def sync(self) -> None:
        """Show the data's current state."""
        self._handle.sync()

    def close(self) -> None:
        """Close the window (idempotent)."""
        if self._handle is not None:
            self._handle.close()
            self._handle = None

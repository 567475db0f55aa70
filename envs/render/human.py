"""``render_mode="human"``: MuJoCo's passive viewer window, where a display exists."""

from __future__ import annotations

import os
import sys

import mujoco

from arm4dof.errors import UsageError

__all__ = ["NoDisplayError", "HumanViewer", "has_display", "require_display"]


class NoDisplayError(UsageError):
    """``render_mode="human"`` without a display to open a window on."""


def has_display() -> bool:
    """Whether a window can be opened: macOS and Windows always, elsewhere ``DISPLAY`` or ``WAYLAND_DISPLAY``."""
    return sys.platform in ("darwin", "win32") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def require_display() -> None:
    """Raise :class:`NoDisplayError` unless :func:`has_display`."""
    if not has_display():
        raise NoDisplayError("render_mode='human' needs a display (DISPLAY or WAYLAND_DISPLAY is not set); "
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

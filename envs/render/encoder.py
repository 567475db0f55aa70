"""H.264 encoding of rendered frames, and the checks of a video's path, size, rate and camera.

:class:`VideoEncoder` writes RGB frames as H.264 yuv420p (``imageio-ffmpeg``, :data:`ENCODER_SETTINGS`)
through a temporary file beside the output (:class:`~arm4dof.envs.logs.outputs.AtomicOutput`), so a
failure or an abort leaves the output as it was. The checks need neither OpenGL nor a file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import mujoco
import numpy as np
from numpy.typing import NDArray

from arm4dof.envs.logs.outputs import AtomicOutput
from arm4dof.envs.render.offscreen import OffscreenRenderer
from arm4dof.errors import UsageError

__all__ = ["MIN_FPS", "MAX_FPS", "VIDEO_SUFFIXES", "MAX_FRAME_PX", "ENCODER_SETTINGS", "VideoEncoder",
           "check_even_size", "check_video_path", "check_video_args", "encode_frames"]

#: Lowest frame rate [1/s]: one frame per 1000 s of run. ffmpeg is given the rate as a fraction of
#: denominator at most 10^6, so below about 5e-7 fps it reads 0 and fails, and near 1e-6 it writes an
#: mp4 that does not play.
MIN_FPS = 1e-3
#: Highest frame rate [1/s]: the shipped arm is sampled at 1 kHz, so more frames only repeat poses.
MAX_FPS = 1000.0
#: Containers the H.264 encoder writes, by file suffix.
VIDEO_SUFFIXES = (".mp4", ".mkv", ".mov", ".avi")
#: Largest frame side of a video [px] (a grid's whole frame included).
MAX_FRAME_PX = 8192


def check_even_size(width: int, height: int) -> None:
    """Refuse a frame size that yuv420p cannot hold (odd) or beyond :data:`MAX_FRAME_PX`.

    Raises:
        UsageError: Naming the size.
    """
    if width % 2 or height % 2:
        raise UsageError(f"yuv420p needs an even width and height, got {width} x {height}")
    if max(width, height) > MAX_FRAME_PX:
        raise UsageError(f"a video frame of {width} x {height} px is larger than {MAX_FRAME_PX} px on a side")


def check_video_path(out: str | Path) -> None:
    """Refuse a video output that is a directory or whose suffix names no container the encoder writes.

    Raises:
        UsageError: Naming the path and the suffixes that work.
    """
    path = Path(out)
    if path.is_dir():
        raise UsageError(f"the video output {path} is a directory; give a file such as {path / 'run.mp4'}")
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise UsageError(f"the video output {path} must end in one of {', '.join(VIDEO_SUFFIXES)}")


def check_video_args(model: mujoco.MjModel, *, width: int, height: int, fps: float, camera: str | int) -> None:
    """Validate a video's frame size, frame rate and camera without OpenGL or any file.

    Raises:
        UsageError: On an odd or too large size, a frame rate outside [:data:`MIN_FPS`, :data:`MAX_FPS`],
            or an unknown camera.
    """
    if not (np.isfinite(fps) and MIN_FPS <= fps <= MAX_FPS):
        raise UsageError(f"the video frame rate must be in [{MIN_FPS:g}, {MAX_FPS:g}] fps, got {fps:.10g}")
    check_even_size(width, height)
    OffscreenRenderer.check_args(model, width=width, height=height, camera=camera)


#: The H.264 encoder's settings (ffmpeg's libx264), as every video is written. One encoder thread: the
#: frames come from a renderer slower than the encoder, and x264's threads would only add their own CPU.
ENCODER_SETTINGS = {"codec": "libx264", "pix_fmt": "yuv420p", "crf": 20, "preset": "veryfast", "threads": 1}


class VideoEncoder:
    """H.264 yuv420p writer (``imageio-ffmpeg``) into a temporary file beside ``out``, which
    becomes ``out`` on :meth:`close`; :meth:`abort` (or a failure) leaves ``out`` as it was.

    Raises:
        UsageError: If the width or height is odd (a ``ValueError``).
        OSError: If no file can be written beside ``out``.
    """

    def __init__(self, out: str | Path, *, width: int, height: int, fps: float) -> None:
        import imageio_ffmpeg

        check_even_size(width, height)
        self.out, self._file = Path(out), AtomicOutput(out, "video file")
        try:
            enc = ENCODER_SETTINGS
            self._gen = imageio_ffmpeg.write_frames(str(self._file.tmp), (width, height), fps=fps, codec=enc["codec"],
                                                    pix_fmt_in="rgb24", pix_fmt_out=enc["pix_fmt"], quality=None,
                                                    macro_block_size=1, ffmpeg_log_level="error",
                                                    output_params=["-crf", str(enc["crf"]), "-preset", enc["preset"],
                                                                   "-threads", str(enc["threads"])])
            self._gen.send(None)
        except BaseException:
            self._file.discard()
            raise
        self.frames = 0

    def write(self, frame: NDArray) -> None:
        """Append one RGB ``(H, W, 3)`` uint8 frame."""
        self._gen.send(np.ascontiguousarray(frame, dtype=np.uint8))
        self.frames += 1

    def close(self) -> int:
        """Finish the file and put it in place; return the number of frames written."""
        try:
            self._gen.close()
        except BaseException:
            self._file.discard()
            raise
        self._file.commit()
        return self.frames

    def abort(self) -> None:
        """Stop ffmpeg and delete the unfinished file (without imageio-ffmpeg's warning that it has no frames:
        it is being thrown away)."""
        import logging

        log = logging.getLogger("imageio_ffmpeg")
        was, log.disabled = log.disabled, True
        try:
            self._gen.close()
        except Exception:  # noqa: BLE001 - the file is being thrown away
            pass
        finally:
            log.disabled = was
        self._file.discard()


def encode_frames(frames: Iterator[NDArray], out: str | Path, *, width: int, height: int, fps: float,
            renderer: OffscreenRenderer | None = None) -> int:
    """Encode ``frames`` into ``out`` and close ``renderer`` (if given); on any failure ``out`` is untouched."""
    try:
        enc = VideoEncoder(out, width=width, height=height, fps=fps)
    except BaseException:
        if renderer is not None:
            renderer.close()
        raise
    try:
        for frame in frames:
            enc.write(frame)
    except BaseException:
        enc.abort()
        raise
    finally:
        if renderer is not None:
            renderer.close()
    return enc.close()

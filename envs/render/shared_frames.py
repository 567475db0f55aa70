"""Video frames handed from forked worker processes to their parent through shared memory.

A chunk of frames returned by a job is pickled by the worker, sent through the pool's result pipe
in 64 KiB pieces and unpickled by the parent: for paper.mp4's 96 frames of 960x480 about half a
second of CPU between them. :class:`SharedFrames` is an anonymous shared mapping made before the
workers are forked (they inherit it), cut into slots of one chunk each: a worker copies its chunk
into the slot it was given (:func:`put_frames`) and returns only the chunk's shape, the parent reads
the frames in place (:meth:`SharedFrames.frames`). A slot is given to the next chunk only once the
parent has used the frames in it (:class:`~arm4dof.envs.render.grid.GridJobs` keeps at most
:attr:`SharedFrames.slots` chunks in flight). The mapping ends with the processes: nothing of it
outlives a killed run.
"""

from __future__ import annotations

import itertools
import mmap
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from arm4dof.errors import UsageError

__all__ = ["SharedFrames", "put_frames"]

#: The mappings of this process by key: what a forked worker finds again from the key a job carries.
_MAPPINGS: dict[int, "SharedFrames"] = {}
_keys = itertools.count(1)


class SharedFrames:
    """``slots`` slots of ``slot_bytes`` each in one anonymous shared mapping; make it before forking.

    The pages are only allocated by the OS as frames are written into them. :meth:`close` unmaps it
    (idempotent); a forked worker's copy ends with the worker.

    Raises:
        UsageError: On a slot count or size below 1.
    """

    def __init__(self, slot_bytes: int, slots: int) -> None:
        if not (isinstance(slots, int) and slots >= 1 and isinstance(slot_bytes, int) and slot_bytes >= 1):
            raise UsageError(f"SharedFrames needs at least one slot of at least one byte, got {slots} x {slot_bytes}")
        self.slot_bytes, self.slots = slot_bytes, slots
        self._map: mmap.mmap | None = mmap.mmap(-1, slot_bytes * slots)  # MAP_SHARED | MAP_ANONYMOUS
        self.key = next(_keys)
        _MAPPINGS[self.key] = self

    def fits(self, n_frames: int, height: int, width: int) -> bool:
        """Whether a chunk of ``n_frames`` RGB frames of ``height`` x ``width`` fits in one slot."""
        return 0 < n_frames * height * width * 3 <= self.slot_bytes

    def _view(self, slot: int, shape: tuple[int, ...]) -> NDArray:
        if self._map is None:
            raise RuntimeError("the shared frames were closed")
        if not (0 <= slot < self.slots) or int(np.prod(shape)) > self.slot_bytes:
            raise ValueError(f"slot {slot} of {self.slots}, or a chunk of shape {shape}, out of range")
        return np.frombuffer(self._map, dtype=np.uint8, count=int(np.prod(shape)),
                             offset=slot * self.slot_bytes).reshape(shape)

    def frames(self, slot: int, shape: tuple[int, ...]) -> NDArray:
        """The chunk of ``shape`` (frames, height, width, 3) in ``slot``, read in place (a read-only view,
        valid until the slot is given to another chunk)."""
        view = self._view(slot, shape)
        view.flags.writeable = False
        return view

    def close(self) -> None:
        """Unmap the memory in this process; while a view of it is still in use, that view's end does."""
        _MAPPINGS.pop(self.key, None)
        if self._map is not None:
            mapping, self._map = self._map, None
            try:
                mapping.close()
            except BufferError:  # a frame is still referenced: the mapping goes with the last such reference
                pass


def put_frames(key: int, slot: int, frames: Sequence[NDArray]) -> tuple[int, ...]:
    """In a forked worker: copy ``frames`` (equal RGB uint8 arrays) into ``slot`` of the mapping ``key``
    made by the parent before the fork; return the chunk's shape for :meth:`SharedFrames.frames`.

    Raises:
        RuntimeError: If this process has no such mapping (a spawned worker, say).
    """
    shared = _MAPPINGS.get(key)
    if shared is None:
        raise RuntimeError(f"no shared frames {key} in this process (the workers were not forked from their parent)")
    shape = (len(frames), *np.shape(frames[0])) if len(frames) else (0, 0, 0, 3)
    out = shared._view(slot, shape)
    for i, frame in enumerate(frames):
        out[i] = frame
    return shape

"""Video frames handed back from forked workers through shared memory: the same frames, in order, and
never a slot overwritten before its frames were used."""

from __future__ import annotations

from concurrent.futures import Future, ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np
import pytest

from arm4dof.envs.render import grid
from arm4dof.envs.render.shared_frames import SharedFrames, put_frames
from arm4dof.errors import UsageError


def _chunk(first: int, stop: int, height: int = 8, width: int = 16) -> list[np.ndarray]:
    """Frames whose every pixel names the frame (and differs between channels), as a worker would draw."""
    return [(np.arange(height * width * 3, dtype=np.uint32).reshape(height, width, 3) * 7 + 31 * k).astype(np.uint8)
            for k in range(first, stop)]


def test_a_forked_worker_puts_frames_its_parent_reads() -> None:
    shared = SharedFrames(3 * 8 * 16 * 3, 2)  # before the fork: the workers inherit it
    try:
        with ProcessPoolExecutor(2, mp_context=get_context("fork")) as ex:
            shapes = [ex.submit(put_frames, shared.key, slot, _chunk(5 * slot, 5 * slot + 3)).result()
                      for slot in (0, 1)]
        for slot, shape in enumerate(shapes):
            assert shape == (3, 8, 16, 3)
            np.testing.assert_array_equal(shared.frames(slot, shape), np.array(_chunk(5 * slot, 5 * slot + 3)))
        assert not shared.frames(0, shapes[0]).flags.writeable
    finally:
        shared.close()
    with pytest.raises(RuntimeError):
        put_frames(shared.key, 0, _chunk(0, 1))  # closed: no longer found
    with pytest.raises(UsageError):
        SharedFrames(100, 0)


class _Plan:
    """What GridJobs reads of a plan: the frame count and size."""

    n_frames, size = 37, (16, 8)


def _jobs(monkeypatch, shared):
    """GridJobs over a fake plan, its jobs run at once here; returns the frames and the most chunks
    that were ever submitted and not yet used."""
    monkeypatch.setattr(grid, "grid_frames", lambda plan, first, stop: _chunk(first, min(stop, plan.n_frames)))
    state = {"open": 0, "most": 0, "fns": set()}

    def submit(fn, *args):
        state["open"] += 1
        state["most"] = max(state["most"], state["open"])
        state["fns"].add(fn.__name__)
        future = Future()
        future.set_result(fn(*args))
        return future

    jobs = grid.GridJobs(_Plan(), submit, shared)
    frames = []
    for i, frame in enumerate(jobs._frames()):
        frames.append(frame.copy())
        if i % grid.GRID_CHUNK_FRAMES == grid.GRID_CHUNK_FRAMES - 1 or i == _Plan.n_frames - 1:
            state["open"] -= 1  # the chunk's last frame is used: the next chunk may take its slot
    return frames, state


def test_grid_jobs_through_two_slots_give_the_frames_in_order(monkeypatch) -> None:
    want = _chunk(0, _Plan.n_frames)
    shared = SharedFrames(grid.GRID_CHUNK_FRAMES * 8 * 16 * 3, 2)
    try:
        frames, state = _jobs(monkeypatch, shared)
    finally:
        shared.close()
    assert len(frames) == len(want) and all(np.array_equal(a, b) for a, b in zip(frames, want))
    assert state["fns"] == {"grid_frames_to_slot"} and state["most"] <= 2  # 5 chunks, never 3 in flight


def test_a_chunk_too_large_for_a_slot_is_returned_as_before(monkeypatch) -> None:
    shared = SharedFrames(8 * 16 * 3, 2)  # one frame a slot: a chunk of 8 does not fit
    try:
        frames, state = _jobs(monkeypatch, shared)
    finally:
        shared.close()
    assert "grid_frames_to_slot" not in state["fns"] and len(frames) == _Plan.n_frames
    assert np.array_equal(frames[-1], _chunk(_Plan.n_frames - 1, _Plan.n_frames)[0])

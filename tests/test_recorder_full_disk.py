"""A disk that fills while a run is being logged: one error naming the MCAP file, from the thread that
writes the samples, never a traceback from the background flusher; the file is closed (its lock released).

Truth: a stream whose every write fails with ENOSPC, put under the recorder's writer after it has opened,
as a full disk does to ``write(2)``.
"""

from __future__ import annotations

import errno
import threading

import mujoco
import numpy as np
import pytest

from arm4dof.envs.logs import foxglove as fx
from arm4dof.envs.logs.recorder import Recorder
from arm4dof.errors import OutputFileError


class _FullDisk:
    """A stream that fails every write as a full disk does (tell() still works)."""

    def __init__(self, stream) -> None:
        self.stream = stream

    def write(self, data) -> int:
        raise OSError(errno.ENOSPC, "No space left on device")

    def tell(self) -> int:
        return self.stream.tell()


def _sample(arm: mujoco.MjModel, k: int) -> fx.StepSample:
    n = arm.nu
    return fx.StepSample(time_s=k * 1e-3, q_rad=np.zeros(arm.nv), qd_rad_s=np.zeros(arm.nv), torque_nm=np.zeros(n),
                         voltage_v=np.zeros(n), current_a=np.zeros(n), tip_m=np.ones(3), ref_m=np.ones(3),
                         tip_quat=np.array([1.0, 0.0, 0.0, 0.0]), criterion=0.0, damping=0.0,
                         saturated=np.zeros(n, dtype=bool))


def test_a_full_disk_is_one_error_naming_the_log(tmp_path, arm) -> None:
    path = tmp_path / "run.mcap"
    rec = Recorder(path, arm, flush_in_background=False, handle_signals=False)
    data = mujoco.MjData(arm)
    mujoco.mj_forward(arm, data)
    rec.write_sample(data, _sample(arm, 0))
    rec._writer._Writer__stream = _FullDisk(rec._stream)
    failures = []
    flusher = threading.Thread(target=lambda: failures.append(_raised(rec.flush)))
    flusher.start()
    flusher.join()
    assert failures == [None]  # the flusher thread keeps the error for the writing thread
    with pytest.raises(OutputFileError, match=f"cannot write MCAP file {path}: No space left on device"):
        rec.write_sample(data, _sample(arm, 1))
    with pytest.raises(OutputFileError, match="No space left"):
        rec.close()
    assert rec._stream.closed
    Recorder(path, arm, flush_in_background=False, handle_signals=False).close()  # its lock was released


def _raised(call) -> BaseException | None:
    try:
        call()
    except BaseException as exc:  # noqa: BLE001 - what the thread would have died of
        return exc
    return None

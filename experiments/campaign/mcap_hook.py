"""The hook that logs a campaign run to MCAP (the runs a spec marks with ``campaign.mcap``).

:func:`run_chunk_task` calls :func:`record_mcap` in the worker, after the chunk
was stepped, once for every run with ``RunSpec.mcap``; what it returns is the
row's ``mcap_file`` column (``None``: not logged).

Not wired yet: the recorder (``envs/recorder.py``, issue 5) is being written.
Wiring it is this one function: re-simulate the single run (the batch runner's
``scaled_model(run.motor_scale)``, ``make_controller(run, robot)`` and
``chunk_sim.initial_q`` give the same model, controller and start) through
``envs.simulate.simulate`` with the recorder, write ``path``, return ``str(path)``.
"""

from __future__ import annotations

from pathlib import Path

from .runspec import RunSpec

__all__ = ["record_mcap", "MCAP_AVAILABLE"]

#: Whether :func:`record_mcap` writes files; the report says so when it does not.
MCAP_AVAILABLE = False


def record_mcap(run: RunSpec, path: Path) -> str | None:
    """Log one run to ``path`` as MCAP.

    Args:
        run: The run (``run.mcap`` is true).
        path: File to write (its directory may not exist yet).

    Returns:
        The file written, or ``None`` when the run was not logged.
    """
    del run, path
    return None

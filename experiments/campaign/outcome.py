"""How a run of a campaign ended, as its row says: ``status`` and ``error``.

``status`` is one of :data:`STATUSES`:

- ``"ok"``: the run ran to its end; ``error`` is empty;
- ``"diverged"``: it ran to its end but its simulation diverged within its run (the rollout
  flagged it); its metrics are NaN and ``error`` says so;
- ``"failed"``: it raised (``error`` is the exception's type and message, and every metric
  is null, since nothing was measured), or its state stayed finite while a metric did not
  (``error`` names the metrics, which are kept).

The batch runner (:mod:`.batch_runner`) builds every row with :func:`finished_row` or
:func:`failed_row`; the report reads a row's status with :func:`status_of`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from .runspec import METRIC_KEYS, RunSpec

__all__ = ["STATUSES", "DIVERGED_ERROR", "finished_row", "failed_row", "status_of"]

#: Values of a row's ``status``.
STATUSES = ("ok", "diverged", "failed")

#: ``error`` of a row whose simulation diverged.
DIVERGED_ERROR = ("the simulation diverged (a non-finite state, or MuJoCo's BADQPOS, BADQVEL or BADQACC "
                  "warning) within its run; its metrics are NaN")


def finished_row(run: RunSpec, metrics: Mapping[str, Any], mcap_file: str | None) -> dict[str, Any]:
    """The row of a run that ran to its end: ``"ok"``; ``"diverged"`` with :data:`DIVERGED_ERROR`; or
    ``"failed"`` when its state stayed finite but a metric did not (an absurd gain can overflow the
    command), naming those metrics."""
    row = {**run.row(), **metrics, "mcap_file": mcap_file, "status": "ok", "error": ""}
    if bool(metrics["diverged"]):
        row.update(status="diverged", error=DIVERGED_ERROR)
    else:
        bad = [key for key, value in metrics.items() if not _finite(value)]
        if bad:
            row.update(status="failed", error=f"the run's state stayed finite but {', '.join(bad)} did not "
                                              "(a command that overflowed?)")
    return row


def _finite(value: Any) -> bool:
    """Whether every number of a metric (a number, a list or numpy array of numbers, or a mapping of term to
    number) is finite; None is not. The Python floats, ints, lists and dicts of floats that
    :meth:`~arm4dof.envs.core.metrics.MetricsSink.metrics` gives are told by their exact type, before the
    general path."""
    kind = type(value)
    if kind is float:
        return math.isfinite(value)
    if kind is int or kind is bool:
        return True
    if kind is list or kind is dict:  # a vector, or the energy balance's terms
        numbers = value if kind is list else value.values()
        if all(type(v) is float for v in numbers):
            return all(map(math.isfinite, numbers))
    if isinstance(value, Mapping):
        value = list(value.values())
    elif hasattr(value, "tolist"):  # a numpy array or scalar
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return all(_finite(v) for v in value)
    return value is not None and math.isfinite(value)


def failed_row(run: RunSpec, exc: BaseException, mcap_file: str | None = None) -> dict[str, Any]:
    """The row of a run that raised ``exc``: ``"failed"``, ``"<type>: <message>"`` and null metrics;
    ``mcap_file`` is its log up to the failure, if it had one."""
    return {**run.row(), **dict.fromkeys(METRIC_KEYS), "mcap_file": mcap_file, "status": "failed",
            "error": f"{type(exc).__name__}: {exc}"}


def status_of(row: Mapping[str, Any]) -> str:
    """A row's status; for a row without one (a runner of an older version) ``"diverged"`` or ``"ok"``."""
    status = row.get("status")
    if status is not None:
        return status
    return "diverged" if row.get("diverged") else "ok"


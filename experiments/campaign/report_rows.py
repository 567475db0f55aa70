"""The campaign report's reading of the dataset's rows: series, vectors from their flat columns, the swept
parameters, which runs finished, their losses. Shared by the summary (:mod:`.report`) and its plots
(:mod:`.report_plots`)."""

from __future__ import annotations

import functools
from collections import defaultdict
from typing import Any

import numpy as np

from arm4dof.experiments.energy_section import losses_j as _row_losses

from .dataset import GAIN_OPTIONS, VECTORS
from .outcome import status_of

__all__ = ["SCALARS", "VECTOR_PARAMETERS", "series_label", "vector_width", "vector", "gains", "swept_parameters",
           "finished_runs", "failed_runs", "losses_j", "task_key", "option_setting"]

SCALARS = ("duration_s", "motor_scale", "noise_rad")

VECTOR_PARAMETERS = ("w", "start_m", "end_m")


def series_label(row: dict[str, Any], by_weights: bool) -> str:
    return f"{row['controller']} ({row['weights']})" if by_weights and row["weights"] else row["controller"]


def vector_width(row: dict[str, Any], name: str) -> int:
    """How many columns ``name_1 .. name_n`` the rows have (those of ``row``; else the schema's width)."""
    return sum(1 for key in row if key.startswith(f"{name}_") and key.removeprefix(f"{name}_").isdigit()) or VECTORS[name]


@functools.cache
def _vector_columns(name: str, width: int) -> tuple[str, ...]:
    return tuple(f"{name}_{i}" for i in range(1, width + 1))


def vector(row: dict[str, Any], name: str, width: int | None = None) -> tuple[float, ...] | None:
    """A vector from its columns ``name_1 .. name_n`` (n = ``width``, by default counted in the row);
    ``None`` when they are all null."""
    values = tuple(map(row.get, _vector_columns(name, vector_width(row, name) if width is None else width)))
    return None if values.count(None) == len(values) else values


#: ``(option, column)`` of every ``gain_*`` column.
_GAIN_COLUMNS = tuple((g, f"gain_{g}") for g in GAIN_OPTIONS)


def gains(row: dict[str, Any]) -> dict[str, float]:
    """The run's controller options from the ``gain_*`` columns (those its controller has)."""
    return {g: row[column] for g, column in _GAIN_COLUMNS if row.get(column) is not None}


def swept_parameters(rows: list[dict[str, Any]]) -> dict[str, int]:
    """Parameters with more than one value across the rows -> number of values (gains as ``ctrl.k``)."""
    values: dict[str, set] = defaultdict(set)
    widths = {key: vector_width(rows[0], key) for key in VECTOR_PARAMETERS} if rows else {}  # one table: the same columns
    for r in rows:
        for key in ("controller", "weights", *SCALARS, "seed"):
            values[key].add(r[key])
        for key, width in widths.items():
            values[key].add(vector(r, key, width))
        for g, v in gains(r).items():
            values[f"{r['controller']}.{g}"].add(v)
    counts = {k: len(v - {None}) for k, v in values.items()}
    return {k: n for k, n in counts.items() if n > 1}


def finished_runs(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The runs that finished without diverging, with a finite error."""
    return [r for r in rows if status_of(r) == "ok" and np.isfinite(r["rms_tip_error_m"])]


def failed_runs(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in rows if status_of(r) == "failed"]


def losses_j(row: dict[str, Any]) -> float:
    """Copper + friction loss of a row [J] (its ``energy_balance``; NaN without one)."""
    return _row_losses(row) if row.get("energy_balance") else float("nan")


def task_key(row: dict[str, Any]) -> tuple:
    """What a run was asked to do, whatever its controller: its reach (start, end [m], T [s]), motor scale and start
    noise [rad] with that noise's seed (the seed only where the noise is not 0, since it draws nothing otherwise)."""
    noise = row["noise_rad"]
    return (vector(row, "start_m"), vector(row, "end_m"), row["duration_s"], row["motor_scale"], noise,
            row["seed"] if noise else None)


def option_setting(row: dict[str, Any]) -> tuple:
    """The run's controller options as a campaign sets them: its gain columns and its ``w``."""
    return tuple(sorted(gains(row).items())), vector(row, "w")

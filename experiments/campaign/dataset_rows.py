"""The columns of the campaign's dataset, and a runner's row flattened into them.

**Columns** (:data:`SCHEMA`): every column but ``energy_balance`` is a scalar, so that pandas and pyarrow can
group by any of them. A vector of n components (:data:`VECTORS`) is stored as n float
columns ``<name>_1 .. <name>_n`` (1-based), e.g. ``end_m_1, end_m_2, end_m_3``; ``w_1 .. w_4``
are null when the run used the default w. Each numeric keyword option any controller
takes has a column ``gain_<option>`` (:data:`GAIN_OPTIONS`): the value the run's controller
was built with (the swept one, else the controller's default), null when its controller
has no such option. ``mcap_file`` is relative to the directory that holds ``runs/``
(e.g. ``mcap/<run_id>.mcap``), null for a run without a log. ``energy_balance`` is the one
struct column: the run's energy terms [J] (:data:`~arm4dof.envs.core.energy.ENERGY_TERMS`), null
for a failed run. ``status`` and ``error`` say how
the run ended (:mod:`~arm4dof.experiments.campaign.outcome`). ``controller_options`` is the JSON of
every option the run's controller was built with (``Controller.record()``: solver, difference,
constraint, ``on_singular``, ... and the W its weights resolve to), null for a run refused before
its controller was built.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.envs.core.energy import ENERGY_TERMS

from .runspec import METRIC_KEYS, RunSpec
from .spec_values import N_JOINTS, CampaignError

__all__ = ["SCHEMA", "VECTORS", "GAIN_OPTIONS", "columns", "schema", "flatten_row", "flatten_rows", "numeric_options",
           "row_joints"]

_F, _I, _S, _B = pa.float64(), pa.int64(), pa.string(), pa.bool_()

#: Columns before flattening, in order: (name, Arrow type, components); 0 components is a
#: scalar column ``name``, n > 0 the float columns ``name_1 .. name_n``. The gain columns
#: follow the run parameters. Adding a vector metric is one line here.
_PARAMETERS = (("run_id", _S, 0), ("controller", _S, 0), ("weights", _S, 0), ("w", _F, N_JOINTS),
               ("start_m", _F, 3), ("end_m", _F, 3), ("duration_s", _F, 0), ("motor_scale", _F, 0),
               ("noise_rad", _F, 0), ("seed", _I, 0), ("mcap", _B, 0), ("model_file", _S, 0), ("site", _S, 0),
               ("joint_limits", _S, 0), ("attach_motors", _S, 0))
_RESULTS = (("max_tip_error_m", _F, 0), ("rms_tip_error_m", _F, 0), ("q_final_rad", _F, N_JOINTS),
            ("peak_torque_nm", _F, N_JOINTS), ("peak_voltage_v", _F, N_JOINTS), ("peak_current_a", _F, N_JOINTS),
            ("electrical_energy_j", _F, 0), ("saturated_steps", _I, 0), ("diverged", _B, 0),
            ("unreachable", _B, 0), ("energy_balance", pa.struct([(t, _F) for t in ENERGY_TERMS]), 0),
            ("limit_clamped_steps", _I, 0), ("min_limit_margin_rad", _F, 0),
            ("limit_violated_steps", _I, 0),
            ("mcap_file", _S, 0), ("chunk_id", _S, 0), ("chunk_wall_time_s", _F, 0),
            ("status", _S, 0), ("error", _S, 0), ("controller_options", _S, 0))

#: Vector name -> number of components (columns ``name_1 .. name_n``) on the shipped arm; a campaign on
#: another model has one column per joint for the per-joint vectors (:func:`columns`).
VECTORS = {name: n for name, _, n in _PARAMETERS + _RESULTS if n}


def columns(n_joints: int = N_JOINTS) -> tuple[tuple, ...]:
    """The ``(name, type, components)`` entries of a campaign on an arm of ``n_joints`` joints."""
    return tuple((name, dtype, n_joints if n == N_JOINTS else n) for name, dtype, n in _PARAMETERS + _RESULTS)

#: Keys a row must carry; the other columns (the campaign's own) are null when a row lacks them.
_REQUIRED = frozenset(RunSpec.__dataclass_fields__) | frozenset(METRIC_KEYS)
assert {name for name, _, _ in _RESULTS} >= set(METRIC_KEYS), "a metric of METRIC_KEYS has no column"


@functools.cache
def numeric_options(controller: str) -> dict[str, float]:
    """Keyword options with a numeric default of a controller class and its bases -> default.

    The most derived class's default wins (``VelocityController`` passes its own ``kv`` up).
    """
    out: dict[str, float] = {}
    for p in controllers.keyword_parameters(controllers.controller_class(controller)):
        if isinstance(p.default, (int, float)) and not isinstance(p.default, bool):
            out.setdefault(p.name, float(p.default))
    return out


#: Every numeric option of any controller, sorted: one ``gain_<option>`` column each.
GAIN_OPTIONS = tuple(sorted({k for name in controllers.CONTROLLERS for k in numeric_options(name)}))


def _fields(spec: tuple) -> list[tuple[str, pa.DataType]]:
    """The Arrow fields of ``(name, type, components)`` entries, vectors flattened."""
    out = []
    for name, dtype, n in spec:
        out += [(name, dtype)] if n == 0 else [(f"{name}_{i}", dtype) for i in range(1, n + 1)]
    return out


def schema(n_joints: int = N_JOINTS) -> pa.Schema:
    """Columns of every part of a campaign on an arm of ``n_joints`` joints: the run parameters, ``gain_*``,
    the metrics, then the campaign's own."""
    entries = columns(n_joints)
    return pa.schema(_fields(entries[:len(_PARAMETERS)]) + [(f"gain_{g}", _F) for g in GAIN_OPTIONS]
                     + _fields(entries[len(_PARAMETERS):]))


#: The columns of a campaign on the shipped arm (:func:`schema`).
SCHEMA = schema()


def row_joints(row: Mapping[str, Any]) -> int:
    """The number of joints of a row's arm: the shipped arm's, or its ``model_file``'s."""
    return N_JOINTS if row.get("model_file") is None else _model_joints(row["model_file"])


@functools.cache
def _model_joints(model_file: str) -> int:
    return load_model(model_file).nv


def _column(rows: Sequence[Mapping[str, Any]], name: str) -> list[Any]:
    """Every row's ``name`` (``None`` where it has none), numpy arrays and scalars as Python lists and
    numbers, as Arrow takes them."""
    return [v.tolist() if hasattr(v, "tolist") else v for v in (r.get(name) for r in rows)]


@functools.cache
def _layout(n_joints: int) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """Per entry of :func:`columns`: its name and its flat columns (``()`` for a scalar column)."""
    return tuple((name, tuple(f"{name}_{i}" for i in range(1, n + 1))) for name, _, n in columns(n_joints))


@functools.cache
def _default_gains(controller: str) -> dict[str, float | None]:
    """The ``gain_*`` columns of a run of ``controller`` that sweeps no gain (its defaults; null where it
    has no such option)."""
    defaults = numeric_options(controller)
    return {f"gain_{g}": float(defaults[g]) if g in defaults else None for g in GAIN_OPTIONS}


def _gains(row: Mapping[str, Any]) -> dict[str, float | None]:
    """The ``gain_*`` columns of a row: its swept gains over its controller's defaults."""
    out = dict(_default_gains(row["controller"]))
    swept = row.get("gains")
    if swept:
        unknown = sorted(set(swept) - set(numeric_options(row["controller"])))
        if unknown:
            raise CampaignError(f"run {row['run_id']}: {row['controller']} has no numeric option {unknown[0]!r}")
        out.update({f"gain_{g}": float(v) for g, v in swept.items()})
    return out


def _vector_columns(rows: Sequence[Mapping[str, Any]], name: str, parts: tuple[str, ...]) -> dict[str, list]:
    """The columns ``parts`` of vector ``name``: each component as a float, null for a ``None`` vector."""
    values = _column(rows, name)
    for r, v in zip(rows, values):
        if v is not None and len(v) != len(parts):
            raise CampaignError(f"run {r['run_id']}: {name} has {len(v)} components, expected {len(parts)}")
    return {part: [None if v is None else float(v[i]) for v in values] for i, part in enumerate(parts)}


def flatten_rows(rows: Sequence[Mapping[str, Any]], *, base: str | Path = ".") -> dict[str, list[Any]]:
    """The columns of :func:`schema` (one list each, a row's value at its index) from a chunk's runner rows
    (``RunSpec.row()`` merged with its metrics), all of one arm.

    Vectors (lists or arrays, or ``None``) become their components; ``gains`` the ``gain_*``
    columns; ``mcap_file`` (absolute, or relative to the current directory) becomes relative to ``base``.

    Raises:
        CampaignError: If a required key is missing, a vector has the wrong length, a gain is unknown, or
            the rows are of arms with different numbers of joints.
    """
    for r in rows:
        missing = _REQUIRED.difference(r)
        if missing:
            raise CampaignError(f"the chunk runner returned no {min(missing)!r} for run {r.get('run_id', '?')}")
    n_joints = row_joints(rows[0]) if rows else N_JOINTS
    if any(row_joints(r) != n_joints for r in rows):
        raise CampaignError(f"the rows of one chunk are of arms with different numbers of joints (run "
                            f"{rows[0]['run_id']} has {n_joints})")
    out: dict[str, list[Any]] = {}
    for name, parts in _layout(n_joints):
        if parts:
            out.update(_vector_columns(rows, name, parts))
        else:
            out[name] = _column(rows, name)
    gains = [_gains(r) for r in rows]
    out.update({f"gain_{g}": [row[f"gain_{g}"] for row in gains] for g in GAIN_OPTIONS})
    out["mcap_file"] = [None if f is None else Path(os.path.relpath(os.path.abspath(f), os.path.abspath(base))).as_posix()
                        for f in out["mcap_file"]]
    return out


def flatten_row(row: Mapping[str, Any], *, base: str | Path = ".") -> dict[str, Any]:
    """One row of :data:`SCHEMA` from a runner's row: :func:`flatten_rows` of that row alone, by column name.

    Raises:
        CampaignError: As :func:`flatten_rows`.
    """
    return {name: values[0] for name, values in flatten_rows([row], base=base).items()}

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
import inspect
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.envs.core.energy import ENERGY_TERMS

from .runspec import METRIC_KEYS, RunSpec
from .spec_values import N_JOINTS, CampaignError

__all__ = ["SCHEMA", "VECTORS", "GAIN_OPTIONS", "columns", "schema", "flatten_row", "numeric_options", "row_joints"]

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
    for cls in controllers.controller_class(controller).__mro__:
        if "__init__" not in vars(cls) or cls is object:
            continue
        for p in inspect.signature(cls.__init__).parameters.values():
            numeric = isinstance(p.default, (int, float)) and not isinstance(p.default, bool)
            if p.kind is p.KEYWORD_ONLY and numeric:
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


def _clean(value: Any) -> Any:
    """Numpy arrays and scalars as Python lists and numbers, as Arrow takes them."""
    return value.tolist() if hasattr(value, "tolist") else value


def _gains(row: Mapping[str, Any]) -> dict[str, float | None]:
    """The ``gain_*`` columns of a row: its swept gains over its controller's defaults."""
    defaults = numeric_options(row["controller"])
    swept = dict(row.get("gains") or {})
    unknown = sorted(set(swept) - set(defaults))
    if unknown:
        raise CampaignError(f"run {row['run_id']}: {row['controller']} has no numeric option {unknown[0]!r}")
    return {f"gain_{g}": float(swept.get(g, defaults[g])) if g in defaults else None for g in GAIN_OPTIONS}


def flatten_row(row: Mapping[str, Any], *, base: str | Path = ".") -> dict[str, Any]:
    """One row of :data:`SCHEMA` from a runner's row (``RunSpec.row()`` merged with its metrics).

    Vectors (lists or arrays, or ``None``) become their components; ``gains`` the ``gain_*``
    columns; ``mcap_file`` (absolute, or relative to the current directory) becomes relative to ``base``.

    Raises:
        CampaignError: If a required key is missing, a vector has the wrong length, or a gain is unknown.
    """
    missing = sorted(_REQUIRED - set(row))
    if missing:
        raise CampaignError(f"the chunk runner returned no {missing[0]!r} for run {row.get('run_id', '?')}")
    out: dict[str, Any] = {}
    for name, _, n in columns(row_joints(row)):
        value = _clean(row.get(name))
        if n == 0:
            out[name] = value
            continue
        if value is not None and len(value) != n:
            raise CampaignError(f"run {row['run_id']}: {name} has {len(value)} components, expected {n}")
        out.update({f"{name}_{i + 1}": None if value is None else float(value[i]) for i in range(n)})
    out.update(_gains(row))
    if out["mcap_file"] is not None:
        out["mcap_file"] = Path(os.path.relpath(os.path.abspath(out["mcap_file"]), os.path.abspath(base))).as_posix()
    return out

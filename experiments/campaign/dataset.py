"""The campaign's results: a Parquet dataset of one row per run, one file per chunk.

Files are ``<out>/runs/part-<chunk id>.parquet``. Each is written to a hidden
temporary file and moved into place with :func:`os.replace`, so a killed
campaign never leaves a half-written part: a run is either done (its row is in
a part) or not started. ``--resume`` reads the done run ids and skips them. Each part stores a
CRC-32 per page, checked when it is read; a part that cannot be read (truncated or overwritten
after it was written) is an error naming it, never skipped: delete it and resume to run its runs again.
:meth:`RunDataset.read` gives one row per run id whatever parts exist: a run found in
two parts (two chunkings of one spec) is one row if its rows agree, and an error if not.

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

**Provenance.** Each part's schema metadata holds :func:`campaign_provenance` under the
key ``b"arm4dof"`` (:func:`arm4dof.envs.logs.provenance.parquet_metadata`): package version,
git commit, MuJoCo version, hash and motors of the unscaled shipped model, the start rule
(``arm4dof.envs.core.START_RULE``, with sigma_q = ``noise_rad``), the spec's name and the
SHA-256 of its text. The per-run entries of the record (controller, its options, seed) are
``None`` there; they are in the columns that its ``per_run_columns`` entry names, and
``motor_scale`` scales the listed motors' R, K and torque limits.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import os
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import mujoco
import pyarrow as pa
import pyarrow.parquet as pq

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.envs.core.energy import ENERGY_TERMS
from arm4dof.envs.core.task import START_RULE
from arm4dof.envs.logs.outputs import AtomicOutput, stale_partials
from arm4dof.envs.logs.provenance import from_parquet_metadata, parquet_metadata, provenance

from .dedupe import VOLATILE, one_row_per_run
from .runspec import METRIC_KEYS, RunSpec
from .spec_values import N_JOINTS, CampaignError

__all__ = ["SCHEMA", "VECTORS", "GAIN_OPTIONS", "VOLATILE", "RunDataset", "campaign_provenance",
           "flatten_row", "numeric_options", "one_row_per_run"]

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


def _row_joints(row: Mapping[str, Any]) -> int:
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
    for name, _, n in columns(_row_joints(row)):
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


def campaign_provenance(name: str, spec_text: str | None, model: mujoco.MjModel | None = None) -> dict[str, Any]:
    """The campaign-level provenance record stored in every part's schema metadata.

    Args:
        name: The spec's name.
        spec_text: The spec file's text (its SHA-256 is recorded); ``None`` records ``None``.
        model: The campaign's model (hashed, its motors listed); default the shipped arm.
    """
    n_joints = N_JOINTS if model is None else model.nv
    per_run = {"controller": ["controller"], "seed": ["seed"], "motors": ["motor_scale"],
               "start_rule": ["start_m_1", "start_m_2", "start_m_3", "noise_rad", "seed"],
               "controller_options": ["weights", *(f"w_{i}" for i in range(1, n_joints + 1)),
                                      *(f"gain_{g}" for g in GAIN_OPTIONS)]}
    digest = None if spec_text is None else hashlib.sha256(spec_text.encode()).hexdigest()
    return provenance(load_model() if model is None else model, controller=None, options=None, start_rule=START_RULE, seed=None,
                      spec_name=name, spec_sha256=digest, per_run_columns=per_run)


def _read_part(part: Path, read: Callable[..., Any], **options: Any) -> Any:
    """``read(part, **options)`` (``pq.read_table`` or ``pq.read_schema``), a table's pages checked against
    their CRC-32 where the writer stored one.

    Raises:
        CampaignError: If the part cannot be read (truncated, overwritten, not Parquet), naming it and
            what to do. Parts are renamed into place whole, so such a part was damaged afterwards.
    """
    if read is pq.read_table:
        options["page_checksum_verification"] = True
    try:
        return read(part, **options)
    except (pa.ArrowException, OSError) as exc:
        reason = re.sub(r"^Could not open Parquet input source '.*?': ", "", " ".join(str(exc).split()))
        raise CampaignError(f"dataset part {part} cannot be read ({reason}); it was damaged after it was "
                            "written: delete it and run again with --resume, which runs its runs again") from None


class RunDataset:
    """The Parquet parts under one directory.

    Args:
        root: Directory of the parts (``<out>/runs``); created on the first write.
        base: Directory ``mcap_file`` is stored relative to; default ``root``'s parent.
    """

    def __init__(self, root: str | Path, *, base: str | Path | None = None) -> None:
        self.root = Path(root)
        self.base = Path(base) if base is not None else self.root.parent

    def parts(self) -> list[Path]:
        """The finished part files, sorted by name."""
        return sorted(self.root.glob("part-*.parquet")) if self.root.is_dir() else []

    def done_ids(self) -> set[str]:
        """Run ids that already have a row.

        Raises:
            CampaignError: If two parts hold differing rows for one run (see :meth:`read`), or a part
                cannot be read (the message names it).
        """
        ids: list[str] = []
        for part in self.parts():
            # every column, not only run_id: a damaged page fails here, before any run, not in the report
            ids += _read_part(part, pq.read_table).column("run_id").to_pylist()
        if len(set(ids)) < len(ids):
            self.read()  # a run in two parts: its rows must agree
        return set(ids)

    def provenance(self) -> dict[str, Any] | None:
        """The provenance record of the first part (``None`` without parts or metadata).

        Raises:
            CampaignError: If that part cannot be read (the message names it).
        """
        parts = self.parts()
        return from_parquet_metadata(_read_part(parts[0], pq.read_schema).metadata) if parts else None

    def read(self) -> pa.Table:
        """One row per run id from all parts, with the first part's schema metadata (empty :data:`SCHEMA` if none).

        Rows keep the order of the parts (sorted by name). A run found in several parts
        (parts of two chunkings of one spec) keeps its row from the first of them, provided
        its rows agree in every column but :data:`VOLATILE`; see :func:`one_row_per_run`.

        Raises:
            CampaignError: If rows of one run differ (the message names the run, the columns and the parts),
                or a part cannot be read (the message names it).
        """
        parts = self.parts()
        if not parts:
            return SCHEMA.empty_table()
        first = _read_part(parts[0], pq.read_schema)
        names = first.names  # one arm per campaign: its joints from the first part
        columns_of = schema(sum(1 for c in names if c.startswith("q_final_rad_")) or N_JOINTS)
        tables = [_read_part(p, pq.read_table, schema=columns_of) for p in parts]
        sources = [p.name for p, t in zip(parts, tables) for _ in range(t.num_rows)]
        table = one_row_per_run(pa.concat_tables(tables), sources)
        return table.replace_schema_metadata(first.metadata)

    def remove_temporaries(self) -> int:
        """Delete temporary files a killed writer left behind; return how many."""
        stale = stale_partials(self.root)
        for path in stale:
            path.unlink(missing_ok=True)
        return len(stale)

    def write_chunk(self, chunk_id: str, rows: list[Mapping[str, Any]], *,
                    provenance: Mapping[str, Any] | None = None) -> Path:
        """Write one chunk's rows (see :func:`flatten_row`) as one part, atomically.

        Args:
            chunk_id: Names the part, ``part-<chunk_id>.parquet``.
            rows: The runner's rows.
            provenance: Record stored in the schema metadata (normally :func:`campaign_provenance`).

        Raises:
            CampaignError: If a row breaks the runner's contract (see :func:`flatten_row`).
        """
        flat = [flatten_row(r, base=self.base) for r in rows]
        columns_of = schema(_row_joints(rows[0])) if rows else SCHEMA
        if provenance is not None:
            columns_of = columns_of.with_metadata(parquet_metadata(provenance))
        table = pa.Table.from_pylist(flat, schema=columns_of)
        self.root.mkdir(parents=True, exist_ok=True)
        final = self.root / f"part-{chunk_id}.parquet"
        with AtomicOutput(final, "dataset part") as tmp:
            pq.write_table(table, tmp, write_page_checksum=True)
        return final

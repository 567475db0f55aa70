"""The campaign's results: a Parquet dataset of one row per run, one file per chunk.

Files are ``<out>/runs/part-<chunk id>.parquet``. Each is written to a hidden
temporary file and moved into place with :func:`os.replace`, so a killed
campaign never leaves a half-written part: a run is either done (its row is in
a part) or not started. ``--resume`` reads the done run ids and skips them. Each part stores a
CRC-32 per page, checked when it is read (the report of a campaign takes the parts it wrote itself from
memory); a part that cannot be read (truncated or overwritten
after it was written) is an error naming it, never skipped: delete it and resume to run its runs again.
So is a directory or a Parquet file without a ``run_id`` column under a part's name.
:meth:`RunDataset.read` gives one row per run id whatever parts exist: a run found in
two parts (two chunkings of one spec) is one row if its rows agree, and an error if not.

**Columns**: :mod:`~arm4dof.experiments.campaign.dataset_rows` (:data:`SCHEMA`, :func:`flatten_row`).

**Provenance.** Each part's schema metadata holds :func:`campaign_provenance` under the
key ``b"arm4dof"`` (:func:`arm4dof.envs.logs.provenance.parquet_metadata`): package version,
git commit, MuJoCo version, hash and motors of the unscaled shipped model, the start rule
(``arm4dof.envs.core.START_RULE``, with sigma_q = ``noise_rad``), the spec's name and the
SHA-256 of its text. The per-run entries of the record (controller, its options, seed) are
``None`` there; they are in the columns that its ``per_run_columns`` entry names, and
``motor_scale`` scales the listed motors' R, K and torque limits.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import mujoco
import pyarrow as pa
import pyarrow.parquet as pq

from arm4dof.assets import load_model
from arm4dof.envs.core.start import START_RULE
from arm4dof.envs.logs.outputs import AtomicOutput, stale_partials
from arm4dof.envs.logs.provenance import PARQUET_KEY, from_parquet_metadata, parquet_metadata, provenance

from .dataset_rows import (GAIN_OPTIONS, SCHEMA, VECTORS, flatten_row, flatten_rows, numeric_options, row_joints,
                           schema)
from .dedupe import VOLATILE, one_row_per_run
from .spec_values import N_JOINTS, CampaignError

__all__ = ["SCHEMA", "VECTORS", "GAIN_OPTIONS", "VOLATILE", "RunDataset", "campaign_provenance",
           "flatten_row", "numeric_options", "one_row_per_run"]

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
            what to do. Parts are renamed into place whole, so such a part was damaged afterwards. Also if it
            is not a regular file or has no ``run_id`` column (a directory or another program's Parquet
            file under a part's name), naming it.
    """
    if read is pq.read_table:
        options["page_checksum_verification"] = True
    try:
        if part.is_dir():  # pyarrow would read a directory as an empty dataset
            raise CampaignError(f"dataset part {part} is a directory, not a part a campaign wrote: move it out "
                                f"of {part.parent}")
        got = read(part, **options)
        names = got.names if isinstance(got, pa.Schema) else pq.read_schema(part).names  # the file's own columns
    except (pa.ArrowException, OSError) as exc:
        reason = re.sub(r"^Could not open Parquet input source '.*?': ", "", " ".join(str(exc).split()))
        raise CampaignError(f"dataset part {part} cannot be read ({reason}); it was damaged after it was "
                            "written: delete it and run again with --resume, which runs its runs again") from None
    if "run_id" not in names:
        raise CampaignError(f"dataset part {part} has no run_id column, so it is not a part a campaign wrote: "
                            f"move it out of {part.parent}")
    return got


class RunDataset:
    """The Parquet parts under one directory.

    Args:
        root: Directory of the parts (``<out>/runs``); created on the first write.
        base: Directory ``mcap_file`` is stored relative to; default ``root``'s parent.
    """

    def __init__(self, root: str | Path, *, base: str | Path | None = None) -> None:
        self.root = Path(root)
        self.base = Path(base) if base is not None else self.root.parent
        #: Part name -> (its file's identity when written, the table written): parts :meth:`write_chunk` wrote
        #: and whose file is still that one are not read back by :meth:`read`.
        self._written: dict[str, tuple[tuple[int, ...], pa.Table]] = {}
        self._kept_bytes = 0  # of the tables in _written, at most KEEP_WRITTEN_BYTES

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
            CampaignError: If that part cannot be read, or its record is not a JSON object whose
                ``model_sha256`` is a string or null (the message names the part).
        """
        parts = self.parts()
        if not parts:
            return None
        try:
            record = from_parquet_metadata(_read_part(parts[0], pq.read_schema).metadata)
        except ValueError as exc:  # not UTF-8, not JSON
            record = exc
        if record is not None and not (isinstance(record, dict)
                                       and isinstance(record.get("model_sha256"), (str, type(None)))):
            raise CampaignError(f"dataset part {parts[0]} has a damaged provenance record (schema metadata "
                                f"{PARQUET_KEY.decode()!r}): delete the part and run again with --resume, "
                                "which runs its runs again")
        return record

    def read(self) -> pa.Table:
        """One row per run id from all parts, with the first part's schema metadata (empty :data:`SCHEMA` if none).

        A part this object wrote is taken from memory while its file is the one written (:meth:`_table`);
        the others are read. Rows keep the order of the parts (sorted by name). A run found in several parts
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
        tables = [self._table(p, columns_of) for p in parts]
        sources = [p.name for p, t in zip(parts, tables) for _ in range(t.num_rows)]
        table = one_row_per_run(pa.concat_tables(tables), sources)
        return table.replace_schema_metadata(first.metadata)

    def _table(self, part: Path, columns_of: pa.Schema) -> pa.Table:
        """The rows of ``part`` as :data:`SCHEMA`'s ``columns_of``: the table this object wrote there, while the
        file is still the one it wrote (same inode, size and modification time), else read from the file."""
        written = self._written.get(part.name)
        if written is not None and written[0] == _identity(part) and written[1].schema.equals(columns_of):
            return written[1]
        return _read_part(part, pq.read_table, schema=columns_of)

    def remove_temporaries(self) -> int:
        """Delete temporary files a killed writer left behind; return how many."""
        stale = stale_partials(self.root)
        for path in stale:
            path.unlink(missing_ok=True)
        return len(stale)

    def write_chunk(self, chunk_id: str, rows: list[Mapping[str, Any]], *,
                    provenance: Mapping[str, Any] | None = None) -> Path:
        """Write one chunk's rows (see :func:`flatten_rows`) as one part, atomically.

        Args:
            chunk_id: Names the part, ``part-<chunk_id>.parquet``.
            rows: The runner's rows.
            provenance: Record stored in the schema metadata (normally :func:`campaign_provenance`).

        Raises:
            CampaignError: If a row breaks the runner's contract (see :func:`flatten_rows`).
        """
        flat = flatten_rows(rows, base=self.base)
        columns_of = schema(row_joints(rows[0])) if rows else SCHEMA
        if provenance is not None:
            columns_of = columns_of.with_metadata(parquet_metadata(provenance))
        table = pa.Table.from_pydict(flat, schema=columns_of)
        self.root.mkdir(parents=True, exist_ok=True)
        final = self.root / f"part-{chunk_id}.parquet"
        with AtomicOutput(final, "dataset part") as tmp:
            pq.write_table(table, tmp, write_page_checksum=True)
        if self._kept_bytes + table.nbytes <= KEEP_WRITTEN_BYTES:  # past it, later parts are read back
            self._written[final.name] = (_identity(final), table.replace_schema_metadata(None))
            self._kept_bytes += table.nbytes
        return final


#: Most bytes of written parts a :class:`RunDataset` keeps in memory for :meth:`RunDataset.read` (about 1 kB a run,
#: so some 60 000 runs); the parts past it are read back from their files, so that the campaign's own process
#: does not grow with the campaign.
KEEP_WRITTEN_BYTES = 64 * 1024 * 1024


def _identity(path: Path) -> tuple[int, ...]:
    """What tells a file from the one that was at ``path`` before: inode, size, modification time [ns]."""
    st = path.stat()
    return st.st_ino, st.st_size, st.st_mtime_ns

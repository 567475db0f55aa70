"""The campaign's results: a Parquet dataset of one row per run, one file per chunk.

Files are ``<root>/part-<chunk id>.parquet``. Each is written to a hidden
temporary file and moved into place with :func:`os.replace`, so a killed
campaign never leaves a half-written part: a run is either done (its row is in
a part) or not started. ``--resume`` reads the done run ids and skips them.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from .runspec import METRIC_KEYS

__all__ = ["SCHEMA", "RunDataset"]

_VEC = pa.list_(pa.float64())

#: Columns of every part: RunSpec.row(), the metrics, then the campaign's own columns.
SCHEMA = pa.schema([
    ("run_id", pa.string()), ("controller", pa.string()), ("weights", pa.string()), ("w", _VEC),
    ("gains", pa.string()), ("start_m", _VEC), ("end_m", _VEC), ("duration_s", pa.float64()),
    ("motor_scale", pa.float64()), ("noise_rad", pa.float64()), ("seed", pa.int64()), ("mcap", pa.bool_()),
    ("max_tip_error_m", pa.float64()), ("rms_tip_error_m", pa.float64()), ("q_final_rad", _VEC),
    ("peak_torque_nm", _VEC), ("peak_voltage_v", _VEC), ("electrical_energy_j", pa.float64()),
    ("saturated_steps", pa.int64()), ("diverged", pa.bool_()),
    ("mcap_file", pa.string()), ("chunk_id", pa.string()), ("chunk_wall_time_s", pa.float64()),
])

_EXTRA = ("mcap_file", "chunk_id", "chunk_wall_time_s")
assert set(METRIC_KEYS) <= set(SCHEMA.names), "SCHEMA misses a metric of runspec.METRIC_KEYS"


def _clean(value: Any) -> Any:
    """Numpy arrays and scalars as Python lists and numbers, as Arrow takes them."""
    return value.tolist() if hasattr(value, "tolist") else value


class RunDataset:
    """The Parquet parts under one directory.

    Args:
        root: Directory of the parts; created on the first write.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def parts(self) -> list[Path]:
        """The finished part files, sorted by name."""
        return sorted(self.root.glob("part-*.parquet")) if self.root.is_dir() else []

    def done_ids(self) -> set[str]:
        """Run ids that already have a row."""
        ids: set[str] = set()
        for part in self.parts():
            ids.update(pq.read_table(part, columns=["run_id"]).column("run_id").to_pylist())
        return ids

    def read(self) -> pa.Table:
        """Every row of every part (an empty table with :data:`SCHEMA` when there is none)."""
        tables = [pq.read_table(p, schema=SCHEMA) for p in self.parts()]
        return pa.concat_tables(tables) if tables else SCHEMA.empty_table()

    def remove_temporaries(self) -> int:
        """Delete temporary files a killed writer left behind; return how many."""
        stale = list(self.root.glob(".tmp-*")) if self.root.is_dir() else []
        for path in stale:
            path.unlink(missing_ok=True)
        return len(stale)

    def write_chunk(self, chunk_id: str, rows: list[dict[str, Any]]) -> Path:
        """Write one chunk's rows as one part, atomically.

        Raises:
            ValueError: If a row misses a column of :data:`SCHEMA` (a runner that broke its contract).
        """
        columns = {}
        for name in SCHEMA.names:
            missing = [r.get("run_id", "?") for r in rows if name not in r and name not in _EXTRA]
            if missing:
                raise ValueError(f"the chunk runner returned no {name!r} for run {missing[0]}")
            columns[name] = [_clean(r.get(name)) for r in rows]
        table = pa.Table.from_pydict(columns, schema=SCHEMA)
        self.root.mkdir(parents=True, exist_ok=True)
        final = self.root / f"part-{chunk_id}.parquet"
        tmp = self.root / f".tmp-{chunk_id}-{os.getpid()}"
        with open(tmp, "wb") as fh:
            pq.write_table(table, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, final)
        return final

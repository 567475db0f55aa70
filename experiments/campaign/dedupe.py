"""One row per run: merging the rows of a run that two parts of a dataset hold.

A campaign writes each run once, but a directory can still hold a run twice: parts of
two chunkings of one spec (two campaigns run there before it was locked, or parts copied
together). :func:`one_row_per_run` keeps each run's first row when its rows agree and
refuses rows that differ, naming them.
"""

from __future__ import annotations

import math
from typing import Any

import pyarrow as pa

from .spec_values import CampaignError

__all__ = ["VOLATILE", "one_row_per_run"]

#: Columns in which two rows of one run may differ and still be the same run: the chunk
#: that ran it (its id depends on how the runs were chunked) and that chunk's wall time [s].
VOLATILE = ("chunk_id", "chunk_wall_time_s")


def _same(a: Any, b: Any) -> bool:
    """Equal, NaN equal to NaN (also inside a struct column's dicts)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))


def one_row_per_run(table: pa.Table, sources: list[str] | None = None) -> pa.Table:
    """``table`` with each ``run_id`` once: the first of its rows, the others dropped if they agree.

    Rows agree when they are equal in every column but :data:`VOLATILE` (nulls equal,
    NaN equal to NaN), columns this module does not know included.

    Args:
        table: Rows with a ``run_id`` column.
        sources: Where each row comes from (e.g. its part's file name), for the error message.

    Raises:
        CampaignError: If two rows of one run differ; names the run, the columns and the sources.
    """
    ids = table.column("run_id").to_pylist()
    if len(set(ids)) == len(ids):
        return table
    rows_of: dict[str, list[int]] = {}
    for i, run_id in enumerate(ids):
        rows_of.setdefault(run_id, []).append(i)
    data = table.drop_columns([c for c in VOLATILE if c in table.column_names])
    for run_id, rows in rows_of.items():
        if len(rows) == 1:
            continue
        first, *others = data.take(rows).to_pylist()
        for i, other in zip(rows[1:], others):
            differ = sorted(c for c in first if not _same(first[c], other[c]))
            if differ:
                where = "" if sources is None else f" ({sources[rows[0]]} and {sources[i]})"
                raise CampaignError(f"the dataset holds two different rows for run {run_id}{where}: they differ in "
                                    f"{', '.join(differ[:5])}{' ...' if len(differ) > 5 else ''}; remove one of them")
    return table.take(sorted(rows[0] for rows in rows_of.values()))

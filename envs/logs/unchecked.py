"""What a recovery may take from the records of an MCAP file that no CRC covers.

A chunk's content is CRC-checked (:mod:`~arm4dof.envs.logs.recovery`); its header's times, the
summary section's copies of schemas and channels, and the statistics record are not, unless the
footer's summary CRC holds. These checks decide what of them to trust.
"""

from __future__ import annotations

import json
import mmap
import struct
import zlib
from typing import Any

from mcap.opcode import Opcode
from mcap.records import Footer, Schema

__all__ = ["bound_times", "header_times", "plausible", "schema_fault", "summary_intact"]


def schema_fault(schema: Schema) -> str:
    """What is wrong with a schema's data for its encoding ("" if nothing is, or the encoding is
    not one that this check knows): protobuf must build into a descriptor pool holding its name."""
    try:
        if schema.encoding == "protobuf":
            from google.protobuf import descriptor_pb2, descriptor_pool

            pool = descriptor_pool.DescriptorPool()
            for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                pool.Add(file)
            pool.FindMessageTypeByName(schema.name)
        elif schema.encoding == "jsonschema":
            json.loads(schema.data)
    except Exception as exc:  # noqa: BLE001 - any failure to build damaged bytes means damage
        return " ".join(f"{type(exc).__name__}: {exc}".split())[:200]
    return ""


def summary_intact(mm: mmap.mmap, footer_pos: int, footer: Footer) -> bool:
    """The summary section passes the footer's CRC (which covers it and the footer up to the CRC
    field); True when the file records no CRC or no summary."""
    start = footer.summary_start
    if not footer.summary_crc or not 0 < start <= footer_pos:
        return True
    return zlib.crc32(mm[start:footer_pos + 1 + 8 + 8 + 8]) == footer.summary_crc


def header_times(mm: mmap.mmap, pos: int) -> tuple[float, float] | None:
    """Message start and end times [s] of a chunk header at ``pos``, if there is one."""
    if pos + 25 > len(mm) or mm[pos] != Opcode.CHUNK:
        return None
    start, end = struct.unpack_from("<QQ", mm, pos + 9)
    return (start * 1e-9, end * 1e-9) if start <= end < 1 << 62 else None


def plausible(head: tuple[float, float], low: float | None, high: float | None, span_s: float) -> bool:
    """A damaged chunk's header times [s] fit its place: between ``low`` and ``high``, or, where one
    side is unknown, no further from the known side and no longer than ``span_s``, the longest
    intact chunk (a header has no CRC: one damaged byte made it say t = 1.8e10 s)."""
    if low is not None and high is not None:
        return low <= head[0] <= head[1] <= high
    if (low is None and high is None) or head[1] - head[0] > span_s:
        return False
    return 0 <= head[0] - low <= span_s if high is None else 0 <= high - head[1] <= span_s


def bound_times(out: Any, mm: mmap.mmap, span_s: float) -> None:
    """Give each damage of ``out`` (a :class:`~.recovery.Scan`) without index times its chunk
    header's times where they are plausible (:func:`plausible`; bounds from the intact messages
    around it, else the statistics record), else the times of those messages."""
    times, stats = out.times_ns, out.statistics
    first, last = (stats.message_start_time * 1e-9, stats.message_end_time * 1e-9) if stats else (None, None)
    for d in out.damage:
        if d.exact:
            continue
        before = times[d.kept_before - 1] * 1e-9 if d.kept_before else None
        after = times[d.kept_before] * 1e-9 if d.kept_before < len(times) else None
        head = header_times(mm, d.start_byte)
        if head and plausible(head, first if before is None else before, last if after is None else after, span_s):
            d.from_s, d.to_s, d.exact = head[0], head[1], True
        else:
            d.from_s, d.to_s = before, after

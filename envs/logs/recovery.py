"""Recovery of torn or damaged MCAP run logs: keep every chunk that checks, skip the rest.

:func:`scan` walks the file record by record, parsing each with the official ``mcap`` reader
(:class:`mcap.stream_reader.StreamReader`) and opening each chunk with
:func:`mcap.stream_reader.breakup_chunk` under CRC validation. A chunk that does not
decompress or fails its CRC is skipped whole and remembered as a :class:`Damage`; the message
indexes that follow it in the file (outside the chunk) tell how many messages it held and
their log times. Where the record framing itself is broken (a damaged length or opcode),
the walk first reads a chunk there by its own fields (a chunk whose CRC checks is a repair, not a
loss), else resynchronises on the next zstd or lz4 chunk whose header is self-consistent. A file
cut short ends in a damage that runs to its end.

Records outside chunks (the summary section's copies of the schemas and channels) carry no CRC:
a copy that differs from the first one read is damage and is not used, and a schema first met
there must parse (a protobuf ``FileDescriptorSet`` that builds, or JSON) to be kept. The times
of a damaged chunk come from its message indexes; its header's times (no CRC either) are used
only where intact messages, or the intact statistics record, bound them on both sides.

:func:`arm4dof.envs.logs.recover_file.recover` writes what the scan kept into a new file.
"""

from __future__ import annotations

import mmap
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Message, MessageIndex, Metadata, Schema, Statistics
from mcap.writer import MCAP0_MAGIC

from .resync import (OPCODES, chunk_records, frame_end, implied_chunk_end, is_chunk_at, metadata_in, next_chunk, parse,
                     parse_chunk)
from .unchecked import bound_times, schema_fault, summary_intact

__all__ = ["Damage", "Scan", "scan", "describe_damage"]

#: Records that a rebuilt file needs (indexes and the summary are written anew).
_KEPT = (Schema, Channel, Message, Metadata, Attachment)


@dataclass
class Damage:
    """One damaged stretch of the file, bytes ``[start_byte, end_byte)``, and what it held.

    ``messages`` is the count the chunk's message indexes give (None: unknown). ``from_s`` ..
    ``to_s`` [s, log time] bound the lost messages; ``exact`` says they are the first and last
    lost message's times (from the indexes or the chunk header), otherwise the times of the
    intact messages around the damage (None: no such message).
    """

    start_byte: int
    end_byte: int
    reason: str
    messages: int | None = None
    from_s: float | None = None
    to_s: float | None = None
    exact: bool = False
    kept_before: int = field(default=0, repr=False, compare=False)  # intact messages before it


@dataclass
class Scan:
    """What a walk found: the log times [ns] of the intact messages in file order, the damage, the
    repairs (a damaged header field of a chunk whose CRC still checks), whether the data
    section's end and the footer were reached, and the statistics record if it is intact."""

    times_ns: array = field(default_factory=lambda: array("q"))
    damage: list[Damage] = field(default_factory=list)
    repairs: list[str] = field(default_factory=list)  # damaged bytes whose records were kept whole
    footer: bool = False
    data_end: bool = False
    statistics: Statistics | None = None


class _Walk:
    """State of one pass over the file (see :func:`scan`)."""

    def __init__(self, mm: mmap.mmap, sink: Callable[[object], None] | None) -> None:
        self.mm, self.out, self.sink = mm, Scan(), sink
        self.open_damage: Damage | None = None  # the last record was this damaged chunk
        self.first_copies: dict[tuple[str, int], Schema | Channel] = {}  # the first copy read of each
        self.last_record: tuple[int, int] | None = None  # extent of the last non-chunk record parsed
        self.footer_at: tuple[int, Footer] | None = None
        self.span_s = 0.0  # the longest time span of an intact chunk [s]

    def check_summary(self) -> None:
        """Distrust the statistics record if the summary section fails the footer's CRC, and say so
        unless a damage already lies in that section."""
        if self.footer_at is None:
            return
        pos, footer = self.footer_at
        start = footer.summary_start
        if summary_intact(self.mm, pos, footer):
            return
        self.out.statistics = None
        if not any(start <= d.start_byte < pos for d in self.out.damage):
            self.out.damage.append(Damage(start, pos, "the summary section fails its CRC (rebuilt from the data)",
                                          messages=0, kept_before=len(self.out.times_ns)))

    def skip(self, start: int) -> int | None:
        """Skip unreadable bytes from ``start`` to the next chunk; return it (None: none left).

        With no chunk left, a record that has a known opcode but runs past the end of the
        file is a torn tail (the file was cut short)."""
        mm, reason = self.mm, ""
        if self.open_damage is not None and self.open_damage.end_byte == start:
            # right after a damaged chunk: its length may be wrong too, so look inside it again
            start, reason = self.open_damage.start_byte, self.open_damage.reason
            self.out.damage.pop()
        elif self.last_record is not None and self.last_record[1] == start:
            # right after a record that parsed: its length may be too long, so look inside it too
            back = next_chunk(mm, self.last_record[0] + 1)
            if back is not None and back < start:
                self.out.damage.append(Damage(self.last_record[0], back, "a record's length runs into the next "
                                              "chunk (its length field is damaged; the record was kept)",
                                              messages=0, kept_before=len(self.out.times_ns)))
                self.last_record = None
                return back
        resume = next_chunk(mm, start + 1)
        if not reason:
            torn = resume is None and (start + 9 > len(mm) or mm[start] in OPCODES)
            reason = "the file ends inside a record (torn)" if torn else "unreadable record framing"
        for _, record in metadata_in(mm, start, len(mm) if resume is None else resume):
            self._keep(record)
            reason += f"; its metadata record {record.name!r} was found whole and kept"
        damage = Damage(start, len(mm) if resume is None else resume, reason, kept_before=len(self.out.times_ns))
        if self.out.data_end and resume is None:  # past the data section: only indexes and summary
            damage.reason, damage.messages = f"{reason} in the summary section (rebuilt from the data)", 0
        self.out.damage.append(damage)
        self.open_damage = self.last_record = None
        return resume

    def take(self, record, start: int, end: int) -> None:
        """Keep a parsed record; open a chunk; count a damaged chunk's messages from its indexes."""
        if isinstance(record, MessageIndex):
            self._count_lost(record)
            return
        self.open_damage, self.last_record = None, None if isinstance(record, Chunk) else (start, end)
        if isinstance(record, (Schema, Channel)):
            why = self._unchecked_copy(record)
            if why:
                self.out.damage.append(Damage(start, end, why, messages=0, kept_before=len(self.out.times_ns)))
            else:
                self._keep(record)
        elif isinstance(record, Chunk):
            records, why, repaired = chunk_records(record)
            if repaired:
                self.out.repairs.append(f"the chunk at byte {start}: {repaired}; its CRC checks, so it was kept")
            if not why:
                self.span_s = max(self.span_s, (record.message_end_time - record.message_start_time) * 1e-9)
            if why:
                self.open_damage = Damage(start, end, why, kept_before=len(self.out.times_ns))
                self.out.damage.append(self.open_damage)
            for r in records:
                self._keep(r)
        elif isinstance(record, Statistics):
            self.out.statistics = record
        elif isinstance(record, Footer):
            self.out.footer, self.footer_at = True, (start, record)
        elif isinstance(record, DataEnd):
            self.out.data_end = True
        else:
            self._keep(record)

    def _unchecked_copy(self, record: Schema | Channel) -> str:
        """Why a schema or channel record read outside any chunk (no CRC) is not to be used; "" if it is."""
        kind = "schema" if isinstance(record, Schema) else "channel"
        first = self.first_copies.get((kind, record.id))
        if first is not None:
            return "" if first == record else f"a damaged copy of {kind} {record.id} (it differs from the first one)"
        why = schema_fault(record) if isinstance(record, Schema) else ""
        return f"schema {record.id} does not parse ({why})" if why else ""

    def _keep(self, record) -> None:
        if isinstance(record, (Schema, Channel)):
            self.first_copies.setdefault(("schema" if isinstance(record, Schema) else "channel", record.id), record)
        if isinstance(record, Message):
            self.out.times_ns.append(record.log_time)
        if isinstance(record, _KEPT) and self.sink is not None:
            self.sink(record)

    def _count_lost(self, index: MessageIndex) -> None:
        d = self.open_damage
        if d is None or not index.records:
            return
        lo, hi = min(t for t, _ in index.records) * 1e-9, max(t for t, _ in index.records) * 1e-9
        d.messages = (d.messages or 0) + len(index.records)
        d.from_s, d.to_s = (lo, hi) if not d.exact else (min(d.from_s, lo), max(d.to_s, hi))
        d.exact = True


def scan(path: str | Path, sink: Callable[[object], None] | None = None) -> Scan:
    """Walk an MCAP file (that starts with the magic); hand ``sink`` every intact schema, channel,
    message, metadata and attachment record, in file order, as it is read.

    Never raises on the file's content; only opening or mapping it can fail (``OSError``).
    """
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        walk, pos = _Walk(mm, sink), len(MCAP0_MAGIC)
        while pos is not None and pos < len(mm) and not walk.out.footer:
            end = frame_end(mm, pos)
            record = None if end is None else parse(mm, pos, end)
            if record is None and mm[pos] != Opcode.CHUNK and is_chunk_at(mm, pos, any_opcode=True):
                end = frame_end(mm, pos, any_opcode=True)  # a chunk whose opcode byte alone is damaged
                record = parse(mm, pos, end, opcode=Opcode.CHUNK)
                if record is not None:
                    walk.out.repairs.append(f"the record at byte {pos}: its opcode byte was damaged; it is a whole "
                                            "chunk, read as one")
            if record is None or (isinstance(record, Chunk) and implied_chunk_end(mm, pos) not in (None, end)):
                fixed_end, fixed = _implied_chunk(walk, pos)  # a chunk whose length field disagrees with its fields
                end, record = (fixed_end, fixed) if fixed is not None else (end, record)
            if record is None:
                pos = walk.skip(pos)
                continue
            walk.take(record, pos, end)
            pos = end
        walk.check_summary()
        bound_times(walk.out, mm, walk.span_s)
        return walk.out


def _implied_chunk(walk: _Walk, pos: int) -> tuple[int | None, Chunk | None]:
    """A whole chunk at ``pos`` whose record length (and opcode) are damaged: its end from its other fields
    and the chunk, if its CRC checks (the repair is noted); else ``(None, None)``."""
    end = implied_chunk_end(walk.mm, pos)
    chunk = None if end is None else parse_chunk(walk.mm, pos, end)
    if chunk is None or not chunk.uncompressed_crc or chunk_records(chunk)[1]:
        return None, None
    walk.out.repairs.append(f"the record at byte {pos}: its length field was damaged; its other fields give a "
                            "whole chunk, read as one")
    return end, chunk


def describe_damage(d: Damage) -> str:
    """One phrase: where, how many messages, which times, why."""
    n = "an unknown number of messages" if d.messages is None else f"{d.messages} messages"
    if d.messages == 0:
        return f"bytes {d.start_byte}..{d.end_byte} (no messages): {d.reason}"
    if d.exact:
        when = f"t = {d.from_s:.3f} .. {d.to_s:.3f} s"
    elif d.from_s is None and d.to_s is None:
        when = "at unknown times"
    elif d.to_s is None:
        when = f"after t = {d.from_s:.3f} s"
    elif d.from_s is None:
        when = f"before t = {d.to_s:.3f} s"
    else:
        when = f"between t = {d.from_s:.3f} s and {d.to_s:.3f} s"
    return f"bytes {d.start_byte}..{d.end_byte} ({n}, {when}): {d.reason}"

"""``recover``: rebuild a torn or damaged MCAP run log from its intact chunks, and say what was lost.

The reading is :func:`arm4dof.envs.logs.recovery.scan` (every chunk CRC-checked, damaged
ones skipped, resynchronising on the next chunk). The new file is written through a
temporary file and renamed (:class:`arm4dof.envs.logs.outputs.AtomicOutput`), and it can
never be the original (same path, hard link or symlink).
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer

from arm4dof.envs.logs.outputs import AtomicOutput, check_outputs, check_regular
from arm4dof.envs.logs.provenance import END_RECORD
from arm4dof.envs.logs.recovery import Damage, Scan, describe_damage, scan
from arm4dof.errors import McapFileError

__all__ = ["RecoverResult", "recover", "lost_text"]

#: The end record's reason in a rebuilt log whose own end record did not survive.
_NO_END = ("no end record survived (the run was killed before it closed its log, or the record was damaged); "
           "rebuilt by arm4dof recover")


@dataclass
class RecoverResult:
    """What :func:`recover` saved and what it could not.

    Attributes:
        out: The new file. messages: Messages written to it; counts: by topic.
        first_time_s, last_time_s: Log times [s] of the first and last saved message (None: none).
        stopped_by: Where reading ended: the footer, the end of a file that has no footer, or
            a torn tail.
        lost_messages: Messages lost in total (the file's statistics record, else the damaged
            chunks' message indexes; None: unknown, e.g. a torn tail or a file with no footer).
        damage: Each damaged stretch (:class:`~arm4dof.envs.logs.recovery.Damage` as a dict).
        repairs: Damaged bytes whose records were kept whole (a chunk whose CRC still checks).
    """

    out: Path
    messages: int
    last_time_s: float | None
    stopped_by: str
    counts: dict[str, int] = field(default_factory=dict)
    first_time_s: float | None = None
    lost_messages: int | None = 0
    damage: list[dict] = field(default_factory=list)
    repairs: list[str] = field(default_factory=list)


class _Rebuild:
    """Write the records of a scan as they come (a sink of :func:`scan`).

    A channel waits for its schema, a message for its channel (a record that sat in a damaged
    chunk may still come from the summary section); what never finds them is dropped.
    """

    def __init__(self, stream) -> None:
        self.w = Writer(stream, compression=CompressionType.ZSTD)
        self.w.start(library="arm4dof recover")
        self.schemas: dict[int, int] = {}
        self.channels: dict[int, tuple[int, str]] = {}
        self.waiting_channels: list[Channel] = []
        self.waiting: list[Message] = []
        self.counts: Counter[str] = Counter()
        self.first = self.last = None
        self.ended = False  # an end record was copied

    def __call__(self, r) -> None:
        if isinstance(r, Schema) and r.id not in self.schemas:
            self.schemas[r.id] = self.w.register_schema(r.name, r.encoding, r.data)
            self._channels(self.waiting_channels)
        elif isinstance(r, Channel) and r.id not in self.channels:
            self._channels([r])
        elif isinstance(r, Message):
            self._message(r) if r.channel_id in self.channels else self.waiting.append(r)
        elif isinstance(r, Metadata):
            self.ended |= r.name == END_RECORD
            self.w.add_metadata(r.name, dict(r.metadata))
        elif isinstance(r, Attachment):
            self.w.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)

    def _channels(self, candidates: list[Channel]) -> None:
        self.waiting_channels = [c for c in self.waiting_channels if c not in candidates]
        for c in candidates:
            if c.schema_id != 0 and c.schema_id not in self.schemas:
                self.waiting_channels.append(c)
            elif c.id not in self.channels:
                self.channels[c.id] = (self.w.register_channel(c.topic, c.message_encoding,
                                                               self.schemas.get(c.schema_id, 0), dict(c.metadata)), c.topic)

    def _message(self, r: Message) -> None:
        cid, topic = self.channels[r.channel_id]
        self.w.add_message(cid, r.log_time, r.data, r.publish_time, r.sequence)
        self.counts[topic] += 1
        self.first = r.log_time if self.first is None else min(self.first, r.log_time)
        self.last = r.log_time if self.last is None else max(self.last, r.log_time)

    def finish(self) -> int:
        """Write the messages whose channel came late, close the file; return the messages dropped."""
        late = [m for m in self.waiting if m.channel_id in self.channels]
        for m in late:
            self._message(m)
        if not self.ended:  # the run never closed its log, or its end record was lost: say so
            self.w.add_metadata(END_RECORD, {"outcome": "unknown", "reason": _NO_END, "last_sample_s": "" if
                                             self.last is None else repr(self.last * 1e-9)})
        self.w.finish()
        return len(self.waiting) - len(late)


def _stopped_by(found: Scan, size: int) -> str:
    last = found.damage[-1] if found.damage else None
    if last is not None and last.end_byte == size:
        return f"byte {last.start_byte}: {last.reason}"
    return "the footer" if found.footer else "the end of the file, which has no footer (it was not closed)"


def _lost(found: Scan, written: int, dropped: int) -> int | None:
    """Messages lost: the statistics record's count minus those written, else the indexes' sum."""
    if found.statistics is not None and found.statistics.message_count >= written:
        return found.statistics.message_count - written
    known = [d.messages for d in found.damage]
    return None if None in known or not (found.footer or found.data_end) else sum(known) + dropped


def recover(path: str | Path, out: str | Path | None = None) -> RecoverResult:
    """Rebuild ``path`` from its intact chunks into ``out`` (default ``<stem>.recovered.mcap`` beside it).

    Never fails on the file's content: damaged chunks are skipped and listed in the result.

    Raises:
        McapFileError: If ``path`` is missing or not MCAP at all.
        UsageError: If ``out`` is the same file as ``path`` (same path, hard link or symlink).
        OSError: If the output cannot be written.
    """
    p = Path(path)
    check_regular(p)
    dest = Path(out) if out is not None else p.with_name(p.stem + ".recovered.mcap")
    check_outputs({"the recovered file": dest}, {"the original": p})
    with open(p, "rb") as f:
        if f.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
            raise McapFileError(f"{p} is not an MCAP file (it does not start with the MCAP magic bytes)")
    with AtomicOutput(dest, "recovered file") as tmp, open(tmp, "wb") as stream:
        rebuild = _Rebuild(stream)
        found = scan(p, rebuild)
        dropped = rebuild.finish()
    written = sum(rebuild.counts.values())
    lost = _lost(found, written, dropped)
    if lost == 0:  # the statistics record counts every message as saved: no stretch held any
        for d in found.damage:
            d.messages = 0 if d.messages is None else d.messages
    return RecoverResult(dest, written, _seconds(rebuild.last), _stopped_by(found, p.stat().st_size),
                         dict(rebuild.counts), first_time_s=_seconds(rebuild.first), lost_messages=lost,
                         damage=[_as_dict(d) for d in found.damage], repairs=list(found.repairs))


def _seconds(ns: int | None) -> float | None:
    return None if ns is None else ns * 1e-9


def _as_dict(d: Damage) -> dict:
    return {f.name: getattr(d, f.name) for f in dataclasses.fields(d) if f.repr} | {"text": describe_damage(d)}


def lost_text(res: RecoverResult) -> str:
    """One sentence on what was lost: nothing, or the count and each damaged stretch (and what was repaired)."""
    fixed = "; repaired: " + "; ".join(res.repairs) if res.repairs else ""
    return _lost_part(res) + fixed


def _lost_part(res: RecoverResult) -> str:
    if not res.damage:
        return "nothing was lost" if res.lost_messages == 0 else \
            "no damaged chunk, but the file has no footer: what was to follow its last byte is unknown"
    n = "an unknown number of" if res.lost_messages is None else str(res.lost_messages)
    return f"lost {n} messages in {len(res.damage)} damaged stretch(es): " + "; ".join(d["text"] for d in res.damage)

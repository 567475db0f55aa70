"""Record framing of a damaged MCAP file: where records are, and which can still be read.

The pieces :mod:`~arm4dof.envs.logs.recovery` walks with: a record's extent from its length
field, one record parsed by the official reader, a chunk header found by its self-consistency
(its length equals the sum of its fields, whatever its opcode byte says), the project's own
metadata records found by their names, a chunk whose size field is damaged decompressed
without it, and a chunk whose record length is damaged read to the end its other fields give (both
kept only if the CRC of what they hold matches).
"""

from __future__ import annotations

import dataclasses
import io
import mmap
import struct
import zlib

from mcap.opcode import Opcode
from mcap.records import Chunk, Metadata
from mcap.stream_reader import StreamReader, breakup_chunk

from .provenance import END_RECORD

__all__ = ["MAX_CHUNK_BYTES", "OPCODES", "chunk_records", "frame_end", "implied_chunk_end", "is_chunk_at",
           "metadata_in", "next_chunk", "parse", "parse_chunk"]

#: A chunk that claims to inflate to more than this [bytes] has a damaged size field.
MAX_CHUNK_BYTES = 1 << 30
OPCODES = frozenset(int(o) for o in Opcode)
_COMP_AT = 37  # a chunk record's compression length: after opcode, length, start, end, size, CRC
_CHUNK_HEAD = _COMP_AT + 4  # the bytes before the compression name
#: The compression field of a chunk header: where the walk resynchronises.
_MARKERS = (b"\x04\x00\x00\x00zstd", b"\x03\x00\x00\x00lz4")
#: The metadata records the project writes, found by their names where the framing is broken.
_METADATA_NAMES = ("arm4dof", END_RECORD)


def frame_end(mm: mmap.mmap, pos: int, *, any_opcode: bool = False) -> int | None:
    """End of the record at ``pos`` if it fits in the file (and, unless ``any_opcode``, its opcode is known)."""
    if pos + 9 > len(mm) or not (any_opcode or mm[pos] in OPCODES):
        return None
    end = pos + 9 + struct.unpack_from("<Q", mm, pos + 1)[0]
    return end if end <= len(mm) else None


def parse(mm: mmap.mmap, pos: int, end: int, *, opcode: int | None = None):
    """The one record in ``mm[pos:end]`` (read as ``opcode`` if given), by the official reader; None if
    it does not parse."""
    data = mm[pos:end] if opcode is None else bytes([opcode]) + mm[pos + 1:end]
    try:
        return next(iter(StreamReader(io.BytesIO(data), skip_magic=True, emit_chunks=True).records))
    except Exception:  # noqa: BLE001 - any failure to parse damaged bytes means damage
        return None


def implied_chunk_end(mm: mmap.mmap, pos: int) -> int | None:
    """End of a chunk at ``pos`` by its own fields (compression name, compressed length), whatever its opcode
    byte and record length say; None if they name no known compression or run past the end of the file."""
    if pos + _CHUNK_HEAD > len(mm):
        return None
    comp = struct.unpack_from("<I", mm, pos + _COMP_AT)[0]
    if comp > 4 or pos + _CHUNK_HEAD + comp + 8 > len(mm) or \
            mm[pos + _CHUNK_HEAD:pos + _CHUNK_HEAD + comp] not in (b"zstd", b"lz4", b""):
        return None
    end = pos + _CHUNK_HEAD + comp + 8 + struct.unpack_from("<Q", mm, pos + _CHUNK_HEAD + comp)[0]
    return end if end <= len(mm) else None


def parse_chunk(mm: mmap.mmap, pos: int, end: int) -> Chunk | None:
    """The bytes ``mm[pos:end]`` read as one chunk record, its opcode and record length set from ``end``
    (:func:`implied_chunk_end`); None if they do not parse as a chunk."""
    data = bytes([Opcode.CHUNK]) + struct.pack("<Q", end - pos - 9) + mm[pos + 9:end]
    try:
        record = next(iter(StreamReader(io.BytesIO(data), skip_magic=True, emit_chunks=True).records))
    except Exception:  # noqa: BLE001 - any failure to parse damaged bytes means damage
        return None
    return record if isinstance(record, Chunk) else None


def is_chunk_at(mm: mmap.mmap, pos: int, *, any_opcode: bool = False) -> bool:
    """A chunk header at ``pos`` whose record length equals the sum of its fields (its opcode byte
    ignored with ``any_opcode``: a damaged opcode does not change the fields)."""
    end = frame_end(mm, pos, any_opcode=any_opcode)
    if end is None or not (any_opcode or mm[pos] == Opcode.CHUNK) or pos + _CHUNK_HEAD > end:
        return False
    comp = struct.unpack_from("<I", mm, pos + _COMP_AT)[0]
    if pos + _CHUNK_HEAD + comp + 8 > end:
        return False
    data = struct.unpack_from("<Q", mm, pos + _CHUNK_HEAD + comp)[0]
    return end - pos - 9 == 8 + 8 + 8 + 4 + 4 + comp + 8 + data


def next_chunk(mm: mmap.mmap, start: int) -> int | None:
    """Offset of the first self-consistent zstd or lz4 chunk header at or after ``start``, or None."""
    hits = {m: mm.find(m, start + _COMP_AT) for m in _MARKERS}
    while any(h >= 0 for h in hits.values()):
        marker, hit = min(((m, h) for m, h in hits.items() if h >= 0), key=lambda mh: mh[1])
        if is_chunk_at(mm, hit - _COMP_AT):
            return hit - _COMP_AT
        hits[marker] = mm.find(marker, hit + 1)
    return None


def metadata_in(mm: mmap.mmap, start: int, stop: int) -> list[tuple[int, Metadata]]:
    """The project's metadata records (:data:`_METADATA_NAMES`) that lie whole and parse in
    ``mm[start:stop]``, by offset: what a damaged stretch still holds besides chunks."""
    found = {}
    for name in _METADATA_NAMES:
        marker = struct.pack("<I", len(name)) + name.encode()
        hit = mm.find(marker, start + 9, stop)
        while hit >= 0:
            pos, end = hit - 9, frame_end(mm, hit - 9)
            if mm[pos] == Opcode.METADATA and end is not None and end <= stop:
                record = parse(mm, pos, end)
                if isinstance(record, Metadata) and record.name == name:
                    found[pos] = record
            hit = mm.find(marker, hit + 1, stop)
    return sorted(found.items())


def chunk_records(chunk: Chunk) -> tuple[list, str, str]:
    """``(records, why, repaired)``: the chunk's records if it decompresses and its CRC matches (else
    ``([], why, "")``); a chunk whose size field is wrong is decompressed without it and kept if
    its CRC then matches (``repaired`` says so)."""
    try:
        if chunk.uncompressed_size <= MAX_CHUNK_BYTES:
            return breakup_chunk(chunk, validate_crc=True), "", ""
        why = f"the chunk claims {chunk.uncompressed_size} bytes uncompressed"
    except Exception as exc:  # noqa: BLE001 - ZstdError, CRCValidationError, struct.error, ...
        why = " ".join(f"{type(exc).__name__}: {exc}".split())
    data = _inflate(chunk)
    if data is None or not chunk.uncompressed_crc or zlib.crc32(data) != chunk.uncompressed_crc:
        return [], why, ""
    fixed = dataclasses.replace(chunk, compression="", data=data, uncompressed_size=len(data))
    try:
        return breakup_chunk(fixed, validate_crc=True), "", f"its size field said {chunk.uncompressed_size} bytes"
    except Exception:  # noqa: BLE001 - the records inside do not parse after all
        return [], why, ""


def _inflate(chunk: Chunk) -> bytes | None:
    """The chunk's data decompressed without its size field (at most :data:`MAX_CHUNK_BYTES`), or None."""
    try:
        if chunk.compression == "zstd":
            import zstandard

            with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(chunk.data)) as reader:
                data = reader.read(MAX_CHUNK_BYTES + 1)
        elif chunk.compression == "lz4":
            import lz4.frame

            data = lz4.frame.decompress(chunk.data)
        else:
            data = bytes(chunk.data)
    except Exception:  # noqa: BLE001 - the compressed bytes are damaged
        return None
    return data if len(data) <= MAX_CHUNK_BYTES else None

"""Reading run logs back: the file checks, the decoded messages and the metadata of a complete log.

Everything goes through the official ``mcap`` reader with ``mcap-protobuf-support``'s
decoder; every failure a user can cause (no such file, not MCAP, truncated, damaged) raises
:class:`McapFileError` with a one-line message (for damage: where it is, from
:func:`arm4dof.envs.logs.recovery.scan`). What is built on the decoded messages lives beside
this module: a replay's joint trajectory in :mod:`arm4dof.envs.logs.logged_trajectory`, the
counts and metrics of ``arm4dof inspect`` in :mod:`arm4dof.envs.logs.log_summary`.
:func:`recover` lives in :mod:`arm4dof.envs.logs.recover_file` and is re-exported here.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any, Iterator

from mcap.exceptions import DecoderNotFoundError, McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.writer import MCAP0_MAGIC
from google.protobuf.message import DecodeError
from mcap_protobuf.decoder import DecoderFactory
from zstandard import ZstdError

from arm4dof.envs.logs.recover_file import RecoverResult, recover
from arm4dof.envs.logs.outputs import check_regular
from arm4dof.errors import McapFileError, moved_names

__all__ = ["McapFileError", "check_mcap", "damage_report", "decoded_messages", "metadata_json", "metadata_of",
           "recover", "RecoverResult"]

#: Public names the split moved out of this module: importing one from here names its module now.
__getattr__ = moved_names(__name__, {"MAX_SAMPLE_ABS": "arm4dof.envs.logs.logged_trajectory",
                                     "Trajectory": "arm4dof.envs.logs.logged_trajectory",
                                     "read_trajectory": "arm4dof.envs.logs.logged_trajectory",
                                     "run_info": "arm4dof.envs.logs.log_summary"})

#: What the reader raises on damaged bytes: framing, CRC, zstd or lz4, protobuf, absurd sizes; TypeError is
#: protobuf's for a schema record whose bytes were damaged ("Couldn't build proto file into descriptor pool").
_READ_ERRORS = (McapError, ValueError, struct.error, EOFError, KeyError, IndexError, ZstdError, DecodeError,
                MemoryError, RuntimeError, TypeError)


def _recover_hint(path: Path) -> str:
    return f"run 'arm4dof recover {path}' to save its intact chunks"


def _damage_line(path: Path, found) -> str | None:
    """One line naming the first damaged stretch of a :func:`~arm4dof.envs.logs.recovery.scan`
    (and how many more), or None if it found none."""
    from arm4dof.envs.logs.recovery import describe_damage

    if not found.damage:
        return None
    more = f" and {len(found.damage) - 1} more" if len(found.damage) > 1 else ""
    return (f"{path} is corrupt: {len(found.damage)} damaged stretch(es), at {describe_damage(found.damage[0])}"
            f"{more}; {_recover_hint(path)}")


def _corrupt(path: Path, exc: BaseException) -> McapFileError:
    """One line for a file the reader failed on: where its damage is, and what to do."""
    from arm4dof.envs.logs.recovery import scan

    return McapFileError(_damage_line(path, scan(path)) or f"{path} is corrupt ({type(exc).__name__}: {exc}) "
                         f"although every chunk checks: {_recover_hint(path)}")


#: A footer record's bytes: opcode, length and its three fields.
_FOOTER_BYTES = 1 + 8 + 8 + 8 + 4


def damage_report(path: str | Path) -> str | None:
    """One line on what :func:`~arm4dof.envs.logs.recovery.scan` finds damaged or repaired in a
    complete file (``inspect`` says what ``recover`` would), or None when it finds nothing."""
    from arm4dof.envs.logs.recovery import scan

    p = check_mcap(path)
    found = scan(p)
    if found.repairs and not found.damage:
        return f"{p} is damaged but every record is whole: {'; '.join(found.repairs)}; {_recover_hint(p)}"
    return _damage_line(p, found)


def check_mcap(path: str | Path) -> Path:
    """Return ``path`` if it is a complete MCAP file (both magics present).

    Raises:
        McapFileError: Missing, not MCAP, or torn (with a hint to ``arm4dof recover``).
    """
    p = Path(path)
    check_regular(p)
    size = p.stat().st_size
    with open(p, "rb") as f:
        head = f.read(len(MCAP0_MAGIC))
        f.seek(max(0, size - len(MCAP0_MAGIC)))
        tail = f.read()
    if head != MCAP0_MAGIC:
        raise McapFileError(f"{p} is not an MCAP file (it does not start with the MCAP magic bytes)")
    if size < 2 * len(MCAP0_MAGIC) + _FOOTER_BYTES or tail != MCAP0_MAGIC:
        raise McapFileError(f"{p} is truncated or was not closed (no footer); "
                            f"run 'arm4dof recover {p}' to save its intact chunks")
    return p


def decoded_messages(path: str | Path, topics: list[str] | None = None) -> Iterator[tuple[Channel, Message, Any]]:
    """Yield ``(channel, message, decoded protobuf)`` of a complete file in log-time order.

    Raises:
        McapFileError: On a bad file or a message that does not decode.
    """
    p = check_mcap(path)
    try:
        with open(p, "rb") as f:
            reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
            for _, channel, message, decoded in reader.iter_decoded_messages(topics=topics):
                yield channel, message, decoded
    except DecoderNotFoundError as exc:  # whole, but written by something else
        raise _foreign(p, exc) from exc
    except _READ_ERRORS as exc:
        raise _corrupt(p, exc) from exc


def _foreign(path: Path, exc: DecoderNotFoundError) -> McapFileError:
    """One line for an intact MCAP file whose messages are not protobuf: it is not an arm4dof log."""
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        channels = [] if summary is None else list(summary.channels.values())
    except _READ_ERRORS:
        channels = []
    found = sorted({f"{c.topic} ({c.message_encoding or 'no encoding'})" for c in channels
                    if c.message_encoding != "protobuf"})
    where = (", ".join(found[:3]) + (f" and {len(found) - 3} more" if len(found) > 3 else "")) if found else str(exc)
    return McapFileError(f"{path} is an MCAP file but not an arm4dof log: its messages are not protobuf ({where}); "
                         "arm4dof reads the logs it writes")


def metadata_of(path: str | Path) -> dict[str, dict[str, str]]:
    """Every metadata record of a complete file, by name."""
    p = check_mcap(path)
    try:
        with open(p, "rb") as f:
            return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    except _READ_ERRORS as exc:
        raise _corrupt(p, exc) from exc


def metadata_json(meta: dict[str, str], key: str) -> Any:
    """Parse a JSON-valued metadata entry, or return it as is."""
    try:
        return json.loads(meta[key])
    except (KeyError, ValueError):
        return meta.get(key)

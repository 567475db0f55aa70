"""Damaged MCAP logs (issue 12, item 4): ``recover`` keeps every intact chunk and never crashes,
``inspect`` names the damage in one line. The truth is the official ``mcap`` reader on the
undamaged file: which messages each chunk holds, and what the recovered file holds."""

from __future__ import annotations

import random
import struct

import pytest
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.records import Chunk, Message

from arm4dof.envs.logs.recover_file import recover
from arm4dof.experiments.cli import main
from arm4dof.experiments.reach import run_reach


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A log of several small chunks, its bytes, every message, and each chunk's messages."""
    path = tmp_path_factory.mktemp("damaged") / "good.mcap"
    run_reach("velocity", duration_s=0.3, mcap_path=path,
              record_options={"image_rate_hz": 0.0, "chunk_size_bytes": 16_000})
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        topics = {c.id: c.topic for c in reader.get_summary().channels.values()}
        every = {(ch.topic, m.sequence): m.data for _, ch, m in reader.iter_messages()}
        offsets = [c.chunk_start_offset for c in reader.get_summary().chunk_indexes]
    chunks = []
    with open(path, "rb") as f:
        for record in StreamReader(f, emit_chunks=True).records:
            if isinstance(record, Chunk):
                chunks.append({(topics[m.channel_id], m.sequence): m.log_time
                               for m in breakup_chunk(record) if isinstance(m, Message)})
    assert len(chunks) == len(offsets) >= 6
    return path, path.read_bytes(), every, chunks, offsets


def _recovered(path) -> dict:
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        return {(ch.topic, m.sequence): m.data for _, ch, m in reader.iter_messages()}


def _damage(tmp_path, data: bytes, at: int, patch: bytes) -> str:
    b = bytearray(data)
    b[at:at + len(patch)] = patch
    bad = tmp_path / "c.mcap"
    bad.write_bytes(bytes(b))
    return str(bad)


def _one_error_line(capsys, argv) -> str:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err


@pytest.mark.parametrize("k", [0, 3])
def test_a_damaged_chunk_is_skipped_and_the_rest_kept(tmp_path, capsys, good, k):
    """16 bytes overwritten inside chunk k's compressed data (zstd fails or the CRC does):
    exactly chunk k's messages are lost, the rest come back byte for byte, and both the count
    and the time range of the loss are printed."""
    _, data, every, chunks, offsets = good
    bad = _damage(tmp_path, data, offsets[k] + 200, bytes(range(16)))
    assert main(["recover", bad]) == 0
    out = capsys.readouterr().out
    got = _recovered(tmp_path / "c.recovered.mcap")
    assert got == {key: v for key, v in every.items() if key not in chunks[k]}
    lost = chunks[k]
    assert f"lost {len(lost)} messages" in out
    assert f"t = {min(lost.values()) * 1e-9:.3f} .. {max(lost.values()) * 1e-9:.3f} s" in out
    err = _one_error_line(capsys, ["inspect", bad])
    assert f"bytes {offsets[k]}.." in err and f"{len(lost)} messages" in err and "arm4dof recover" in err


def test_broken_framing_resynchronises_on_the_next_chunk(tmp_path, capsys, good):
    """The header of chunk 2 overwritten, its length field and the fields that would frame it without that
    (test_damaged_framing has the length alone): the walk finds chunk 3 and keeps everything after."""
    _, data, every, chunks, offsets = good
    bad = _damage(tmp_path, data, offsets[2] + 1, b"\xff" * 40)
    res = recover(bad)
    assert _recovered(res.out) == {key: v for key, v in every.items() if key not in chunks[2]}
    assert res.lost_messages == len(chunks[2])  # from the intact statistics record
    assert res.damage[0]["start_byte"] == offsets[2] and res.damage[0]["end_byte"] == offsets[3]


def test_a_torn_tail_keeps_the_chunks_before_it(tmp_path, capsys, good):
    _, data, every, chunks, offsets = good
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: offsets[4] + 500])
    assert main(["recover", str(cut)]) == 0
    out = capsys.readouterr().out
    kept = {key for c in chunks[:4] for key in c}
    assert set(_recovered(tmp_path / "cut.recovered.mcap")) == kept
    assert "torn" in out and "unknown number" in out
    head = chunks[4]  # the cut chunk's header still gives the times of what was lost
    assert f"t = {min(head.values()) * 1e-9:.3f} .. {max(head.values()) * 1e-9:.3f} s" in out


def test_random_damage_never_crashes(tmp_path, capsys, good):
    """Random overwrites, zeroed pages and cuts: recover always writes a file the official
    reader opens, holding only messages of the original, unchanged; inspect fails in one line."""
    _, data, every, _, _ = good
    rng = random.Random(12)
    for trial in range(30):
        at = rng.randrange(8, len(data))
        kind = trial % 3
        b = bytearray(data)
        if kind == 0:
            b[at:at + 16] = rng.randbytes(16)
        elif kind == 1:
            b[at:at + 4096] = bytes(len(b[at:at + 4096]))
        else:
            del b[at:]
        bad = tmp_path / "c.mcap"
        bad.write_bytes(bytes(b))
        res = recover(bad)
        got = _recovered(res.out)
        assert len(got) == res.messages and all(every[key] == v for key, v in got.items()), (kind, at)
        code = main(["inspect", str(bad)])
        err = capsys.readouterr().err
        assert code in (0, 1) and "Traceback" not in err and len(err.strip().splitlines()) <= 1, (kind, at, err)


def test_recover_refuses_to_overwrite_the_original_through_a_link(tmp_path, capsys, good):
    path, data, _, _, _ = good
    src = tmp_path / "src.mcap"
    src.write_bytes(data)
    (tmp_path / "hard.mcap").hardlink_to(src)
    (tmp_path / "soft.mcap").symlink_to(src)
    for out in (src, tmp_path / "hard.mcap", tmp_path / "soft.mcap"):
        assert main(["recover", str(src), "--out", str(out)]) == 2
        assert "same file" in capsys.readouterr().err
    assert src.read_bytes() == data


def test_a_damaged_schema_is_one_line_from_inspect(tmp_path, capsys, good):
    """A schema record whose name no longer matches its dependencies: protobuf refuses to build it."""
    _, data, *_ = good
    at = data.find(b"foxglove/Vector3.proto")
    assert at > 0
    path = _damage(tmp_path, data, at + 2, b"v")
    line = _one_error_line(capsys, ["inspect", path])
    assert "is corrupt" in line


def _summary_record(data: bytes, opcode: Opcode = Opcode.SCHEMA) -> tuple[int, int]:
    """Offset and length of the first such record after the data section's end (no CRC there)."""
    pos, past_data = 8, False
    while pos < len(data) - 8:
        op, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        past_data |= op == Opcode.DATA_END
        if past_data and op == opcode:
            return pos, length
        pos += 9 + length
    raise AssertionError(f"no {opcode.name} record in the summary section")


def test_a_damaged_summary_copy_of_a_schema_is_reported_and_not_used(tmp_path, capsys, good):
    """The summary repeats each schema outside any chunk, with no CRC of its own: a damaged copy is
    named (it said "nothing was lost"), and the recovered file keeps the chunk's intact copy."""
    _, data, every, *_ = good
    at, length = _summary_record(data)
    bad = _damage(tmp_path, data, at + 9 + length // 2, b"\xff\xfe\xfd")
    assert main(["recover", bad]) == 0
    out = capsys.readouterr().out
    assert "nothing was lost" not in out and "lost 0 messages" in out
    assert f"bytes {at}..{at + 9 + length}" in out and "damaged copy of schema" in out
    assert _recovered(tmp_path / "c.recovered.mcap") == every  # decodes with the official reader
    assert main(["inspect", str(tmp_path / "c.recovered.mcap")]) == 0


def test_a_schema_known_only_from_a_damaged_summary_copy_is_dropped_with_its_messages(tmp_path, good):
    """Chunk 0 (which holds the first copies of the schemas) damaged, and the summary's copy of a
    schema too: that schema does not build, so it is not written, and nor are its channel's messages."""
    _, data, every, chunks, offsets = good
    at, length = _summary_record(data)
    b = bytearray(data)
    b[offsets[0] + 200:offsets[0] + 216] = bytes(range(16))
    b[at + 9 + length // 2:at + 9 + length // 2 + 3] = b"\xff\xfe\xfd"
    (tmp_path / "c.mcap").write_bytes(bytes(b))
    res = recover(tmp_path / "c.mcap")
    texts = [d["text"] for d in res.damage]
    assert any("does not parse" in t for t in texts), texts
    got = _recovered(res.out)
    assert set(got) < set(every) - set(chunks[0]) and all(every[k] == v for k, v in got.items())
    assert res.lost_messages == len(every) - len(got)  # the statistics record counts what was dropped


def test_damaged_summary_statistics_fail_the_summary_crc_and_are_not_trusted(tmp_path, good):
    _, data, every, *_ = good
    pos, _ = _summary_record(data, Opcode.STATISTICS)
    bad = _damage(tmp_path, data, pos + 9, struct.pack("<Q", 10**12))  # message_count
    res = recover(bad)
    assert [d["reason"] for d in res.damage] == ["the summary section fails its CRC (rebuilt from the data)"]
    assert res.messages == len(every) and res.lost_messages == 0


def test_a_torn_chunk_whose_header_times_are_damaged_is_bounded_by_the_messages(tmp_path, capsys, good):
    """A torn last chunk whose header claims an end at 4e9 s: the loss is reported after the last
    intact message, not over the header's times."""
    _, data, _, chunks, offsets = good
    b = bytearray(data[: offsets[4] + 500])
    b[offsets[4] + 17:offsets[4] + 25] = struct.pack("<Q", 4 * 10**18)  # 4e9 s
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bytes(b))
    assert main(["recover", str(cut)]) == 0
    out = capsys.readouterr().out
    last_kept = max(t for c in chunks[:4] for t in c.values()) * 1e-9
    assert f"after t = {last_kept:.3f} s" in out and "4000000000" not in out

"""Damaged MCAP logs (issue 12, item 4): ``recover`` keeps every intact chunk and never crashes,
``inspect`` names the damage in one line. The truth is the official ``mcap`` reader on the
undamaged file: which messages each chunk holds, and what the recovered file holds."""

from __future__ import annotations

import random

import pytest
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
    """The length field of chunk 2 overwritten: the walk finds chunk 3 and keeps everything after."""
    _, data, every, chunks, offsets = good
    bad = _damage(tmp_path, data, offsets[2] + 1, b"\xff" * 8)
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

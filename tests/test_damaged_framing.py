"""Damage to a log's framing that loses nothing: ``recover`` keeps every whole record, and ``inspect``
says what ``recover`` would find. The truth is the official ``mcap`` reader on the undamaged file.
"""

from __future__ import annotations

import struct

import pytest
from mcap.opcode import Opcode
from mcap.reader import make_reader

from arm4dof.envs.logs.provenance import END_RECORD
from arm4dof.envs.logs.recover_file import lost_text, recover
from arm4dof.experiments.cli import main
from arm4dof.experiments.reach import run_reach


def _records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of every top-level record after the magic, by its framing."""
    out, pos = [], 8
    while pos < len(data) - 8:
        length = struct.unpack_from("<Q", data, pos + 1)[0]
        out.append((pos, data[pos], length))
        pos += 9 + length
    return out


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    path = tmp_path_factory.mktemp("framing") / "good.mcap"
    run_reach("velocity", duration_s=0.3, mcap_path=path,
              record_options={"image_rate_hz": 0.0, "chunk_size_bytes": 16_000})
    data = path.read_bytes()
    with open(path, "rb") as f:
        every = {(c.topic, m.sequence): m.data for _, c, m in make_reader(f, validate_crcs=True).iter_messages()}
    return data, every, _records(data)


def _write(tmp_path, data: bytearray) -> str:
    bad = tmp_path / "c.mcap"
    bad.write_bytes(bytes(data))
    return str(bad)


def _recovered(path) -> tuple[dict, list[str]]:
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        messages = {(c.topic, m.sequence): m.data for _, c, m in reader.iter_messages()}
    with open(path, "rb") as f:
        names = [m.name for m in make_reader(f).iter_metadata()]
    return messages, names


def test_an_end_record_too_long_by_16_bytes_loses_nothing(tmp_path, log):
    """Its length ran 16 bytes into the last chunk: the walk used to land inside that chunk and lose it."""
    data, every, records = log
    end = next(pos for pos, op, _ in records if op == Opcode.METADATA and data.find(END_RECORD.encode(), pos) < pos + 30)
    b = bytearray(data)
    b[end + 1:end + 9] = struct.pack("<Q", struct.unpack_from("<Q", data, end + 1)[0] + 16)
    res = recover(_write(tmp_path, b))
    messages, names = _recovered(res.out)
    assert messages == every and names.count(END_RECORD) == 1 and res.lost_messages == 0
    assert "length runs into the next chunk" in res.damage[0]["reason"]


def test_metadata_in_a_damaged_stretch_is_found_and_kept(tmp_path, log):
    """The header's length field damaged: the provenance record after it was skipped with it."""
    data, every, records = log
    b = bytearray(data)
    b[9:17] = struct.pack("<Q", 1 << 40)  # the Header record's length: the framing is lost from byte 8
    res = recover(_write(tmp_path, b))
    messages, names = _recovered(res.out)
    assert messages == every and "arm4dof" in names
    assert "metadata record 'arm4dof' was found whole and kept" in res.damage[0]["reason"]
    assert res.lost_messages == 0 and "no messages" in lost_text(res) and "unknown number" not in lost_text(res)


@pytest.mark.parametrize("field", ["opcode", "uncompressed_size", "length", "opcode and length", "shorter length",
                                   "longer length"])
def test_a_chunk_whose_header_field_alone_is_damaged_is_kept_and_named(tmp_path, capsys, log, field):
    """Its CRC still checks: every message comes back, recover names the repair, inspect the damage. A record
    length that runs past the end of the file (one high bit flipped) is implied by the chunk's other fields."""
    data, every, records = log
    chunk = [pos for pos, op, _ in records if op == Opcode.CHUNK][2]
    b = bytearray(data)
    if field == "opcode":
        b[chunk] = 0
    elif field == "uncompressed_size":
        b[chunk + 25:chunk + 33] = struct.pack("<Q", 1 << 40)
    elif field in ("shorter length", "longer length"):  # it still frames a record, which holds too little or more
        length = struct.unpack_from("<Q", data, chunk + 1)[0]
        b[chunk + 1:chunk + 9] = struct.pack("<Q", length + (-100 if field == "shorter length" else 100))
    else:
        b[chunk + 1:chunk + 9] = struct.pack("<Q", 1 << 40)
        b[chunk] = 0 if field == "opcode and length" else b[chunk]
    bad = _write(tmp_path, b)
    res = recover(bad)
    assert _recovered(res.out)[0] == every and not res.damage and len(res.repairs) == 1
    assert f"byte {chunk}" in res.repairs[0]
    assert main(["inspect", bad]) == 1
    err = capsys.readouterr().err
    assert "damaged but every record is whole" in err and len(err.strip().splitlines()) == 1


def test_inspect_reports_a_summary_that_fails_its_crc(tmp_path, capsys, log):
    data, _, records = log
    stats = next(pos for pos, op, _ in records if op == Opcode.STATISTICS)
    b = bytearray(data)
    b[stats + 9:stats + 17] = struct.pack("<Q", 10**12)
    assert main(["inspect", _write(tmp_path, b)]) == 1
    assert "the summary section fails its CRC" in capsys.readouterr().err


def test_a_recovered_log_of_a_killed_run_says_it_ended_early(tmp_path, capsys, log):
    data, _, records = log
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: [pos for pos, op, _ in records if op == Opcode.CHUNK][3] + 100])  # as a SIGKILL leaves
    res = recover(cut)
    assert main(["inspect", str(res.out)]) == 0
    out = capsys.readouterr().out
    assert "ended early (unknown: no end record survived" in out and "duration_s = 0.3 s" in out


@pytest.mark.parametrize("content", [b"\x89MCAP0\r\n\x89MCAP0\r\n", b""], ids=["two-magics", "empty"])
def test_inspect_of_a_file_too_short_to_be_mcap_is_one_clear_line(tmp_path, capsys, content):
    path = tmp_path / "m.mcap"
    path.write_bytes(content)
    assert main(["inspect", str(path)]) == 1
    err = capsys.readouterr().err
    assert "Errno" not in err and len(err.strip().splitlines()) == 1


def test_a_directory_or_fifo_as_input_and_a_directory_as_output_are_named(tmp_path, capsys, log):
    import os

    (tmp_path / "dir.mcap").mkdir()
    os.mkfifo(tmp_path / "f.mcap")
    for argv, said in ((["recover", str(tmp_path / "dir.mcap")], "is a directory"),
                       (["inspect", str(tmp_path / "f.mcap")], "not a regular file")):
        assert main(argv) == 1
        assert said in capsys.readouterr().err
    good = tmp_path / "good.mcap"
    good.write_bytes(log[0])
    assert main(["recover", str(good), "--out", str(tmp_path / "dir.mcap")]) == 2  # refused before reading
    assert "is a directory: give a file name" in capsys.readouterr().err

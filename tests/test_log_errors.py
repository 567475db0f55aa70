"""Bad files given to the log commands: one clear line and exit status 1 (a runtime failure), never a traceback."""

from __future__ import annotations

import pytest

from arm4dof.experiments.cli import main
from arm4dof.experiments.reach import run_reach


@pytest.fixture(scope="module")
def torn(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    path = d / "run.mcap"
    run_reach("velocity", duration_s=0.05, mcap_path=path, record_options={"image_rate_hz": 0.0})
    data = path.read_bytes()
    cut = d / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    return cut


def _error(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err


def test_unwritable_paths(tmp_path, capsys):
    assert "cannot write" in _error(capsys, ["run", "--controller", "velocity", "--duration-s", "0.01",
                                             "--mcap", str(tmp_path / "no" / "dir" / "x.mcap")])
    assert "cannot write" in _error(capsys, ["run", "--controller", "velocity", "--duration-s", "0.01",
                                             "--video", str(tmp_path / "no" / "x.mp4")])


def test_not_mcap(tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_text("hello, not a log\n")
    for argv in (["inspect", str(junk)], ["recover", str(junk)],
                 ["video", "--from", str(junk), "--out", str(tmp_path / "v.mp4")]):
        assert "not an MCAP file" in _error(capsys, argv)
    assert "no such file" in _error(capsys, ["inspect", str(tmp_path / "missing.mcap")])


def test_truncated(torn, capsys, tmp_path):
    for argv in (["inspect", str(torn)], ["video", "--from", str(torn), "--out", str(tmp_path / "v.mp4")]):
        assert "arm4dof recover" in _error(capsys, argv)
    assert main(["recover", str(torn)]) == 0
    assert "recovered" in capsys.readouterr().out
    assert main(["inspect", str(torn.with_name("cut.recovered.mcap"))]) == 0


def test_a_foreign_mcap_file_is_not_called_corrupt(tmp_path, capsys):
    """An intact MCAP file another program wrote (JSON messages) is named as not an arm4dof log, with its
    channel's encoding, and the user is not sent to recover a file that is whole."""
    from mcap.writer import Writer

    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema(name="x", encoding="jsonschema", data=b"{}")
        channel = writer.register_channel(topic="/a", message_encoding="json", schema_id=schema)
        writer.add_message(channel, log_time=0, data=b"{}", publish_time=0)
        writer.finish()
    err = _error(capsys, ["inspect", str(path)])
    assert "is an MCAP file but not an arm4dof log" in err and "/a (json)" in err and "recover" not in err


@pytest.mark.parametrize("topic, every", [("/joint_states", False), ("/motors", False), ("/controller", False),
                                         ("/controller", True)])
def test_a_sample_with_an_entry_missing_is_one_line_naming_it(tmp_path, capsys, topic, every):
    """A whole, valid log in which one message lacks a joint, a motor or a saturation flag (edited, or written by
    another tool): inspect and video name the topic and the time, instead of numpy's ragged-array traceback; so
    is one whose every /controller message has a flag fewer than it has motors (the metrics' traceback)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer
    from mcap_protobuf.decoder import DecoderFactory

    good, path = tmp_path / "good.mcap", tmp_path / "edited.mcap"
    run_reach("velocity", duration_s=0.02, mcap_path=good, record_options={"image_rate_hz": 0.0})
    with open(good, "rb") as f, open(path, "wb") as out:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary, writer = reader.get_summary(), Writer(out)
        writer.start()
        schemas = {k: writer.register_schema(s.name, s.encoding, s.data) for k, s in summary.schemas.items()}
        channels = {k: writer.register_channel(c.topic, c.message_encoding, schemas[c.schema_id])
                    for k, c in summary.channels.items()}
        for _, channel, message, decoded in reader.iter_decoded_messages():
            if channel.topic == topic and (every or message.log_time == 10_000_000):
                field = {"/joint_states": "joints", "/motors": "motors", "/controller": "saturated"}[topic]
                del getattr(decoded, field)[-1]
            writer.add_message(channels[channel.id], message.log_time, decoded.SerializeToString(), message.log_time)
        writer.finish()
    argvs = [["inspect", str(path)]] + ([["video", "--from", str(path), "--out", str(tmp_path / "v.mp4"),
                                          "--size", "32x24"]] if topic == "/joint_states" else [])
    for argv in argvs:
        err = _error(capsys, argv)
        assert topic in err and ("3 /controller saturation flags per sample for 4 /motors" if every
                                 else "t = 0.010000 s") in err


@pytest.mark.parametrize("value", ["abc", "nan", "0", "-0.001", "inf"])
def test_a_bad_timestep_in_the_metadata_is_one_line_naming_it(tmp_path, capsys, value):
    """The metrics integrate over the recorded timestep: one that is not a positive number (an edited
    metadata record, which no CRC covers) is named, not a ValueError traceback or NaN metrics."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    good, path = tmp_path / "good.mcap", tmp_path / "edited.mcap"
    run_reach("velocity", duration_s=0.02, mcap_path=good, record_options={"image_rate_hz": 0.0})
    with open(good, "rb") as f, open(path, "wb") as out:
        reader = make_reader(f)
        summary, writer = reader.get_summary(), Writer(out)
        writer.start()
        schemas = {k: writer.register_schema(s.name, s.encoding, s.data) for k, s in summary.schemas.items()}
        channels = {k: writer.register_channel(c.topic, c.message_encoding, schemas[c.schema_id])
                    for k, c in summary.channels.items()}
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, {**record.metadata, **({"timestep_s": value}
                                                                    if record.name == "arm4dof" else {})})
        for _, channel, message in reader.iter_messages():
            writer.add_message(channels[channel.id], message.log_time, message.data, message.log_time)
        writer.finish()
    assert f"timestep_s {value!r}" in _error(capsys, ["inspect", str(path)])

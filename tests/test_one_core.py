"""One simulation core: the same run through every path of the command line gives the same bits.

The paper's reach with the velocity criterion (T = 1 s) is run four ways: ``arm4dof run``
with an MCAP log, ``arm4dof inspect`` of that log, a one-run campaign that logs its run
from inside its batch, and ``arm4dof paper``. Each reports the metrics of the one metrics
sink, so they must agree exactly, and every log of the run must hold the same messages.
"""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow.parquet as pq
from mcap.reader import make_reader

from arm4dof.envs.core.metrics import METRIC_KEYS
from arm4dof.experiments.cli import main

SPEC = """
[campaign]
name = "one"
mcap = 1
[sweep]
controller = "velocity"
"""


def _json(capsys, argv: list[str]) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    """Every message of a log as (topic, log time, payload), in file order, read by the official reader."""
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        return [(c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages(log_time_order=False)]


def _row_value(row: dict, key: str, like: object) -> object:
    if isinstance(like, list):
        return [row[f"{key}_{i}"] for i in range(1, len(like) + 1)]
    return row[key]


def test_run_inspect_campaign_and_paper_agree_to_the_bit(tmp_path: Path, capsys) -> None:
    run = _json(capsys, ["run", "--controller", "velocity", "--mcap", str(tmp_path / "run.mcap"),
                         "--image-hz", "0", "--json"])
    logged = _json(capsys, ["inspect", str(tmp_path / "run.mcap"), "--json"])["metrics"]
    spec = tmp_path / "one.toml"
    spec.write_text(SPEC)
    _json(capsys, ["campaign", str(spec), "--out", str(tmp_path / "camp"), "--workers", "0", "--json"])
    row = pq.read_table(tmp_path / "camp" / "runs").to_pylist()[0]
    _json(capsys, ["paper", "--out", str(tmp_path / "paper"), "--no-video", "--image-hz", "0", "--json"])
    paper = json.loads((tmp_path / "paper" / "summary.json").read_text())["controllers"]["velocity"]
    assert not run["diverged"] and run["max_tip_error_m"] < 1e-3
    for key in METRIC_KEYS:
        assert paper[key] == run[key], key
        assert _row_value(row, key, run[key]) == run[key], key
        if key != "diverged":  # a log does not record divergence
            assert logged[key] == run[key], key
    # The provenance record has the same keys wherever it is written.
    assert set(paper["provenance"]) == set(run["provenance"])
    # One run, three logs (run --mcap, the campaign's batch, the paper): the same messages.
    messages = _messages(tmp_path / "run.mcap")
    assert len(messages) > 6 * 1000
    assert _messages(tmp_path / "camp" / row["mcap_file"]) == messages
    assert _messages(tmp_path / "paper" / "velocity.mcap") == messages

"""The records a campaign's directory keeps besides its rows: the provenance in each part's metadata and
``spec.toml``. A damaged provenance is one line naming the part; ``spec.toml`` is the spec of the rows."""

from __future__ import annotations


import pyarrow.parquet as pq
import pytest

from arm4dof.errors import CampaignError
from arm4dof.experiments.campaign.dataset import RunDataset
from arm4dof.experiments.cli import main

from campaign_helpers import TINY


def _campaign(tmp_path, text: str = TINY, name: str = "tiny.toml") -> list[str]:
    spec = tmp_path / name
    spec.write_text(text)
    return ["campaign", str(spec), "--out", str(tmp_path / "out"), "--resume", "--workers", "0", "--threads", "1"]


@pytest.mark.parametrize("record", [b"{not json", b"[1, 2]", b"\xff\xfe", b'{"model_sha256": 5}'])
def test_a_damaged_provenance_is_named_with_its_part_not_a_traceback(tmp_path, capsys, record) -> None:
    argv = _campaign(tmp_path, TINY.replace('name = "tiny"', 'name = "tiny"\nchunk_runs = 8'))
    assert main(argv) == 0
    data = RunDataset(tmp_path / "out" / "runs")
    first, last = data.parts()
    table = pq.read_table(first)
    pq.write_table(table.replace_schema_metadata({**table.schema.metadata, b"arm4dof": record}), first)
    last.unlink()  # so that --resume has runs to do and compares the models
    capsys.readouterr()
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert f"dataset part {first}" in err and "provenance" in err, err
    with pytest.raises(CampaignError, match="provenance"):
        RunDataset(tmp_path / "out" / "runs").provenance()


def test_spec_toml_is_the_spec_of_the_rows_after_a_campaign_that_wrote_none(tmp_path, capsys) -> None:
    """A campaign stopped before its first part leaves its spec.toml; the next spec there writes its own."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "spec.toml").write_text("# another spec, whose campaign ended before any run was written\n")
    argv = _campaign(tmp_path)
    assert main(argv) == 0
    assert (out / "spec.toml").read_text() == TINY
    digest = RunDataset(out / "runs").provenance()["spec_sha256"]
    (out / "spec.toml").write_text("# edited after the campaign\n")
    assert main(argv) == 0  # resumed, every run done: the spec of the rows stays
    assert (out / "spec.toml").read_text() == "# edited after the campaign\n"
    assert RunDataset(out / "runs").provenance()["spec_sha256"] == digest
    capsys.readouterr()


def test_a_spec_read_from_a_pipe_is_saved_and_hashed_as_read(tmp_path) -> None:
    """The spec is read once: from /dev/stdin (a pipe, readable once) spec.toml and the provenance's spec_sha256
    are of the text the runs came from, not of the empty second read."""
    import hashlib
    import os
    import subprocess
    import sys

    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    done = subprocess.run([sys.executable, "-m", "arm4dof.experiments", "campaign", "/dev/stdin", "--out", str(out),
                           "--workers", "0"], input=TINY, text=True, capture_output=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    assert (out / "spec.toml").read_text() == TINY
    assert RunDataset(out / "runs").provenance()["spec_sha256"] == hashlib.sha256(TINY.encode()).hexdigest()

"""``--backend ray`` with a cluster that does not answer: a clear error within ``--ray-timeout``."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from arm4dof.experiments.campaign.ray_connect import RAY_TIMEOUT_S, host_port
from arm4dof.experiments.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "experiments", "campaign"]

TINY = """
[campaign]
name = "tiny"
[sweep]
controller = "velocity"
duration_s = 0.02
seed = [0, 1]
"""


def closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("server, message", [(False, "cannot reach the Ray cluster"),
                                             (True, "accepted a connection but did not answer")])
def test_an_unreachable_ray_cluster_fails_within_the_timeout(tmp_path, server, message) -> None:
    pytest.importorskip("ray")
    listener = socket.create_server(("0.0.0.0", 0)) if server else None  # accepts, never answers
    port = listener.getsockname()[1] if server else closed_port()
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    began = time.monotonic()
    try:
        # Ray 2.61 and later refuse at once, on the client, to connect without an auth token unless told the
        # cluster has none: told so, it waits on the silent server as older versions do.
        done = subprocess.run([*CLI, str(spec), "--out", str(tmp_path / "out"), "--backend", "ray",
                               "--ray-address", f"127.0.0.1:{port}", "--ray-timeout", "3"],
                              cwd=ROOT, capture_output=True, text=True, timeout=120,
                              env={**os.environ, "RAY_AUTH_MODE": "disabled"})
    finally:
        if listener is not None:
            listener.close()
    assert time.monotonic() - began < 20
    assert done.returncode == 1 and message in done.stderr and f"127.0.0.1:{port}" in done.stderr, done.stderr
    assert "Traceback" not in done.stderr


def test_ray_timeout_option_defaults_under_30_s_and_is_checked(capsys) -> None:
    args = build_parser().parse_args(["campaign", "x.toml"])
    assert args.ray_timeout == RAY_TIMEOUT_S and 0 < RAY_TIMEOUT_S < 30
    assert main(["campaign", "x.toml", "--ray-timeout", "0"]) == 2
    assert "--ray-timeout" in capsys.readouterr().err


def test_host_port_reads_the_address_forms_ray_takes() -> None:
    assert host_port("10.0.0.5:6379") == ("10.0.0.5", 6379)
    assert host_port("ray://head.example:10001") == ("head.example", 10001)
    assert host_port("[::1]:6379") == ("::1", 6379)
    assert host_port("auto") is None and host_port("local") is None and host_port("host:") is None


#: Chunks of 4 runs of 1 s: a few seconds of Ray tasks, so that a signal lands among them.
SLOW = """
[campaign]
name = "slow"
chunk_runs = 4
[sweep]
controller = "velocity"
duration_s = 1.0
seed = { count = 24 }
"""


def test_sigterm_stops_a_ray_campaign_as_it_stops_a_local_one(tmp_path) -> None:
    """SIGTERM once a part is written: one line naming SIGTERM, status 143, no stack dump, the parts kept (Ray's
    handlers, set by ray.init, exited with 1, and ray.wait turned the signal into a bare KeyboardInterrupt)."""
    pytest.importorskip("ray")
    from arm4dof.experiments.campaign.dataset import RunDataset

    from campaign_helpers import group_reaped

    spec, out = tmp_path / "slow.toml", tmp_path / "out"
    spec.write_text(SLOW)
    proc = subprocess.Popen([*CLI, str(spec), "--out", str(out), "--backend", "ray", "--workers", "2"], cwd=ROOT,
                            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    with group_reaped(proc):
        deadline = time.monotonic() + 120
        while not RunDataset(out / "runs").parts() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, proc.stderr.read()
        proc.terminate()
        _, err = proc.communicate(timeout=60)
    if "You have likely discovered a bug in Ray" in err:  # Ray's core aborted the process: nothing of ours to judge
        pytest.xfail("Ray's core failed an internal check at the interrupt: " + err.split("Check failed:")[-1][:200])
    last = err.rstrip().splitlines()[-1]
    assert proc.returncode == 143, err
    assert last.startswith("arm4dof campaign: interrupted by SIGTERM; campaign slow: "), err
    assert last.endswith("; --resume continues") and "SIGTERM received" not in err, err
    assert RunDataset(out / "runs").done_ids()

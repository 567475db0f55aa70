"""Outputs that never wipe inputs (issue 12, item 5, and item 6's bounds for ``run`` and ``video``).

Truth: ``os.path.samefile`` and ``os.stat`` for file identity, the bytes of the inputs before and
after, a real child process killed with SIGKILL, and the wall clock of a refused run.
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from arm4dof.envs.logs.outputs import AtomicOutput, check_outputs, file_identity, write_atomic
from arm4dof.errors import UsageError
from arm4dof.experiments import cmd_run
from arm4dof.experiments.cli import main
from arm4dof.experiments.reach import TRACE_BYTES_PER_SAMPLE, run_reach

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("outputs") / "run.mcap"
    run_reach("velocity", duration_s=0.05, mcap_path=path, record_options={"image_rate_hz": 0.0})
    return path


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_file_identity_agrees_with_samefile(tmp_path):
    a = tmp_path / "a.bin"
    a.write_bytes(b"x")
    (tmp_path / "hard").hardlink_to(a)
    (tmp_path / "soft").symlink_to(a)
    (tmp_path / "sub").mkdir()
    for other in (tmp_path / "hard", tmp_path / "soft", tmp_path / "sub" / ".." / "a.bin"):
        assert os.path.samefile(a, other) and file_identity(a) == file_identity(other)
    b = tmp_path / "b.bin"
    b.write_bytes(b"x")
    assert not os.path.samefile(a, b) and file_identity(a) != file_identity(b)
    # not yet existing: the same resolved path is the same file to be
    assert file_identity(tmp_path / "new") == file_identity(tmp_path / "sub" / ".." / "new")
    with pytest.raises(UsageError, match="--video .* is the same file as --mcap"):
        check_outputs({"--mcap": tmp_path / "new", "--video": tmp_path / "sub" / ".." / "new"})
    with pytest.raises(UsageError, match="--out .*soft is the same file as --from"):
        check_outputs({"--out": tmp_path / "soft"}, {"--from": [b, a]})
    check_outputs({"--out": tmp_path / "c"}, {"--from": [a, a, b]})  # reading one file twice is fine


@pytest.mark.parametrize("how", ["same", "hard", "soft"])
def test_video_out_never_overwrites_its_source(tmp_path, capsys, run_log, how):
    src = tmp_path / "r.mcap"
    src.write_bytes(run_log.read_bytes())
    out = {"same": src, "hard": tmp_path / "h.mp4", "soft": tmp_path / "s.mp4"}[how]
    if how == "hard":
        out.hardlink_to(src)
    elif how == "soft":
        out.symlink_to(src)
    before = _digest(src)
    assert main(["video", "--from", str(src), "--out", str(out)]) == 2
    assert "same file" in capsys.readouterr().err
    assert _digest(src) == before and os.stat(src).st_size == len(run_log.read_bytes())


def _no_simulation(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("simulated although the arguments were bad")
    monkeypatch.setattr(cmd_run, "run_reach", refuse)


@pytest.mark.parametrize("extra, message", [
    (["--mcap", "F", "--video", "F"], "same file"),
    (["--mcap", "F", "--video", "./sub/../F"], "same file"),
    (["--video", "v.mp4", "--camera", "nope"], "unknown camera 'nope'"),
    (["--video", "v.mp4", "--video-fps", "1e12"], "frame rate"),
    (["--video", "v.mp4", "--video-fps", "1e-6"], "frame rate"),  # ffmpeg's rate would round to 0 or 1/10^6
    (["--video", "v.mp4", "--video-fps", "1000", "--duration-s", "1001"], "more than 1000000 frames"),
    (["--video", "v.mp4", "--video-size", "641x480"], "even width"),
    (["--video", "clip"], "must end in one of .mp4"),
    (["--video", "sub"], "is a directory"),
])
def test_run_refuses_bad_outputs_before_simulating(tmp_path, capsys, monkeypatch, extra, message):
    _no_simulation(monkeypatch)
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--controller", "velocity", *extra]) == 2
    assert message in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sub"]  # nothing created, not even 0 bytes


def test_run_refuses_a_duration_beyond_memory_with_the_estimate(capsys, monkeypatch):
    from arm4dof.envs.core import memory

    monkeypatch.setattr(memory, "available_memory_bytes", lambda: 2**30)
    start = time.perf_counter()
    assert main(["run", "--controller", "velocity", "--duration-s", "1000"]) == 2
    err = capsys.readouterr().err
    assert time.perf_counter() - start < 5.0  # refused, not simulated
    assert "1000001 samples" in err and f"{1000001 * TRACE_BYTES_PER_SAMPLE / 2**30:.3g} GiB" in err


def test_the_memory_estimate_covers_a_real_run():
    """The per-sample estimate bounds what a run really takes at its peak (tracemalloc)."""
    import tracemalloc

    run_reach("velocity", duration_s=0.01)  # compile and warm up first
    tracemalloc.start()
    try:
        run_reach("velocity", duration_s=2.0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak / 2001 <= TRACE_BYTES_PER_SAMPLE


def test_a_failed_video_leaves_no_file(tmp_path, monkeypatch, run_log):
    """A failure while encoding keeps the previous file and leaves no temporary file behind."""
    from arm4dof.envs.render import video

    out = tmp_path / "v.mp4"
    out.write_bytes(b"previous video")

    original = video.render_frames

    def broken(*args, **kwargs):
        for k, frame in enumerate(original(*args, **kwargs)):
            if k == 2:
                raise RuntimeError("renderer failed")
            yield frame

    monkeypatch.setattr(video, "render_frames", broken)
    with pytest.raises(RuntimeError, match="renderer failed"):
        video.write_video(run_log, out, width=64, height=48, fps=200)
    assert out.read_bytes() == b"previous video" and [p.name for p in tmp_path.iterdir()] == ["v.mp4"]


def test_atomic_output_survives_sigkill(tmp_path):
    """A child killed with SIGKILL halfway through writing leaves the old file as it was."""
    target = tmp_path / "summary.json"
    target.write_text("old\n")
    child = textwrap.dedent(f"""
        import os, signal
        from arm4dof.envs.logs.outputs import AtomicOutput
        with AtomicOutput({str(target)!r}) as tmp:
            tmp.write_text("half of the new")
            os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", child], capture_output=True, timeout=60,
                          env={**os.environ, "PYTHONPATH": os.environ.get("PYTHONPATH", "")})
    assert proc.returncode == -signal.SIGKILL
    assert target.read_text() == "old\n"


def test_atomic_output_commits_and_discards(tmp_path):
    target = tmp_path / "a.txt"
    write_atomic(target, "one")
    assert target.read_text() == "one"
    with pytest.raises(KeyboardInterrupt):
        with AtomicOutput(target) as tmp:
            tmp.write_text("two")
            raise KeyboardInterrupt
    assert target.read_text() == "one" and [p.name for p in tmp_path.iterdir()] == ["a.txt"]
    link = tmp_path / "link.txt"
    link.symlink_to(target)
    write_atomic(link, "three")  # through a symlink: the link stays, its target is replaced
    assert link.is_symlink() and target.read_text() == "three"


def test_a_recording_starts_with_the_mcap_magic_on_disk(tmp_path, arm):
    from arm4dof.envs.logs.recorder import Recorder

    path = tmp_path / "r.mcap"
    rec = Recorder(path, arm, flush_in_background=False, handle_signals=False)
    try:
        assert os.stat(path).st_size > 8 and path.read_bytes()[:8] == b"\x89MCAP0\r\n"
    finally:
        rec.close()


def test_a_log_another_recorder_is_writing_is_refused_and_left_whole(tmp_path, arm):
    """Two runs on one --mcap path: the second is refused before it truncates the first's log, which
    then closes as a log the official reader reads whole; once closed, the path can be written again."""
    from mcap.reader import make_reader

    from arm4dof.envs.logs.recorder import Recorder

    path = tmp_path / "r.mcap"
    first = Recorder(path, arm, flush_in_background=False, handle_signals=False)
    try:
        written = path.read_bytes()
        with pytest.raises(UsageError, match="being written by another"):
            Recorder(path, arm, flush_in_background=False, handle_signals=False)
        assert path.read_bytes() == written
    finally:
        first.close()
    with open(path, "rb") as f:
        assert make_reader(f, validate_crcs=True).get_summary().statistics.channel_count == len(first._channels)
    Recorder(path, arm, flush_in_background=False, handle_signals=False).close()


def test_a_filesystem_without_locks_is_written_unlocked(tmp_path, arm, monkeypatch):
    """flock fails with ENOLCK on some network filesystems: the log is written as before the lock existed."""
    import errno
    import fcntl

    from arm4dof.envs.logs.recorder import Recorder

    def no_locks(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")
    monkeypatch.setattr(fcntl, "flock", no_locks)
    Recorder(tmp_path / "r.mcap", arm, flush_in_background=False, handle_signals=False).close()
    assert (tmp_path / "r.mcap").read_bytes()[:8] == b"\x89MCAP0\r\n"


def test_a_log_path_that_is_a_fifo_is_refused_at_once(tmp_path, arm):
    """Opening a FIFO for writing waits for a reader forever (``run --mcap FIFO`` hung), and the writer could
    not seek in it anyway: it is refused, in a child so that a hang fails the test instead of stopping it."""
    fifo = tmp_path / "r.mcap"
    os.mkfifo(fifo)
    child = textwrap.dedent(f"""
        from arm4dof.assets import load_model
        from arm4dof.envs.logs.recorder import Recorder
        from arm4dof.errors import UsageError
        try:
            Recorder({str(fifo)!r}, load_model(), flush_in_background=False, handle_signals=False)
        except UsageError as exc:
            print(exc)
    """)
    proc = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "not a regular file" in proc.stdout, proc.stderr


def test_a_grid_too_wide_to_encode_is_refused_before_rendering(tmp_path, capsys, run_log):
    out = tmp_path / "g.mp4"
    argv = ["video", "--grid", "--from", str(run_log), "--from", str(run_log), "--columns", "100", "--out", str(out)]
    assert main(argv) == 2
    assert "larger than 8192 px" in capsys.readouterr().err and not out.exists()


def test_a_full_disk_is_reported_naming_the_output(tmp_path):
    """A write error that names no file (ENOSPC) comes out of AtomicOutput naming the output; nothing is left."""
    import errno

    target = tmp_path / "fig.png"
    with pytest.raises(OSError) as info:
        with AtomicOutput(target):
            raise OSError(errno.ENOSPC, "No space left on device")
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(target)
    assert str(target) in str(info.value)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(PermissionError):  # an error that already names its file is kept as it is
        with AtomicOutput(target):
            raise PermissionError(errno.EACCES, "Permission denied", "/elsewhere")


@pytest.mark.parametrize("link", ["loop", "dangling", "under dangling"])
def test_an_out_through_a_symlink_that_leads_nowhere_is_one_usage_line(tmp_path, capsys, link) -> None:
    """A symlink loop (Path.resolve raises RuntimeError) or a dangling link (mkdir: 'File exists') as --out, or
    above it: exit 2 naming the link, nothing created."""
    from campaign_helpers import TINY

    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    if link == "loop":
        (tmp_path / "a").symlink_to(tmp_path / "b")
        (tmp_path / "b").symlink_to(tmp_path / "a")
        out = tmp_path / "a"
    else:
        (tmp_path / "a").symlink_to(tmp_path / "nowhere" / "dir")
        out = tmp_path / "a" / ("sub" if link == "under dangling" else "")
    before = sorted(os.listdir(tmp_path))
    assert main(["campaign", str(spec), "--out", str(out), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "--out" in err and "symlink" in err, err
    assert sorted(os.listdir(tmp_path)) == before


def test_an_output_that_is_a_fifo_or_device_is_refused_not_replaced(tmp_path, capsys, run_log):
    """Renaming a finished file onto a FIFO or a device node replaces the node (as root, ``recover --out
    /dev/null`` made /dev/null a regular file): such an output is refused, and left as it was."""
    import stat

    fifo = tmp_path / "out.fifo"
    os.mkfifo(fifo)
    assert main(["recover", str(run_log), "--out", str(fifo)]) == 2
    assert "not a regular file" in capsys.readouterr().err
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and sorted(p.name for p in tmp_path.iterdir()) == ["out.fifo"]
    with pytest.raises(UsageError, match="not a regular file"):
        AtomicOutput(fifo)


@pytest.mark.parametrize("argv", [
    ["run", "--controller", "velocity", "--mcap", "{loop}"],
    ["run", "--controller", "velocity", "--video", "{loop}/v.mp4"],
    ["run", "--controller", "velocity", "--model", "{loop}"],
    ["paper", "--no-video", "--out", "{loop}"],
    ["arm7", "--controllers", "velocity", "--out", "{loop}/sub"],
    ["optimal", "--out", "{loop}"],
    ["train", "--steps", "16", "--n-envs", "1", "--eval-episodes", "1", "--out", "{loop}"],
])
def test_a_symlink_loop_is_refused_in_one_line_before_anything_runs(tmp_path, capsys, monkeypatch, argv):
    """A path through a symlink loop (a -> b -> a) is an error line naming the option, not a traceback."""
    _no_simulation(monkeypatch)
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    assert main([arg.format(loop=tmp_path / "a") for arg in argv]) in (1, 2)
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "symbolic links" in err or "symlink loop" in err, err


def test_optimal_refuses_an_out_that_is_a_file_as_paper_does(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for out in (blocker, blocker / "sub"):
        assert main(["optimal", "--out", str(out)]) == 2
        assert "is a file, not a directory: give a directory" in capsys.readouterr().err


@pytest.mark.parametrize("command", [["paper", "--no-video"], ["optimal"], ["arm7", "--controllers", "velocity"],
                                     ["train", "--steps", "16", "--n-envs", "1", "--eval-episodes", "1"]])
def test_an_out_that_is_a_dangling_symlink_is_named_as_one(tmp_path, capsys, command):
    (tmp_path / "out").symlink_to(tmp_path / "gone")
    assert main([*command, "--out", str(tmp_path / "out")]) == 2
    assert f"is a symlink to {tmp_path / 'gone'}, which does not exist" in capsys.readouterr().err


def test_a_second_recorder_on_a_log_being_written_is_refused_and_leaves_it_intact(tmp_path, arm):
    """Two runs streaming to one --mcap interleaved their bytes in one file; the second is refused, untouched."""
    from arm4dof.envs.logs.recorder import Recorder

    path = tmp_path / "r.mcap"
    first = Recorder(path, arm, flush_in_background=False, handle_signals=False)
    try:
        size = os.stat(path).st_size
        with pytest.raises(UsageError, match=f"MCAP file {path} is being written by another recorder"):
            Recorder(path, arm, flush_in_background=False, handle_signals=False)
        assert os.stat(path).st_size == size and path.read_bytes()[:8] == b"\x89MCAP0\r\n"
    finally:
        first.close()
    Recorder(path, arm, flush_in_background=False, handle_signals=False).close()  # free again once closed

"""The conventions of the ``arm4dof`` command line: exit status, ``--json``, ``--version``, help text.

Commands run in-process through :func:`arm4dof.experiments.cli.main` (stdout and stderr
captured); only the signal tests start a subprocess, since a signal needs a process of its own.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import pytest

import arm4dof
from arm4dof.envs.logs.recorder_safety import RecordingInterrupted
from arm4dof.errors import Arm4dofError, Interrupted
from arm4dof.experiments import cmd_model, report
from arm4dof.experiments.cli import COMMANDS, build_parser, chosen_command, main
from conftest import wrapped_keyboard_interrupt

TINY_SPEC = """
[campaign]
name = "tiny"
[sweep]
controller = "velocity"
duration_s = 0.05
seed = [0, 1]
"""


def _json(capsys, argv: list[str]) -> tuple[dict, str]:
    """Run ``argv`` with --json; return the one JSON object on stdout and the text on stderr."""
    assert main(argv + ["--json"]) == 0
    out, err = capsys.readouterr()
    assert out.endswith("\n") and out.count("\n") == 1, out  # one line, one object
    return json.loads(out), err


def _fails(capsys, argv: list[str], status: int) -> str:
    """Run ``argv``; check the exit status and that stderr is one line without a traceback."""
    assert main(argv) == status
    out, err = capsys.readouterr()
    assert out == "" and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err


@pytest.fixture(scope="module")
def run_log(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "run.mcap"
    assert main(["run", "--controller", "velocity", "--duration-s", "0.05", "--mcap", str(path),
                 "--image-hz", "0"]) == 0
    return path


# -- --version and help -------------------------------------------------------------------------

def test_version(capsys) -> None:
    assert main(["--version"]) == 0
    out = capsys.readouterr().out
    assert arm4dof.__version__ in out and mujoco.__version__ in out and "MuJoCo" in out


def test_help_exits_0(capsys) -> None:
    assert main(["--help"]) == 0 and "COMMAND" in capsys.readouterr().out


MARKUP = ("``", ":mod:", ":class:", ":func:", ":data:", ":meth:")


def _parsers(parser: argparse.ArgumentParser, prog: str = "arm4dof"):
    """``(prog, parser)`` for the parser and, recursively, every subparser."""
    yield prog, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, f"{prog} {name}")


def _texts(parser: argparse.ArgumentParser):
    """``(what, text)`` for every description, epilog and help string the parser prints."""
    yield "description", parser.description
    yield "epilog", parser.epilog
    for group in parser._action_groups:
        yield f"group {group.title!r}", group.description
    for action in parser._actions:
        yield f"{action.dest!r}", action.help
        for choice in getattr(action, "_choices_actions", []):  # a subcommand's one-line help
            yield f"subcommand {choice.dest!r}", choice.help


def test_help_has_no_rest_markup_and_every_positional_has_help() -> None:
    problems = []
    for prog, parser in _parsers(build_parser()):
        problems += [f"{prog}: {what} has reST markup: {text!r}" for what, text in _texts(parser)
                     if text and any(mark in text for mark in MARKUP)]
        problems += [f"{prog}: positional {a.dest!r} has no help" for a in parser._actions
                     if not a.option_strings and not a.help]
    assert len(list(_parsers(build_parser()))) == 11  # arm4dof and its ten commands
    assert not problems, "\n".join(problems)


def _subparser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    return dict(_parsers(parser))[f"arm4dof {name}"]


def test_the_one_command_parser_parses_and_helps_as_the_full_one() -> None:
    """What :func:`main` builds for ``arm4dof CMD ...`` (that command alone) prints the same help and
    usage as the full parser, at the top level and for the command."""
    full = build_parser()
    assert [chosen_command(a) for a in (["campaign", "x"], ["--help"], [], ["nosuch"], ["-h", "run"])] == \
        ["campaign", None, None, None, None]
    for name in COMMANDS:
        one = build_parser(name)
        assert [prog for prog, _ in _parsers(one)] == ["arm4dof", f"arm4dof {name}"]
        assert one.format_usage() == full.format_usage()
        assert _subparser(one, name).format_help() == _subparser(full, name).format_help()


def test_a_command_imports_its_own_module_only() -> None:
    code = ("import sys; from arm4dof.experiments.cli import main; assert main(['campaign', '--help']) == 0; "
            "print(sorted(m for m in sys.modules if m.startswith('arm4dof.experiments.cmd_')), "
            "'gymnasium' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "['arm4dof.experiments.cmd_campaign'] False"


def test_the_script_exits_with_mains_status_and_its_output_whole() -> None:
    """``python -m arm4dof.experiments`` (:func:`~arm4dof.experiments.cli.script_main`, which freezes the
    collector before exit): the status is main's, and stdout's one JSON object arrives complete."""
    cli = [sys.executable, "-m", "arm4dof.experiments"]
    done = subprocess.run(cli + ["model", "--json"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and json.loads(done.stdout)["joints"] == ["q1", "q2", "q3", "q4"], done.stderr
    done = subprocess.run(cli + ["nosuch"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "invalid choice: 'nosuch'" in done.stderr


# -- exit status --------------------------------------------------------------------------------

def test_missing_files_exit_1(capsys, tmp_path) -> None:
    """Every input file that is missing or a directory: exit 1 (a runtime failure, as the README says),
    one line naming the file and the reason in words."""
    assert "no such file" in _fails(capsys, ["inspect", str(tmp_path / "missing.mcap")], 1)
    assert "absent.xml" in _fails(capsys, ["model", "--model", str(tmp_path / "absent.xml")], 1)
    missing = str(tmp_path / "missing.toml")
    run = ["run", "--controller", "velocity"]
    for argv, says in [(["campaign", missing], f"spec {missing} cannot be read: No such file or directory"),
                       (["campaign", str(tmp_path)], f"spec {tmp_path} cannot be read: Is a directory"),
                       (run + ["--task", missing], f"task file {missing} cannot be read: No such file"),
                       (run + ["--task", str(tmp_path)], f"task file {tmp_path} cannot be read: Is a directory"),
                       (run + ["--attach-motors", missing], f"motor datasheet {missing} cannot be read: No such"),
                       (run + ["--model", str(tmp_path / "absent.xml")], "model file not found"),
                       (run + ["--model", str(tmp_path)], f"model file {tmp_path} is a directory: give an MJCF")]:
        err = _fails(capsys, argv, 1)
        assert says in err and "Errno" not in err, err


def test_unknown_keys_are_worded_alike_in_task_files_datasheets_and_specs(capsys, tmp_path) -> None:
    """One wording: the whole dotted key quoted, after the file where messages name it, then what is allowed."""
    files = {"t.toml": "[reach]\nfoo = 1\n", "m.toml": "[default]\nfoo = 1\n",
             "s.toml": "[sweep]\ncontroller = 'velocity'\nfoo = 1\n", "top.toml": "foo = 1\n"}
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    run = ["run", "--controller", "velocity"]
    for argv, says in [(run + ["--task", str(tmp_path / "t.toml")], f"{tmp_path / 't.toml'}: unknown key 'reach.foo'; "
                        "allowed: start_m, end_m"),
                       (run + ["--task", str(tmp_path / "top.toml")], f"{tmp_path / 'top.toml'}: unknown key 'foo'; "
                        "allowed: reach"),
                       (run + ["--attach-motors", str(tmp_path / "m.toml")], f"{tmp_path / 'm.toml'}: unknown key "
                        "'default.foo'; allowed: resistance_ohm"),
                       (["campaign", str(tmp_path / "s.toml")], "error: unknown key 'sweep.foo'; allowed: controller"),
                       (["campaign", str(tmp_path / "top.toml")], "error: unknown key 'foo'; allowed: campaign")]:
        assert says in _fails(capsys, argv, 2)


@pytest.mark.parametrize("command", ["campaign", "paper"])
def test_an_out_that_cannot_be_a_directory_is_named_in_words(capsys, tmp_path, command) -> None:
    spec = tmp_path / "tiny.toml"
    spec.write_text('[sweep]\ncontroller = "velocity"\nduration_s = 0.02\n')
    afile = tmp_path / "afile"
    afile.write_text("keep me")
    argv = ["campaign", str(spec), "--workers", "0"] if command == "campaign" else ["paper", "--no-video"]
    for out, status, says in [(afile, 2, f"--out {afile} is a file, not a directory: give a directory"),
                              (afile / "sub", 2, f"inside {afile}, which is a file, not a directory"),
                              (Path("/proc/x"), 1, "cannot write --out directory /proc/x: No such file or directory")]:
        err = _fails(capsys, argv + ["--out", str(out)], status)
        assert says in err and "Errno" not in err, err
    assert afile.read_text() == "keep me"


@pytest.mark.parametrize("argv, option", [
    (["run", "--controller", "velocity", "--duration-s", "-1"], "--duration-s"),
    (["run", "--controller", "nope"], "--controller"),
    (["run", "--controller", "velocity", "--no-such-flag"], "--no-such-flag"),
    (["campaign", "x.toml", "--workers", "-1"], "--workers"),
    (["video", "--from", "a.mcap", "--out", "v.mp4", "--columns", "0"], "--columns"),
    (["run", "--controller", "velocity", "--video-size", "640x"], "--video-size"),
    (["paper", "--out", ""], "--out"),
    (["arm7", "--out", ""], "--out"),
    (["optimal", "--out", " "], "--out"),
    (["campaign", "x.toml", "--out", ""], "--out"),
    (["video", "--from", "a.mcap", "--out", ""], "--out"),
], ids=["negative-duration", "unknown-controller", "unknown-flag", "negative-workers", "zero-columns",
        "bad-size", "empty-paper-out", "empty-arm7-out", "blank-optimal-out", "empty-campaign-out",
        "empty-video-out"])
def test_bad_flags_exit_2(capsys, argv, option) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert option in err and len(err.strip().splitlines()[-1]) > 0
    assert "empty" in err or not any(a.isspace() or not a for a in argv)  # not taken for "."


def test_malformed_campaign_spec_exits_2(capsys, tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[sweep\n")
    assert "not valid TOML" in _fails(capsys, ["campaign", str(bad), "--out", str(tmp_path / "o")], 2)
    bad.write_text("[sweep]\ncontroller = 'velocity'\nduration_s = -1\n")
    assert "duration_s" in _fails(capsys, ["campaign", str(bad), "--out", str(tmp_path / "o")], 2)
    assert not (tmp_path / "o").exists()


def test_usage_errors_raised_by_commands_exit_2(capsys, run_log) -> None:
    assert "--grid" in _fails(capsys, ["video", "--from", str(run_log), "--from", str(run_log),
                                       "--out", str(run_log.with_suffix(".mp4"))], 2)
    assert "overwrite" in _fails(capsys, ["recover", str(run_log), "--out", str(run_log)], 2)


@pytest.mark.parametrize("status", [1, 2, 7])
def test_any_arm4dof_error_maps_to_its_exit_status(capsys, monkeypatch, status) -> None:
    class NewError(Arm4dofError):  # a class main() cannot have listed
        exit_status = status

    def fail(args):
        raise NewError("line one\n  line two")

    monkeypatch.setattr(cmd_model, "run", fail)
    assert _fails(capsys, ["model"], status) == "arm4dof model: error: line one line two\n"


def test_os_error_exits_1(capsys, tmp_path) -> None:
    err = _fails(capsys, ["run", "--controller", "velocity", "--duration-s", "0.01",
                          "--video", str(tmp_path / "no" / "dir" / "x.mp4")], 1)
    assert "cannot write" in err


def _interrupt_with(exc: BaseException):
    def run(args):
        raise exc
    return run


@pytest.mark.parametrize("exc, status, name", [
    (KeyboardInterrupt(), 130, "SIGINT"), (Interrupted(signal.SIGTERM), 143, "SIGTERM"),
    (RecordingInterrupted(signal.SIGTERM), 143, "SIGTERM"), (wrapped_keyboard_interrupt(), 130, "SIGINT"),
], ids=["sigint", "sigterm", "recording", "inside-a-kernel"])
def test_interrupts_exit_128_plus_the_signal(capsys, monkeypatch, exc, status, name) -> None:
    monkeypatch.setattr(cmd_model, "run", _interrupt_with(exc))
    assert _fails(capsys, ["model"], status) == f"arm4dof model: interrupted by {name}\n"


def _sigterm_caught(pid: int) -> bool:
    """True once the process has a handler for SIGTERM (main() installs it; the default kills)."""
    status = Path(f"/proc/{pid}/status").read_text()
    caught = int(next(line.split()[1] for line in status.splitlines() if line.startswith("SigCgt:")), 16)
    return bool(caught >> (signal.SIGTERM - 1) & 1)


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads /proc/PID/status")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_a_run_with_128_plus_n(tmp_path, sig) -> None:
    log = tmp_path / "run.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "arm4dof.experiments", "run", "--controller", "velocity",
                             "--duration-s", "30", "--mcap", str(log), "--image-hz", "0"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        while proc.poll() is None and not (_sigterm_caught(proc.pid) and log.exists() and log.stat().st_size > 20_000) \
                and time.monotonic() < deadline:
            time.sleep(0.02)  # until the simulation runs: its log has its first flushed chunk
        assert proc.poll() is None, proc.communicate()
        os.kill(proc.pid, sig)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert err.strip() == f"arm4dof run: interrupted by {signal.Signals(sig).name}; {log} was closed properly"
    assert out == ""


# -- --json -------------------------------------------------------------------------------------

def test_run_json(capsys) -> None:
    summary, err = _json(capsys, ["run", "--controller", "velocity", "--duration-s", "0.05"])
    assert summary["controller"] == "velocity" and summary["duration_s"] == 0.05
    assert "max tip error [mm]" in err  # the table goes to stderr


def test_model_json(capsys) -> None:
    facts, err = _json(capsys, ["model"])
    assert len(facts["S_model_kg_m2"]) == 4 and err == ""


def test_inspect_and_recover_json(capsys, run_log, tmp_path) -> None:
    info, _ = _json(capsys, ["inspect", str(run_log)])
    assert info["counts"]["/joint_states"] > 0
    res, err = _json(capsys, ["recover", str(run_log), "--out", str(tmp_path / "r.mcap")])
    assert res["out"] == str(tmp_path / "r.mcap") and res["messages"] == info["messages"]
    assert set(res) == {"out", "messages", "first_time_s", "last_time_s", "stopped_by", "counts", "lost_messages",
                        "damage", "repairs"} and "recovered" in err
    assert res["lost_messages"] == 0 and res["damage"] == res["repairs"] == [] and res["stopped_by"] == "the footer"


def test_campaign_json(capsys, tmp_path) -> None:
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY_SPEC)
    res, err = _json(capsys, ["campaign", str(spec), "--out", str(tmp_path / "out"), "--workers", "0"])
    assert res["out_dir"] == str(tmp_path / "out") and res["total"] == 2 and res["new"] == 2
    assert all(isinstance(p, str) and Path(p).exists() for p in res["report_files"])
    assert "2 runs" in err


def test_paper_json(capsys, tmp_path) -> None:
    res, err = _json(capsys, ["paper", "--no-video", "--horizon-s", "0.05", "--out", str(tmp_path)])
    assert res["out_dir"] == str(tmp_path) and "velocity" in res["controllers"]
    assert {"summary.json", "joints.csv", "velocity.mcap"} <= set(res["files"]) and "paper.mp4" not in res["files"]
    assert "max tip error" in err


def test_stray_prints_go_to_stderr_under_json(capsys, monkeypatch) -> None:
    def noisy(args):
        print("a library line that is not JSON")
        report.print_json({"ok": True}, args.json_out)
        return 0

    monkeypatch.setattr(cmd_model, "run", noisy)
    assert _json(capsys, ["model"]) == ({"ok": True}, "a library line that is not JSON\n")

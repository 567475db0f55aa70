"""The 7-DOF study (``arm4dof arm7``, experiments/arm7_study.py) on the Panda: a short run of the command,
its margins against the trace and the published ranges, and the two reaches on which a criterion leaves
a joint range without the limit barrier and stays inside with it."""

from __future__ import annotations

import json

import numpy as np
from pathlib import Path

import pytest

from arm4dof.experiments import arm7_report, cli
from arm4dof.experiments.arm7_study import VARIANTS, panda_robot, run_one

# Franka's published ranges [rad], typed in again (tests/test_panda_model.py checks the model against them).
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])


@pytest.fixture(scope="module")
def robot():
    return panda_robot()


def test_short_study_writes_its_files_and_one_json_object(tmp_path, capsys):
    out = tmp_path / "study"
    argv = ["arm7", "--out", str(out), "--json", "--horizon-s", "0.05", "--controllers", "geometric,velocity",
            "--reaches", "default"]
    assert cli.main(argv) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads((out / "arm7_study.json").read_text())
    assert [(r["controller"], r["variant"]) for r in printed["rows"]] == [
        (name, v) for name in ("geometric", "velocity") for v in VARIANTS]
    reach = printed["reaches"]["default"]
    assert reach["horizon_s"] == pytest.approx(0.05)
    s = 0.05 / reach["duration_s"]
    np.testing.assert_allclose(np.linalg.norm(np.subtract(reach["end_m"], reach["start_m"])),
                               0.2 * (6 * s**2 - 8 * s**3 + 3 * s**4), rtol=1e-9)  # eq 91's alpha at t/T
    text = (out / "arm7_study.md").read_text()
    for row in printed["rows"]:
        assert f"| {row['controller']} | {row['variant']} |" in text and f"{row['min_margin_rad']:+.4f}" in text
    assert (out / "arm7_default.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    broken = {**printed, "rows": [dict(printed["rows"][0], diverged=True, max_tip_error_m=None, min_margin_rad=None,
                                       peak_speed_over_limit=None), *printed["rows"][1:]]}
    assert "Diverged, left out below: geometric (none)." in arm7_report.markdown(broken)  # NaN became None in JSON
    for run in printed["runs"]:  # every option of the controller is on record, the variant's included
        options = run["provenance"]["controller_options"]
        assert options["name"] == run["controller"]
        assert options["limit_clamp"] == VARIANTS[run["variant"]]["limit_clamp"]


@pytest.mark.parametrize("argv", [["--controllers", "nope"], ["--controllers", ","], ["--reaches", "far"],
                                  ["--horizon-s", "nan"], ["--horizon-s", "-1"], ["--horizon-s", "11"]])
def test_bad_arguments_exit_2_without_a_traceback(argv, capsys):
    assert cli.main(["arm7", *argv]) == 2
    err = capsys.readouterr().err
    assert "error" in err and "Traceback" not in err


def test_an_out_that_is_a_file_exits_2_and_an_unwritable_one_1_in_one_line_before_simulating(tmp_path, capsys):
    """--out through the check of paper's and campaign's (check_outputs directories=): a file, or a path inside
    one, is a usage error naming it; a directory that cannot be made (under /proc) a runtime error."""
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    for out, status, said in ((blocker, 2, f"--out {blocker} is a file, not a directory: give a directory"),
                              (blocker / "sub", 2, f"inside {blocker}, which is a file, not a directory"),
                              (Path("/proc/arm4dof-no-such-dir"), 1, "cannot write --out directory /proc/")):
        assert cli.main(["arm7", "--out", str(out), "--controllers", "geometric"]) == status, out
        err = capsys.readouterr().err
        assert err.startswith("arm4dof arm7: error:") and err.count("\n") == 1 and said in err, err
    assert blocker.read_text() == "not a directory"


def test_an_empty_list_says_it_is_empty_and_what_is_allowed(capsys):
    for flag, allowed in (("--controllers", "acceleration, energy"), ("--reaches", "default, fold")):
        for text in ("", " , "):
            assert cli.main(["arm7", flag, text]) == 2
            err = capsys.readouterr().err
            assert f"{flag} {text!r} names nothing: give one or more of {allowed}" in err and "unknown" not in err


def test_margins_match_the_trace_and_the_published_ranges(robot):
    run = run_one("velocity", robot, reach="fold", variant="none", horizon_s=0.4)
    q = run.trace.q_rad
    per_joint = np.minimum(q - Q_MIN, Q_MAX - q).min(axis=0)
    row = run.row()
    np.testing.assert_allclose(row["min_margin_per_joint_rad"], per_joint, atol=1e-12)
    assert row["min_margin_rad"] == pytest.approx(per_joint.min(), abs=1e-12)
    assert row["min_margin_joint"] == f"q{np.argmin(per_joint) + 1}"
    assert row["max_tip_error_m"] == pytest.approx(run.trace.tip_error_m.max(), rel=1e-9)


#: The barrier's gain on the Panda, as a multiple of each criterion's default (unit-consistent since issue17c).
PANDA_GAIN_SCALE = 1.0


@pytest.mark.parametrize("name, reach, joint, variant, tol_m", [
    ("energy_regularised", "default", 5, "both", 5e-3), ("extended_jacobian", "fold", 1, "barrier", 2e-3)])
def test_the_barrier_holds_a_limit_the_criterion_alone_runs_past(robot, name, reach, joint, variant, tol_m):
    """Without barrier or clamp the criterion drives joint ``joint`` past its range (into MuJoCo's limit
    constraint); at the criterion's default gain (issue17a's defaults held neither: 237 mm behind, and
    q2 0.015 rad past its limit) the barrier keeps every joint inside, and the tip error falls by > 20 times.
    energy_regularised's barrier alone leaves q6 0.8 mrad into MuJoCo's constraint: the clamp stops it."""
    alone = run_one(name, robot, reach=reach, variant="none")
    q = alone.trace.q_rad[:, joint]
    assert q.min() < Q_MIN[joint] or q.max() > Q_MAX[joint]
    held = run_one(name, robot, reach=reach, variant=variant, gain_scale=PANDA_GAIN_SCALE)
    assert np.all((held.trace.q_rad > Q_MIN) & (held.trace.q_rad < Q_MAX))
    assert held.metrics["limit_violated_steps"] == 0 and held.trace.tip_error_m.max() < tol_m
    assert alone.trace.tip_error_m.max() > 20 * held.trace.tip_error_m.max()


def test_on_the_fold_the_barrier_reaches_the_best_margin_any_pose_has_at_the_end(robot):
    """An independent optimiser (scipy SLSQP) finds the largest least-margin of a pose whose flange is at the
    fold's end point; no run can do better over the reach, and geometric with the barrier comes within 0.5 mrad."""
    from scipy.optimize import minimize

    import mujoco

    held = run_one("geometric", robot, reach="fold", variant="barrier", gain_scale=10.0)  # limit_gain 10 1/s
    target, m = held.trace.ref_m[-1], robot.model
    data = mujoco.MjData(m)

    def miss(z):
        data.qpos[:] = z[:7]
        mujoco.mj_kinematics(m, data)
        return data.site_xpos[robot.site_id] - target

    box = {"type": "ineq", "fun": lambda z: np.concatenate([z[:7] - Q_MIN - z[7], Q_MAX - z[:7] - z[7]])}
    z0 = np.append(held.trace.q_rad[-1], 0.0)
    best = minimize(lambda z: -z[7], z0, method="SLSQP", constraints=[{"type": "eq", "fun": miss}, box],
                    options={"ftol": 1e-12, "maxiter": 500})
    assert best.success and np.linalg.norm(miss(best.x)) < 1e-8
    margin = held.metrics["min_limit_margin_rad"]
    assert margin <= best.x[7] + 1e-9 and margin > best.x[7] - 5e-4


def test_a_rerun_leaves_no_figure_of_another_reach_and_a_busy_out_is_refused(tmp_path, capsys):
    """An earlier study's arm7_default.png stayed beside a --reaches fold study that does not describe it;
    and two studies into one --out at once could leave one's JSON beside the other's Markdown."""
    from arm4dof.experiments.campaign.outdir import OutputLock

    out = tmp_path / "study"
    out.mkdir()
    (out / "arm7_default.png").write_bytes(b"an earlier study's")
    (out / "notes.png").write_bytes(b"mine")
    argv = ["arm7", "--out", str(out), "--horizon-s", "0.01", "--controllers", "geometric", "--reaches", "fold"]
    with OutputLock(out):
        assert cli.main(argv) == 2
    assert "is in use by another arm4dof process" in capsys.readouterr().err
    assert not (out / "arm7_study.json").exists()
    assert cli.main(argv) == 0
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [
        "arm7_fold.png", "arm7_study.json", "arm7_study.md", "notes.png"]


def _row(name, variant, margin, near=()):
    return {"controller": name, "variant": variant, "diverged": False, "min_margin_rad": margin,
            "min_margin_joint": "q7", "max_tip_error_m": 1e-3, "barrier_margin_joints": list(near)}


def test_an_unchanged_margin_says_whether_the_barrier_could_act():
    """A least margin the barrier left unchanged is put down to no joint coming within its margin only where
    none did (the rows' barrier_margin_joints); where one did, the sentence says the barrier acted."""
    rows = [_row("geometric", "none", 0.7), _row("geometric", "both", 0.7),
            _row("energy", "none", 0.4522, ["q7"]), _row("energy", "both", 0.4523, ["q7"])]
    text = " ".join(arm7_report._sentences(rows))
    assert "no joint came within the barrier's margin: geometric." in text
    assert "a joint came within the barrier's margin, so it acted, but moved the least margin by less: energy " \
           "(q7)." in text
    assert "no joint came near enough" not in text


def test_the_rows_name_the_joints_within_the_barriers_margin(robot):
    """barrier_margin_joints: the joints whose least distance to a limit went below limit_margin times their
    half-range (d < d0, where the barrier acts), from the trace."""
    run = run_one("energy", robot, reach="fold", variant="both", horizon_s=0.3)
    row = run.row()
    half = (Q_MAX - Q_MIN) / 2
    d0 = run.provenance["controller_options"]["limit_margin"]
    near = [f"q{j + 1}" for j in range(7) if row["min_margin_per_joint_rad"][j] < d0 * half[j]]
    assert row["barrier_margin_joints"] == near == ["q7"]  # energy drives q7 near its range on the fold

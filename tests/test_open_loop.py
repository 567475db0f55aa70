"""``--feedback off`` (every tracking gain at 0), ``--start rest`` (qd0 = 0 on a reach that starts at rest)
and the open/closed-loop study's order in h."""

from __future__ import annotations

import json

import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.envs.core.trajectory import HumanLikeReach
from arm4dof.experiments.cli import main
from arm4dof.experiments.feedback_study import comparison_section, feedback_table, observed_order
from arm4dof.experiments.reach import controller_options, run_reach

NAMES = sorted(controllers.CONTROLLERS)


@pytest.mark.parametrize("name", NAMES)
def test_feedback_off_zeroes_every_gain_and_nothing_else(name) -> None:
    robot = controllers.Robot(load_model())
    ctrl = controllers.make(name, robot, **controller_options(name, None)[0])
    before, after = ctrl.options(), controllers.without_feedback(ctrl).options()
    gains = {k for k, v in before.items() if k.startswith("k") and isinstance(v, float)}
    assert gains and gains <= set(controllers.FEEDBACK_GAINS), "a gain FEEDBACK_GAINS does not know"
    assert any(before[g] != 0 for g in gains)
    assert all(after[g] == 0.0 for g in gains)
    assert {k: v for k, v in after.items() if k not in gains} == {k: v for k, v in before.items() if k not in gains}
    run = run_reach(name, horizon_s=0.003, feedback="off")
    assert run.summary["feedback"] == "off" and run.provenance["feedback"] == "off"
    assert all(run.provenance["controller_options"][g] == 0.0 for g in gains)


def test_open_loop_error_is_first_order_in_h() -> None:
    """With every gain at 0 the velocity criterion's error halves with h (Euler's first order) and is
    far above the closed loop's."""
    off = {h: run_reach("velocity", timestep_s=h, feedback="off").summary["max_tip_error_m"] for h in (2e-3, 1e-3)}
    on = run_reach("velocity", timestep_s=1e-3).summary["max_tip_error_m"]
    assert 0.9 < observed_order(list(off), list(off.values())) < 1.1
    assert off[1e-3] > 10 * on


def test_observed_order_and_table_from_known_errors() -> None:
    hs = [2e-3, 1e-3, 5e-4]
    assert observed_order(hs, [3.0 * h**2 for h in hs]) == pytest.approx(2.0)
    rows = [{"controller": "c", "feedback": f, "timestep_s": h, "max_tip_error_m": (7.0 if f == "off" else 1.0) * h}
            for f in ("on", "off") for h in hs]
    table = feedback_table(rows)
    assert table[2].endswith("| 1.00 |") and "| c | off | 14 | 7 | 3.5 |" in table[3]
    rows += [{**r, "controller": "geometric", "max_tip_error_m": r["timestep_s"]} for r in rows]
    for r in rows:
        r.update(saturated_steps=0, energy_balance={"electrical_j": 1.0, "residual_j": r["timestep_s"]},
                 start="consistent", weights="model", duration_s=1.0)  # as a run's summary has them
    text = next(line for line in comparison_section(rows) if line.startswith("For "))
    assert text.startswith("For `c`, at h = 1 ms the open-loop error is 7 mm, against 1 mm with feedback; open "
                           "loop its observed order in h is 1.00.")  # one criterion: no 7-7 mm range
    rows += [{**r, "controller": "d", "max_tip_error_m": r["max_tip_error_m"] * (2.0 if r["feedback"] == "off" else 1.0)}
             for r in rows if r["controller"] == "c"]
    text = next(line for line in comparison_section(rows) if line.startswith("For "))
    assert text.startswith("For `c`, `d`, at h = 1 ms the open-loop error is 7-14 mm, against 1 mm with feedback; "
                           "open loop their observed order in h is 1.00.")
    assert "For `geometric` the gains change the error by less than half." in text


def test_the_rest_reach_starts_at_rest_is_c2_and_is_eq_90_after_the_blend() -> None:
    blend, plain = HumanLikeReach(rest_blend=0.2), HumanLikeReach()
    x0, xd0, _ = blend(0.0)
    assert np.array_equal(x0, plain(0.0)[0]) and np.array_equal(xd0, np.zeros(3))
    t = np.linspace(0.2, 1.0, 50)
    for a, b in zip(blend(t), plain(t)):
        assert np.allclose(a, b, atol=1e-15)
    h = 1e-6  # C2: the derivatives are those of x, and xdd is continuous at s_b
    ts = np.linspace(1e-3, 0.999, 997)
    x, xd, xdd = blend(ts)
    assert np.allclose((blend(ts + h)[0] - blend(ts - h)[0]) / (2 * h), xd, atol=1e-6)
    assert np.allclose((blend(ts + h)[1] - blend(ts - h)[1]) / (2 * h), xdd, atol=1e-4)
    assert np.allclose(blend(0.2 - 1e-9)[2], blend(0.2 + 1e-9)[2], atol=1e-6)


@pytest.mark.parametrize("name", NAMES)
def test_start_rest_starts_every_criterion_at_rest(name) -> None:
    run = run_reach(name, horizon_s=0.003, start="rest")
    assert np.array_equal(run.trace.qd_rad_s[0], np.zeros(4))
    assert run.summary["start"] == "rest" and "qd0 = 0" in run.provenance["start_rule"]


def test_cli_records_the_options(capsys) -> None:
    assert main(["run", "--controller", "energy", "--duration-s", "0.01", "--feedback", "off", "--start", "rest",
                 "--timestep-ms", "0.5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["feedback"], out["start"], out["timestep_s"]) == ("off", "rest", 5e-4)
    assert out["provenance"]["controller_options"]["kp"] == 0.0 and "residual_j" in out["energy_balance"]


@pytest.mark.parametrize("argv, message", [
    (["--timestep-ms", "0.3"], "does not divide the run's 1 s into whole steps"),  # it ended at 0.9999 s
    (["--timestep-ms", "700"], r"timestep_s must be in \(0, 0.01\] s, got 0.7"),  # one 0.7 s step, -1033 J residual
    # the model's own h: the run ended at 1 s
    (["--duration-s", "1.0004"], "does not divide the run's 1.0004 s into whole steps"),
    (["--timestep-ms", "1", "--duration-s", "1.0004"], "does not divide the run's 1.0004 s into whole steps"),
])
def test_a_timestep_that_cannot_reach_t_equal_T_or_is_absurd_is_refused(capsys, argv, message) -> None:
    import re

    from arm4dof.experiments.cli import main

    assert main(["run", "--controller", "velocity", *argv]) == 2
    assert re.search(message, capsys.readouterr().err)


def test_the_recorded_start_rule_carries_its_noise_values():
    """The start rule in a run's summary and provenance gives the values of sigma_q and sigma_qd it names (none:
    0), and a noisy start writes its own."""
    from arm4dof.envs.core.task import START_RULES, StartNoise, start_rule_text

    run = run_reach("velocity", duration_s=0.01)
    assert run.summary["start_rule"] == run.provenance["start_rule"] == \
        START_RULES["consistent"] + " (sigma_q = 0 rad, sigma_qd = 0 rad/s)"
    assert start_rule_text("rest", StartNoise(q_rad=0.01, qd_rad_s=[0.02, 0.03])).endswith(
        "(sigma_q = 0.01 rad, sigma_qd = [0.02, 0.03] rad/s)")


def test_the_open_loop_study_runs_with_the_paper_runs_s_and_says_so(tmp_path, capsys) -> None:
    """``arm4dof paper --weights paper``: the open-loop study's velocity runs use the printed S too (like for
    like with the runs above them), and its section names S and the start rule, from its rows."""
    import json

    from arm4dof.experiments.cli import main

    argv = ["paper", "--out", str(tmp_path), "--horizon-s", "0.01", "--weights", "paper", "--no-video",
            "--image-hz", "0", "--workers", "1", "--start", "rest"]
    assert main(argv) == 0
    rows = json.loads((tmp_path / "summary.json").read_text())["feedback_study"]["rows"]
    assert {(r["weights"], r["start"]) for r in rows} == {("paper", "rest")}
    text = (tmp_path / "comparison.md").read_text()
    assert "The study's runs: S of eq 96 `paper` (velocity, acceleration), start `rest`, the whole reach" in text


def test_the_residual_section_names_the_runs_that_saturated() -> None:
    """The residual is discretisation error only without saturation: the section names the saturated runs."""
    rows = [{"controller": c, "feedback": f, "timestep_s": h, "max_tip_error_m": h, "start": "consistent",
             "weights": "model", "duration_s": 1.0, "saturated_steps": 11 if (c, h) == ("energy", 1e-3) else 0,
             "energy_balance": {"electrical_j": 1.0, "residual_j": h}}
            for c in ("velocity", "energy") for f in ("on", "off") for h in (2e-3, 1e-3)]
    text = "\n".join(comparison_section(rows))
    assert "Not discretisation error alone where the drives saturated: `energy` at h = 1 ms (11 steps)" in text
    for r in rows:
        r["saturated_steps"] = 0
    assert "saturated:" not in "\n".join(comparison_section(rows)) and "Not discretisation" not in "\n".join(
        comparison_section(rows))


def test_a_run_too_long_to_count_its_steps_is_refused_not_crashed(capsys) -> None:
    """--duration-s 1e308 is inf steps of 1 ms: the whole-steps check named the run length's limit instead of
    failing with an OverflowError in round()."""
    from arm4dof.experiments.cli import main

    assert main(["run", "--controller", "velocity", "--duration-s", "1e308"]) == 2
    assert "a run lasts at most" in capsys.readouterr().err


@pytest.mark.parametrize("horizon, message", [
    ("1e308", "a run lasts at most"),  # was an OverflowError
    ("1e300", "a run lasts at most"),  # was refused after summary.json had been removed
    ("0.2005", r"--horizon-s = 0.2005 s .*give --horizon-s 0.2 s"),  # paper has no h to choose
])
def test_paper_refuses_a_bad_horizon_before_touching_out(tmp_path, capsys, horizon, message) -> None:
    """``arm4dof paper --horizon-s`` that no run could simulate is refused before anything in --out is removed,
    with a message naming --horizon-s and a fix paper allows (its h is the model's, not an option)."""
    import re

    from arm4dof.experiments.cli import main

    fast = ["paper", "--out", str(tmp_path), "--no-video", "--no-feedback-study", "--image-hz", "0", "--workers", "1"]
    assert main([*fast, "--horizon-s", "0.01"]) == 0
    before = sorted(p.name for p in tmp_path.iterdir())
    capsys.readouterr()
    assert main([*fast, "--horizon-s", horizon]) == 2
    err = capsys.readouterr().err
    assert re.search(message, err), err
    assert "choose h" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_half_a_step_off_is_refused_however_long_the_run() -> None:
    """The whole-steps tolerance does not grow with the run: 1000.0005 s at 1 ms is 1000000.5 steps, and passed a
    tolerance of 1e-6 x steps (one whole step); a decimal T that is whole steps still passes."""
    from arm4dof.errors import UsageError
    from arm4dof.experiments.reach import check_whole_steps

    for span in (1000.0005, 99999.9995):
        with pytest.raises(UsageError, match="does not divide"):
            check_whole_steps(1e-3, span)
    for span in (0.3, 12345.678, 99999.999):
        check_whole_steps(1e-3, span)

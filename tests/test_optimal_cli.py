"""``arm4dof optimal`` end to end (small N), its errors, and the playback controller's spline."""

from __future__ import annotations

import json
import sys
import time

import numpy as np
import pytest

from arm4dof.controllers import Robot
from arm4dof.controllers.playback import JointSpline, PlaybackController
from arm4dof.envs.core.energy import ENERGY_TERMS
from arm4dof.errors import ControllerInputError, MissingExtraError
from arm4dof.experiments.cli import main


def _spline() -> JointSpline:
    rng = np.random.default_rng(3)
    t = np.array([0.0, 0.2, 0.5, 1.0])
    q0, qd0, qdd = rng.standard_normal(2), rng.standard_normal(2), rng.standard_normal((4, 2))
    q, qd = [q0], [qd0]
    for k in range(3):  # the knots of a C2 piecewise cubic: integrate the constant jerk exactly
        dt, jerk = t[k + 1] - t[k], (qdd[k + 1] - qdd[k]) / (t[k + 1] - t[k])
        q.append(q[-1] + dt * qd[-1] + dt**2 / 2 * qdd[k] + dt**3 / 6 * jerk)
        qd.append(qd[-1] + dt * qdd[k] + dt**2 / 2 * jerk)
    return JointSpline(t, np.array(q), np.array(qd), qdd)


def test_the_spline_is_c2_and_its_derivatives_are_its_own():
    spline, h = _spline(), 1e-6
    t = np.linspace(0.0013, 0.9987, 52)  # none within h of a knot (0.2, 0.5), where the jerk jumps
    q, qd, qdd = spline(t)
    assert np.abs((spline(t + h)[0] - spline(t - h)[0]) / (2 * h) - qd).max() < 1e-7
    assert np.abs((spline(t + h)[1] - spline(t - h)[1]) / (2 * h) - qdd).max() < 1e-7
    assert np.abs((spline(t + h)[2] - spline(t - h)[2]) / (2 * h) - spline.jerk_rad_s3(t)).max() < 1e-6
    for knot in spline.time_s[1:-1]:  # continuous through every knot
        for a, b in zip(spline(knot - 1e-12), spline(knot + 1e-12)):
            assert np.abs(a - b).max() < 1e-9
    q_at, qd_at, _ = spline(np.array([-1.0, 2.0]))  # outside: held at rest at the ends
    assert np.array_equal(q_at, spline.q_rad[[0, -1]]) and not qd_at.any()


def test_the_spline_fit_recovers_a_spline_from_its_samples():
    spline = _spline()
    t = np.linspace(0.0, 1.0, 301)
    fitted = JointSpline.fit(spline.time_s, t, spline(t)[0])
    for name in ("q_rad", "qd_rad_s", "qdd_rad_s2"):
        assert np.abs(getattr(fitted, name) - getattr(spline, name)).max() < 1e-8, name
    noisy = JointSpline.fit(spline.time_s, t, spline(t)[0] + 1e-3 * np.sign(np.sin(400 * t))[:, None])
    assert np.abs(noisy(t)[0] - spline(t)[0]).max() < 2e-3  # least squares: noise is not followed


def test_spline_and_playback_inputs_are_checked(arm):
    good = _spline()
    with pytest.raises(ControllerInputError, match="increasing"):
        JointSpline(good.time_s[::-1], good.q_rad, good.qd_rad_s, good.qdd_rad_s2)
    with pytest.raises(ControllerInputError, match="NaN"):
        JointSpline(good.time_s, good.q_rad * np.nan, good.qd_rad_s, good.qdd_rad_s2)
    with pytest.raises(ControllerInputError, match="shape"):
        JointSpline(good.time_s, good.q_rad[:3], good.qd_rad_s, good.qdd_rad_s2)
    with pytest.raises(ControllerInputError, match="4 joints"):
        PlaybackController(Robot(arm), trajectory=good)
    with pytest.raises(ControllerInputError, match="time_s"):
        PlaybackController(Robot(arm), trajectory={"q": 1})


def test_without_casadi_the_error_names_the_extra(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "casadi", None)  # import casadi now raises ImportError
    from arm4dof.experiments.optimal import require_casadi

    with pytest.raises(MissingExtraError, match=r"arm4dof\[optimal\]"):
        require_casadi()
    assert main(["optimal", "--criteria", "jerk", "--intervals", "4"]) == 1
    assert "pip install 'arm4dof[optimal]'" in capsys.readouterr().err


def test_bad_flags_are_usage_errors(capsys, tmp_path):
    assert main(["optimal", "--criteria", "comfort"]) == 2
    assert main(["optimal", "--intervals", "0"]) == 2
    assert main(["optimal", "--end-m", "1", "2"]) == 2
    pytest.importorskip("casadi")
    assert main(["optimal", "--intervals", "100000", "--out", str(tmp_path)]) == 2
    assert "intervals must be an integer in" in capsys.readouterr().err
    for flags, said in ((["--duration-s", "0.002"], "at least 0.1 s"), (["--intervals", "150", "--duration-s", "0.1"],
                        "shorter than the physics step"), (["--end-m", "3", "3", "3"], "leaves the arm's reach")):
        began = time.perf_counter()
        assert main(["optimal", "--criteria", "jerk", "--out", str(tmp_path), *flags]) == 2, flags
        assert said in capsys.readouterr().err and time.perf_counter() - began < 60  # up front, no solve
    assert main(["optimal", "--end-m", "1", "nan", "1", "--out", str(tmp_path)]) == 2
    assert "end_m must be finite" in capsys.readouterr().err


def test_an_image_rate_above_the_physics_rate_is_refused_before_any_run(capsys, tmp_path, monkeypatch):
    pytest.importorskip("casadi")
    from arm4dof.experiments.optimal import compare

    def no_run(*args, **kwargs):
        raise AssertionError("a local run and a solve before the bad --image-hz was found")

    monkeypatch.setattr(compare, "compare_criteria", no_run)
    assert main(["optimal", "--mcap", "--image-hz", "5000", "--out", str(tmp_path / "o")]) == 2
    assert "above the physics rate" in capsys.readouterr().err


def test_optimal_writes_its_json_figure_and_the_comparison_section(tmp_path, capsys):
    pytest.importorskip("casadi")
    from arm4dof.experiments.optimal.report import optimal_section

    (tmp_path / "summary.json").write_text(json.dumps(_tiny_summary()))
    reach = ["--duration-s", "0.8", "--end-m", "1.1", "0.8", "1.2", "--bump-m", "0", "1", "-0.5"]  # not the paper's
    assert main(["optimal", "--criteria", "jerk", "--intervals", "4", "--out", str(tmp_path), "--json", *reach]) == 0
    captured = capsys.readouterr()
    printed = json.loads(captured.out)
    entry = printed["criteria"]["jerk"]
    assert {"local_cost", "global_cost", "ratio", "path_error_max_m", "q_final_rad", "energy_balance"} <= set(entry)
    assert entry["global_cost"] <= entry["local_cost"] and entry["local_run"] == "velocity"
    assert not entry["path_error_m"]["within_tolerance"]  # N = 4 strays mm from eq 90 between the knots: flagged
    assert "WARNING: the jerk optimum strays" in captured.err
    assert printed["options"]["intervals"] == 4 and "IPOPT" in printed["options"]["solver"]
    assert printed["provenance"]["mujoco_version"] and "git_commit" in printed["provenance"]
    assert printed["options"]["reach"] == {"equation": "eq 90-91", "duration_s": 0.8, "start_m": [1.0, 1.0, 1.0],
                                           "end_m": [1.1, 0.8, 1.2], "bump_m": [0.0, 1.0, -0.5]}
    assert json.loads((tmp_path / "optimal.json").read_text())["criteria"]["jerk"]["ratio"] == entry["ratio"]
    assert (tmp_path / "optimal_joints.png").stat().st_size > 10_000
    text = (tmp_path / "comparison.md").read_text()
    assert "\n".join(optimal_section(printed, _tiny_summary())) in text and f"{entry['ratio']:.4f}" in text and "WARNING" in text
    assert "Under all 1 costs" not in text and "least under `jerk`" not in text and "the one cost computed" in text
    assert "The motor-control model (`jerk`) has no local criterion" in text
    assert "**Not like for like:**" in text and "T [s] 0.8 here, 1 there" in text  # T = 0.8 s beside a 1 s run
    assert "end_rule" not in text and "end_rule" not in printed["options"]["start_rule"]  # no field name as text
    assert printed["options"]["local_run_settings"] == {"weights": "model", "duration_s": 0.8, "horizon_s": 0.8,
                                                        "start": "consistent", "feedback": "on"}
    (tmp_path / "summary.json").write_text('{"controllers": 3}')  # not a paper run's: a note, not a failure
    from arm4dof.experiments.cmd_optimal import _rerender_comparison

    assert not _rerender_comparison(tmp_path)
    assert "comparison.md not rendered" in capsys.readouterr().err


def _tiny_summary() -> dict:
    """The least summary.json comparison.md renders from: one controller's metrics."""
    metrics = {"options": {"name": "velocity", "kx": 50.0}, "max_tip_error_m": 1e-4, "rms_tip_error_m": 5e-5,
               "kinetic_energy_start_j": 2.0, "electrical_energy_j": -0.1, "kinetic_energy_integral": 1.0,
               "criterion_integral": 0.7, "qd_final_norm_rad_s": 0.0, "peak_voltage_v": [1.0] * 4,
               "saturated_steps": 0, "start_rule": "consistent", "energy_balance": dict.fromkeys(ENERGY_TERMS, 0.1)}
    return {"controllers": {"velocity": metrics}, "weights": "model", "paper_check": None,
            "run": {"duration_s": 1.0, "horizon_s": 1.0, "timestep_s": 0.001, "integrator": "mjINT_EULER",
                    "start_rule": "consistent"}}


def test_the_section_names_every_way_the_paper_run_beside_it_differs():
    """An optimal.json (S = model, T = 1 s) beside a paper run of --weights paper --horizon-s 0.3 --start rest:
    the section's first sentence names the three, each with both values; beside a like run it says nothing."""
    from arm4dof.experiments.optimal.report import paper_differences

    reach = {"equation": "eq 90-91", "duration_s": 1.0, "start_m": [1.0, 1.0, 1.0], "end_m": [1.2, 0.6, 1.1],
             "bump_m": [0.0, 2.0, -1.0]}
    opts = {"reach": reach, "local_run_settings": {"weights": "model", "duration_s": 1.0, "horizon_s": 1.0,
                                                   "start": "consistent", "feedback": "on"}}
    like = _tiny_summary()
    like["controllers"]["velocity"].update(start="consistent", provenance={"feedback": "on", "reach": dict(reach)})
    assert paper_differences(like, opts) == []
    unlike = json.loads(json.dumps(like))
    unlike["weights"], unlike["run"]["horizon_s"] = "paper", 0.3000000000000002
    unlike["controllers"]["velocity"]["start"] = "rest"
    unlike["controllers"]["velocity"]["provenance"]["reach"]["end_m"] = [1.1, 0.6, 1.1]
    assert paper_differences(unlike, opts) == [
        "S (--weights) `model` here, `paper` there", "the horizon [s] (--horizon-s) 1 here, 0.3 there",
        "the start rule (--start) `consistent` here, `rest` there", "end point (1.200, 0.600, 1.100) m here, "
        "(1.100, 0.600, 1.100) m there"]


def test_a_second_run_into_a_busy_directory_is_refused(tmp_path, capsys):
    pytest.importorskip("casadi")
    from arm4dof.experiments.campaign.outdir import OutputLock

    with OutputLock(tmp_path):  # as a running arm4dof optimal or campaign holds it
        assert main(["optimal", "--criteria", "jerk", "--intervals", "4", "--out", str(tmp_path)]) == 2
    assert "is in use by another arm4dof process" in capsys.readouterr().err and not (tmp_path / "optimal.json").exists()


def test_a_stale_or_broken_optimal_json_leaves_comparison_md_without_the_section(tmp_path):
    from arm4dof.experiments.optimal.report import read_optimal

    for text in ("", "[1, 2]", '{"criteria": {}}', '{"criteria": {"jerk": {}}, "options": {}}',
                 '{"criteria": {"jerk": 1}, "options": {"reach": "eq 90"}}'):
        (tmp_path / "optimal.json").write_text(text)
        assert read_optimal(tmp_path) is None, text
    assert read_optimal(tmp_path / "missing") is None


def test_a_duration_that_is_not_whole_steps_is_refused_up_front_naming_the_flag(capsys, tmp_path, monkeypatch):
    """``--duration-s 0.1005`` is 100.5 steps of the model's 1 ms: refused before any run or solve, naming
    --duration-s and a T that fits, not 'choose h' (optimal has no timestep option)."""
    pytest.importorskip("casadi")
    from arm4dof.experiments.optimal import compare

    def no_run(*args, **kwargs):
        raise AssertionError("a local run and a solve before the bad --duration-s was found")

    monkeypatch.setattr(compare, "compare_criteria", no_run)
    assert main(["optimal", "--duration-s", "0.1005", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "--duration-s = 0.1005 s is not a whole number of the model's timesteps" in err and "choose h" not in err

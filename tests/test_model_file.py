"""Bad model files give a clear error naming the file; the CLI reports it in one line.

Also runs ``python -m arm4dof.experiments.cli model --json`` once in a subprocess and checks
its facts against the paper's numbers (eqs 96-97) and the motor datasheet.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from arm4dof.assets import ModelFileError, load_model, model_path
from arm4dof.experiments.cli import main

REPO = Path(__file__).resolve().parents[1]
BROKEN_XML = "<mujoco>\n  <worldbody>\n    <body name='a'>\n  </worldbody>\n</mujoco>\n"


def test_missing_model_file_names_the_file(tmp_path):
    path = tmp_path / "no_such_model.xml"
    with pytest.raises(ModelFileError, match="no_such_model.xml"):
        load_model(path)


def test_a_model_path_that_is_no_regular_file_is_not_called_missing():
    with pytest.raises(ModelFileError, match="model file /dev/null is not a regular file"):
        load_model("/dev/null")


def test_malformed_model_file_names_the_file(tmp_path):
    path = tmp_path / "broken.xml"
    path.write_text(BROKEN_XML)
    with pytest.raises(ModelFileError, match="broken.xml"):
        load_model(path)


def test_unshipped_asset_name_raises():
    with pytest.raises(ModelFileError, match="nothing.xml"):
        model_path("nothing.xml")


@pytest.mark.parametrize("name, content", [("bad.xml", BROKEN_XML), ("absent.xml", None)])
def test_cli_reports_a_bad_model_in_one_line_and_exits_1(tmp_path, capsys, name, content):
    path = tmp_path / name
    if content is not None:
        path.write_text(content)
    assert main(["model", "--model", str(path)]) == 1
    out, err = capsys.readouterr()
    assert out == ""
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert name in err and "Traceback" not in err


def test_cli_model_json_in_a_subprocess():
    proc = subprocess.run(
        [sys.executable, "-m", "arm4dof.experiments.cli", "model", "--json"],
        cwd=REPO, capture_output=True, text=True, timeout=120, check=True,
    )
    facts = json.loads(proc.stdout.strip().splitlines()[-1])
    # Eq 96 from three 1 kg, 1 m thin rods (NOTES.md), and as printed.
    np.testing.assert_allclose(facts["S_model_kg_m2"], [8 / 3, 5 / 3, 4 / 3, 1 / 3], atol=1e-9)
    np.testing.assert_allclose(facts["S_paper_kg_m2"], [8 / 3, 49 / 12, 4 / 3, 1 / 3], atol=1e-15)
    assert facts["S_model_includes_rotor_inertia"] is False
    # Eq 97 exactly as printed in the paper.
    printed_w = [[11 / 3, 1, 1, 1], [1, 61 / 12, 1, 1], [1, 1, 7 / 3, 1], [1, 1, 1, 4 / 3]]
    np.testing.assert_allclose(facts["W_paper_kg_m2"], printed_w, atol=1e-15)
    np.testing.assert_allclose(np.array(facts["W_model_kg_m2"]) - np.diag(facts["S_model_kg_m2"]), 1.0, atol=1e-15)
    # M with rotors minus M without is N^2 I_rotor on the diagonal.
    rotor = 156.0**2 * 1.42e-5
    diff = np.array(facts["mass_matrix_q0_with_rotors_kg_m2"]) - np.array(facts["mass_matrix_q0_arm_kg_m2"])
    np.testing.assert_allclose(diff, rotor * np.eye(4), atol=1e-12)
    assert [b["mass_kg"] for b in facts["bodies"]] == [1.0, 1.0, 1.0]
    k = np.sqrt(0.0603 * 0.0604)
    for motor in facts["motors"]:
        assert (motor["kt_nm_a"], motor["ke_v_s_rad"]) == (0.0603, 0.0604)
        assert motor["stall_torque_joint_nm"] == pytest.approx(156 * k * 48 / 1.16, rel=1e-12)
        assert motor["no_load_speed_joint_rad_s"] == pytest.approx(48 / (k * 156), rel=1e-12)
        assert motor["electrical_time_constant_s"] == pytest.approx(0.33e-3 / 1.16, rel=1e-12)
    assert all(e["margin_nm"] > 0 for e in facts["eq12"])


def test_eq12_names_the_search_that_found_g():
    """g of eq 12 is the largest gravity torque a seeded search found (a lower bound of the sup): the facts name
    the search (samples, seed, ascent steps), each joint's domain and where g was found, and the text says so."""
    from arm4dof.experiments.model_facts import EQ12_SEARCH, model_facts
    from arm4dof.experiments.report import format_facts

    path = model_path("panda.xml")
    facts = model_facts(load_model(path), path=path, site="flange")
    assert facts["eq12_search"] == {**EQ12_SEARCH, "g_is": "a lower bound of the sup"}
    model = load_model(path)
    for j, row in enumerate(facts["eq12"]):  # every Panda joint is limited: its domain is its range
        assert row["domain_rad"] == list(model.jnt_range[model.dof_jntid[j]])
        assert len(row["argmax_q_rad"]) == model.nv
    text = format_facts(facts)
    assert (f"{EQ12_SEARCH['samples']} random samples (seed {EQ12_SEARCH['seed']}), then "
            f"{EQ12_SEARCH['ascent_iterations']} gradient-ascent steps: a lower bound of the sup") in text
    free = model_facts(load_model(), path=model_path())  # the paper's arm has no ranges: [-pi, pi]
    assert all(row["domain_rad"] == [-np.pi, np.pi] for row in free["eq12"])


def test_the_model_text_names_each_joints_domain_and_where_g_was_found():
    """The README says ``arm4dof model`` names each joint's search domain and where g was found: the text table,
    not only --json, gives them per joint (the Panda's ranges differ joint by joint)."""
    from arm4dof.experiments.model_facts import model_facts
    from arm4dof.experiments.report import format_facts

    path = model_path("panda.xml")
    facts = model_facts(load_model(path), path=path, site="flange")
    text = format_facts(facts)
    for row in facts["eq12"]:
        line = next(x for x in text.splitlines() if x.split()[:1] == [row["joint"]] and "[" in x)
        lo, hi = row["domain_rad"]
        assert f"[{lo:.3f}, {hi:.3f}]" in line, line
        assert "(" + ", ".join(f"{x:.3f}" for x in row["argmax_q_rad"]) + ")" in line, line

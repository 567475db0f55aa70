"""Any model: ``arm4dof run --model``, its default reach, ``--attach-motors`` and the errors for models
the criteria cannot drive (each names what is missing).

Truth: the shipped arm's actuators (arm4dof.xml, written by hand from the maxon datasheet) against
the same datasheet attached through MjSpec; the default reach against its definition (0.2 m along
(1, 1, -1)/sqrt 3 from the keyframe's tip, computed here with MuJoCo's kinematics).
"""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.assets import load_model, model_path
from arm4dof.assets.build import ModelSource, build_model
from arm4dof.assets.motors import attach_motors, load_datasheet, parse_datasheet
from arm4dof.envs.core.task import UnreachableTargetError
from arm4dof.errors import ConfigFileError, ModelError, ModelFileError
from arm4dof.experiments.cli import main
from arm4dof.experiments.reach import run_reach

ARM7 = Path("tests/models/arm7.xml")

#: The shipped arm's motors (README, "Motors"), as a datasheet.
MAXON = """
[default]
resistance_ohm = 1.16
torque_constant_nm_per_a = 0.0603
back_emf_v_s_per_rad = 0.0604
inductance_h = 0.00033
gear = 156
current_limit_a = 5.0
voltage_v = 48.0
rotor_inertia_kg_m2 = 1.42e-5
rotor_friction_nm_s_per_rad = 5.24e-6
"""

_LINK = """<body name="b{i}" pos="{pos}"><joint name="j{i}" {joint}/>
  <inertial pos="0 0 0.15" mass="0.5" diaginertia="0.004 0.004 0.0001"/>{inner}</body>"""


def _mjcf(tmp_path: Path, *, joint: str = 'type="hinge" axis="0 0 1"', site: bool = True,
          actuator: str = "dcmotor", name: str = "m.xml") -> Path:
    """A 3-link arm (the first joint ``joint``, then two hinges about y), one actuator of kind ``actuator``
    per joint, keyframe bent out of the straight (singular) pose."""
    inner = '<site name="tip" pos="0 0 0.3"/>' if site else ""
    for i in (2, 1):
        inner = _LINK.format(i=i, pos="0 0 0.3", joint='type="hinge" axis="0 1 0"', inner=inner)
    body = _LINK.format(i=0, pos="0 0 0", joint=joint, inner=inner)
    extra = {"dcmotor": 'gear="100" resistance="1" motorconst="0.05" ctrlrange="-24 24" saturation="0 5 0"',
             "motor": 'gear="100"', "position": 'kp="10"'}[actuator]
    acts = "".join(f'<{actuator} joint="j{i}" {extra}/>' for i in range(3))
    path = tmp_path / name
    key = '<keyframe><key qpos="0 1.0 -0.5"/></keyframe>' if "ball" not in joint and "free" not in joint else ""
    path.write_text(f'<mujoco><option integrator="Euler"/><worldbody>{body}</worldbody>'
                    f'<actuator>{acts}</actuator>{key}</mujoco>')
    return path


def test_maxon_datasheet_reproduces_the_shipped_actuators():
    spec = attach_motors(mujoco.MjSpec.from_file(str(model_path())), parse_datasheet(__import__("tomllib").loads(MAXON)))
    attached, shipped = spec.compile(), load_model()
    for field in ("actuator_gainprm", "actuator_biasprm", "actuator_dynprm", "actuator_gear", "actuator_ctrlrange",
                  "actuator_forcerange", "actuator_armature", "actuator_damping", "actuator_gaintype",
                  "actuator_trnid", "actuator_actnum"):
        np.testing.assert_array_equal(getattr(attached, field), getattr(shipped, field), err_msg=field)


def _arm7_with(tmp_path: Path, actuator: str) -> Path:
    """arm7 with its dcmotors replaced by ``<motor gear="156">`` or ``<position kp="100">`` actuators."""
    text = ARM7.read_text()
    extra = {"motor": 'gear="156"', "position": 'kp="100"'}[actuator]
    for i in range(1, 8):
        text = text.replace(f'<dcmotor name="m{i}" joint="j{i}" class="maxon_re40_gp42c"/>',
                            f'<{actuator} name="m{i}" joint="j{i}" {extra}/>')
    path = tmp_path / f"arm7_{actuator}.xml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("old, new, message", [
    ('gear="156"', 'gear="0"', "gear 0: the gear ratio N must be finite and not 0"),
    ('ctrlrange="-48 48"', 'ctrlrange="0 0"', 'no ctrlrange (ctrlrange="0 0" leaves it unlimited)'),
    ('ctrlrange="-48 48"', 'ctrlrange="-48 48" input="pos"', "input 'pos': the controllers command its terminal voltage"),
])
def test_a_dcmotor_without_gear_or_voltage_range_is_refused_by_the_cli(tmp_path, capsys, old, new, message):
    path = tmp_path / "bad.xml"
    path.write_text(Path("tests/models/planar3.xml").read_text().replace(old, new, 1))
    for argv in (["model", "--model", str(path)],
                 ["run", "--controller", "velocity", "--model", str(path), "--end=1.2,0,0.3", "--duration-s", "0.2"]):
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"error: actuator 'm1' has {message}" in err


@pytest.mark.parametrize("field, column, value, message", [
    ("actuator_gear", 0, np.inf, r"gear inf: the gear ratio N must be finite and not 0"),
    ("actuator_gainprm", 0, 0.0, r"resistance 0 Ohm and motorconst 0.06035 N m/A: both must be finite and > 0"),
    ("actuator_gainprm", 1, -1.0, r"resistance 1.16 Ohm and motorconst -1 N m/A"),
    ("actuator_ctrlrange", 0, 60.0, r"ctrlrange \[60, 48\] V: the voltage range must be finite with low < high"),
    ("actuator_forcerange", 1, 0.0, r"current limit 0 A \(saturation\): it must be finite and > 0"),
])
def test_motor_constants_the_inversion_cannot_use_are_refused_by_name(field, column, value, message):
    model = load_model()
    getattr(model, field)[2, column] = value
    with pytest.raises(ModelError, match=rf"^actuator 'm3' has {message}"):
        controllers.Robot(model)


@pytest.mark.parametrize("kind", ["motor", "position"])
def test_other_actuators_are_refused_and_attach_motors_makes_them_run(tmp_path, kind):
    path = _arm7_with(tmp_path, kind)
    with pytest.raises(ModelError, match=r"actuator 'm1' is not a <dcmotor>.*--attach-motors"):
        controllers.Robot(load_model(path))
    sheet = tmp_path / "motors.toml"
    sheet.write_text(MAXON + "\n[joint.j7]\ngear = 100\n")
    run = run_reach("geometric", source=ModelSource(path=path, motors_file=sheet))
    model = build_model(path, motors=load_datasheet(sheet))
    assert model.actuator_gear[:, 0].tolist() == [156.0] * 6 + [100.0]
    assert run.summary["max_tip_error_m"] < 1e-4 and run.summary["saturated_steps"] == 0
    # the same arm as the shipped arm7, whose motors are these (but for j7's gear)
    np.testing.assert_array_equal(model.actuator_gainprm[:6], load_model(ARM7).actuator_gainprm[:6])


@pytest.mark.parametrize("joint, kind", [('type="ball"', "ball"), ('type="free"', "free")])
def test_joints_that_are_not_hinges_are_named(tmp_path, joint, kind):
    path = _mjcf(tmp_path, joint=joint)
    with pytest.raises(ModelError, match=f"joint 'j0' is a {kind} joint"):
        run_reach("velocity", source=ModelSource(path=path), duration_s=0.01)


def test_slide_joints_are_driven(tmp_path):
    """Slides are kept (a 1-dof joint whose J column MuJoCo gives): the run tracks the reach."""
    path = _mjcf(tmp_path, joint='type="slide" axis="0 1 0"')
    assert run_reach("velocity", source=ModelSource(path=path)).summary["max_tip_error_m"] < 1e-3


def test_a_slide_joint_outside_its_range_is_named_in_metres(tmp_path):
    from arm4dof.envs.core.model_reach import require_inside
    from arm4dof.envs.core.task import UnreachableTargetError

    robot = controllers.Robot(load_model(_mjcf(tmp_path, joint='type="slide" axis="0 1 0" range="-0.2 0.2"')), site="tip")
    with pytest.raises(UnreachableTargetError, match=r"puts joint 'j0' at 0.5 m, outside its range \[-0.2, 0.2\] m"):
        require_inside(robot, np.array([0.5, 1.0, -0.5]), "the start point")


def test_missing_sites_are_named(tmp_path):
    with pytest.raises(ModelError, match="no site"):
        run_reach("velocity", source=ModelSource(path=_mjcf(tmp_path, site=False)), duration_s=0.01)
    with pytest.raises(ModelError, match=r"unknown site 'H'; the model has sites \['tip'\]"):
        run_reach("velocity", source=ModelSource(path=_mjcf(tmp_path), site="H"), duration_s=0.01)


def test_out_of_reach_target_and_bad_files(tmp_path):
    with pytest.raises(UnreachableTargetError, match=r"end point \[5.0, 0.0, 0.0\] m is out of reach"):
        run_reach("velocity", end_m=(5.0, 0.0, 0.0), duration_s=0.01)
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body>")
    with pytest.raises(ModelFileError, match="bad.xml"):
        run_reach("velocity", source=ModelSource(path=bad))
    with pytest.raises(ModelFileError, match="not found"):
        run_reach("velocity", source=ModelSource(path=tmp_path / "nope.xml"))


@pytest.mark.parametrize("text, match", [
    ("[default]\nresistance_ohm = -1.0\n", r"default.resistance_ohm must be a finite number > 0"),
    ("[default]\nohms = 1.0\n", r"m.toml: unknown key 'default.ohms'; allowed: resistance_ohm"),
    ("[default]\nresistance_ohm = 1.0\n", r"joint 'j0' has no torque_constant_nm_per_a"),
    (MAXON + "[joint.elbow]\ngear = 3\n", r"no joint 'elbow'"),
    ("[default\n", "not valid TOML"),
    (MAXON.replace("0.0603", "1e-300").replace("0.0604", "1e-300"),  # K = sqrt(Kt Ke) underflows to 0 in MuJoCo
     r"m.toml: joint 'j0': .*motor constant K must be positive"),
    (MAXON.replace("gear = 156", "gear = 1e200"),  # N^2 I overflows: "S holds NaN or inf" named no input
     r"m.toml: joint 'j0': its values at the joint .* are not finite with gear N = 1e\+200"),
])
def test_malformed_datasheets_are_named(tmp_path, text, match):
    sheet = tmp_path / "m.toml"
    sheet.write_text(text)
    with pytest.raises(ConfigFileError, match=match):
        ModelSource(path=_mjcf(tmp_path, actuator="motor"), motors_file=sheet).build()


def test_default_reach_of_a_foreign_model(capsys):
    """0.2 m along (1, 1, -1)/sqrt 3 from the tip at keyframe "home", in 1 s, from rest (b = 0)."""
    assert main(["run", "--model", str(ARM7), "--controller", "geometric", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    model = load_model(ARM7)
    data = mujoco.MjData(model)
    data.qpos[:] = model.key_qpos[0]
    mujoco.mj_kinematics(model, data)
    x0 = data.site_xpos[0]
    reach = out["reach"]
    np.testing.assert_allclose(reach["start_m"], x0, atol=1e-15)
    np.testing.assert_allclose(np.subtract(reach["end_m"], x0), 0.2 * np.array([1, 1, -1]) / np.sqrt(3), atol=1e-15)
    assert reach["bump_m"] == [0.0, 0.0, 0.0] and reach["duration_s"] == 1.0
    assert out["max_tip_error_m"] < 1e-4 and out["provenance"]["site"] == "H"
    assert len(out["q_final_rad"]) == 7
    capsys.readouterr()
    # extended_jacobian's default synergy has n - 3 rows on any arm (it stopped with "needs 4" before)
    assert main(["run", "--model", str(ARM7), "--controller", "extended_jacobian", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = out["provenance"]["controller_options"]["constraint"]["matrix"]
    assert np.shape(rows) == (4, 7)
    assert out["max_tip_error_m"] < 1e-4 and out["saturated_steps"] == 0  # the old chained rows: 385 mm
    assert main(["run", "--model", "assets/panda.xml", "--controller", "extended_jacobian", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["max_tip_error_m"] < 1e-4 and out["saturated_steps"] == 0


@pytest.mark.parametrize("path, site", [(ARM7, None), (Path("assets/panda.xml"), "flange")])
def test_default_synergy_holds_the_joints_a_pivoted_qr_picks_last(path, site):
    """extended_jacobian's default rows on n > 4 joints hold the n - 3 joints that scipy's column-pivoted QR
    of J(q^0) (an independent implementation) leaves after its first three, about the home pose."""
    import scipy.linalg

    from arm4dof.controllers.synergy_constraint import default_synergy, held_joints

    robot = controllers.Robot(load_model(path), site=site or "H")
    rng = np.random.default_rng(3)
    for q in [robot.model.key_qpos[0]] + [rng.uniform(-1.5, 1.5, 7) for _ in range(5)]:
        data = mujoco.MjData(robot.model)
        data.qpos[:] = q
        mujoco.mj_forward(robot.model, data)
        jac = np.zeros((3, 7))
        mujoco.mj_jacSite(robot.model, data, jac, None, robot.site_id)
        pivots = scipy.linalg.qr(jac, pivoting=True, mode="r")[1]
        assert held_joints(robot, q).tolist() == sorted(pivots[3:].tolist())
    synergy = default_synergy(robot)
    held = held_joints(robot, robot.model.key_qpos[0])
    np.testing.assert_array_equal(synergy.matrix, np.eye(7)[held])
    np.testing.assert_array_equal(synergy.offset, robot.model.key_qpos[0][held])


def test_cli_reach_flags_task_file_and_start_rule(tmp_path, capsys):
    task = tmp_path / "reach.toml"
    task.write_text("[reach]\nend_m = [1.1, 0.8, 1.0]\nduration_s = 0.5\n")
    assert main(["run", "--controller", "velocity", "--task", str(task), "--start", "rest", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["reach"]["end_m"] == [1.1, 0.8, 1.0] and out["duration_s"] == 0.5 and out["start"] == "rest"
    assert main(["run", "--controller", "velocity", "--task", str(task), "--duration-s", "0.2",
                 "--start=1.0,1.0,1.0", "--start-rule", "rest", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["duration_s"] == 0.2 and out["reach"]["start_m"] == [1.0, 1.0, 1.0] and out["start"] == "rest"
    assert main(["run", "--controller", "velocity", "--start", "rest", "--start-rule", "consistent"]) == 2
    assert "disagree" in capsys.readouterr().err
    assert main(["run", "--controller", "velocity", "--end", "1,2"]) == 2
    task.write_text("[reach]\nend_m = [1.1, 0.8]\n")
    assert main(["run", "--controller", "velocity", "--task", str(task)]) == 2
    assert "reach.end_m must be a list of 3 numbers" in capsys.readouterr().err
    assert main(["run", "--controller", "velocity", "--end", "4,0,0"]) == 2
    assert "out of reach" in capsys.readouterr().err
    assert main(["run", "--controller", "velocity", "--model", str(tmp_path / "none.xml")]) == 1


def test_an_unreachable_start_is_refused_before_the_log_is_created(tmp_path, capsys):
    """A start point that inverse kinematics cannot reach is an error (exit 2) naming it, and no MCAP file
    is left behind, as for an unreachable end point."""
    log = tmp_path / "run.mcap"
    assert main(["run", "--controller", "velocity", "--start", "0.1,0.1,0.1", "--end", "0.3,0.3,0.3",
                 "--mcap", str(log), "--image-hz", "0"]) == 2
    assert "start point [0.1, 0.1, 0.1] m is out of reach" in capsys.readouterr().err
    assert not log.exists()


def test_paper_run_is_unchanged_by_the_new_flags(capsys):
    """The paper's arm without flags: no model/reach entries in the summary, eq 90's bits."""
    plain = run_reach("velocity", duration_s=0.1).summary
    again = run_reach("velocity", duration_s=0.1, start_m=(1.0, 1.0, 1.0), end_m=(1.2, 0.6, 1.1)).summary
    assert "model_file" not in plain and plain["q_final_rad"] == again["q_final_rad"]


def test_env_on_a_foreign_model_is_arm4dof_run_bit_for_bit():
    """v1 on arm7, residual mode with zero action: q(T) of ``arm4dof run --model`` (its default reach)."""
    import gymnasium as gym

    run = run_reach("geometric", source=ModelSource(path=ARM7))
    env = gym.make("arm4dof:Arm4DOF-v1", xml_file=str(ARM7), base_controller="geometric")
    obs, info = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape == (3 * 7 + 12 + 7,)
    for _ in range(100):  # T = 1 s at 100 Hz
        obs, *_ = env.step(np.zeros(7))
    assert obs[:7].tolist() == run.q_final_rad
    v0 = gym.make("arm4dof:Arm4DOF-v0", model_path=str(ARM7), site="H").unwrapped
    assert v0.bump_m == (0.0, 0.0, 0.0) and v0.action_space.shape == (7,)
    with pytest.raises(ModelError, match="unknown site 'tip'"):
        gym.make("arm4dof:Arm4DOF-v0", model_path=str(ARM7), site="tip")


def test_campaign_spec_with_a_model_path_runs_its_default_reach():
    import tomllib

    from arm4dof.errors import SpecError
    from arm4dof.experiments.campaign.batch_runner import run_chunk
    from arm4dof.experiments.campaign.dataset import flatten_row
    from arm4dof.experiments.campaign.spec import parse_spec

    spec = parse_spec(tomllib.loads(f'[campaign]\nmodel = "{ARM7}"\n[sweep]\ncontroller = "geometric"\n'
                                    'duration_s = [0.5, 1.0]\n'))
    runs = list(spec.runs)
    one = run_reach("geometric", source=ModelSource(path=ARM7)).summary
    assert runs[1].model_file == str(ARM7) and list(runs[1].start_m) == one["reach"]["start_m"]
    rows = run_chunk(runs, nthread=1)
    assert rows[1]["max_tip_error_m"] == one["max_tip_error_m"] and rows[1]["q_final_rad"] == one["q_final_rad"]
    flat = flatten_row(rows[1])
    assert flat["q_final_rad_7"] == one["q_final_rad"][6] and flat["model_file"] == str(ARM7)
    with pytest.raises(SpecError, match="campaign.model 'nope.xml': model file not found"):
        parse_spec(tomllib.loads('[campaign]\nmodel = "nope.xml"\n[sweep]\ncontroller = "geometric"\n'))
    with pytest.raises(SpecError, match=r"sweep.w must be a list of 7 numbers"):
        parse_spec(tomllib.loads(f'[campaign]\nmodel = "{ARM7}"\n[sweep]\ncontroller = "velocity"\nw = [1, 1, 1, 1]\n'))


def test_model_facts_with_attached_motors_are_the_shipped_ones(tmp_path, capsys):
    """``arm4dof model --attach-motors``: the maxon sheet on the shipped arm gives its facts (eq 12 included)
    but for the motors' names."""
    sheet = tmp_path / "maxon.toml"
    sheet.write_text(MAXON)
    assert main(["model", "--json"]) == 0
    shipped = json.loads(capsys.readouterr().out)
    assert main(["model", "--json", "--attach-motors", str(sheet)]) == 0
    attached = json.loads(capsys.readouterr().out)
    for motor in shipped["motors"] + attached["motors"]:
        motor.pop("name")
    assert attached == shipped


def test_campaign_on_a_model_fails_only_the_run_whose_start_is_out_of_reach(tmp_path):
    """One unreachable start_m fails its own run, not its chunk's others (rt17 finding 2); a logged run on a
    model without site H records the model's site (rt17 finding 1)."""
    import tomllib

    from arm4dof.experiments.campaign.batch_runner import run_chunk
    from arm4dof.experiments.campaign.spec import parse_spec

    spec = parse_spec(tomllib.loads('[campaign]\nmodel = "assets/panda.xml"\nmcap = 2\n[sweep]\n'
                                    'controller = "geometric"\nduration_s = 0.05\n'
                                    'start_m = [[9, 9, 9], [0.3, 0.0, 0.59]]\n'))
    rows = run_chunk(list(spec.runs), nthread=1, mcap_dir=str(tmp_path))
    assert [r["status"] for r in rows] == ["failed", "ok"]
    assert "start point [9.0, 9.0, 9.0]" in rows[0]["error"] and rows[1]["error"] in (None, "")
    assert rows[1]["mcap_file"] and np.isfinite(rows[1]["max_tip_error_m"])
    from arm4dof.envs.logs.mcap_io import metadata_of

    logged = metadata_of(rows[1]["mcap_file"])["arm4dof"]
    assert json.loads(logged["bump_m"]) == [0.0, 0.0, 0.0]  # eq 90's b is 0 off the paper's arm


def test_resume_refuses_a_dataset_of_a_changed_model(tmp_path):
    """rt17 finding 3: the runs of a model file that changed between the kill and --resume are not mixed."""
    import shutil
    import tomllib

    from arm4dof.errors import OutputDirError
    from arm4dof.experiments.campaign.driver import run_campaign
    from arm4dof.experiments.campaign.spec import parse_spec

    model = tmp_path / "arm7.xml"
    shutil.copy(ARM7, model)
    text = f'[campaign]\nmodel = "{model}"\n[sweep]\ncontroller = "geometric"\nduration_s = [0.02, 0.03]\n'
    run_campaign(parse_spec(tomllib.loads(text)), out_dir=tmp_path / "out", workers=0, bar=False)
    model.write_text(model.read_text().replace('armature="', 'armature="1'), encoding="utf-8")
    with pytest.raises(OutputDirError, match="another model"):
        run_campaign(parse_spec(tomllib.loads(text)), out_dir=tmp_path / "out", workers=0, resume=True, bar=False)


def test_reach_inputs_refused_before_any_ik():
    """rt17 findings 4-6 and 12: human ranges only on the paper arm; a start outside a range named by joint;
    a wrong-shaped or non-numeric point a UsageError (not a numpy error); no inf in the out-of-reach text."""
    import gymnasium as gym

    from arm4dof.assets.build import build_model
    from arm4dof.envs.core.model_reach import model_reach, require_inside, require_reachable
    from arm4dof.envs.core.task import UnreachableTargetError
    from arm4dof.errors import ModelError, UsageError

    with pytest.raises(ModelError, match="joint_limits='human' is the paper's arm"):
        build_model("assets/panda.xml", joint_limits="human")
    panda = controllers.Robot(build_model("assets/panda.xml"), site="flange")
    outside = panda.model.qpos0.copy()
    outside[3] = -5.02  # beyond q4's range
    with pytest.raises(UnreachableTargetError, match=r"puts joint 'q4' at -5.02\d* rad, outside its range"):
        require_inside(panda, outside, "the start point")
    # Newton from the keyframe reaches (-0.5, 0, 0.3) with q4 at -5.02 rad; the retries find angles inside the ranges
    q0 = np.asarray(model_reach(panda, paper=False, start_m=(-0.5, 0.0, 0.3))["q0_rad"])
    lim = panda.limits
    assert np.all((q0 >= lim.low_rad) | ~lim.limited) and np.all((q0 <= lim.high_rad) | ~lim.limited)
    for bad in ((1, 2), "abc", (1, 1, 1, 1), (np.nan, 0, 0)):
        with pytest.raises(UsageError):
            model_reach(panda, paper=False, start_m=bad)
    with pytest.raises(UsageError, match="end_m"):
        gym.make("arm4dof:Arm4DOF-v0", end_m=(1, 2)).reset()
    with pytest.raises(UnreachableTargetError, match=r"it is 1e\+300 m from the base"):
        require_reachable(panda, (1e300, 0.0, 0.0))


def test_env_attaches_motors_from_a_datasheet(tmp_path):
    """rt17 finding 10 (env part): ``attach_motors`` in v0 and v1; the maxon sheet on the shipped arm gives the
    shipped arm's actuators, so the first observation after reset is the same."""
    import gymnasium as gym

    from arm4dof.errors import InputFileError

    sheet = tmp_path / "maxon.toml"
    sheet.write_text(MAXON)
    for env_id in ("arm4dof:Arm4DOF-v0", "arm4dof:Arm4DOF-v1"):
        plain, attached = gym.make(env_id), gym.make(env_id, attach_motors=str(sheet))
        np.testing.assert_array_equal(attached.unwrapped.model.actuator_gear, plain.unwrapped.model.actuator_gear)
        np.testing.assert_array_equal(attached.reset(seed=0)[0], plain.reset(seed=0)[0])
        with pytest.raises(InputFileError, match="cannot be read"):  # the sheet is read, not ignored
            gym.make(env_id, attach_motors=str(tmp_path / "nope.toml"))


def test_campaign_attaches_motors_to_a_model_with_other_actuators(tmp_path):
    """``[campaign] attach_motors``: a model with <motor> actuators is refused alone and runs with the
    datasheet, whose gears the runs' model carries; the dataset and the provenance name the sheet; a missing
    sheet is refused when the spec is parsed, naming the key."""
    import json
    import tomllib

    import pyarrow.parquet as pq

    from arm4dof.experiments.campaign.driver import run_campaign
    from arm4dof.experiments.campaign.spec import parse_spec
    from arm4dof.experiments.campaign.spec_values import SpecError

    path, sheet = _arm7_with(tmp_path, "motor"), tmp_path / "motors.toml"
    sheet.write_text(MAXON + "\n[joint.j7]\ngear = 100\n")
    body = '[sweep]\ncontroller = "geometric"\nduration_s = 1.0\n'
    with pytest.raises(SpecError, match="campaign.model.*not a <dcmotor>"):
        parse_spec(tomllib.loads(f'[campaign]\nmodel = "{path}"\n{body}'))
    with pytest.raises(SpecError, match=r"campaign.attach_motors '.*nope.toml'"):
        parse_spec(tomllib.loads(f'[campaign]\nmodel = "{path}"\nattach_motors = "{tmp_path}/nope.toml"\n{body}'))
    with pytest.raises(SpecError, match="attach_motors must be a non-empty string"):
        parse_spec(tomllib.loads(f'[campaign]\nmodel = "{path}"\nattach_motors = 3\n{body}'))
    spec = parse_spec(tomllib.loads(f'[campaign]\nmodel = "{path}"\nattach_motors = "{sheet}"\n{body}'))
    assert spec.runs[0].model_source().build()[0].actuator_gear[:, 0].tolist() == [156.0] * 6 + [100.0]
    run_campaign(spec, out_dir=tmp_path / "out", workers=0, bar=False)
    table = pq.read_table(tmp_path / "out" / "runs").to_pylist()
    assert [r["status"] for r in table] == ["ok"] and table[0]["attach_motors"] == str(sheet)
    assert table[0]["max_tip_error_m"] < 1e-3
    meta = json.loads(pq.read_schema(next((tmp_path / "out" / "runs").rglob("*.parquet"))).metadata[b"arm4dof"])
    assert [m["gear"] for m in meta["motors"]] == [156.0] * 6 + [100.0]
    assert "motors " + str(sheet) in (tmp_path / "out" / "summary.md").read_text()


def test_the_reach_range_is_searched_once_per_geometry(monkeypatch) -> None:
    """Models that differ only in their motors (a campaign's motor_scale) share one search of the reach range;
    another joint range is another geometry, searched again."""
    from arm4dof.controllers import reach_range as search_module
    from arm4dof.experiments.campaign.batch_runner import scaled_model

    monkeypatch.setattr(search_module, "_REACH_RANGES", {})
    calls = []
    search = search_module._distance_range
    monkeypatch.setattr(search_module, "_distance_range", lambda *args: calls.append(args) or search(*args))
    ranges = [controllers.Robot(scaled_model(scale)).reach_range_m for scale in (1.0, 0.5, 3.0)]
    assert len(calls) == 1 and ranges[0] == ranges[1] == ranges[2]
    limited = controllers.Robot(scaled_model(1.0, ModelSource(joint_limits="human")))
    assert limited.reach_range_m != ranges[0] and len(calls) == 2


@pytest.mark.parametrize("flag", ["--model", "--task", "--attach-motors"])
def test_the_log_may_not_overwrite_an_input_file(tmp_path, capsys, flag):
    """--mcap naming the run's own model, task file or motor datasheet is refused (exit 2) before anything is
    written: the input file keeps its bytes."""
    source = tmp_path / "input.file"
    text = b"[reach]\nduration_s = 0.01\n"  # a valid task file (the task is read first); refused before any use
    source.write_bytes(text)
    assert main(["run", "--controller", "velocity", "--duration-s", "0.01", "--image-hz", "0", flag, str(source),
                 "--mcap", str(source)]) == 2
    assert f"--mcap {source} is the same file as {flag} {source}" in capsys.readouterr().err
    assert source.read_bytes() == text


def test_a_run_that_diverges_says_so_and_exits_1(tmp_path, capsys):
    """A reach the arm cannot follow (a bump of 10^6 m) makes the simulation diverge: the summary's metrics are NaN
    and it has a diverged row, stderr says so, and the exit status is 1, not 0."""
    task = tmp_path / "far.toml"
    task.write_text("[reach]\nbump_m = [1e6, 0, 0]\n")
    assert main(["run", "--controller", "velocity", "--duration-s", "0.1", "--task", str(task)]) == 1
    out, err = capsys.readouterr()
    assert "yes: every metric is NaN" in out and "nan" in out
    assert "arm4dof run: error: the simulation diverged" in err

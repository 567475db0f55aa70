"""Model-side edges of foreign arms: a negative gear ratio, and arms of fewer than three joints.

Truth: MuJoCo's dcmotor applies N K i at the joint for any sign of N (so |N| K i_max bounds the joint
torque); the same arm with +156 and -156 on every joint reaches equally well (the controllers invert the
motor, sign included). An arm of two hinges has a 3 x 2 tip Jacobian, whose span is two directions.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.assets.build import ModelSource
from arm4dof.controllers.dynamics import Covariant
from arm4dof.errors import Arm4dofError, ModelError
from arm4dof.experiments.model_facts import model_facts
from arm4dof.experiments.reach import run_reach

ARM7 = Path("tests/models/arm7.xml")
K = math.sqrt(0.0603 * 0.0604)  # arm7's motors: maxon RE 40, K = sqrt(Kt Ke) [N m/A]


def _arm7_geared(tmp_path: Path, gear: int) -> Path:
    path = tmp_path / f"arm7_{gear}.xml"
    path.write_text(ARM7.read_text().replace('gear="156"', f'gear="{gear}"'))
    return path


def test_a_negative_gear_gives_a_positive_torque_limit_and_eq12_margin(tmp_path):
    path = _arm7_geared(tmp_path, -156)
    robot = controllers.Robot(load_model(path))
    np.testing.assert_allclose(robot.joint_torque_limit_nm, 156 * K * 5.0, rtol=1e-12)
    np.testing.assert_allclose(robot.motor_constants["torque_limit_nm"], 156 * K * 5.0, rtol=1e-12)
    assert Covariant(robot).controllability(samples=200, iters=5).holds
    facts = model_facts(load_model(path), path=path)
    for row in facts["motors"]:
        assert row["torque_limit_joint_nm"] == pytest.approx(156 * K * 5.0)
        assert row["stall_torque_joint_nm"] == pytest.approx(156 * K * 48.0 / 1.16)
        assert row["no_load_speed_joint_rad_s"] == pytest.approx(48.0 / (K * 156))


def test_a_negative_gear_reaches_as_the_positive_one(tmp_path):
    plus = run_reach("velocity", source=ModelSource(path=_arm7_geared(tmp_path, 156)), keep_trace=False)
    minus = run_reach("velocity", source=ModelSource(path=_arm7_geared(tmp_path, -156)), keep_trace=False)
    assert minus.summary["saturated_steps"] == plus.summary["saturated_steps"] == 0
    assert minus.summary["max_tip_error_m"] < 1e-4


def test_an_arm_of_two_hinges_gets_a_reach_or_a_typed_error(tmp_path):
    link = ('<body name="b{i}" pos="{pos}"><joint name="j{i}" type="hinge" axis="{axis}"/>'
            '<inertial pos="0.5 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>{inner}</body>')
    inner = link.format(i=2, pos="1 0 0", axis="0 1 0", inner='<site name="tip" pos="1 0 0"/>')
    motors = "".join(f'<dcmotor joint="j{i}" gear="100" resistance="1" motorconst="0.05" ctrlrange="-24 24" '
                     'saturation="0 5 0"/>' for i in (1, 2))
    path = tmp_path / "two.xml"
    path.write_text(f'<mujoco><worldbody>{link.format(i=1, pos="0 0 0", axis="0 0 1", inner=inner)}</worldbody>'
                    f'<actuator>{motors}</actuator><keyframe><key qpos="0.3 0.4"/></keyframe></mujoco>')
    try:
        run = run_reach("velocity", source=ModelSource(path=path), keep_trace=False)
    except Arm4dofError:
        return  # a typed refusal (the end is out of the surface the tip moves on) is fine
    assert run.summary["max_tip_error_m"] < 1e-3


@pytest.mark.parametrize("extra, match", [
    ('<equality><joint name="couple" joint1="j6" joint2="j7"/></equality>', r"equality constraint 'couple'"),
    ('<tendon><fixed name="t" range="-0.01 0.01"><joint joint="j2" coef="1"/><joint joint="j3" coef="1"/>'
     '</fixed></tendon>', r"tendon 't' has a range"),
])
def test_constraints_the_criteria_cannot_honour_are_refused_by_name(tmp_path, extra, match):
    """An equality constraint or a tendon's range adds constraint forces the criteria neither plan for nor
    compensate (the velocity run on arm7 so missed the tip by 70 mm and 65 mm)."""
    path = tmp_path / "arm7_constrained.xml"
    path.write_text(ARM7.read_text().replace("</actuator>", "</actuator>" + extra))
    with pytest.raises(ModelError, match=match):
        controllers.Robot(load_model(path))


def test_a_free_tendon_is_no_constraint(tmp_path):
    path = tmp_path / "arm7_tendon.xml"
    path.write_text(ARM7.read_text().replace(
        "</actuator>", '</actuator><tendon><fixed name="t"><joint joint="j2" coef="1"/></fixed></tendon>'))
    controllers.Robot(load_model(path))


@pytest.mark.parametrize("extra, match", [
    ('cogging="0.005 12 0"', r"cogging torque \(amplitude 0.005 N m"),
    ('thermal="4.65 0 41.6 0.0039 25 25"', r"a thermal model \(thermal resistance 4.65 K/W"),
    ('lugre="1 0.001 0.002 0.003 0.5"', r"LuGre friction \(bristle stiffness 1 N m/rad"),
    ('saturation="0 5 2000"', r"a current-rate limit \(2000 A/s"),
    ('delay="0.002" nsample="4"', r"a control delay \(0.002 s: its voltage acts 2 steps late"),
])
def test_motor_physics_the_inversion_ignores_is_refused_by_name(tmp_path, extra, match):
    """The motor inversion (eqs 9-11) is that of a motor with a constant R, no cogging, no friction state and
    no limit on di/dt, whose voltage acts at once. MuJoCo's dcmotor can model each; the inversion would ignore them
    without a word (the paper's velocity reach then ends 0.30 mm off with cogging and 0.16 mm off with LuGre
    friction, against 0.002 mm; a copy of the arm's file, its reach 0.2 m from the keyframe, ends 0.045 mm off
    with a 2 ms actuator delay, against 0.0016 mm)."""
    path = tmp_path / "arm7_motor.xml"
    text = ARM7.read_text()
    assert 'saturation="0 5 0"' in text
    path.write_text(text.replace('saturation="0 5 0"', extra if extra.startswith("saturation") else
                                 'saturation="0 5 0" ' + extra, 1))
    with pytest.raises(ModelError, match=r"actuator '\w+' has " + match):
        controllers.Robot(load_model(path))

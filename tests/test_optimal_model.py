"""The symbolic covariant model of ``arm4dof optimal`` against MuJoCo, and its quadrature against exact integrals."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

pytest.importorskip("casadi")

from arm4dof.controllers import Robot  # noqa: E402
from arm4dof.errors import ModelError  # noqa: E402
from arm4dof.experiments.optimal.costs import gauss_points, torque_rate  # noqa: E402
from arm4dof.experiments.optimal.model import SymbolicArm  # noqa: E402


@pytest.mark.parametrize("which", ["arm", "planar3", "arm7"])
def test_mass_bias_passive_tip_and_jacobian_match_mujoco(which, request):
    model = request.getfixturevalue(which)
    robot = Robot(model)
    arm, data = SymbolicArm(robot), mujoco.MjData(model)
    rng = np.random.default_rng(1)
    mass, jac = np.zeros((model.nv, model.nv)), np.zeros((3, model.nv))
    for _ in range(30):
        q, qd, qdd = rng.uniform(-3, 3, model.nv), rng.uniform(-6, 6, model.nv), rng.uniform(-20, 20, model.nv)
        data.qpos[:], data.qvel[:], data.qacc[:] = q, qd, qdd
        mujoco.mj_inverse(model, data)  # qfrc_inverse = M qacc + qfrc_bias - qfrc_passive
        mujoco.mj_fullM(model, data, mass)
        mujoco.mj_jacSite(model, data, jac, None, robot.site_id)
        assert np.abs(np.array(arm.mass(q)) - mass).max() < 1e-9
        assert np.abs(np.array(arm.bias(q, qd)).ravel() - data.qfrc_bias).max() < 1e-9
        assert np.abs(-arm.damping * qd - data.qfrc_passive).max() < 1e-9
        assert np.abs(np.array(arm.torque(q, qd, qdd)).ravel() - data.qfrc_inverse).max() < 1e-9
        assert np.abs(np.array(arm.tip(q)).ravel() - data.site_xpos[robot.site_id]).max() < 1e-12
        assert np.abs(np.array(arm.tip_jacobian(q)) - jac).max() < 1e-12


def test_rotor_terms_come_from_the_dcmotor(arm):
    """MuJoCo 4 keeps a dcmotor's rotor inertia and friction on the actuator, reflected by gear^2."""
    robot = Robot(arm)
    sym = SymbolicArm(robot)
    assert np.allclose(sym.armature, 156**2 * 1.42e-5) and np.allclose(sym.damping, 156**2 * 5.24e-6)
    assert not arm.dof_armature.any()


@pytest.mark.parametrize("option, body, joint, named", [
    ("", "", 'stiffness="3"', "springs"),
    ("", 'gravcomp="1"', "", "gravity compensation"),
    ('<option density="1.2" viscosity="0.001"/>', "", "", "fluid forces"),
    ('<option wind="1 0 0"/>', "", "", "fluid forces"),
    ("", "", 'range="-1 1" limited="true"', "joint limits"),
])
def test_what_the_model_leaves_out_is_refused_by_name(option, body, joint, named):
    model = mujoco.MjModel.from_xml_string(_ONE_JOINT.format(option=option, body=body, joint=joint))
    with pytest.raises(ModelError, match=named):
        SymbolicArm(Robot(model))


def test_contacts_are_refused():
    xml = _ONE_JOINT.format(option="", body="", joint="").replace(
        '<site name="H"', '<geom type="sphere" size="0.1" pos="1 0 0"/><site name="H"')
    with pytest.raises(ModelError, match="contacts"):
        SymbolicArm(Robot(mujoco.MjModel.from_xml_string(xml)))


_ONE_JOINT = """<mujoco>{option}<worldbody><body {body}><joint name="j" type="hinge" axis="0 1 0" {joint}/>
<inertial pos="0.5 0 0" mass="1" diaginertia="0.1 0.1 0.1"/><site name="H" pos="1 0 0"/></body></worldbody>
<actuator><dcmotor joint="j" resistance="1" motorconst="0.1" saturation="0 5 0" ctrlrange="-48 48"/></actuator></mujoco>"""


def test_gauss_quadrature_is_exact_to_degree_five():
    times, weights = gauss_points(7, 1.3)
    for degree in range(6):
        assert np.sum(weights * times**degree) == pytest.approx(1.3 ** (degree + 1) / (degree + 1), rel=1e-13)
    assert np.sum(weights * times**6) != pytest.approx(1.3**7 / 7, rel=1e-9)  # and not beyond


def test_torque_rate_differentiates_a_quadratic_exactly():
    times, _ = gauss_points(5, 1.0)
    tau = np.stack([3 * times**2 - times + 2, -times**2 + 4 * times])  # two "torques" quadratic in t
    rate = np.array(torque_rate(tau, 0.2))
    assert np.abs(rate - np.stack([6 * times - 1, -2 * times + 4])).max() < 1e-10

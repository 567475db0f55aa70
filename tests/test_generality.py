"""The same controllers on a second model (the 7-DOF test arm) and on singular/unreachable targets.

arm7 (tests/models/arm7.xml) is used rather than planar3: the controllers track a
3-D site, and a planar arm's J has a zero row, so J W^-1 J^T is always singular there.
On arm7 the start pose is a bent one of our choosing, and the velocity/acceleration
weights are S = diag M(q_start) (the paper's diag a_ab(q0) at the initial pose): the
default S = diag M(qpos0) is degenerate on arm7 because qpos0 is the straight pose,
where the four z-axis joints carry ~1e-12 kg m^2 and W = w w^T + S is near singular.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.controllers.base import Reference
from arm4dof.controllers.errors import ControllerInputError, SingularJacobianError
from arm4dof.controllers.synergy_constraint import LinearSynergy, finger_coupling
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.state import State
from arm4dof.controllers.weights import model_s, synergy_weight
from arm4dof.envs.core import ReachTask, Trace, simulate
from arm4dof.envs.core.trajectory import HumanLikeReach

#: A bent arm7 pose, on the synergy manifold below (q3 = q5 = q7 = 0, q6 = -(2/3) q4).
ARM7_START = np.array([0.3, 0.9, 0.0, -0.9, 0.0, 0.6, 0.0])


def arm7_synergy() -> LinearSynergy:
    """l = n - 3 = 4 linear constraints for the extended Jacobian on arm7."""
    a = np.zeros((4, 7))
    a[0, 2] = a[1, 4] = a[2, 6] = 1.0  # the forearm/wrist twists stay at 0
    a[3, 5], a[3, 3] = 1.0, 2.0 / 3.0  # q6 = -(2/3) q4, a finger-like coupling
    return LinearSynergy(matrix=a, offset=np.zeros(4))


def rollout(model: mujoco.MjModel, name: str, reach: HumanLikeReach, q0: np.ndarray, duration_s: float,
            **options) -> Trace:
    """Run controller ``name`` on ``reach`` from ``q0`` at the consistent start velocity."""
    ctl = controllers.make(name, Robot(model), **options)
    task = ReachTask(timestep_s=model.opt.timestep, start_m=reach.start_m, end_m=reach.end_m,
                     duration_s=reach.duration_s, horizon_s=duration_s, q0_rad=q0, bump_m=reach.bump_m)
    return simulate(ctl, task)


def arm7_options(robot: Robot, name: str) -> dict:
    if name in ("velocity", "acceleration"):
        return {"weights": synergy_weight(model_s(robot, ARM7_START), np.ones(7))}
    if name == "extended_jacobian":
        return {"constraint": arm7_synergy()}
    return {}


@pytest.mark.parametrize("name", sorted(set(controllers.CONTROLLERS) - {"energy"}))  # kappa = 0: 4.8 mm
def test_controllers_drive_the_7dof_arm_within_1_mm(arm7, name):
    robot = Robot(arm7)
    data = mujoco.MjData(arm7)
    data.qpos[:] = ARM7_START
    mujoco.mj_forward(arm7, data)
    start = data.site_xpos[robot.site_id].copy()
    reach = HumanLikeReach(start_m=start, end_m=start + np.array([0.1, -0.1, 0.05]), duration_s=1.0,
                           bump_m=(0.0, 0.2, -0.1))
    ro = rollout(arm7, name, reach, ARM7_START, 1.0, **arm7_options(robot, name))
    assert ro.q_rad.shape == (1001, 7)
    assert ro.tip_error_m.max() < 1e-3, f"max tip error {ro.tip_error_m.max():.3e} m"
    assert not ro.saturated.any()
    lo, hi = arm7.actuator_ctrlrange.T
    assert np.all((ro.voltage_v >= lo) & (ro.voltage_v <= hi))
    np.testing.assert_allclose(ro.tip_m[-1], reach.end_m, atol=1e-3)
    if name == "extended_jacobian":  # the synergy held along the way
        assert np.abs(np.einsum("ln,kn->kl", arm7_synergy().matrix, ro.q_rad)).max() < 1e-3


# ---------------------------------------------------------------- singular and unreachable targets

#: The paper's arm reaches at most 1 + sqrt(2) m: segment 4 is always normal to segment 3, and
#: |tip|^2 = 3 - 2 sin q3 + 2 sin q4 cos q3 <= 3 + 2 sqrt(2). A target there is a stretched, singular pose.
BOUNDARY_M = (1.0 + np.sqrt(2.0)) / np.sqrt(3.0) * np.ones(3)
CASES = {
    "singular": HumanLikeReach(end_m=BOUNDARY_M, bump_m=(0.0, 0.0, 0.0)),
    "unreachable": HumanLikeReach(end_m=(5.0, 0.0, 0.0), bump_m=(0.0, 0.0, 0.0)),
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("name", sorted(controllers.CONTROLLERS))
def test_singular_and_unreachable_targets_stay_bounded_and_flagged(arm, name, case):
    reach = CASES[case]
    try:
        ro = rollout(arm, name, reach, np.zeros(4), 1.2)
    except SingularJacobianError as exc:  # the extended Jacobian may refuse, by design
        assert name == "extended_jacobian" and "det J_EXT" in str(exc)
        return
    assert np.all(np.isfinite(ro.q_rad)) and np.all(np.isfinite(ro.voltage_v))
    assert np.all(np.isfinite(ro.torque_nm))
    lo, hi = arm.actuator_ctrlrange.T
    assert np.all((ro.voltage_v >= lo) & (ro.voltage_v <= hi))
    assert np.all(np.abs(ro.torque_nm) <= Robot(arm).joint_torque_limit_nm + 1e-9)
    flagged = (ro.damping > 0) | ro.saturated.any(axis=1)
    assert flagged.any()
    # The flag is raised where it matters: whenever the tip is more than 1 cm off.
    off = ro.tip_error_m > 1e-2
    assert off.any()  # neither target can be tracked to the end
    assert flagged[np.argmax(off)] or flagged[:np.argmax(off) + 1].any()
    assert np.all(np.linalg.norm(ro.tip_m, axis=1) <= 1.0 + np.sqrt(2.0) + 1e-9)
    if name != "extended_jacobian":
        assert (ro.damping > 0).any(), "singularity-robust damping never switched on"


def test_extended_jacobian_refuses_an_exactly_singular_synergy(arm):
    """finger_coupling ratio 1 at q = 0: joints 3 and 4 move the tip in opposite directions, det J_EXT = 0."""
    robot = Robot(arm)
    ctl = controllers.make("extended_jacobian", robot,
                           constraint=finger_coupling(4, leader=2, follower=3, ratio=1.0))
    data = mujoco.MjData(arm)
    mujoco.mj_forward(arm, data)
    state = State.from_data(robot, data)
    ref = Reference(*(v[None] for v in HumanLikeReach()(0.0)))
    with pytest.raises(SingularJacobianError, match=r"det J_EXT"):
        ctl(state, ref)
    with pytest.raises(SingularJacobianError, match=r"dependent"):
        ctl.start_velocity(state, ref)
    # The same arm with the default ratio 2/3 is fine there.
    assert np.all(np.isfinite(controllers.make("extended_jacobian", robot)(state, ref).voltage_v))


def _batch_state(model: mujoco.MjModel, robot: Robot, q: np.ndarray) -> State:
    """The state of a batch at joint angles ``q`` ``(B, n)``, at rest."""
    from arm4dof.envs.core import BatchStepper

    stepper = BatchStepper(model, len(q), nthread=1, robot=robot)
    stepper.set_state(np.arange(len(q)), q, np.zeros_like(q))
    return stepper.state()


def test_damped_extended_jacobian_flags_and_damps_only_the_singular_member(arm):
    """on_singular="damp" (what a campaign batch uses): member 0 sits where det J_EXT = 0 (ratio 1
    at q = 0), member 1 is regular. Member 0 is flagged (damping > 0) with a finite command;
    member 1 gets exactly what it gets alone from the default controller, which still raises."""
    robot = Robot(arm)
    coupling = finger_coupling(4, leader=2, follower=3, ratio=1.0)
    q = np.array([[0.0, 0.0, 0.0, 0.0], [0.1, -0.2, 0.3, 0.3]])
    state, alone = _batch_state(arm, robot, q), _batch_state(arm, robot, q[1:])
    ref = Reference(*(np.broadcast_to(v, (2, 3)).copy() for v in HumanLikeReach()(0.3)))
    one_ref = Reference(*(v[1:] for v in (ref.x_m, ref.xd_m_s, ref.xdd_m_s2)))
    damped = controllers.make("extended_jacobian", robot, constraint=coupling, on_singular="damp")
    strict = controllers.make("extended_jacobian", robot, constraint=coupling)
    with pytest.raises(SingularJacobianError, match=r"det J_EXT = 0"):
        strict(state, ref)
    result, single = damped(state, ref), strict(alone, one_ref)
    assert np.all(np.isfinite(result.voltage_v)) and result.singular.tolist() == [True, False]
    assert 0 < result.damping[0] <= damped.pinv.max_damping**2
    np.testing.assert_array_equal(result.voltage_v[1], single.voltage_v[0])
    np.testing.assert_array_equal(result.qd_ref_rad_s[1], single.qd_ref_rad_s[0])
    start = damped.start_velocity(state, ref)
    assert np.all(np.isfinite(start))
    np.testing.assert_array_equal(start[1], strict.start_velocity(alone, one_ref)[0])
    # the damped least-squares answer: J^T (J J^T + lambda^2 I)^-1 b, not an arbitrary finite one
    j = np.concatenate([state.jac[0], coupling.matrix])
    rhs = np.concatenate([ref.lagged_velocity(arm.opt.timestep)[0], [0.0]])
    lam2 = damped._damping(j[None])[0]
    np.testing.assert_allclose(start[0], j.T @ np.linalg.solve(j @ j.T + lam2 * np.eye(4), rhs), rtol=1e-12)


def test_on_singular_is_checked_and_recorded(arm):
    robot = Robot(arm)
    with pytest.raises(ControllerInputError, match=r"on_singular must be one of \['raise', 'damp'\], got 'skip'"):
        controllers.make("extended_jacobian", robot, on_singular="skip")
    assert controllers.make("extended_jacobian", robot).options()["on_singular"] == "raise"
    assert controllers.make("extended_jacobian", robot, on_singular="damp").options()["on_singular"] == "damp"

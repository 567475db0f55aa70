"""State.from_batch (a ``mujoco.batch.Batch``) against State.from_data (``mj_*`` calls).

Two independent routes to the same numbers: from_data uses ``mj_fullM``,
``mj_jacSite`` and ``mj_jacDot``; from_batch, the builder every stepper uses, rebuilds M
from the sparse rows and J, Jdot from ``cdof`` and ``cdof_dot``. M and J agree to the bit,
Jdot (the same sums in another order) to 1e-13. Checked on the shipped arm and on
two test models (planar 3-link, 7-DOF), at random states including the time.
"""

from __future__ import annotations

import copy
import pickle

import mujoco
import numpy as np
import pytest
from mujoco.batch import Batch

from arm4dof.controllers.errors import ControllerInputError
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.state import BATCH_FIELDS, State

NSIM = 8


def _random_states(model: mujoco.MjModel, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {
        "time": rng.uniform(0.0, 100.0, NSIM),
        "qpos": rng.uniform(-np.pi, np.pi, (NSIM, model.nq)),
        "qvel": rng.uniform(-3.0, 3.0, (NSIM, model.nv)),
        "act": rng.uniform(-4.0, 4.0, (NSIM, model.na)),
    }


def _from_batch(robot: Robot, states: dict[str, np.ndarray]) -> State:
    batch = Batch(robot.model, NSIM, 2, persistent=True)
    fields = {name: batch.bind(name) for name in BATCH_FIELDS}  # all bound before the first call
    for name, value in states.items():
        fields[name][...] = value
    batch.forward()
    return State.from_batch(robot, fields)


def _from_data(robot: Robot, states: dict[str, np.ndarray], sim: int) -> State:
    data = mujoco.MjData(robot.model)
    data.time = states["time"][sim]
    data.qpos[:], data.qvel[:], data.act[:] = states["qpos"][sim], states["qvel"][sim], states["act"][sim]
    mujoco.mj_forward(robot.model, data)
    return State.from_data(robot, data)


@pytest.mark.parametrize("name", ["arm", "planar3", "arm7"])
def test_batch_and_data_builders_agree(name, request):
    model = request.getfixturevalue(name)
    robot = Robot(model)
    rng = np.random.default_rng(11)
    for _ in range(3):
        states = _random_states(model, rng)
        batched = _from_batch(robot, states)
        assert batched.batch_size == NSIM
        for sim in range(NSIM):
            single = _from_data(robot, states, sim)
            for name in State.FIELDS + ("tip_velocity_m_s",):
                got = getattr(batched, name)[sim]
                want = getattr(single, name)[0]
                assert got.shape == want.shape, name
                if name in ("jac_dot", "tip_velocity_m_s"):  # the same sums in another order (mj_jacDot, einsum)
                    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13, err_msg=name)
                else:  # M is mj_fullM's, J is mj_jacSite's, bit for bit
                    np.testing.assert_array_equal(got, want, err_msg=name)


@pytest.mark.parametrize("name", ["arm", "arm7"])
def test_a_built_states_q_and_qd_are_its_buffers_blocks(name, request):
    """q and qd (made by the state kernel) are (B, n) C-ordered views of the buffer at the layout's offsets, as
    every other field's lazy view is."""
    robot = Robot(request.getfixturevalue(name))
    state = _from_batch(robot, _random_states(robot.model, np.random.default_rng(3)))
    at, n = state.layout.offsets(NSIM), robot.nv
    for field, start in (("q", at.q), ("qd", at.qd)):
        view = getattr(state, field)
        assert view.shape == (NSIM, n) and view.flags.c_contiguous and view.flags.writeable, field
        assert np.shares_memory(view, state.buffer), field
        np.testing.assert_array_equal(view, state.buffer[start:start + NSIM * n].reshape(NSIM, n), err_msg=field)
        assert view.ctypes.data == state.buffer.ctypes.data + 8 * start, field


@pytest.mark.parametrize("name", ["arm", "planar3", "arm7"])
def test_time_is_carried_exactly(name, request):
    model = request.getfixturevalue(name)
    robot = Robot(model)
    states = _random_states(model, np.random.default_rng(5))
    states["time"] = np.array([0.0, 1e-3, 0.5, 1.0, 12.25, 1e3, 123.456, 7.0])
    batched = _from_batch(robot, states)
    np.testing.assert_array_equal(batched.time_s, states["time"])
    assert batched.time_s.shape == (NSIM,)
    assert _from_data(robot, states, 6).time_s.shape == (1,)


@pytest.mark.parametrize("name", ["arm", "planar3", "arm7"])
def test_builders_match_mujoco_independently(name, request):
    """Tip velocity and Jdot against finite differences, so both builders cannot be wrong together."""
    model = request.getfixturevalue(name)
    robot = Robot(model)
    states = _random_states(model, np.random.default_rng(2))
    batched = _from_batch(robot, states)
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = states["qpos"][0], states["qvel"][0]
    mujoco.mj_forward(model, data)
    # Tip velocity J qd against a central difference of the site position along qd.
    # Jdot against a central difference of J along qd.
    step = 1e-6
    tips, jacs = [], []
    for sign in (1.0, -1.0):
        data.qpos[:] = states["qpos"][0] + sign * step * states["qvel"][0]
        mujoco.mj_forward(model, data)
        jac = np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jac, None, robot.site_id)
        tips.append(data.site_xpos[robot.site_id].copy())
        jacs.append(jac)
    np.testing.assert_allclose(batched.tip_velocity_m_s[0], (tips[0] - tips[1]) / (2 * step), atol=1e-7)
    np.testing.assert_allclose(batched.jac_dot[0], (jacs[0] - jacs[1]) / (2 * step), atol=1e-6)
    # The mass matrix is symmetric positive definite.
    mass = batched.mass[0]
    np.testing.assert_allclose(mass, mass.T, atol=1e-14)
    assert np.all(np.linalg.eigvalsh(mass) > 0)


@pytest.mark.parametrize("name", ["arm", "arm7"])
def test_a_state_of_arrays_packs_the_buffer_a_built_state_has(name, request):
    """The buffer a kernel reads is the same for a built state and one made from its arrays."""
    model = request.getfixturevalue(name)
    robot = Robot(model)
    built = _from_batch(robot, _random_states(model, np.random.default_rng(8)))
    copied = State(**{field: getattr(built, field).copy() for field in State.FIELDS})
    offsets = robot.state_layout.offsets(NSIM)
    derived = offsets.tip_velocity_m_s  # the last field: J qd, einsum's sum order for a state of arrays
    np.testing.assert_array_equal(copied.buffer[:derived], built.buffer[:derived])
    np.testing.assert_allclose(copied.buffer[derived:], built.buffer[derived:], rtol=0, atol=1e-13)
    assert built.buffer.size == NSIM * robot.state_layout.size
    np.testing.assert_array_equal(built.buffer[offsets.qd:offsets.qd + NSIM * model.nv], built.qd.ravel())


def test_a_misshapen_state_of_arrays_is_refused_when_packed(arm):
    robot = Robot(arm)
    state = _from_batch(robot, _random_states(arm, np.random.default_rng(9)))
    broken = state.replace(jac=state.jac[:, :, :3])
    with pytest.raises(ControllerInputError, match=r"state\.jac must have shape \(8, 3, 4\)"):
        broken.buffer


@pytest.mark.parametrize("copier", [copy.deepcopy, lambda s: pickle.loads(pickle.dumps(s))], ids=["deepcopy", "pickle"])
def test_a_copied_states_fields_are_views_of_its_own_buffer(copier, arm):
    """A copy or an unpickled built state keeps its fields as views of its own buffer (q and qd come from the
    kernel already made): writing its q reaches the buffer that compiled kernels read."""
    robot = Robot(arm)
    state = _from_batch(robot, _random_states(robot.model, np.random.default_rng(4)))
    state.mass  # a field read before the copy
    clone = copier(state)
    np.testing.assert_array_equal(clone.buffer, state.buffer)
    for name in State.FIELDS:
        assert np.shares_memory(getattr(clone, name), clone.buffer), name
    clone.q[0, 0] = 42.0
    at = clone.layout.offsets(NSIM)
    assert clone.buffer[at.q] == 42.0 and state.q[0, 0] != 42.0

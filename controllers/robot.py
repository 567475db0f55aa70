"""What the controllers need to know about a model, read once from the ``MjModel``.

Nothing here assumes four joints or this particular arm: the joints, the task
site and the DC-motor actuators all come from the model. The arm must be a tree
of 1-DOF joints (hinge or slide), each driven by exactly one ``<dcmotor>`` with
a joint transmission. Slides are kept (the criteria only need a 1-DOF joint whose column of J
MuJoCo gives; their units are then m and N); ball and free joints are refused, since the
criteria, the motor inversion and the joint limits are written per scalar dof.
"""

from __future__ import annotations


import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ModelError
from .layout import layout_of
from .limits import JointLimits
from .reach_range import reach_range
from .robot_checks import check_actuators, check_constraints, check_joints

__all__ = ["MotorConstants", "Robot"]


#: Per-actuator constants of the motor inversion (eqs 9-11), one record per actuator, read by name.
#:
#: With gear N, motor constant K = sqrt(Kt Ke), resistance R, current limit i_max and
#: E = 1 - exp(-h R / L) the fraction of the current's step response reached in one
#: step h (E = 1 without inductance L), :func:`~arm4dof.controllers.motor.torque_to_voltage` reads::
#:
#:     u   = volts_per_nm tau - carry_ohm i + emf_v_per_rad_s qd      = R (tau/(N K) - (1-E) i)/E + K N qd
#:     i+  = amps_per_volt (u - emf_v_per_rad_s qd) + current_kept i  = E/R (u - K N qd) + (1-E) i
#:     tau = nm_per_amp i+,  |tau| <= torque_limit_nm
#:
#: Fields: ``torque_limit_nm`` |N| K i_max [N m]; ``volts_per_nm`` R / (N K E) [V/(N m)];
#: ``carry_ohm`` R (1 - E) / E [Ohm]; ``emf_v_per_rad_s`` K N (eq 11); ``amps_per_volt`` E / R [A/V];
#: ``current_kept`` 1 - E; ``nm_per_amp`` N K (eqs 10-11); ``voltage_low_v``, ``voltage_high_v`` the
#: ``ctrlrange`` [V]. The compiled kernels (``controllers/_motor.pyx``) take the structured array as one
#: argument and read each record as a C struct of these fields (the dtype is checked at the call).
MotorConstants = np.dtype([(name, np.float64) for name in (
    "torque_limit_nm", "volts_per_nm", "carry_ohm", "emf_v_per_rad_s", "amps_per_volt", "current_kept",
    "nm_per_amp", "voltage_low_v", "voltage_high_v")])


class Robot:
    """Static structure of an arm: indices, motor constants and the integrator's damping.

    ``motor_constants`` holds the :data:`MotorConstants` records of its motors, by name;
    ``current_limit_a`` their current limits i_max [A]; ``base_m`` and ``reach_m`` bound where the
    site can go (:meth:`out_of_reach`).

    Args:
        model: The compiled model.
        site: Name of the task-space site (the tip).

    Raises:
        ModelError: On a model that is not an ``MjModel``, an unknown site, a joint that is not hinge or
            slide, an equality constraint or a tendon range, a dof without exactly one joint-transmission
            dcmotor, or a motor not commanded by its terminal voltage, with a zero or non-finite gear, a
            resistance, motor constant or current limit not > 0, a ctrlrange that is unlimited, empty or
            inverted, or a feature the inversion of eqs 9-11 leaves out (a thermal model, cogging, LuGre
            friction, a di/dt limit, a control delay): :mod:`~arm4dof.controllers.robot_checks`.
    """

    def __init__(self, model: mujoco.MjModel, *, site: str = "H") -> None:
        if not isinstance(model, mujoco.MjModel):
            raise ModelError(f"Robot needs a compiled mujoco.MjModel, got {type(model).__name__}: load one first, "
                             "e.g. arm4dof.assets.load_model(path)")
        self.model = model
        if not isinstance(site, str):  # mj_name2id would crash the interpreter on None
            raise ModelError(f"site must be a site's name (a string), got {site!r}")
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        if sid < 0:
            names = [model.site(i).name for i in range(model.nsite)]
            if not names:
                raise ModelError(f"the model has no site: add a <site> at the tip to track (site {site!r} asked for)")
            raise ModelError(f"unknown site {site!r}; the model has sites {names}")
        self.site_name = site
        self.site_id = sid
        self.site_body = int(model.site_bodyid[sid])
        self.site_root = int(model.body_rootid[self.site_body])
        self.site_dof_mask = self._dof_chain(model, self.site_body)
        check_joints(model)
        check_constraints(model)
        self.qpos_index = np.asarray(model.jnt_qposadr[model.dof_jntid], dtype=int)
        self.sparse_rows = np.repeat(np.arange(model.nv), model.M_rownnz)
        self.sparse_cols = np.asarray(model.M_colind, dtype=int).copy()
        # Index into the sparse M rows of each dense (nv, nv) entry; the index past them (their
        # count) stands for the entries the sparsity structure leaves out, which are 0.
        dense = np.full((model.nv, model.nv), self.sparse_rows.size)
        dense[self.sparse_rows, self.sparse_cols] = np.arange(self.sparse_rows.size)
        dense[self.sparse_cols, self.sparse_rows] = np.arange(self.sparse_rows.size)
        self.dense_mass_index = dense.ravel()
        self._read_motors(model)
        self.limits = JointLimits.of_model(model)  #: The dofs' ranges (:mod:`~arm4dof.controllers.limits`).
        self.base_m, self.reach_m = self._workspace(model)
        self._reach_range: tuple[float, float] | None = None
        self.state_layout = layout_of(model.nv, self.gear.size)  #: Where a built State keeps its arrays.
        #: What the state kernel needs of the robot, in its argument order (its index arrays int64).
        self.state_indices = (self.dense_mass_index, self.qpos_index, self.act_index.astype(np.int64), self.site_id,
                              self.site_root, self.site_dof_mask)

    @staticmethod
    def _dof_chain(model: mujoco.MjModel, body: int) -> NDArray:
        """Mask of the dofs that move ``body``: its dof ancestry, as ``mj_jac`` walks it."""
        mask = np.zeros(model.nv)
        b = int(model.body_weldid[body])
        dof = int(model.body_dofadr[b] + model.body_dofnum[b] - 1) if model.body_dofnum[b] else -1
        while dof >= 0:
            mask[dof] = 1.0
            dof = int(model.dof_parentid[dof])
        return mask

    def _workspace(self, m: mujoco.MjModel) -> tuple[NDArray, float]:
        """The base (the anchor of the first joint that moves the site) [m] and the reach [m]: no q puts
        the site farther from the base than the reach.

        At ``qpos0``, the anchors of the site's joints, root first, then the site, form a chain of
        segments; a hinge turns everything after it about an axis through its anchor, so no segment
        changes length, and a slide can lengthen the chain by at most its travel (its range, or
        without one an unbounded reach). The reach is the sum of the segments and the travels.
        """
        data = mujoco.MjData(m)
        mujoco.mj_kinematics(m, data)
        joints = [int(m.dof_jntid[d]) for d in np.flatnonzero(self.site_dof_mask)]  # parents have lower ids
        points = np.array([data.xanchor[j] for j in joints] + [data.site_xpos[self.site_id]])
        reach = float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
        for j in joints:
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:
                lo, hi = m.jnt_range[j] if m.jnt_limited[j] else (-np.inf, np.inf)
                q0 = m.qpos0[m.jnt_qposadr[j]]
                reach += max(abs(hi - q0), abs(q0 - lo))
        return points[0].copy(), reach

    def out_of_reach(self, points_m: ArrayLike) -> NDArray:
        """Whether each point ``(..., 3)`` [m] lies outside the shell of distances from :attr:`base_m` that
        the site can take (:attr:`reach_range_m`, with 0.1 mm of slack), so that no q reaches it. A point
        inside the shell may still be out of reach (the shell is a bound, not the workspace)."""
        distance = np.linalg.norm(np.asarray(points_m, dtype=float) - self.base_m, axis=-1)
        near, far = self.reach_range_m
        return (distance > far + _REACH_SLACK_M) | (distance < near - _REACH_SLACK_M)

    @property
    def reach_range_m(self) -> tuple[float, float]:
        """The least and the greatest distance of the site from :attr:`base_m` over the joints' ranges
        (unlimited hinges over a full turn) [m], computed once: the extremes of 4096 random
        configurations, each refined by projected gradient steps on the distance (d|p|/dq = p^T J / |p|),
        the greatest capped by :attr:`reach_m`, the chain bound."""
        if self._reach_range is None:
            self._reach_range = reach_range(self.model, self.site_id, self.qpos_index, self.base_m, self.reach_m)
        return self._reach_range

    def applied_currents(self, current_a: ArrayLike) -> NDArray:
        """The currents the motors apply [A], ``(..., n_act)``: the winding currents ``current_a`` (MuJoCo's
        ``act``, integrated from eq 9 without a limit) clipped to +-:attr:`current_limit_a`, which is
        the joint torque MuJoCo applies (``actuator_force``, clipped to ``forcerange``) over N K."""
        return np.clip(current_a, -self.current_limit_a, self.current_limit_a)

    def _read_motors(self, m: mujoco.MjModel) -> None:
        check_actuators(m)
        dofs = m.jnt_dofadr[m.actuator_trnid[:, 0]]
        self.act_dof = np.asarray(dofs, dtype=int)
        self.resistance_ohm = m.actuator_gainprm[:, 0].copy()
        self.motorconst = m.actuator_gainprm[:, 1].copy()  # K = sqrt(Kt Ke) [N m/A]
        self.tau_e_s = m.actuator_dynprm[:, 0].copy()  # L/R [s], 0 without inductance
        self.gear = m.actuator_gear[:, 0].copy()
        self.ctrlrange_v = m.actuator_ctrlrange.copy()
        self.force_limit_nm = np.where(m.actuator_forcelimited, m.actuator_forcerange[:, 1], np.inf)
        self.current_limit_a = _datasheet_limit(self.force_limit_nm / self.motorconst)  #: i_max [A], inf if unlimited
        #: The timestep h [s] the motor constants and h D are for, which every controller on this robot steps
        #: with (a model whose ``opt.timestep`` changes afterwards needs a new Robot).
        h = self.timestep_s = m.opt.timestep
        with np.errstate(divide="ignore"):
            self.current_gain = np.where(self.tau_e_s > 0, -np.expm1(-h / self.tau_e_s), 1.0)
        self.act_index = np.where(self.tau_e_s > 0, m.actuator_actadr + m.actuator_actnum - 1, -1)
        self._act_has = self.act_index >= 0
        self._act_all = bool(self._act_has.all())  # every motor has an inductance: one gather
        # Velocity derivative D that the integrator folds into (M + h D): reflected motor
        # damping for Euler; implicitfast/implicit also linearise the back-EMF, G^2 E K^2 / R.
        damping = m.dof_damping.copy()
        damping[self.act_dof] += self.gear**2 * m.actuator_damping
        #: Viscous friction per dof, joint damping + N^2 (rotor damping) [N m s/rad]: the power it takes is qd^T D qd.
        self.viscous_damping = damping.copy()
        if m.opt.integrator in (mujoco.mjtIntegrator.mjINT_IMPLICITFAST, mujoco.mjtIntegrator.mjINT_IMPLICIT):
            damping[self.act_dof] += self.gear**2 * self.current_gain * self.motorconst**2 / self.resistance_ohm
        elif m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
            damping[:] = 0.0
        self.implicit_damping = damping
        self.h_damping = m.opt.timestep * damping  # h D of eq 53's (M + h D) qdd
        self.motor_constants = self._motor_constants()

    def _motor_constants(self) -> np.ndarray:
        """The :data:`MotorConstants` records of these motors, read-only (a robot's motors are fixed)."""
        n_k, e, r = self.gear * self.motorconst, self.current_gain, self.resistance_ohm
        values = dict(
            torque_limit_nm=np.abs(self.gear) * self.force_limit_nm, volts_per_nm=r / (n_k * e),
            carry_ohm=r * (1.0 - e) / e,
            emf_v_per_rad_s=n_k, amps_per_volt=e / r, current_kept=1.0 - e, nm_per_amp=n_k,
            voltage_low_v=self.ctrlrange_v[:, 0], voltage_high_v=self.ctrlrange_v[:, 1])
        consts = np.empty(self.gear.size, dtype=MotorConstants)
        for name, value in values.items():
            consts[name] = value
        consts.flags.writeable = False
        return consts

    @property
    def nv(self) -> int:
        """Number of joints."""
        return self.model.nv

    @property
    def inductance_h(self) -> NDArray:
        """Winding inductance L = tau_e R [H], per actuator."""
        return self.tau_e_s * self.resistance_ohm

    @property
    def joint_torque_limit_nm(self) -> NDArray:
        """Largest joint torque each motor can give, h = |N| K i_max (eq 12's h), per dof (a negative gear N
        turns the joint the other way, with the same limit)."""
        out = np.empty(self.nv)
        out[self.act_dof] = np.abs(self.gear) * self.force_limit_nm
        return out

    def currents(self, act: NDArray) -> NDArray:
        """Motor currents [A] from the activation array ``(B, na)``; 0 where L = 0."""
        act = np.asarray(act, dtype=float).reshape(act.shape[0], -1)
        if self._act_all:  # every motor has an inductance: one gather
            return act[:, self.act_index]
        has = self._act_has
        out = np.zeros((act.shape[0], self.gear.size))
        out[:, has] = act[:, self.act_index[has]]
        return out


_REACH_SLACK_M = 1e-4  # what the refined extremes may miss the true ones by, and then some


def _datasheet_limit(limit_a: NDArray) -> NDArray:
    """i_max [A] as the model states it: MuJoCo keeps only the torque limit K i_max (``forcerange``),
    and K i_max / K can come back one rounding off the stated value (5.000000000000001 A for 5 A
    when K is scaled). A ratio within 4 ulps of a 12-significant-digit number is that number;
    any other ratio is kept as it is, so the limit never moves by more than 4 ulps."""
    stated = np.array([float(f"{x:.12g}") for x in limit_a.tolist()])
    with np.errstate(invalid="ignore"):  # inf - inf of an unlimited motor: kept as it is
        return np.where(np.abs(stated - limit_a) <= 4 * np.spacing(np.abs(limit_a)), stated, limit_a)

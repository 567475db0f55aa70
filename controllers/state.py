"""Kinematic and dynamic state of an arm, built from MuJoCo, batched over a leading axis.

A :class:`State` holds everything one control step needs. It is built either
from an ``MjData`` (a batch of one, with ``mj_fullM``, ``mj_jacSite`` and
``mj_jacDot``) or from the bound fields of a ``mujoco.batch.Batch`` (dense M
from the sparse rows, J and Jdot from ``cdof``/``cdof_dot``). Both builders give
the same numbers; the controllers never know which one ran.

The controllers trust a State. :func:`check_state` is the check for one built from
arrays that came from outside (an observation, a user's arrays): it names the first
field of the wrong shape or holding NaN or inf, or a mass matrix
that is not symmetric positive definite.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from .compiled import as_c_float64, kernels
from .errors import ControllerInputError, check_finite, check_spd
from .layout import FIELD_NAMES, StateLayout, layout_of
from .robot import Robot

_state = kernels("controllers._state")  # controllers/_state.pyx, compiled at install

__all__ = ["State", "BATCH_FIELDS", "check_state"]

#: Batch fields the batch builder reads; bind them all before the first step.
BATCH_FIELDS = (
    "time", "qpos", "qvel", "act", "M", "qfrc_bias", "qfrc_passive",
    "cdof", "cdof_dot", "site_xpos", "subtree_com",
)


def _as_float64(value: NDArray) -> NDArray:
    """``value`` as a C-ordered float64 array, what the compiled kernels read (no copy when it is one); a
    value numpy cannot convert is kept as it is, for :func:`check_state` to name."""
    try:
        return as_c_float64(value)
    except (TypeError, ValueError):
        return value


class State:
    """Arm state at one instant, every array with a leading batch axis B (read-only by convention).

    Attributes:
        time_s: Simulation time [s], ``(B,)``.
        q: Joint angles [rad], ``(B, n)``.
        qd: Joint velocities [rad/s], ``(B, n)``.
        current_a: Motor currents [A], ``(B, n_act)`` (zeros without inductance).
        mass: Joint-space inertia M = a_ab (eq 4), armature included [kg m^2], ``(B, n, n)``.
        jac: Translational site Jacobian J [m/rad], ``(B, 3, n)``.
        jac_dot: Its time derivative [m/(rad s)], ``(B, 3, n)``.
        bias_nm: ``qfrc_bias``: Coriolis/centrifugal plus gravity [N m], ``(B, n)``.
        passive_nm: ``qfrc_passive``: damping and springs [N m], ``(B, n)``.
        tip_m: Site position [m], ``(B, 3)``.
        tip_velocity_m_s: Site velocity J qd [m/s], ``(B, 3)`` (derived, not a constructor argument).
        buffer: Every field in one flat float64 array, laid out by ``layout``
            (:class:`~arm4dof.controllers.layout.StateLayout`): what compiled kernels read.

    A state from :meth:`from_batch` is its buffer: q and qd come as views of it from the kernel, and
    every other field's view is made when the field is first read (then kept). A state built from arrays
    keeps them as C-ordered float64 (converted when they are not), and packs a buffer (a copy, shapes
    checked) only when one is asked for.
    A copy (``copy.deepcopy``) or an unpickled state has its own buffer, and its fields are views of that one.
    """

    FIELDS = FIELD_NAMES[:-1]  #: The constructor's arguments, in order.
    __slots__ = tuple("_" + name for name in FIELD_NAMES) + ("_buffer", "_views", "layout", "batch_size")

    def __init__(self, time_s: NDArray, q: NDArray, qd: NDArray, current_a: NDArray, mass: NDArray, jac: NDArray,
                 jac_dot: NDArray, bias_nm: NDArray, passive_nm: NDArray, tip_m: NDArray) -> None:
        time_s, q, qd, current_a, mass, jac, jac_dot, bias_nm, passive_nm, tip_m = (
            _as_float64(a) for a in (time_s, q, qd, current_a, mass, jac, jac_dot, bias_nm, passive_nm, tip_m))
        self._time_s, self._q, self._qd, self._current_a, self._mass = time_s, q, qd, current_a, mass
        self._jac, self._jac_dot, self._bias_nm, self._passive_nm = jac, jac_dot, bias_nm, passive_nm
        self._tip_m, self._tip_velocity_m_s, self._buffer = tip_m, None, None
        shape = np.shape(q)
        self.batch_size = shape[0] if shape else 0
        self.layout = layout_of(shape[-1] if shape else 0, np.shape(current_a)[-1] if np.ndim(current_a) else 0)

    @classmethod
    def _of_buffer(cls, buffer: NDArray, layout: StateLayout, batch_size: int) -> "State":
        """A state whose fields are views of ``buffer``, made on first read."""
        state = cls.__new__(cls)
        state._time_s = state._q = state._qd = state._current_a = state._mass = state._jac = state._jac_dot = None
        state._bias_nm = state._passive_nm = state._tip_m = state._tip_velocity_m_s = None
        state._buffer, state.layout, state.batch_size = buffer, layout, batch_size
        state._views = layout.views(batch_size)
        return state

    @property
    def buffer(self) -> NDArray:
        """Every field in one flat float64 array, laid out by ``layout`` (packed on first read for a
        state built from arrays)."""
        if self._buffer is None:
            arrays = {name: getattr(self, name) for name in self.FIELDS}
            self.layout.check(arrays, self.batch_size)  # before J qd is formed from them
            arrays["tip_velocity_m_s"] = self.tip_velocity_m_s
            self._buffer = self.layout.pack(arrays, self.batch_size)
            self._views = self.layout.views(self.batch_size)
        return self._buffer

    @property
    def tip_velocity_m_s(self) -> NDArray:
        """Site velocity J qd [m/s], ``(B, 3)``."""
        if self._tip_velocity_m_s is None:
            self._tip_velocity_m_s = (self._view("tip_velocity_m_s") if self._buffer is not None
                                      else np.einsum("bij,bj->bi", self.jac, self.qd))
        return self._tip_velocity_m_s

    def _view(self, name: str) -> NDArray:
        where, shape = self._views[name]
        return self._buffer[where].reshape(shape)

    def __getstate__(self) -> dict:
        """The slots to copy or pickle, without the fields that are views of the buffer: copied apart from it
        they would no longer be its blocks, so the copy makes its own views of its own buffer on first read."""
        buffer = getattr(self, "_buffer", None)
        out = {}
        for slot in self.__slots__:
            value = getattr(self, slot, None)
            out[slot] = None if buffer is not None and isinstance(value, np.ndarray) and value.base is buffer \
                else value
        return out

    def __setstate__(self, state: dict) -> None:
        for slot, value in state.items():
            setattr(self, slot, value)

    def __repr__(self) -> str:
        return f"State(batch_size={self.batch_size}, time_s={self.time_s!r})"

    @property
    def jac_dot_qd(self) -> NDArray:
        """Jdot qd [m/s^2], the velocity part of the tip acceleration, ``(B, 3)``."""
        return np.einsum("bij,bj->bi", self.jac_dot, self.qd)

    def replace(self, **changes: NDArray) -> "State":
        """A new state with ``changes`` (constructor arguments); its J qd is recomputed from its own J and qd."""
        unknown = set(changes) - set(self.FIELDS)
        if unknown:
            raise TypeError(f"State.replace got unknown fields {sorted(unknown)}")
        return State(**{name: changes.get(name, getattr(self, name)) for name in self.FIELDS})

    @classmethod
    def from_data(cls, robot: Robot, data: mujoco.MjData) -> "State":
        """Build a batch of one from an ``MjData`` whose position and velocity stages are current."""
        m, n = robot.model, robot.model.nv
        mass = np.zeros((n, n))
        mujoco.mj_fullM(m, data, mass)
        jac, jac_dot = np.zeros((3, n)), np.zeros((3, n))
        mujoco.mj_jacSite(m, data, jac, None, robot.site_id)
        mujoco.mj_jacDot(m, data, jac_dot, None, data.site_xpos[robot.site_id], robot.site_body)
        fields = dict(
            time_s=np.array(data.time), q=data.qpos[robot.qpos_index], qd=data.qvel,
            current_a=robot.currents(data.act[None])[0], mass=mass, jac=jac, jac_dot=jac_dot,
            bias_nm=data.qfrc_bias, passive_nm=data.qfrc_passive, tip_m=data.site_xpos[robot.site_id],
        )
        return cls(**{k: np.array(v, dtype=float)[None] for k, v in fields.items()})

    @classmethod
    def from_batch(cls, robot: Robot, fields: dict[str, NDArray] | tuple[NDArray, ...]) -> "State":
        """Build from ``{name: Batch.bind(name)}`` for every name in :data:`BATCH_FIELDS`, or from the
        tuple of those arrays in that order (a stepper keeps it, as its arrays are live).

        Every array comes from one compiled pass over the batch (``_state.batch_state``), copied out
        of the live fields into one new buffer: M from its sparse rows, J and Jdot from ``cdof``
        and ``cdof_dot`` about the tree's ``subtree_com``, as ``mj_jacSite`` and ``mj_jacDot``
        compute them, and J qd beside them:

            M[i, j]      = M_rows[dense_index[i n + j]] (0 outside the sparsity structure)
            J^T row d    = cdof_lin[d] + cdof_ang[d] x o,                    o = p - subtree_com[root]
            Jdot^T row d = cdof_dot_lin[d] + cdof_dot_ang[d] x o + cdof_ang[d] x (J qd)

        The fields are float64 arrays whose members ``a[s]`` are C-ordered (the batch axis may have
        any stride, as a ``Batch``'s bound ``qpos`` has); another layout raises TypeError.
        """
        arrays = fields if isinstance(fields, tuple) else tuple(fields[name] for name in BATCH_FIELDS)
        b = arrays[2].shape[0]
        return cls.with_health(robot, arrays, np.zeros((b, 1, 2), dtype=np.int32)[:, :, 1], _NO_COLUMNS)[0]

    @classmethod
    def with_health(cls, robot: Robot, arrays: tuple[NDArray, ...], warnings: NDArray, columns: NDArray
                    ) -> tuple["State", bool, int]:
        """:meth:`from_batch` of the tuple, with the health of the same pass: ``(state, finite, total)``,
        whether every q, qd and current is finite and the sum of ``warnings[:, columns]`` (MuJoCo's
        warning counters, int32 ``(B, mjNWARNING)`` at any strides, and the int64 columns that count)."""
        buffer, q, qd, finite, total = _state.batch_state(*arrays, *robot.state_indices, warnings, columns)
        state = cls._of_buffer(buffer, robot.state_layout, arrays[2].shape[0])
        state._q, state._qd = q, qd  # made by the kernel: views of the buffer, as the lazy ones are
        return state, finite, total


_NO_COLUMNS = np.zeros(0, dtype=np.int64)


def _field(name: str) -> property:
    """The property of field ``name``: its array, or its view of the buffer made on first read."""
    slot = "_" + name

    def get(self: State) -> NDArray:
        value = getattr(self, slot)
        if value is None:
            value = self._view(name)
            setattr(self, slot, value)
        return value

    return property(get, doc=f"See :class:`State` ({name}).")


for _name in State.FIELDS:
    setattr(State, _name, _field(_name))



def check_state(robot: Robot, state: State) -> State:
    """Return ``state`` if every field is finite and has its shape for ``robot`` and ``mass`` is symmetric
    positive definite; else raise.

    Shapes, with B = ``state.q.shape[0]``, n = ``robot.nv`` and n_act the motors: ``time_s``
    ``(B,)``; ``q``, ``qd``, ``bias_nm``, ``passive_nm`` ``(B, n)``; ``current_a`` ``(B, n_act)``;
    ``mass`` ``(B, n, n)``; ``jac``, ``jac_dot`` ``(B, 3, n)``; ``tip_m`` ``(B, 3)``.

    Raises:
        ControllerInputError: On a ``state`` that is not a :class:`State`; naming the field
            (``state.<name>``) that is not finite or of the wrong shape, with the shape it must have
            (and the joint count when ``q`` is ``(B, m)`` with m not the robot's), or ``state.mass`` when it
            is not symmetric positive definite.
    """
    if not isinstance(state, State):
        raise ControllerInputError(f"state must be an arm4dof.controllers.State, got {type(state).__name__}")
    shape, n, n_act = np.shape(state.q), robot.nv, robot.gear.size  # before check_finite: None reads as NaN
    if len(shape) != 2 or shape[1] != n or shape[0] < 1:
        joints = f" ({shape[1]} joints, the robot {n})" if len(shape) == 2 and shape[1] != n else ""
        raise ControllerInputError(
            f"state.q must have shape (B, {n}) with B >= 1 for this {n}-joint robot, got {shape}{joints}")
    b = shape[0]
    shapes = {"time_s": (b,), "q": (b, n), "qd": (b, n), "current_a": (b, n_act), "mass": (b, n, n),
              "jac": (b, 3, n), "jac_dot": (b, 3, n), "bias_nm": (b, n), "passive_nm": (b, n), "tip_m": (b, 3)}
    for name, shape in shapes.items():
        value = getattr(state, name)
        if np.shape(value) != shape:  # first: a field given as None reads as a NaN of shape ()
            raise ControllerInputError(
                f"state.{name} must have shape {shape} for this {n}-joint robot, got {np.shape(value)}")
        check_finite(f"state.{name}", value)
    check_spd("state.mass", state.mass, n)  # the criteria factor M (eq 4's a_ab): an indefinite one gives NaN
    return state


"""The one flat buffer a built :class:`~arm4dof.controllers.state.State` keeps its arrays in.

A state of B simulations is one float64 array: its fields one after another, each a
C-ordered ``(B, ...)`` block. A field is then a contiguous view of that buffer, made only
when it is read, and a compiled kernel can take the whole state as one argument.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .errors import ControllerInputError

__all__ = ["FIELD_NAMES", "STATE_FIELDS", "Offsets", "StateLayout", "layout_of"]

#: The arrays of a :class:`State`, in order, with their shape after the batch axis B in terms
#: of n joints and n_act motors ("n" and "a"; digits are literal).
STATE_FIELDS = (("time_s", ()), ("q", ("n",)), ("qd", ("n",)), ("current_a", ("a",)), ("mass", ("n", "n")),
                ("jac", (3, "n")), ("jac_dot", (3, "n")), ("bias_nm", ("n",)), ("passive_nm", ("n",)),
                ("tip_m", (3,)), ("tip_velocity_m_s", (3,)))


class StateLayout:
    """Where each :data:`STATE_FIELDS` array lives in a built state's one flat buffer.

    The buffer of B simulations holds the fields one after another, each a C-ordered
    ``(B, ...)`` block, so a field is a contiguous view ``buffer[B a : B b].reshape(B, ...)``.
    """

    def __init__(self, n: int, n_act: int) -> None:
        self.n, self.n_act, self.spans, self.tails, at = n, n_act, {}, {}, 0
        for name, tail in STATE_FIELDS:
            shape = tuple(n if d == "n" else n_act if d == "a" else d for d in tail)
            size = int(np.prod(shape, dtype=np.int64))
            self.spans[name], self.tails[name], at = (at, at + size), shape, at + size
        self.size = at  #: Floats per simulation.
        self._offsets: dict[int, Offsets] = {}
        self._views: dict[int, dict] = {}

    def offsets(self, batch_size: int) -> "Offsets":
        """Where each field starts in a buffer of ``batch_size`` simulations: element ``(s, i)`` of
        field f (``i`` its flat index within one simulation) is ``buffer[offsets.f + s * size_f + i]``."""
        found = self._offsets.get(batch_size)
        if found is None:
            found = self._offsets[batch_size] = Offsets(*(batch_size * self.spans[name][0] for name in FIELD_NAMES))
        return found

    def views(self, batch_size: int) -> dict[str, tuple[slice, tuple[int, ...]]]:
        """``{field: (slice of the buffer, shape)}`` for ``batch_size`` simulations."""
        found = self._views.get(batch_size)
        if found is None:
            found = self._views[batch_size] = {
                name: (slice(batch_size * a, batch_size * b), (batch_size,) + self.tails[name])
                for name, (a, b) in self.spans.items()}
        return found

    def check(self, arrays: dict[str, NDArray], batch_size: int) -> None:
        """Raise :class:`ControllerInputError` naming the first field of ``arrays`` whose shape is not
        ``(B,) + tail``."""
        for name, value in arrays.items():
            want = (batch_size,) + self.tails[name]
            if np.shape(value) != want:
                raise ControllerInputError(f"state.{name} must have shape {want} for {self.n} joints and "
                                           f"{self.n_act} motors, got {np.shape(value)}")

    def pack(self, arrays: dict[str, NDArray], batch_size: int) -> NDArray:
        """The buffer of ``{field: (B, ...) array}`` for every field (a copy; shapes checked)."""
        self.check(arrays, batch_size)
        return np.concatenate([np.asarray(arrays[name], dtype=np.float64).reshape(-1) for name in FIELD_NAMES])


#: The field names, in order.
FIELD_NAMES = tuple(name for name, _ in STATE_FIELDS)
Offsets = NamedTuple("Offsets", [(name, int) for name in FIELD_NAMES])
Offsets.__doc__ = "Start of each state field in a buffer of B simulations (:meth:`StateLayout.offsets`)."


@functools.lru_cache(maxsize=None)
def layout_of(n: int, n_act: int) -> StateLayout:
    """The layout of a state of ``n`` joints and ``n_act`` motors (one object per pair)."""
    return StateLayout(n, n_act)

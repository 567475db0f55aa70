"""One run of a campaign: every parameter a sweep can vary, and the row it produces.

A campaign spec expands into a list of :class:`RunSpec`; a chunk of runs that
share a :attr:`RunSpec.group` is stepped together in one
``mujoco.batch.Batch``; each finished run becomes one row (:func:`RunSpec.row`
plus its metrics) of the Parquet dataset.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from arm4dof.assets.build import ModelSource
from arm4dof.envs.core.metrics import METRIC_KEYS as CORE_METRIC_KEYS

__all__ = ["RunSpec", "METRIC_KEYS"]

#: Metrics every finished run reports, in order: the core's (``arm4dof.envs.core.METRIC_KEYS``,
#: the keys of ``arm4dof run --json`` minus wall time). Vector metrics are lists, one entry per
#: joint or motor; the dataset stores them one column per component (``dataset.SCHEMA``).
METRIC_KEYS = CORE_METRIC_KEYS


@dataclass(frozen=True)
class RunSpec:
    """Parameters of one closed-loop run of the reach (eqs 90-91).

    Attributes:
        run_id: Stable unique id (the same spec always gives the same ids), used for resume.
        controller: Controller name, one of ``controllers.CONTROLLERS``.
        weights: ``"model"`` or ``"paper"`` for the synergy criteria, else ``None``.
        w: Synergy weights w_a, or ``None`` for ones.
        gains: Controller keyword options (e.g. ``{"kx": 50.0}`` or ``{"kp": 900.0, "kd": 60.0}``).
        start_m: Start point x0 [m].
        end_m: End point xk [m].
        duration_s: Duration T [s].
        motor_scale: Factor on the motors' R, K and gear-side torque limit (1 = datasheet).
        noise_rad: Standard deviation of the initial joint-angle noise [rad].
        seed: Seed of that noise.
        mcap: Whether this run is also logged to MCAP.
        model_file: The MJCF model (``[campaign] model``), ``None`` for the shipped arm.
        site: Its task site (``None``: ``H``, else the model's only site).
        joint_limits: ``"model"`` or ``"human"`` (:data:`~arm4dof.assets.build.JOINT_LIMITS`).
        attach_motors: A motor datasheet (TOML) whose dcmotors replace the model's actuators, ``None``: none.
    """

    run_id: str
    controller: str
    weights: str | None = None
    w: tuple[float, ...] | None = None
    gains: dict[str, float] = field(default_factory=dict)
    start_m: tuple[float, float, float] = (1.0, 1.0, 1.0)
    end_m: tuple[float, float, float] = (1.2, 0.6, 1.1)
    duration_s: float = 1.0
    motor_scale: float = 1.0
    noise_rad: float = 0.0
    seed: int = 0
    mcap: bool = False
    model_file: str | None = None
    site: str | None = None
    joint_limits: str = "model"
    attach_motors: str | None = None

    @property
    def group(self) -> tuple:
        """Runs with the same group share one model, one Batch and one controller object.

        Start, end, duration, noise and seed vary freely inside a group (the reference
        and the initial state are batched); everything that builds the model or the
        controller defines the group.
        """
        return (self.controller, self.weights, self.w, tuple(sorted(self.gains.items())), self.motor_scale,
                self.model_file, self.site, self.joint_limits, self.attach_motors)

    def model_source(self) -> ModelSource:
        """The run's model: its file, site, joint ranges and attached motors."""
        return ModelSource(path=None if self.model_file is None else Path(self.model_file), site=self.site,
                           joint_limits=self.joint_limits,
                           motors_file=None if self.attach_motors is None else Path(self.attach_motors))

    def row(self) -> dict[str, Any]:
        """Every field by name: vectors as lists (``w`` ``None`` for ones), ``gains`` as a new dict.

        The dataset (:func:`~arm4dof.experiments.campaign.dataset.flatten_row`) turns the vectors
        into one column per component and ``gains`` into the ``gain_*`` columns.
        """
        d = {name: getattr(self, name) for name in _FIELD_NAMES}  # asdict() deep-copies: 10x slower
        d["gains"] = dict(sorted(self.gains.items()))
        d["w"] = list(self.w) if self.w is not None else None
        d["start_m"], d["end_m"] = list(self.start_m), list(self.end_m)
        return d


_FIELD_NAMES = tuple(f.name for f in fields(RunSpec))  # RunSpec.row()'s keys, in order

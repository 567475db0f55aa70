"""One rollout of a policy on a task, returned as a trace: the shortest way to simulate from Python.

    trace = simulate(controllers.make("velocity", robot), ReachTask(timestep_s=h))
"""

from __future__ import annotations

from typing import Sequence

from .rollout import Policy, Rollout, Sink
from .stepper import DataStepper, Stepper
from .start import StartNoise
from .trace import Trace, TraceSink

__all__ = ["simulate"]


def simulate(policy: Policy, task, *, stepper: Stepper | None = None, sinks: Sequence[Sink] = (),
             noise: StartNoise | None = None, member: int = 0, label: str = "") -> Trace:
    """Run ``policy`` on ``task`` from the task's start state and return simulation ``member``'s trace.

    Args:
        policy: A controller (its ``robot.model`` is simulated) or an action policy.
        task: A :class:`~.task.ReachTask` or :class:`~.task.PathTask`.
        stepper: Default one ``MjData`` of the policy's model (the task's batch size must then be 1).
        sinks: Further sinks. noise: The start noise. member: Whose trace. label: The trace's label.
    """
    stepper = stepper or DataStepper(policy.robot.model, policy.robot)
    trace = TraceSink(policy.robot, member, int(task.n_steps[member]), label=label)
    Rollout(stepper, task, policy, sinks=[trace, *sinks], noise=noise).run()
    return trace.trace()

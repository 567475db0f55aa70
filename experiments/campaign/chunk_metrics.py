"""Per-step bookkeeping of a :class:`~arm4dof.experiments.campaign.chunk_sim.ChunkSim`, as compiled kernels.

Each is one pass over the batch, with each run masked to its own [0, T] (K_run steps):
the running metrics of :func:`arm4dof.experiments.reach.run_reach` and the test that nothing
diverged since the last step.
"""

from __future__ import annotations

import numpy as np

from arm4dof.controllers.jit import kernel

__all__ = ["observe_metrics", "control_metrics", "health"]


@kernel
def observe_metrics(k, n_steps, x_ref, tip, u_prev, current, max_sq, sum_sq, power_sum):
    """Add state k's terms to each run still inside its [0, T] (in place).

        |x_ref - x|^2 -> max_sq, sum_sq   (k <= K_run);     u(k-1) . i(k) -> power_sum   (k - 1 < K_run)
    """
    for s in range(n_steps.shape[0]):
        if k <= n_steps[s]:
            sq = (x_ref[s, 0] - tip[s, 0]) ** 2 + (x_ref[s, 1] - tip[s, 1]) ** 2 + (x_ref[s, 2] - tip[s, 2]) ** 2
            max_sq[s] = max(max_sq[s], sq)
            sum_sq[s] += sq
        if u_prev.shape[0] and k - 1 < n_steps[s]:
            power = 0.0  # [W]
            for a in range(current.shape[1]):
                power += u_prev[s, a] * current[s, a]
            power_sum[s] += power


@kernel
def control_metrics(k, n_steps, torque, voltage, saturated, peak_tau, peak_u, saturated_steps):
    """Add step k's command to each run whose [0, T] it lies in (k < K_run): peaks and saturations."""
    for s in range(n_steps.shape[0]):
        if k < n_steps[s]:
            any_saturated = False
            for a in range(torque.shape[1]):
                peak_tau[s, a] = max(peak_tau[s, a], abs(torque[s, a]))
                peak_u[s, a] = max(peak_u[s, a], abs(voltage[s, a]))
                any_saturated |= saturated[s, a]
            saturated_steps[s] += any_saturated


@kernel
def health(q, qd, act, warning, columns):
    """``(finite, total)``: whether every q, qd and act is finite, and the sum of the warning
    counts ``warning[:, columns, 1]``."""
    finite, total = True, 0
    for s in range(q.shape[0]):
        for d in range(q.shape[1]):
            finite &= np.isfinite(q[s, d]) and np.isfinite(qd[s, d])
        for a in range(act.shape[1]):
            finite &= np.isfinite(act[s, a])
        for c in columns:
            total += warning[s, c, 1]
    return finite, total

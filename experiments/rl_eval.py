"""Evaluation of a policy on ``Arm4DOF-v1``: final tip error on random reaches and electrical energy.

Every evaluation runs the same episodes: ``episodes`` random reaches (``task="random"``), one per
sub-environment of one batched env reset with ``seed``, for the registered 200 steps (2 s). The
reach a seed draws does not depend on the mode, so the direct and the residual policy, zero
action, random actions and the velocity controller meet the same reaches.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Callable

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from arm4dof.envs.gym.registration import ENV_ID_V1, V1_MAX_EPISODE_STEPS

__all__ = ["EVAL_SEED", "EvalResult", "evaluate", "baselines"]

#: Seed of the evaluation reaches (training uses other seeds).
EVAL_SEED = 1_000_000


@dataclass(frozen=True)
class EvalResult:
    """Means over the episodes.

    Attributes:
        final_goal_error_m: |xk - x| at the last step [m]. max_final_goal_error_m: its worst episode [m].
        mean_tracking_error_m: |x_ref - x| over the steps [m]. max_tracking_error_m: its largest [m].
        energy_j: Electrical energy of an episode, sum u i dt (eq 9) [J]. episode_return: Sum of rewards.
    """

    final_goal_error_m: float
    max_final_goal_error_m: float
    mean_tracking_error_m: float
    max_tracking_error_m: float
    energy_j: float
    episode_return: float

    def row(self) -> dict[str, float]:
        """As a dict (a table row)."""
        return asdict(self)


def evaluate(act: Callable[[NDArray], NDArray], *, base_controller: str | None = None, episodes: int = 64,
             seed: int = EVAL_SEED, nthread: int = 0, env_kwargs: dict[str, Any] | None = None) -> EvalResult:
    """Run ``act`` (observations ``(n, 31)`` -> actions ``(n, 4)``) on the evaluation reaches."""
    env = gym.make_vec(f"arm4dof:{ENV_ID_V1}", episodes, task="random", base_controller=base_controller,
                       nthread=nthread, **(env_kwargs or {}))
    obs, _ = env.reset(seed=seed)
    track, energy, ret = [], np.zeros(episodes), np.zeros(episodes)
    for _ in range(V1_MAX_EPISODE_STEPS):
        obs, reward, _, truncated, info = env.step(act(obs))
        track.append(info["tracking_error_m"])
        energy += info["energy_j"]
        ret += reward
    env.close()
    assert truncated.all(), "every evaluation episode ends at the registered max_episode_steps"
    final, track = info["goal_error_m"], np.array(track)
    return EvalResult(float(final.mean()), float(final.max()), float(track.mean()), float(track.max()),
                      float(energy.mean()), float(ret.mean()))


def baselines(*, base_controller: str | None = None, episodes: int = 64, seed: int = EVAL_SEED,
              nthread: int = 0, env_kwargs: dict[str, Any] | None = None) -> dict[str, EvalResult]:
    """Zero action and uniform random actions in the mode's env (with ``env_kwargs``, e.g. the residual
    scale a random action is multiplied by), and the velocity controller (the residual env with zero
    action and v1's defaults) on the same reaches."""
    rng = np.random.default_rng(seed)
    same = dict(base_controller=base_controller, episodes=episodes, seed=seed, nthread=nthread, env_kwargs=env_kwargs)
    out = {"zero action": evaluate(lambda o: np.zeros((len(o), 4)), **same),
           "random action": evaluate(lambda o: rng.uniform(-1, 1, (len(o), 4)), **same)}
    if base_controller != "velocity":
        out["velocity controller"] = evaluate(lambda o: np.zeros((len(o), 4)), base_controller="velocity",
                                              episodes=episodes, seed=seed, nthread=nthread)
    return out

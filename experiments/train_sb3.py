"""What a training asks of stable-baselines3 (the ``[rl]`` extra): the batched, normalised training env, the
PPO or SAC model (new, or from a checkpoint) and the callback that takes the learning curve's points.

SB3 and torch are imported only when called (:func:`import_sb3` names the missing extra), so the package
imports without them.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import gymnasium as gym

from arm4dof.envs.gym.registration import ENV_ID_V1
from arm4dof.errors import UsageError
from arm4dof.experiments.train_checkpoint import Resumed

__all__ = ["curve_callback", "import_sb3", "make_model", "training_env"]


def import_sb3():
    """``(stable_baselines3, torch)``, or :class:`UsageError` naming the ``[rl]`` extra."""
    try:
        import stable_baselines3
        import torch
    except ImportError as exc:
        raise UsageError(f"training needs the rl extra: pip install 'arm4dof[rl]' ({exc})") from None
    return stable_baselines3, torch


def make_model(sb3, settings: dict[str, Any], hp: dict[str, Any], vec, resumed: Resumed | None):
    """A new PPO or SAC on ``vec`` with the SB3 keyword arguments ``hp``, or the checkpoint's policy; a resumed
    SAC, whose replay buffer is not in the checkpoint, collects ``learning_starts`` steps again before it learns."""
    algorithm = sb3.PPO if settings["algo"] == "ppo" else sb3.SAC
    if resumed is None:
        return algorithm("MlpPolicy", vec, seed=settings["seed"], device="cpu", verbose=0, **hp)
    model = algorithm.load(resumed.files / "policy.zip", env=vec, device="cpu")
    if "learning_starts" in hp:
        model.learning_starts = int(model.num_timesteps) + hp["learning_starts"]
    return model


def training_env(n_envs: int, seed: int, base_controller: str | None, nthread: int, env_kwargs: dict[str, Any],
                 gamma: float, normalisation: Path | None = None):
    """``n_envs`` random-reach envs in one batch, as SB3's ``VecEnv``, with episode statistics and
    normalised observations and rewards (the statistics of ``normalisation``, a saved ``VecNormalize``, if given)."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from arm4dof.envs.gym.sb3_vec import BatchVecEnv

    vec = BatchVecEnv(gym.make_vec(f"arm4dof:{ENV_ID_V1}", n_envs, task="random", base_controller=base_controller,
                                   nthread=nthread, **env_kwargs))
    vec.seed(seed)
    if normalisation is not None:
        return VecNormalize.load(str(normalisation), VecMonitor(vec))
    return VecNormalize(VecMonitor(vec), norm_obs=True, norm_reward=True, gamma=gamma)


def curve_callback(every: int, probe, curve: list[dict[str, float]], start: float, checkpoint):
    """An SB3 callback that appends ``probe()`` (an evaluation row) to ``curve`` every ``every`` steps, prints it
    and calls ``checkpoint()``."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Curve(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps // every > (self.num_timesteps - self.training_env.num_envs) // every:
                row = probe()
                curve.append({"steps": self.num_timesteps, "wall_s": time.perf_counter() - start, **row})
                print(f"{self.num_timesteps:>9} steps {curve[-1]['wall_s']:7.0f} s  final error "
                      f"{row['final_goal_error_m'] * 1e3:8.2f} mm  tracking {row['mean_tracking_error_m'] * 1e3:8.3f} mm"
                      f"  energy {row['energy_j']:7.3f} J", flush=True)
                checkpoint()
            return True

    return Curve()

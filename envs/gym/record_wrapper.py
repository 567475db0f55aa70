"""``RecordMcap``: a Gymnasium wrapper that logs each episode of ``Arm4DOF-v0`` to its own MCAP file.

As Gymnasium's ``RecordVideo``, it keeps every episode: a path with an ``{episode}`` placeholder names
each file, and a path without one gets ``-episode-{episode}`` before its suffix (``rec.mcap``:
``rec-episode-0.mcap``, ``rec-episode-1.mcap``, ...). The path, the recorder's keywords and the
directory are checked when the wrapper is made, before any episode.

The recorder is a sink on the environment's rollout: every physics step of the episode is
logged (the same messages as ``arm4dof run --mcap``, less ``/controller``: an agent has no
criterion), and when the episode ends, or is cut short by a reset or ``close``, its last state
is logged with the held action's command.
"""

from __future__ import annotations

import inspect
import string
from pathlib import Path
from typing import Any

import gymnasium as gym

from arm4dof.envs.core import START_RULE
from arm4dof.envs.logs.provenance import mcap_metadata, provenance
from arm4dof.envs.logs.recorder import Recorder
from arm4dof.envs.logs.outputs import check_outputs, check_writable
from arm4dof.envs.logs.sink import McapSink
from arm4dof.errors import UsageError

__all__ = ["RecordMcap", "episode_pattern"]

#: Recorder keywords the wrapper sets itself (from the env and ``policy``).
_SET_BY_WRAPPER = ("path", "model", "metadata", "site", "controller")


def episode_pattern(path_pattern: str | Path) -> str:
    """The file pattern of :class:`RecordMcap`: ``path_pattern`` if it has ``{episode}`` (a format spec such
    as ``{episode:03d}`` allowed), else the path with ``-episode-{episode}`` before its suffix.

    Raises:
        UsageError: On any other placeholder (``{bogus}``, ``{}``), an unmatched brace or a bad format spec.
    """
    text = str(path_pattern)
    try:
        fields = {field for _, field, _, _ in string.Formatter().parse(text) if field is not None}
    except ValueError as exc:  # an unmatched brace
        raise UsageError(f"RecordMcap path {text!r}: {exc} (write a literal brace as {{{{ or }}}})") from None
    if fields - {"episode"}:
        raise UsageError(f"RecordMcap path {text!r}: {{episode}} (the episode index 0, 1, ...) is its only "
                         f"placeholder, got {', '.join(sorted(f'{{{f}}}' for f in fields - {'episode'}))}")
    try:
        text.format(episode=0)
    except ValueError as exc:
        raise UsageError(f"RecordMcap path {text!r}: a bad format of the episode index (an int): {exc}") from None
    if fields:
        return text
    path = Path(text)
    return str(path.with_name(f"{path.stem}-episode-{{episode}}{path.suffix}"))


def env_record(base: Any) -> dict[str, Any]:
    """What shaped an episode of the unwrapped env ``base``, JSON-able: direct or residual mode (the base criterion,
    every option of it and the residual's scale [N m]), the action, the reward weights, the task and the episode's
    reach as planned (x0, xk [m], T [s], control steps with the settling, start noise [rad])."""
    criterion = getattr(base, "base_controller", None)
    out: dict[str, Any] = {"mode": "residual" if criterion else "direct",
                           "action": "torque correction" if criterion else base.action_mode,
                           "normalize_action": base.normalize_action, "frame_skip": base.frame_skip}
    if criterion:
        out.update(base_controller=criterion, base_controller_options=base.policy.controller.options(),
                   residual_scale_nm=float(base.residual_scale_nm))
    w = base.weights
    out["reward_weights"] = {"tracking_per_m": float(w.tracking_per_m), "energy_per_j": float(w.energy_per_j),
                             "effort": float(w.effort)}
    if hasattr(base, "task_name"):
        out["task"] = base.task_name
    ep = base.episode
    out["episode"] = {"start_m": [float(x) for x in ep.start_m], "end_m": [float(x) for x in ep.end_m],
                      "duration_s": float(ep.duration_s), "steps": int(ep.n_steps),
                      "q0_rad": None if ep.q0_rad is None else [float(x) for x in ep.q0_rad], "noise": float(ep.noise)}
    return out


def _recorder_options(options: dict[str, Any]) -> dict[str, Any]:
    """``options`` if each is a keyword of :class:`Recorder` the wrapper does not set, else :class:`UsageError`."""
    params = inspect.signature(Recorder.__init__).parameters
    allowed = sorted(n for n, p in params.items() if p.kind is p.KEYWORD_ONLY and n not in _SET_BY_WRAPPER)
    ours, bad = sorted(set(options) & set(_SET_BY_WRAPPER)), sorted(set(options) - set(allowed) - set(_SET_BY_WRAPPER))
    if ours:
        raise UsageError(f"RecordMcap sets the recorder's {', '.join(ours)} itself (from the env and policy=): drop it")
    if bad:
        raise UsageError(f"RecordMcap: {', '.join(bad)} {'is not a recorder option' if len(bad) == 1 else 'are not recorder options'}; "
                         f"allowed: {', '.join(allowed)}")
    return dict(options)


class RecordMcap(gym.Wrapper):
    """Record every episode to ``path_pattern.format(episode=i)`` (one MCAP file per episode).

    Args:
        env: An ``Arm4DOF-v0`` environment (possibly wrapped).
        path_pattern: Output path; ``{episode}`` is replaced by the episode index (0, 1, ...).
            Without it the index goes before the suffix (``rec.mcap``: ``rec-episode-0.mcap``, ...), so
            every episode is kept (:func:`episode_pattern`).
        policy: What drives the arm, for the metadata record (e.g. ``"ppo"``).
        **recorder_options: Keyword options of :class:`arm4dof.envs.logs.recorder.Recorder`.

    Raises:
        UsageError: On a path with another placeholder than ``{episode}``, a recorder keyword that is not
            one, or a first episode's path that is an existing directory.
        OutputFileError: When the first episode's file cannot be created (a missing directory, say).
    """

    def __init__(self, env: gym.Env, path_pattern: str | Path, *, policy: str = "policy",
                 **recorder_options: Any) -> None:
        pattern, options = episode_pattern(path_pattern), _recorder_options(recorder_options)
        first = pattern.format(episode=0)
        check_outputs({"RecordMcap path": [path_pattern, first]})  # neither an existing directory
        check_writable(first, "MCAP file")
        super().__init__(env)
        self.path_pattern, self.policy = pattern, policy
        self._options, self._episode = options, -1
        self.recorder: Recorder | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Close the previous episode's file, start a new one on the new episode's rollout."""
        self._close_recorder()
        obs, info = self.env.reset(seed=seed, options=options)
        self._episode += 1
        base = self.env.unwrapped
        env_options = {**env_record(base), "reset_options": options or {}}
        record = provenance(base.model, controller=self.policy, options=env_options, start_rule=START_RULE, seed=seed,
                            episode=self._episode, control_period_s=float(base.dt),
                            **base.model_source.record(base.robot.site_name))
        self.recorder = Recorder(self.path_pattern.format(episode=self._episode), base.model,
                                 metadata=mcap_metadata(record), site=base.robot.site_name,
                                 controller=self.policy, **self._options)
        base.rollout.sinks.append(McapSink(self.recorder, diagnostics=False))
        return obs, info

    def step(self, action: Any):
        """Step the env; at the end of the episode log its final state."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            self._close_recorder()
        return obs, reward, terminated, truncated, info

    def _close_recorder(self) -> None:
        """Log the episode's last state (one control of the held action, not applied) and close."""
        if self.recorder is not None:
            try:
                self.env.unwrapped.rollout.control()
            finally:
                self.env.unwrapped.rollout.sinks.pop()
                self.recorder.close()
                self.recorder = None

    def close(self) -> None:
        """Close the open MCAP file and the environment."""
        self._close_recorder()
        super().close()

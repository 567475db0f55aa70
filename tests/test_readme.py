"""The README's claims about names and calls, checked against the code they describe."""

from __future__ import annotations

import ast
import re
import warnings
from pathlib import Path

import gymnasium as gym
import pytest

import arm4dof  # noqa: F401 - registers the envs
from arm4dof.experiments.campaign.spec_values import CONTROLLER_NAMES, accepts

README = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
INLINE = re.sub(r"```.*?```", "", README, flags=re.S)  # inline code only, not the fenced blocks


def _sweep_row(key: str) -> set[str]:
    """The controller names in the value column of the campaign's ``[sweep]`` row ``key``."""
    row = re.search(rf"^\| `{key}` \|[^|]*\|(.*)\|$", README, flags=re.M)
    assert row, key
    return set(re.findall(r"[a-z_]+", row.group(1))) & set(CONTROLLER_NAMES)


def test_the_sweep_table_lists_every_controller_the_spec_takes() -> None:
    assert _sweep_row("controller") == set(CONTROLLER_NAMES)
    assert _sweep_row("w") == {n for n in CONTROLLER_NAMES if accepts(n, "w")}
    assert _sweep_row("weights") == {n for n in CONTROLLER_NAMES if accepts(n, "weights")}


def _calls(prefix: str) -> list[tuple[list, dict]]:
    """The positional and keyword arguments of every inline-code call starting with ``prefix``
    whose arguments are all literals (the positional ones strings: an id, not ``...``)."""
    calls = []
    for span in re.findall(r"`([^`]+)`", INLINE):
        if not span.startswith(prefix):
            continue
        call = ast.parse(span.replace("\n", " "), mode="eval").body
        try:
            args = [ast.literal_eval(a) for a in call.args]
            kwargs = {k.arg: ast.literal_eval(k.value) for k in call.keywords}
        except ValueError:  # a placeholder such as PATH
            continue
        if all(isinstance(a, str) for a in args):
            calls.append((args, kwargs))
    return calls


def _check_reach(env, reach: dict) -> None:
    """The episode is the given reach: its x0, xk [m] and T [s]."""
    ep = env.unwrapped.episode
    for key in ("start_m", "end_m", "duration_s"):
        if key in reach:
            assert getattr(ep, key) == pytest.approx(reach[key], abs=1e-12), key


def test_the_readme_s_env_reach_calls_run_as_written() -> None:
    """v0 takes the reach in its constructor and as reset options, v1 only as reset options."""
    makes, resets = _calls("gym.make("), _calls("env.reset(")
    assert makes and resets
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", ".*Arm4DOF-v0 is out of date", DeprecationWarning)
        for args, kwargs in makes:
            env = gym.make(*args, **kwargs)
            env.reset(seed=0)
            _check_reach(env, kwargs)
        for env_id in ("arm4dof:Arm4DOF-v0", "arm4dof:Arm4DOF-v1"):
            env = gym.make(env_id)
            for _, kwargs in resets:
                env.reset(seed=0, **kwargs)
                _check_reach(env, kwargs["options"])
    with pytest.raises(TypeError, match="start_m"):
        gym.make("arm4dof:Arm4DOF-v1", start_m=[1.0, 1.0, 1.0])

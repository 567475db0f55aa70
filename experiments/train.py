"""Train PPO or SAC on ``Arm4DOF-v1`` random reaches (direct or residual), with a learning curve.

Needs the ``[rl]`` extra. N training envs step in one batch (:class:`~arm4dof.envs.gym.sb3_vec.BatchVecEnv`),
observations and rewards are normalised by SB3's ``VecNormalize``. Every ``eval_every`` steps
the deterministic policy is evaluated on 32 fixed random reaches (:mod:`arm4dof.experiments.rl_eval`,
seed :data:`CURVE_SEED`); at the end on the evaluation reaches (``EVAL_SEED``) against the
baselines. Outputs in ``out``: ``curve.csv``, ``curve.png``, ``policy.zip``, ``vecnormalize.pkl``,
``summary.json``, each written atomically. At every curve point a checkpoint is written (the curve so far,
the policy and its normalisation, ``checkpoint.json``: :mod:`~arm4dof.experiments.train_checkpoint`), so a
run that is killed keeps its curve and its last checkpoint, and ``resume`` continues it; ``summary.json``
(and ``curve.png``) come only with the finished run (an earlier run's are removed when a new run starts in
the same ``out``). The output files are written by :mod:`~arm4dof.experiments.train_outputs`; what is asked
of stable-baselines3 is in :mod:`~arm4dof.experiments.train_sb3`.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from arm4dof.envs.gym.registration import ENV_ID_V1
from arm4dof.experiments.campaign.outdir import OutputLock
from arm4dof.experiments.train_checkpoint import CHECKPOINT, Resumed, read_checkpoint, save_policy, write_checkpoint
from arm4dof.experiments.train_outputs import clear_for_new_run, make_out, write_curve, write_results
from arm4dof.experiments.train_sb3 import curve_callback, import_sb3, make_model, training_env
from arm4dof.errors import UsageError
from arm4dof.experiments.rl_eval import EVAL_SEED, baselines, evaluate

__all__ = ["ALGOS", "HYPERPARAMETERS", "learned", "train"]

ALGOS = ("ppo", "sac")
#: Seed of the curve's evaluation reaches: sub-env i draws from seed + i, so these 32 share none with
#: the final evaluation's (``EVAL_SEED`` + 0..63) nor with training's (seed + 0..n_envs - 1).
CURVE_SEED = EVAL_SEED + 10_000
#: Reaches of each curve point (and of ``curve_baselines``).
CURVE_EPISODES = 32
#: Hyperparameters per algorithm (SB3 keyword arguments).
HYPERPARAMETERS: dict[str, dict[str, Any]] = {
    "ppo": dict(n_steps=256, batch_size=512, n_epochs=10, learning_rate=3e-4, gamma=0.99, gae_lambda=0.95,
                clip_range=0.2, ent_coef=0.0, policy_kwargs=dict(net_arch=[256, 256], log_std_init=-1.0)),
    "sac": dict(learning_rate=3e-4, buffer_size=300_000, batch_size=256, gamma=0.99, learning_starts=5_000,
                train_freq=1, gradient_steps=1, policy_kwargs=dict(net_arch=[256, 256])),
}


#: Floats per env and step in PPO's rollout buffer (float32): the observation (31), the action (4),
#: reward, episode start, value, log-probability, advantage and return.
ROLLOUT_FLOATS = 31 + 4 + 6


#: Most torch and batch threads: as ``arm4dof paper --workers`` (far more crashed torch at start).
MAX_THREADS = 64
#: The largest reward weight of ``env_kwargs`` a training takes: far above v1's (1000 /m, 50 /J, 0.01), and low
#: enough that a step's reward stays finite in SB3's float32 buffers (1e39 overflowed them and the policy went NaN).
MAX_REWARD_WEIGHT = 1e6


def _check_weights(env_kwargs: dict[str, Any]) -> None:
    """Refuse a reward weight of ``env_kwargs`` above :data:`MAX_REWARD_WEIGHT` (the env checks the rest)."""
    for name in ("tracking_weight", "energy_weight", "effort_weight"):
        value = env_kwargs.get(name)
        if isinstance(value, (int, float)) and value > MAX_REWARD_WEIGHT:
            flag = f" (--{name.replace('_', '-')})" if name != "tracking_weight" else ""
            raise UsageError(f"{name}{flag} must be at most {MAX_REWARD_WEIGHT:g} for training, got {value:g}")


def _check_sizes(n_envs: int, algo: str, eval_episodes: int, seed: int, nthread: int) -> None:
    """Refuse, before anything is allocated or written, ``n_envs`` beyond the memory available (the batch's
    :data:`~arm4dof.envs.gym.batched.BYTES_PER_ENV` plus, for PPO, its rollout of ``n_steps`` per env), an
    ``eval_episodes`` batch beyond it (evaluated only after the training), a seed outside 0 .. 2**32 - 1 and
    threads outside 1 .. :data:`MAX_THREADS`."""
    from arm4dof.controllers.errors import check_int_in
    from arm4dof.envs.gym.batched import check_num_envs
    from arm4dof.experiments.argtypes import SEED_MAX

    rollout = HYPERPARAMETERS["ppo"]["n_steps"] * ROLLOUT_FLOATS * 4 if algo == "ppo" else 0
    check_num_envs(n_envs, rollout, what="n_envs")
    check_num_envs(eval_episodes, what="eval_episodes (--eval-episodes)")
    check_int_in("seed (--seed)", seed, 0, SEED_MAX, shown=f"0 .. 2**32 - 1 = {SEED_MAX}")
    check_int_in("nthread (--threads)", nthread, 1, MAX_THREADS)


#: The targets of :func:`learned` [m]: direct, the final goal error; residual, the mean tracking error.
DIRECT_GOAL_M, RESIDUAL_TRACKING_M = 0.05, 1e-3


def learned(mode: str, row: dict[str, float], reference: dict[str, float]) -> bool:
    """The targets of issue 14 (:func:`target_rule`): direct, final tip error <= 5 cm; residual, mean tracking
    < 1 mm with less electrical energy than the controller alone (``reference``)."""
    if mode == "direct":
        return row["final_goal_error_m"] <= DIRECT_GOAL_M
    return row["mean_tracking_error_m"] < RESIDUAL_TRACKING_M and row["energy_j"] < reference["energy_j"]


def target_rule(mode: str) -> str:
    """:func:`learned`'s rule for ``mode``, in words, as ``summary.json`` names it."""
    if mode == "direct":
        return f"final goal error <= {DIRECT_GOAL_M:g} m"
    return (f"mean tracking error < {RESIDUAL_TRACKING_M:g} m and less electrical energy than the zero action "
            "(the base criterion alone)")


def env_settings(base_controller: str | None, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The effective settings of the envs a training makes (``record_wrapper.env_record``: mode, action, reward
    weights, residual scale, base criterion and its options, task) and their control period [s]; not an episode's
    reach, which each reset draws anew."""
    import gymnasium as gym  # noqa: PLC0415 - with the rl extra, as the training itself

    from arm4dof.envs.gym.record_wrapper import env_record  # noqa: PLC0415

    env = gym.make(f"arm4dof:{ENV_ID_V1}", task="random", base_controller=base_controller, **env_kwargs)
    try:
        env.reset(seed=0)
        record = {k: v for k, v in env_record(env.unwrapped).items() if k != "episode"}
        return json.loads(json.dumps({**record, "control_period_s": float(env.unwrapped.dt)}, default=str))
    finally:
        env.close()


def train(*, mode: str = "direct", algo: str = "ppo", steps: int = 200_000, n_envs: int = 16, seed: int = 0,
          out: Path = Path("results/train"), base_controller: str | None = None, nthread: int = 1,
          eval_every: int = 50_000, eval_episodes: int = 64, env_kwargs: dict[str, Any] | None = None,
          resume: bool = False) -> dict[str, Any]:
    """Train, write the curve and the policy, evaluate; return the summary (also ``summary.json``).

    ``steps`` is a request: SB3 trains whole batch steps of ``n_envs`` env steps, and PPO whole rollouts
    of ``n_steps`` x ``n_envs`` (256 x 16 = 4096 by default), so the run ends at the first such multiple
    at or past ``steps``. The summary's ``steps`` is what was trained (the model's ``num_timesteps``),
    ``steps_requested`` the request. A curve point is taken at the first batch step at or past each
    multiple of ``eval_every``, and its ``steps`` is the env steps trained by then.

    The curve and its baselines (``curve_baselines``) are on the curve's 32 reaches, the final
    evaluation and ``baselines`` on the evaluation's; ``steps_to_target`` is the first curve point
    that meets :func:`learned`.

    ``resume`` continues the killed training in ``out`` from its last checkpoint
    (:mod:`~arm4dof.experiments.train_checkpoint`) to ``steps``, with the same settings: the policy, its
    normalisation and the curve so far are the checkpoint's; the training envs start again from ``seed``, so
    the result is not bit for bit that of an uninterrupted run (``summary.json`` says ``resumed_from_steps``).
    SAC's replay buffer is not in the checkpoint (it may hold hundreds of MB): a resumed SAC refills it from
    its resumed steps.

    Raises:
        UsageError: On a bad mode or algo, a base controller in the direct mode (the residual mode's default
            is velocity), ``n_envs`` or ``eval_episodes`` that would not fit in the memory available, a seed
            outside 0 .. 2**32 - 1, ``nthread`` outside 1 .. 64, a reward weight in ``env_kwargs`` above
            :data:`MAX_REWARD_WEIGHT`, an ``env_kwargs`` the env refuses, or an ``out`` that is not a directory
            and cannot be made one (each before ``out`` is made or changed).
        OutputDirBusy: If another arm4dof process holds ``out`` (a training, a campaign, a paper run).
        UsageError: With ``resume``, as :func:`~arm4dof.experiments.train_checkpoint.read_checkpoint` says.

    ``env_kwargs`` (``Arm4DOF-v1`` arguments such as ``energy_weight`` or ``residual_scale_nm``) apply to the
    training, the policy's evaluation and the zero and random baselines (:func:`baselines`).
    """
    if mode not in ("direct", "residual") or algo not in ALGOS:
        raise UsageError(f"mode must be direct or residual and algo one of {ALGOS}, got {mode!r}, {algo!r}")
    if mode == "direct" and base_controller is not None:
        raise UsageError(f"base_controller (--base-controller {base_controller}) is an option of the residual mode; "
                         "the direct mode has none: drop it or give --mode residual")
    bc = (base_controller or "velocity") if mode == "residual" else None
    _check_sizes(n_envs, algo, eval_episodes, seed, nthread)
    kw = dict(env_kwargs or {})
    _check_weights(kw)
    settings = json.loads(json.dumps({"mode": mode, "algo": algo, "n_envs": n_envs, "seed": seed, "base_controller": bc,
                                      "eval_every": eval_every, "env_kwargs": kw, "hyperparameters": HYPERPARAMETERS[algo]}))
    if resume and not out.is_dir():
        raise UsageError(f"{out} has no training checkpoint ({CHECKPOINT}) to resume: drop --resume")
    env = env_settings(bc, kw)  # one env made here: what it refuses (a residual scale, ...) is said before --out
    make_out(out)
    with OutputLock(out):  # a second run on the same --out is refused, naming this one's PID
        resumed = read_checkpoint(out, settings) if resume else clear_for_new_run(out)
        return _train(settings, steps, out, nthread, eval_episodes, resumed, env)


def _train(settings: dict[str, Any], steps: int, out: Path, nthread: int, eval_episodes: int,
           resumed: Resumed | None, env: dict[str, Any]) -> dict[str, Any]:
    """:func:`train` past its checks, in its locked ``out`` (from the checkpoint ``resumed``, if given)."""
    sb3, torch = import_sb3()
    torch.set_num_threads(max(1, nthread))
    bc, kw = settings["base_controller"], settings["env_kwargs"]
    hp = HYPERPARAMETERS[settings["algo"]]
    vec = training_env(settings["n_envs"], settings["seed"], bc, nthread, kw, hp["gamma"],
                       None if resumed is None else resumed.files / "vecnormalize.pkl")
    model = make_model(sb3, settings, hp, vec, resumed)
    act = lambda o: model.predict(vec.normalize_obs(o), deterministic=True)[0]  # noqa: E731
    on_curve = {k: v.row() for k, v in baselines(base_controller=bc, episodes=CURVE_EPISODES, seed=CURVE_SEED,
                                                 nthread=nthread, env_kwargs=kw).items()}
    curve = [] if resumed is None else list(resumed.curve)
    start = time.perf_counter() - (curve[-1]["wall_s"] if curve else 0.0)  # a resumed curve's clock goes on
    probe = lambda: evaluate(act, base_controller=bc, episodes=CURVE_EPISODES,  # noqa: E731
                             seed=CURVE_SEED, nthread=nthread, env_kwargs=kw).row()

    def checkpoint() -> None:
        write_curve(out, curve)
        write_checkpoint(out, settings, model, vec, curve)

    done = 0 if resumed is None else resumed.steps
    model.learn(max(0, steps - done), callback=curve_callback(settings["eval_every"], probe, curve, start, checkpoint),
                reset_num_timesteps=resumed is None)
    train_s = time.perf_counter() - start
    checkpoint()  # the learning's end: a kill during the evaluation below resumes to the evaluation alone
    save_policy(out, model, vec)
    final = evaluate(act, base_controller=bc, episodes=eval_episodes, nthread=nthread, env_kwargs=kw).row()
    base = {k: v.row() for k, v in baselines(base_controller=bc, episodes=eval_episodes, nthread=nthread,
                                             env_kwargs=kw).items()}
    run = dict(steps_trained=int(model.num_timesteps), steps_requested=steps, eval_episodes=eval_episodes,
               threads=nthread, resumed=resumed, train_s=train_s, env=env)
    summary = _summary(settings, run, curve, on_curve, final, base)
    write_results(out, curve, summary)
    return summary


def _summary(settings: dict[str, Any], run: dict[str, Any], curve: list[dict[str, float]],
             on_curve: dict[str, dict[str, float]], final: dict[str, float],
             base: dict[str, dict[str, float]]) -> dict[str, Any]:
    """``summary.json`` of a finished training: its settings, the ``run``'s facts (steps trained and requested,
    evaluation episodes, threads, the checkpoint resumed, wall time [s]), the first curve point that meets
    :func:`learned`, the final evaluation ``final`` against the baselines ``base`` and the curve's baselines."""
    mode, resumed = settings["mode"], run["resumed"]
    reference = "zero action" if mode == "residual" else "velocity controller"
    return {"mode": mode, "algo": settings["algo"], "base_controller": settings["base_controller"],
            "steps": run["steps_trained"], "steps_requested": run["steps_requested"], "n_envs": settings["n_envs"],
            "seed": settings["seed"], "eval_every": settings["eval_every"], "eval_episodes": run["eval_episodes"],
            "curve_episodes": CURVE_EPISODES,
            "threads": run["threads"],  # torch's reductions may differ in the last bits with the thread count
            "resumed_from_steps": None if resumed is None else resumed.steps, "train_wall_s": run["train_s"],
            "steps_to_target": next((r["steps"] for r in curve if learned(mode, r, on_curve[reference])), None),
            "target_rule": target_rule(mode), "target_reached": learned(mode, final, base[reference]),
            "reaches": {"curve": {"episodes": CURVE_EPISODES, "seed": CURVE_SEED},
                        "final": {"episodes": run["eval_episodes"], "seed": EVAL_SEED}},
            "env_kwargs": settings["env_kwargs"], "env": run["env"],
            "policy": final, "baselines": base, "curve_baselines": on_curve,
            "hyperparameters": HYPERPARAMETERS[settings["algo"]]}

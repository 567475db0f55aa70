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
the same ``out``).
"""

from __future__ import annotations

import csv
import json
import shutil
import time
from pathlib import Path
from typing import Any

import gymnasium as gym

from arm4dof.envs.gym.registration import ENV_ID_V1
from arm4dof.envs.logs.outputs import AtomicOutput, check_outputs, write_atomic
from arm4dof.experiments.campaign.outdir import OutputLock
from arm4dof.experiments.train_checkpoint import (CHECKPOINT, CHECKPOINTS, Resumed, check_fresh, read_checkpoint,
                                                  save_policy, write_checkpoint)
from arm4dof.errors import UsageError
from arm4dof.experiments.rl_eval import EVAL_SEED, baselines, evaluate

__all__ = ["ALGOS", "CURVE_COLUMNS", "HYPERPARAMETERS", "learned", "replot", "train"]

ALGOS = ("ppo", "sac")
#: Seed of the curve's evaluation reaches: sub-env i draws from seed + i, so these 32 share none with
#: the final evaluation's (``EVAL_SEED`` + 0..63) nor with training's (seed + 0..n_envs - 1).
CURVE_SEED = EVAL_SEED + 10_000
#: Reaches of each curve point (and of ``curve_baselines``).
CURVE_EPISODES = 32
#: Columns of ``curve.csv``.
CURVE_COLUMNS = ("steps", "wall_s", "final_goal_error_m", "mean_tracking_error_m", "energy_j", "episode_return")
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


def _make_out(out: Path) -> None:
    """Make the output directory ``out``, or :class:`UsageError` naming it (an existing file, say)."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"out (--out) must be a directory, and {out} is a file: give another path")
    check_outputs({}, directories={"--out": out})  # a symlink loop, a dangling link, a file above: named as such
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot make the output directory {out} (--out): {exc.strerror}") from None


def _sb3():
    try:
        import stable_baselines3
        import torch
    except ImportError as exc:
        raise UsageError(f"training needs the rl extra: pip install 'arm4dof[rl]' ({exc})") from None
    return stable_baselines3, torch


def learned(mode: str, row: dict[str, float], reference: dict[str, float]) -> bool:
    """The targets of issue 14: direct, final tip error <= 5 cm; residual, mean tracking < 1 mm with less
    electrical energy than the controller alone (``reference``)."""
    if mode == "direct":
        return row["final_goal_error_m"] <= 0.05
    return row["mean_tracking_error_m"] < 1e-3 and row["energy_j"] < reference["energy_j"]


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
            :data:`MAX_REWARD_WEIGHT`, or an ``out`` that is not a directory and cannot be made one.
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
    _make_out(out)
    with OutputLock(out):  # a second run on the same --out is refused, naming this one's PID
        resumed = read_checkpoint(out, settings) if resume else _fresh(out)
        return _train(settings, steps, out, nthread, eval_episodes, resumed)


def _fresh(out: Path) -> None:
    """Make ``out`` ready for a new training: refused over an unfinished one or another command's summary.json; a
    finished training's outputs there are removed (they are never left beside a new, unfinished curve)."""
    check_fresh(out)
    summary = out / "summary.json"
    if summary.is_file():
        try:
            ours = "algo" in json.loads(summary.read_text())
        except (OSError, ValueError, TypeError):
            ours = False
        if not ours:
            raise UsageError(f"{out} holds a summary.json that is not a training's: give another --out")
        for name in ("summary.json", "curve.png", "curve.csv", "policy.zip", "vecnormalize.pkl", CHECKPOINT):
            (out / name).unlink(missing_ok=True)
    shutil.rmtree(out / CHECKPOINTS, ignore_errors=True)


def _train(settings: dict[str, Any], steps: int, out: Path, nthread: int, eval_episodes: int,
           resumed: Resumed | None) -> dict[str, Any]:
    """:func:`train` past its checks, in its locked ``out`` (from the checkpoint ``resumed``, if given)."""
    sb3, torch = _sb3()
    torch.set_num_threads(max(1, nthread))
    mode, algo, bc, kw = settings["mode"], settings["algo"], settings["base_controller"], settings["env_kwargs"]
    hp = HYPERPARAMETERS[algo]
    vec = _training_env(settings["n_envs"], settings["seed"], bc, nthread, kw, hp["gamma"],
                        None if resumed is None else resumed.files / "vecnormalize.pkl")
    model = _model(sb3, settings, vec, resumed)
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
    model.learn(max(0, steps - done), callback=_curve_callback(settings["eval_every"], probe, curve, start, checkpoint),
                reset_num_timesteps=resumed is None)
    train_s = time.perf_counter() - start
    checkpoint()  # the learning's end: a kill during the evaluation below resumes to the evaluation alone
    save_policy(out, model, vec)
    final = evaluate(act, base_controller=bc, episodes=eval_episodes, nthread=nthread, env_kwargs=kw).row()
    base = {k: v.row() for k, v in baselines(base_controller=bc, episodes=eval_episodes, nthread=nthread,
                                             env_kwargs=kw).items()}
    reference = "zero action" if mode == "residual" else "velocity controller"
    summary = {"mode": mode, "algo": algo, "base_controller": bc, "steps": int(model.num_timesteps),
               "steps_requested": steps, "n_envs": settings["n_envs"], "seed": settings["seed"],
               "eval_every": settings["eval_every"], "eval_episodes": eval_episodes, "curve_episodes": CURVE_EPISODES,
               "threads": nthread,  # torch's reductions may differ in the last bits with the thread count
               "resumed_from_steps": None if resumed is None else resumed.steps, "train_wall_s": train_s,
               "steps_to_target": next((r["steps"] for r in curve if learned(mode, r, on_curve[reference])), None),
               "target_reached": learned(mode, final, base[reference]), "env_kwargs": kw, "policy": final,
               "baselines": base, "curve_baselines": on_curve, "hyperparameters": hp}
    _write(out, curve, summary)
    return summary


def _model(sb3, settings: dict[str, Any], vec, resumed: Resumed | None):
    """A new PPO or SAC on ``vec``, or the checkpoint's policy; a resumed SAC, whose replay buffer is not in the
    checkpoint, collects ``learning_starts`` steps again before it learns."""
    algorithm = sb3.PPO if settings["algo"] == "ppo" else sb3.SAC
    hp = HYPERPARAMETERS[settings["algo"]]
    if resumed is None:
        return algorithm("MlpPolicy", vec, seed=settings["seed"], device="cpu", verbose=0, **hp)
    model = algorithm.load(resumed.files / "policy.zip", env=vec, device="cpu")
    if "learning_starts" in hp:
        model.learning_starts = int(model.num_timesteps) + hp["learning_starts"]
    return model


def _training_env(n_envs: int, seed: int, base_controller: str | None, nthread: int, env_kwargs: dict[str, Any],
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


def _curve_callback(every: int, probe, curve: list[dict[str, float]], start: float, checkpoint):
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


def replot(out: Path) -> None:
    """Write ``curve.png`` again from a finished run's ``curve.csv`` and ``summary.json``."""
    with open(out / "curve.csv", newline="") as fh:
        curve = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]
    _write(out, curve, json.loads((out / "summary.json").read_text()))


def write_curve(out: Path, curve: list[dict[str, float]]) -> None:
    """``curve.csv``: the points so far, replaced atomically (also at every curve point, to watch a training)."""
    with AtomicOutput(out / "curve.csv", "learning curve") as tmp, tmp.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CURVE_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(curve)


def _write(out: Path, curve: list[dict[str, float]], summary: dict[str, Any]) -> None:
    """``curve.csv``, ``curve.png`` and ``summary.json``, each atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    write_curve(out, curve)
    write_atomic(out / "summary.json", json.dumps(summary, indent=2, default=str) + "\n", "summary")
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    steps = [r["steps"] for r in curve]
    a.semilogy(steps, [r["final_goal_error_m"] * 1e3 for r in curve], "o-", label="policy")
    b.plot(steps, [r["energy_j"] for r in curve], "o-", label="policy")
    for name, row in summary["curve_baselines"].items():
        name = f"{name} ({summary['base_controller']} alone)" if name == "zero action" and summary["base_controller"] else name
        a.axhline(max(row["final_goal_error_m"] * 1e3, 1e-6), ls="--", lw=1, label=name, color=f"C{len(a.lines)}")
        b.axhline(row["energy_j"], ls="--", lw=1, label=name, color=f"C{len(b.lines)}")
    a.set(xlabel="training steps", ylabel="final tip error [mm] (32 random reaches)", title=summary["mode"])
    b.set(xlabel="training steps", ylabel="electrical energy per episode [J]", title=summary["mode"])
    for ax in (a, b):
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
        ax.legend(fontsize=8)
    fig.tight_layout()
    with AtomicOutput(out / "curve.png", "figure") as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)

"""Campaign throughput against raw ``Batch.step``, measured side by side in one run.

    python benchmarks/bench_campaign.py [--runs 1024] [--steps 1000] [--repeats 3] [--nthread 2]
                                        [--workers N] [--controllers velocity,...] [--single-process]
                                        [--single] [--cli]

* raw: ``Batch(model, N, nthread, persistent=True)``, constant controls, ``steps`` calls of
  ``Batch.step(stage=mjSTAGE_VEL)``: the ceiling, in arm-steps/s;
* raw, same batches: one Python thread per worker, each stepping its share of the N arms in
  consecutive batches of ``batch_runner.BATCH_RUNS`` on one C thread, as the campaign's workers step
  them (smaller batches stay in cache, so this ceiling is higher);
* raw, same batches, timers stopped: the same with MuJoCo's timers reading 0 s, as a rollout steps
  (:func:`~arm4dof.envs.core.timers.timers_stopped`): the like-for-like ceiling. The two raw figures above
  are MuJoCo as it ships, whose own clock a campaign does not pay;
* campaign: :func:`~arm4dof.experiments.campaign.driver.run_campaign` on a spec of N runs of the
  paper's example (T = steps h), as ``arm4dof campaign`` runs it by default: local worker
  processes (one per CPU), chunks of ``campaign.chunk_runs``, rows to Parquet. Timed from the
  call until the last chunk is written, worker start included, the report excluded
  (``CampaignResult.run_wall_s``; the report's time is printed apart);
* one process: :func:`~arm4dof.experiments.campaign.batch_runner.run_chunk` on all N runs in this
  process, its two halves overlapped on threads (what a single worker with ``nthread`` threads
  reaches; only with ``--single-process``).

After the verdicts, :func:`print_budget` splits what each campaign took beyond like-for-like raw stepping into
the part outside its chunks and the part inside them, against the allowance the 85 % goal leaves.

Beside each wall-time ratio a CPU-time one (``cpu``): user plus system seconds of the raw stepping (timers stopped)
threads against those of the campaign until its report starts, its worker processes' and this process's
(``--cli``, in ``bench_campaign_cli.py``: of each whole process tree). It counts the work done rather than
the time taken, so time the machine gives other tenants is left out of it; cache and clock contention
still move it (on the 2-core host of 2026-12-17 it spread about as widely as the wall-time ratio).

The paper's example (section 4) is the velocity criterion, eq 98, with W of eq 97; it is
timed with both weights, ``model`` and ``paper``, and the goal of issue 6 section 4 (at
least 70% of raw) is judged on it. Raw runs alternate with the cases (raw, case, raw, case,
..., raw), so machine noise hits them alike; the figures are medians over the repeats, and
each ratio is the median of the per-repeat ratios to the mean of the two raw runs beside
the case. ``--cli`` times the command line instead, end to end (process start, import, workers, Parquet
parts and report, into a new directory): ``python -m arm4dof.experiments campaign SPEC --out DIR`` on
the same spec written to a TOML file, in turns with a raw process (``python -c``: import mujoco and
arm4dof's model, then make and step each of the campaign's chunks, ``campaign.chunk_runs`` arms a batch,
one after another: the same batches, since one batch of every run is slower per arm), so that both pay a
process start. ``--single`` adds the
single-simulation and per-sim batch µs/step table of ``bench_controllers.py``.
"""

from __future__ import annotations

import argparse
import platform
import resource
import sys
import tempfile
import threading
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco.batch import Batch


from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.experiments.campaign.batch_runner import BATCH_RUNS, run_chunk
from arm4dof.experiments.campaign.dataset import RunDataset
from arm4dof.experiments.campaign.driver import default_workers, make_chunks, run_campaign
from arm4dof.experiments.campaign.overlap import pieces
from arm4dof.experiments.campaign.runspec import RunSpec
from arm4dof.experiments.campaign.spec import parse_spec
from arm4dof.envs.core.timers import timers_stopped

#: Fraction of raw ``Batch.step`` throughput the campaign must reach (issue 6, section 4).
GOAL = 0.7

#: Fraction every criterion's campaign must reach, run_campaign called in this process with its local workers
#: (issue 15, goal 2; the command line end to end is ``--cli``).
EVERY_GOAL = 0.85


def cpu_s(who: int) -> float:
    """User plus system CPU seconds of this process (``resource.RUSAGE_SELF``, every thread) or of its
    children that have been waited for (``RUSAGE_CHILDREN``, theirs included)."""
    usage = resource.getrusage(who)
    return usage.ru_utime + usage.ru_stime


def time_raw(n: int, steps: int, nthread: int) -> float:
    """Seconds for ``steps`` raw batch steps of ``n`` arms at constant voltages, one batch on ``nthread`` threads."""
    return time_raw_batches([[n]], steps, nthread)[0]


def campaign_batches(n: int, workers: int) -> list[list[int]]:
    """Per worker, the sizes of the batches a campaign of ``n`` runs steps: :func:`make_chunks`' chunks dealt
    to the workers in turn, each cut into batches by :func:`pieces` (a worker's chunk is not split)."""
    spec = paper_spec("velocity", None, n, 1)
    lanes: list[list[int]] = [[] for _ in range(max(1, workers))]
    for k, (_, runs) in enumerate(make_chunks(list(spec.runs), spec.chunk_runs, workers=workers)):
        lanes[k % len(lanes)] += [s.stop - s.start for group in pieces(len(runs), BATCH_RUNS, False) for s in group]
    return lanes


def time_raw_batches(lanes: list[list[int]], steps: int, nthread: int = 1) -> tuple[float, float]:
    """Wall seconds, and this process's CPU seconds (every thread), for one Python thread per lane, each
    stepping its batches (of the sizes given, e.g. from :func:`campaign_batches`) one after another on
    ``nthread`` C threads, ``steps`` raw steps each at constant voltages; the batches are made before the
    clock starts (``Batch.step`` releases the GIL, so the lanes run side by side)."""
    model = load_model()
    batches = [[Batch(model, size, nthread, persistent=True) for size in lane] for lane in lanes]
    for lane in batches:
        for batch in lane:
            batch.bind("ctrl")[:] = 0.25 * model.actuator_ctrlrange[:, 1]
            batch.step(stage=mujoco.mjtStage.mjSTAGE_VEL)

    def run(lane: list) -> None:
        for batch in lane:
            for _ in range(steps):
                batch.step(stage=mujoco.mjtStage.mjSTAGE_VEL)

    threads = [threading.Thread(target=run, args=(lane,)) for lane in batches]
    start, cpu = time.perf_counter(), cpu_s(resource.RUSAGE_SELF)
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return time.perf_counter() - start, cpu_s(resource.RUSAGE_SELF) - cpu


def paper_spec(name: str, weights: str | None, n: int, steps: int):
    """A campaign of ``n`` runs of the paper's reach with one controller, lasting ``steps`` steps."""
    sweep = {"controller": name, "duration_s": steps * load_model().opt.timestep, "seed": {"count": n}}
    if weights is not None:
        sweep["weights"] = weights
    return parse_spec({"campaign": {"name": f"bench-{name}"}, "sweep": sweep})


def time_campaign(name: str, weights: str | None, n: int, steps: int, workers: int
                  ) -> tuple[float, float, float, float]:
    """(run, report) wall seconds of ``arm4dof campaign`` on ``n`` runs of the paper's example, the CPU
    seconds of the campaign until its last chunk is written (``CampaignResult.run_cpu_s``: its worker
    processes' start, import and stepping, and this process's chunking, warm-up and rows to Parquet), and
    the wall seconds of its chunks per worker (their ``chunk_wall_time_s``, summed over the chunks and
    divided by the workers that ran, ``workers`` or the chunks if fewer, at least one: what a worker spent inside
    chunks, were they dealt out evenly). The
    report's plotting import is a forked report process's in the first campaign of this process (not in
    that CPU time), then once a thread's here, whose part before the last chunk was written counts; the
    later repeats find the modules loaded (report_writer)."""
    spec = paper_spec(name, weights, n, steps)
    with tempfile.TemporaryDirectory() as out:
        result = run_campaign(spec, out_dir=out, workers=workers, bar=False)
        chunks = RunDataset(Path(out) / "runs").read().select(["chunk_id", "chunk_wall_time_s"]).to_pylist()
    assert result.new == n
    walls = {row["chunk_id"]: row["chunk_wall_time_s"] for row in chunks}
    chunk_s = sum(walls.values()) / max(1, min(workers, len(walls)))  # no more processes start than chunks
    return result.run_wall_s, result.report_wall_s, result.run_cpu_s, chunk_s


def time_one_process(name: str, weights: str | None, n: int, steps: int, nthread: int) -> float:
    """Seconds for ``run_chunk`` on ``n`` runs in this process (two overlapped halves)."""
    h = load_model().opt.timestep
    runs = [RunSpec(run_id=f"{name}-{i}", controller=name, weights=weights, duration_s=steps * h)
            for i in range(n)]
    start = time.perf_counter()
    rows = run_chunk(runs, nthread=nthread)
    elapsed = time.perf_counter() - start
    assert len(rows) == n and not any(r["diverged"] for r in rows)
    return elapsed


def cases(names: list[str] | None) -> list[tuple[str, str | None]]:
    """(controller, weights): the paper's example with both weights first, then the rest."""
    rest = [(name, None) for name in sorted(controllers.CONTROLLERS) if name != "velocity"]
    todo = [("velocity", "paper"), ("velocity", "model"), *rest]
    return [c for c in todo if names is None or c[0] in names]


def time_raws(args: argparse.Namespace) -> tuple[float, float, float, float, float]:
    """Raw seconds of one batch of every run on ``nthread`` threads; of the campaign's own batches side by side,
    and their CPU seconds; and the same two with MuJoCo's timers stopped."""
    lanes = campaign_batches(args.runs, args.workers)
    with timers_stopped():
        stopped = time_raw_batches(lanes, args.steps)
    return time_raw(args.runs, args.steps, args.nthread), *time_raw_batches(lanes, args.steps), *stopped


def measure(args: argparse.Namespace) -> dict[str, dict]:
    """Per case: lists of raw, campaign, report (and one-process) seconds and ratios, side by side.

    Raw runs before the first case and after every case; each case is judged against the mean
    of the two raw runs on either side of it, so a burst of load on the shared machine weighs
    on both sides of a ratio alike. Every raw reference is timed each time: one batch of every run (the
    issue's ceiling), the batches the campaign steps, and those with MuJoCo's timers stopped (like for like).
    """
    keys = ("raw", "same", "stopped", "campaign", "report", "ratio", "same_ratio", "stopped_ratio", "cpu_ratio",
            "process", "process_ratio", "chunks")
    out = {c: {k: [] for k in keys} for c in cases(args.controllers)}
    before = time_raws(args)
    for _ in range(args.repeats):
        for case, m in out.items():
            run_s, report_s, campaign_cpu_s, chunk_s = time_campaign(*case, args.runs, args.steps, args.workers)
            process_s = time_one_process(*case, args.runs, args.steps, args.nthread) if args.single_process else None
            after = time_raws(args)
            raw, same, _, stopped, stopped_cpu = (0.5 * (a + b) for a, b in zip(before, after))
            m["raw"].append(raw)
            m["same"].append(same)
            m["stopped"].append(stopped)
            m["campaign"].append(run_s)
            m["report"].append(report_s)
            m["chunks"].append(chunk_s)
            m["ratio"].append(raw / run_s)
            m["same_ratio"].append(same / run_s)
            m["stopped_ratio"].append(stopped / run_s)
            m["cpu_ratio"].append(stopped_cpu / campaign_cpu_s)
            if process_s is not None:
                m["process"].append(process_s)
                m["process_ratio"].append(raw / process_s)
            before = after
    return out


def print_table(args: argparse.Namespace, out: dict[str, dict]) -> None:
    """The raw ceilings, the campaign per case with its ratios to both, and the verdicts."""
    arm_steps = args.runs * args.steps
    raw = float(np.median([t for m in out.values() for t in m["raw"]]))
    same = float(np.median([t for m in out.values() for t in m["same"]]))
    stopped = float(np.median([t for m in out.values() for t in m["stopped"]]))
    print(f"raw Batch.step   N={args.runs}, {args.steps} steps, nthread={args.nthread}, constant controls: "
          f"{raw:.3f} s, {arm_steps / raw / 1e6:.3f} M arm-steps/s (median of the {args.repeats * len(out)} "
          "means of the raw runs beside each case)")
    print(f"raw, same batches: one thread per worker side by side, each stepping the batches (at most {BATCH_RUNS} "
          f"arms) of its chunks on one C thread, as the campaign's workers do: {same:.3f} s, "
          f"{arm_steps / same / 1e6:.3f} M arm-steps/s")
    print(f"raw, same batches, MuJoCo's timers stopped (as a rollout steps): {stopped:.3f} s, "
          f"{arm_steps / stopped / 1e6:.3f} M arm-steps/s ({same / stopped:.2f} times the speed with them)")
    print(f"campaign: {args.workers} local workers, run wall time (workers' start to the last Parquet part); "
          "ratio: raw one batch / campaign; same: raw same batches / campaign; stopped: the same, timers stopped "
          "(like for like); cpu: CPU seconds of raw same batches, timers stopped (the stepping threads) / CPU "
          "seconds of the campaign before its report (its workers' start, import and stepping, and this process's "
          "share: chunks, warm-up, Parquet)")
    head = (f"{'controller':<18} {'weights':<8} {'wall s':>8} {'M arm-steps/s':>14} {'runs/s':>8} {'ratio':>6} "
            f"{'same':>6} {'stopped':>8} {'cpu':>6}")
    print(head + (f" {'1-proc s':>9} {'ratio':>6}" if args.single_process else "") + f" {'report s':>9}")
    for (name, weights), m in out.items():
        wall = float(np.median(m["campaign"]))
        line = (f"{name:<18} {weights or '-':<8} {wall:>8.3f} {arm_steps / wall / 1e6:>14.3f} "
                f"{args.runs / wall:>8.0f} {np.median(m['ratio']):>6.2f} {np.median(m['same_ratio']):>6.2f} "
                f"{np.median(m['stopped_ratio']):>8.2f} {np.median(m['cpu_ratio']):>6.2f}")
        if args.single_process:
            line += f" {np.median(m['process']):>9.3f} {np.median(m['process_ratio']):>6.2f}"
        print(line + f" {np.median(m['report']):>9.2f}")
    paper = {weights: m for (name, weights), m in out.items() if name == "velocity"}
    if paper:
        worst = min(float(np.median(m["ratio"])) for m in paper.values())
        like = min(float(np.median(m["stopped_ratio"])) for m in paper.values())
        spread = "; ".join(f"{w}: {np.round(m['ratio'], 2).tolist()}" for w, m in paper.items())
        verdict = "meets" if worst >= GOAL else "misses"
        print(f"verdict: the paper's example (velocity, weights paper and model) runs at {worst:.2f} of raw one batch "
              f"as MuJoCo ships it (worse of the two; per-repeat ratios {spread}), {verdict} the {GOAL:.0%} goal set "
              f"against it; like for like (the same batches, timers stopped) it runs at {like:.2f}")
    for key, against in (("ratio", "one batch of every run"), ("same_ratio", "the same batches"),
                         ("stopped_ratio", "the same batches with MuJoCo's timers stopped"),
                         ("cpu_ratio", "the same batches with the timers stopped, in CPU seconds")):
        (name, weights), worst = min(((c, float(np.median(m[key]))) for c, m in out.items()), key=lambda x: x[1])
        verdict = "meet" if worst >= EVERY_GOAL else "miss"
        scope = "every criterion" if len(out) == len(cases(None)) else f"the {len(out)} cases run"
        print(f"verdict: against raw stepping of {against}, the slowest case ({name}"
              f"{', ' + weights if weights else ''}) runs at {worst:.2f}: the campaigns {verdict} the "
              f"{EVERY_GOAL:.0%} goal for {scope}")


def print_budget(out: dict[str, dict]) -> None:
    """Where the like-for-like goal's allowance goes: at :data:`EVERY_GOAL` of raw stepping of the same batches
    with the timers stopped, a campaign may take ``stopped / EVERY_GOAL``, i.e. ``stopped * (1 / EVERY_GOAL - 1)``
    beyond raw stepping. Per case (medians of the per-repeat seconds): that allowance, the campaign's time outside
    its chunks (run wall minus the chunks' wall per worker: the workers' start, chunking, rows to Parquet,
    reaping) and inside them beyond raw stepping (the control and its Python, each run's start and rows)."""
    print(f"like for like at {EVERY_GOAL:.0%}: seconds a campaign may spend beyond raw stepping (same batches, timers "
          "stopped), and where it spends them")
    print(f"{'controller':<18} {'weights':<8} {'allowed s':>10} {'outside chunks s':>17} {'in chunks s':>12} "
          f"{'outside / allowed':>18}")
    shares = []
    for (name, weights), m in out.items():
        stopped, wall, chunks = (np.asarray(m[k]) for k in ("stopped", "campaign", "chunks"))
        allowed = float(np.median(stopped * (1 / EVERY_GOAL - 1)))
        outside, inside = float(np.median(wall - chunks)), float(np.median(chunks - stopped))
        shares.append((outside / allowed, name, weights))
        print(f"{name:<18} {weights or '-':<8} {allowed:>10.3f} {outside:>17.3f} {inside:>12.3f} "
              f"{outside / allowed:>18.0%}")
    low, name, weights = min(shares)
    print(f"outside its chunks alone, a campaign spends {low:.0%} or more of that allowance (least: {name}"
          f"{', ' + weights if weights else ''}), before any control step")


def main() -> int:
    """Parse options and print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1024)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--nthread", type=int, default=2, help="MuJoCo threads of the raw batch (and one process)")
    parser.add_argument("--workers", type=int, default=default_workers(), help="campaign workers (default: CPUs)")
    parser.add_argument("--controllers", type=lambda s: s.split(","), default=None,
                        help="comma-separated controllers to time (default: all)")
    parser.add_argument("--single-process", action="store_true", help="also run_chunk in this process")
    parser.add_argument("--single", action="store_true", help="also the µs/step table of bench_controllers")
    parser.add_argument("--cli", action="store_true", help="time the command line end to end instead")
    args = parser.parse_args()
    print(f"mujoco {mujoco.__version__}, numpy {np.__version__}, python {platform.python_version()}, "
          f"{platform.machine()}; medians over {args.repeats} repeats")
    if args.cli:
        from bench_campaign_cli import measure_cli  # noqa: PLC0415 - benchmarks/bench_campaign_cli.py

        measure_cli(args)
        return 0
    out = measure(args)
    print_table(args, out)
    print_budget(out)
    if args.single:
        from bench_controllers import main as controllers_main  # noqa: PLC0415

        sys.argv = sys.argv[:1]
        controllers_main()
    return 0


if __name__ == "__main__":
    from anchors import print_anchors  # the same run's anchors: benchmarks/anchors.py

    status = main()
    print_anchors()
    sys.exit(status)

"""Run a campaign: skip what is done, chunk the rest, execute, write rows, then the report.

Layout of the output directory::

    .lock             held while a campaign runs here (outdir.OutputLock); its text is the holder's PID
    spec.toml         the spec as given, written by a campaign that finds no rows here (kept on --resume)
    runs/part-*.parquet   the dataset, one part per finished chunk (dataset.RunDataset); each part's
                          schema metadata holds the campaign's provenance (dataset.campaign_provenance)
    mcap/<run_id>.mcap    the runs the spec marks for MCAP; the rows' mcap_file is this path, relative to out
                          (written in mcap/.tmp-*/ and moved here when complete: outdir.publish_logs)
    summary.md, *.png     the report (report.write_report, in a forked process where one can be: report_writer)
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import resource
import time
from dataclasses import dataclass
from pathlib import Path

from arm4dof.envs.logs.outputs import check_output_dir
from arm4dof.errors import OutputDirError

from .backends import DEFAULT_RUNNER, RAY_TIMEOUT_S, Chunk, execute, usable_cpus
from .dataset import RunDataset, campaign_provenance
from .outdir import OutputLock, check_outside_campaigns, remove_stale_logs
from .progress import Progress
from .report_writer import ReportWriter
from .runspec import RunSpec
from .spec import CampaignSpec
from .spec_limits import MAX_LOGGED_PER_CHUNK, check_workers, most_workers

__all__ = ["CampaignResult", "make_chunks", "run_campaign", "default_threads", "default_workers"]


@dataclass(frozen=True)
class CampaignResult:
    """What a call did: runs in the spec, run now, found done; the report's files; ``failed``, the
    runs of the dataset whose row has status ``"failed"`` (those found done included).

    ``run_wall_s`` is the wall time from the call until the last chunk was written [s]
    (workers' start, stepping, the dataset; not the report), ``report_wall_s`` the report's.
    ``run_cpu_s`` is the CPU time (user + system) [s] of the same span: this process's (every thread,
    whatever else it runs meanwhile) and its local worker processes' (reaped once they stop, before
    the report; a Ray cluster's are not counted, nor the report process's plotting import: report_writer).
    """

    out_dir: Path
    total: int
    new: int
    resumed: int
    report_files: tuple[Path, ...]
    run_wall_s: float = 0.0
    report_wall_s: float = 0.0
    failed: int = 0
    run_cpu_s: float = 0.0


def _cpu_s() -> float:
    """User + system CPU time [s] of this process and of its children that were waited for."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def make_chunks(runs: list[RunSpec], chunk_runs: int, *, workers: int = 1) -> list[Chunk]:
    """Split runs into chunks of one group each, at most ``chunk_runs`` runs, sizes balanced.

    A campaign smaller than ``workers * chunk_runs`` gets smaller chunks, about
    ``len(runs) / workers`` runs each, so that every worker has one. A group with more than
    :data:`MAX_LOGGED_PER_CHUNK` runs to log puts those in chunks of their own, at most that many
    each, so a chunk never holds more MCAP files open. A chunk's id is a hash of its run ids,
    so the same runs always give the same file name.
    """
    chunk_runs = max(1, min(chunk_runs, math.ceil(len(runs) / max(1, workers))))
    groups: dict[tuple, list[RunSpec]] = {}
    for run in runs:
        groups.setdefault(run.group, []).append(run)
    chunks = []
    for members in groups.values():
        logged = [r for r in members if r.mcap]
        if len(logged) <= MAX_LOGGED_PER_CHUNK:
            chunks += _pieces(members, chunk_runs)
        else:
            chunks += _pieces([r for r in members if not r.mcap], chunk_runs)
            chunks += _pieces(logged, min(chunk_runs, MAX_LOGGED_PER_CHUNK))
    return chunks


def _pieces(members: list[RunSpec], size: int) -> list[Chunk]:
    """``members`` in balanced chunks of at most ``size`` runs, each named by a hash of its run ids."""
    pieces, out = math.ceil(len(members) / size), []
    for k in range(pieces):
        part = members[k * len(members) // pieces:(k + 1) * len(members) // pieces]
        out.append((hashlib.sha1("\n".join(r.run_id for r in part).encode()).hexdigest()[:16], part))
    return out


def default_workers() -> int:
    """Local worker processes by default: one per CPU this process may use."""
    return len(usable_cpus())


def local_workers(workers: int | None, spec: CampaignSpec) -> int:
    """Local worker processes for ``spec``: ``workers`` (default :func:`default_workers`, lowered to what the
    machine's memory holds), of which at most one per run can have a chunk.

    Raises:
        UsageError: If the machine's memory cannot hold the processes the ``workers`` given would start
            (:func:`~.spec_limits.check_workers`).
    """
    if workers == 0:
        return 0
    if workers is None:
        return max(1, min(default_workers(), most_workers(spec.runs, spec.chunk_runs, spec.timestep_s)))
    return check_workers(workers, spec.runs, spec.chunk_runs, spec.timestep_s)


def default_threads(backend: str, workers: int) -> int:
    """MuJoCo threads per chunk: the CPUs shared among local workers; 1 per Ray task."""
    if backend == "ray":
        return 1
    return max(1, len(usable_cpus()) // max(1, workers))


def _same_model(data: RunDataset, record: dict, out: Path) -> None:
    """Refuse to add runs to a dataset whose parts simulated another model (its file changed since).

    Raises:
        OutputDirError: Naming both SHA-256 digests.
    """
    before = data.provenance()
    if before and before.get("model_sha256") not in (None, record.get("model_sha256")):
        raise OutputDirError(f"{out} holds runs of another model (sha256 {before['model_sha256'][:12]}..., now "
                             f"{str(record.get('model_sha256'))[:12]}...): the model file changed since; "
                             "choose another --out")


def _pending(spec: CampaignSpec, data: RunDataset, *, resume: bool, out: Path) -> tuple[list[RunSpec], int]:
    """The runs still to do and the number already done; refuse to mix campaigns."""
    done = data.done_ids()
    if done and not resume:
        raise OutputDirError(f"{out} already holds {len(done)} runs; pass --resume to continue, "
                            "or choose another --out")
    unknown = done - {r.run_id for r in spec.runs}
    if unknown:
        raise OutputDirError(f"{out} holds {len(unknown)} runs that this spec does not define "
                            f"(e.g. {sorted(unknown)[0]}); it belongs to another spec: choose another --out")
    return [r for r in spec.runs if r.run_id not in done], len(done)


def run_campaign(spec: CampaignSpec, *, out_dir: str | Path, backend: str = "local", workers: int | None = None,
                 nthread: int | None = None, resume: bool = False, ray_address: str | None = None,
                 ray_timeout_s: float = RAY_TIMEOUT_S, runner: str = DEFAULT_RUNNER, spec_text: str | None = None,
                 bar: bool | None = None) -> CampaignResult:
    """Run every run of ``spec`` not yet in ``out_dir``'s dataset, then write the report.

    ``out_dir`` is locked for the whole call (:class:`~.outdir.OutputLock`): a second campaign
    there fails at once, and a killed one leaves it unlocked. If the call is interrupted or a
    chunk fails, the local workers are stopped at once; the chunks written so far stay.

    Args:
        spec: The validated campaign.
        out_dir: Output directory (created).
        backend: ``"local"`` or ``"ray"``.
        workers: Local worker processes (0: in this process), or CPUs of a local Ray instance;
            default :func:`default_workers`.
        nthread: MuJoCo threads per chunk; default :func:`default_threads`.
        resume: Continue a campaign whose dataset is in ``out_dir``.
        ray_address: Existing Ray cluster (default ``RAY_ADDRESS``, else a local instance).
        ray_timeout_s: Longest wait for that cluster to answer [s] (:func:`~.backends.init_ray`).
        runner: ``module:function`` that steps a chunk.
        spec_text: The spec file's text, saved as ``spec.toml``; its SHA-256 goes into the provenance.
        bar: Draw the progress bar; default when stderr is a terminal.

    Raises:
        OutputDirBusy: If another live campaign holds ``out_dir`` (the message names its PID).
        CampaignError: If ``out_dir`` holds another campaign, or one without ``resume``, or a chunk fails.
        UsageError: If this machine's memory cannot hold ``workers`` local processes (before anything is written).
    """
    start, cpu_start = time.perf_counter(), _cpu_s()
    out = Path(out_dir)
    if backend == "local":  # processes of this machine: bounded by its memory before anything is written
        workers = local_workers(workers, spec)
    else:
        workers = default_workers() if workers is None else workers
    check_output_dir(out)  # a file, a symlink that leads nowhere: before the checks that resolve it
    check_outside_campaigns(out)
    with contextlib.ExitStack() as stack:
        stack.enter_context(OutputLock(out))
        data = RunDataset(out / "runs")
        pending, resumed = _pending(spec, data, resume=resume, out=out)
        data.remove_temporaries()
        remove_stale_logs(out / "mcap")
        if spec_text is not None and (not resumed or not (out / "spec.toml").exists()):  # the spec of the rows
            (out / "spec.toml").write_text(spec_text, encoding="utf-8")
        nthread = default_threads(backend, workers) if nthread is None else nthread
        first = spec.runs[0] if spec.runs else None
        shipped = first is None or (first.model_file, first.joint_limits, first.attach_motors) == (None, "model", None)
        model = None if shipped else \
            first.model_source().build()[0]
        record = campaign_provenance(spec.name, spec_text, model)
        _same_model(data, record, out)
        report = stack.enter_context(ReportWriter(backend))  # forked first: it starts importing matplotlib
        progress = Progress(spec.name, total=len(spec.runs), done=resumed, bar=bar)
        todo = make_chunks(pending, spec.chunk_runs, workers=workers)
        chunks = execute(todo, backend=backend, workers=workers, nthread=nthread, runner=runner,
                         mcap_dir=str(out / "mcap"), ray_address=ray_address, ray_timeout_s=ray_timeout_s)
        left = len(todo)
        try:
            with contextlib.closing(chunks):  # stops the workers here, not whenever the generator is collected
                for (chunk_id, runs), rows in chunks:
                    for row in rows:
                        row["chunk_id"] = chunk_id
                    data.write_chunk(chunk_id, rows, provenance=record)
                    progress.advance(len(runs))
                    left -= 1
                    if 0 < left < workers:
                        report.worker_idle()
            # the last chunk is written and the workers are reaped: what follows is the report's
            ran, cpu_ran = time.perf_counter(), _cpu_s()
        except KeyboardInterrupt as exc:  # SIGINT, SIGTERM: the command line's one line gives the signal, then this
            exc.add_note(f"{progress.close(str(out), show=False)}; --resume continues")
            raise
        finally:
            if not progress.closed:
                progress.close(str(out))
            report.settle()  # never outlives the call: a later campaign here may fork its workers
        table = data.read()
        files = report.write(table, out, name=spec.name)
    return CampaignResult(out_dir=out, total=len(spec.runs), new=progress.new, resumed=resumed,
                          report_files=tuple(files), run_wall_s=ran - start,
                          report_wall_s=time.perf_counter() - ran, run_cpu_s=cpu_ran - cpu_start,
                          failed=table.column("status").to_pylist().count("failed"))

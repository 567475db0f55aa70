"""Campaign specs (TOML): validate them and expand them into a list of :class:`RunSpec`.

A spec has three tables (the README's "Campaigns" section has the full format)::

    [campaign]            name, sampling = "grid" | "random", samples, sample_seed, chunk_runs, mcap,
                          model (an MJCF file), site, joint_limits = "model" | "human"
    [sweep]               controller, weights, w, start_m, end_m, duration_s, motor_scale, noise_rad, seed
    [gains.<controller>]  that controller's gains, e.g. kx = [25.0, 50.0]

A scalar (or one vector) fixes a parameter; a list sweeps it (grid axis, or the
values a random sample picks from); ``{low, high, log}`` is a random range and
``{count, start}`` a range of seeds. Each controller gets its own product or
samples: ``weights``, ``w`` and gains apply only to controllers that take them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from arm4dof.assets.toml_file import check_keys, read_toml_text

from .runspec import RunSpec
from .spec_expand import Axis, controller_axes, grid, random_samples, select_mcap
from .spec_model import model_axes
from .spec_limits import INT64_MAX, MAX_RUNS, check_memory, check_name, check_size, product
from .spec_values import (CHECKERS, CONTROLLER_NAMES, N_JOINTS, VECTOR_LENGTHS, CampaignError, SpecError, accepts,
                          duration_of, gain_names, non_negative, timestep_s, vector)

__all__ = ["CampaignSpec", "CampaignError", "SpecError", "load_spec", "parse_spec", "MAX_RUNS", "DEFAULT_CHUNK_RUNS"]

#: Default ``campaign.chunk_runs``: each control step pays a fixed Python cost per call, which larger
#: batches amortise (figures in docs/performance.md); a killed campaign redoes at most one chunk per worker.
DEFAULT_CHUNK_RUNS = 512
_CAMPAIGN_KEYS = ("name", "sampling", "samples", "sample_seed", "chunk_runs", "mcap", "model", "site", "joint_limits",
                 "attach_motors")
_TABLES = ("campaign", "sweep", "gains")


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign: its options and the runs it expands to."""

    name: str
    sampling: str
    chunk_runs: int
    runs: tuple[RunSpec, ...] = field(repr=False)
    #: The physics step h of the campaign's model [s] (its durations and memory estimate are in steps of it).
    timestep_s: float = field(default_factory=timestep_s)
    #: The spec file's text, as :func:`load_spec` read it (None for a parsed document).
    text: str | None = field(default=None, repr=False)


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate a TOML spec, keeping its text (read once); the name defaults to the file's stem.

    Raises:
        SpecError: On a file that is not UTF-8, malformed TOML or any bad key, type or value.
        InputFileError: If the file is missing or cannot be read (an ``OSError``, exit 1).
    """
    path = Path(path)
    doc, text = read_toml_text(path, "spec", SpecError)
    return dataclasses.replace(parse_spec(doc, default_name=path.stem), text=text)


def _unknown(at: str, table: dict, allowed: tuple[str, ...]) -> None:
    """Refuse a key of the table ``at`` (dotted, ``""``: the document) not in ``allowed``, worded as every
    TOML file's (:func:`~arm4dof.assets.toml_file.check_keys`)."""
    check_keys("", table, allowed, SpecError, at=at)


def _int(key: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise SpecError(f"{key} must be an integer >= {minimum}, got {value!r}")
    return value


def _table(doc: dict, key: str) -> dict:
    value = doc.get(key, {})
    if not isinstance(value, dict):
        raise SpecError(f"{key} must be a table ([{key}]), got {type(value).__name__}")
    return value


def parse_spec(doc: dict[str, Any], *, default_name: str = "campaign") -> CampaignSpec:
    """Validate a parsed TOML document and expand it into runs.

    The number of runs is counted, exactly and over every controller, before any is expanded
    (at most ``MAX_RUNS``); the expanded spec's memory is estimated before it is returned
    (:func:`~.spec_limits.check_memory`).

    Raises:
        SpecError: Naming the first bad key, type or value and what is allowed.
    """
    _unknown("", doc, _TABLES)
    camp, sweep, gains = (_table(doc, k) for k in _TABLES)
    _unknown("campaign", camp, _CAMPAIGN_KEYS)
    name = check_name(camp.get("name", default_name))
    sampling = camp.get("sampling", "grid")
    if sampling not in ("grid", "random"):
        raise SpecError(f"campaign.sampling must be 'grid' or 'random', got {sampling!r}")
    if sampling == "grid" and ("samples" in camp or "sample_seed" in camp):
        raise SpecError("campaign.samples and campaign.sample_seed need sampling = 'random'")
    if sampling == "random" and "samples" not in camp:
        raise SpecError("campaign.samples (runs per controller) is required with sampling = 'random'")
    fixed, n_joints, h = model_axes(camp)
    axes, per_controller = _sweep_axes(sweep, gains, random=sampling == "random", n_joints=n_joints, h=h)
    axes.update({k: v for k, v in fixed.items() if k not in axes})
    chunk_runs = _int("campaign.chunk_runs", camp.get("chunk_runs", DEFAULT_CHUNK_RUNS), 1)
    mcap = camp.get("mcap", 0)
    if mcap != "all":
        mcap = _int("campaign.mcap (a count per controller, or 'all')", mcap, 0)
    if sampling == "grid":
        check_size({n: _grid_size(n, axes, g) for n, g in per_controller.items()})
        runs = list(grid(axes, per_controller))
    else:
        samples = _int("campaign.samples", camp["samples"], 1)
        check_size({n: samples for n in per_controller})
        rng = np.random.default_rng(_int("campaign.sample_seed", camp.get("sample_seed", 0), 0))
        runs = list(random_samples(axes, per_controller, samples, rng))
    runs = select_mcap(runs, mcap)
    check_memory(runs, chunk_runs, h)
    return CampaignSpec(name=name, sampling=sampling, runs=tuple(runs), chunk_runs=chunk_runs, timestep_s=h)


def _grid_size(name: str, axes: dict[str, Axis], gains: dict[str, Axis]) -> int:
    """Runs in controller ``name``'s grid: the exact product of the lengths of the axes it takes."""
    keys, _ = controller_axes(name, axes, gains)
    return product(len(axes[k].values) for k in keys) * product(len(a.values) for a in gains.values())


def _axis(key: str, raw: Any, check, *, random: bool, vector: bool) -> Axis:
    """Parse one parameter: a value, a list of values, ``{low, high, log}`` or ``{count, start}``."""
    if isinstance(raw, dict):
        return _range_axis(key, raw, check, random=random)
    is_list = isinstance(raw, list) and (not vector or (bool(raw) and all(isinstance(v, list) for v in raw)))
    if not is_list:
        return Axis(values=(check(key, raw),))
    if not raw:
        raise SpecError(f"{key} must not be an empty list")
    values = tuple(check(f"{key}[{i}]", v) for i, v in enumerate(raw))
    if len(set(values)) != len(values):
        raise SpecError(f"{key} lists a value twice: {raw!r}")
    return Axis(values=values)


def _range_axis(key: str, raw: dict, check, *, random: bool) -> Axis:
    if key.endswith("seed"):  # a range object: its length is known, its values are never listed
        _unknown(key, raw, ("count", "start"))
        count = _int(f"{key}.count", raw.get("count"), 1)
        start = _int(f"{key}.start", raw.get("start", 0), 0)
        if start + count - 1 > INT64_MAX:
            raise SpecError(f"{key}: seeds {start} .. {start + count - 1} pass the int64 limit {INT64_MAX}")
        return Axis(values=range(start, start + count))
    if check is CHECKERS["controller"] or check is CHECKERS["weights"]:
        raise SpecError(f"{key} must be a string or a list of strings, got a table")
    _unknown(key, raw, ("low", "high", "log"))
    if not random:
        raise SpecError(f"{key}: a {{low, high}} range needs campaign.sampling = 'random'; a grid takes a list")
    if "low" not in raw or "high" not in raw:
        raise SpecError(f"{key} needs both low and high")
    low, high = check(f"{key}.low", raw["low"]), check(f"{key}.high", raw["high"])
    log = raw.get("log", False)
    if not isinstance(log, bool):
        raise SpecError(f"{key}.log must be true or false, got {log!r}")
    if np.any(np.asarray(low) > np.asarray(high)) or (log and np.any(np.asarray(low) <= 0)):
        raise SpecError(f"{key} needs low <= high{' and low > 0 with log = true' if log else ''}")
    return Axis(low=low, high=high, log=log)


def _sweep_axes(sweep: dict, gains: dict, *, random: bool, n_joints: int = N_JOINTS, h: float | None = None
                ) -> tuple[dict[str, Axis], dict[str, dict[str, Axis]]]:
    """The common axes and, per controller, its gain axes (``w`` of ``n_joints`` numbers, durations in physics
    steps of ``h`` [s], default the shipped arm's)."""
    _unknown("sweep", sweep, tuple(CHECKERS))
    if "controller" not in sweep:
        raise SpecError(f"sweep.controller is required: one or a list of {list(CONTROLLER_NAMES)}")
    checkers = {**CHECKERS, "w": vector(n_joints), "duration_s": duration_of(timestep_s() if h is None else h)}
    axes = {k: _axis(f"sweep.{k}", sweep[k], checkers[k], random=random, vector=k in VECTOR_LENGTHS)
            for k in CHECKERS if k in sweep}
    names = axes["controller"].values
    for option in ("weights", "w"):
        if option in axes and not any(accepts(n, option) for n in names):
            takers = [n for n in CONTROLLER_NAMES if accepts(n, option)]
            raise SpecError(f"sweep.{option} applies to {takers}; none of sweep.controller {list(names)} takes it")
    _unknown("gains", gains, names)
    per_controller = {}
    for name in names:
        table = gains.get(name, {})
        if not isinstance(table, dict):
            raise SpecError(f"gains.{name} must be a table ([gains.{name}])")
        _unknown(f"gains.{name}", table, gain_names(name))
        per_controller[name] = {k: _axis(f"gains.{name}.{k}", v, non_negative, random=random, vector=False)
                                for k, v in sorted(table.items())}
    return axes, per_controller

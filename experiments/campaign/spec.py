"""Campaign specs (TOML): validate them and expand them into a list of :class:`RunSpec`.

A spec has three tables (the README's "Campaigns" section has the full format)::

    [campaign]            name, sampling = "grid" | "random", samples, sample_seed, chunk_runs, mcap
    [sweep]               controller, weights, w, start_m, end_m, duration_s, motor_scale, noise_rad, seed
    [gains.<controller>]  that controller's gains, e.g. kx = [25.0, 50.0]

A scalar (or one vector) fixes a parameter; a list sweeps it (grid axis, or the
values a random sample picks from); ``{low, high, log}`` is a random range and
``{count, start}`` a range of seeds. Each controller gets its own product or
samples: ``weights``, ``w`` and gains apply only to controllers that take them.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .runspec import RunSpec
from .spec_values import CHECKERS, CONTROLLER_NAMES, VECTOR_LENGTHS, CampaignError, SpecError, accepts, gain_names, non_negative

__all__ = ["CampaignSpec", "CampaignError", "SpecError", "load_spec", "parse_spec", "MAX_RUNS", "DEFAULT_CHUNK_RUNS"]

#: Most runs one spec may expand to.
MAX_RUNS = 1_000_000
#: Default ``campaign.chunk_runs``: each control step pays a fixed Python cost per call, which larger
#: batches amortise (figures in docs/performance.md); a killed campaign redoes at most one chunk per worker.
DEFAULT_CHUNK_RUNS = 512
_CAMPAIGN_KEYS = ("name", "sampling", "samples", "sample_seed", "chunk_runs", "mcap")
_TABLES = ("campaign", "sweep", "gains")


@dataclass(frozen=True)
class Axis:
    """The values one parameter takes: a list, or a uniform (or log-uniform) range."""

    values: tuple | None = None
    low: Any = None
    high: Any = None
    log: bool = False

    def draw(self, rng: np.random.Generator) -> Any:
        """One random value: a uniform choice of the list, or a draw in the range."""
        if self.values is not None:
            return self.values[int(rng.integers(len(self.values)))]
        lo, hi = np.asarray(self.low, dtype=float), np.asarray(self.high, dtype=float)
        x = np.exp(rng.uniform(np.log(lo), np.log(hi))) if self.log else rng.uniform(lo, hi)
        x = np.asarray(x)
        return tuple(float(v) for v in x) if x.ndim else float(x)


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign: its options and the runs it expands to."""

    name: str
    sampling: str
    chunk_runs: int
    runs: tuple[RunSpec, ...] = field(repr=False)


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate a TOML spec; the name defaults to the file's stem.

    Raises:
        SpecError: On malformed TOML or any bad key, type or value.
        OSError: If the file cannot be read.
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None
    return parse_spec(doc, default_name=path.stem)


def _unknown(where: str, keys: Any, allowed: tuple[str, ...]) -> None:
    for key in keys:
        if key not in allowed:
            raise SpecError(f"unknown key {where}{key!r}; allowed: {', '.join(allowed)}")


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

    Raises:
        SpecError: Naming the first bad key, type or value and what is allowed.
    """
    _unknown("", doc, _TABLES)
    camp, sweep, gains = (_table(doc, k) for k in _TABLES)
    _unknown("campaign.", camp, _CAMPAIGN_KEYS)
    name = camp.get("name", default_name)
    if not isinstance(name, str) or not name.strip() or "/" in name:
        raise SpecError(f"campaign.name must be a non-empty string without '/', got {name!r}")
    sampling = camp.get("sampling", "grid")
    if sampling not in ("grid", "random"):
        raise SpecError(f"campaign.sampling must be 'grid' or 'random', got {sampling!r}")
    if sampling == "grid" and ("samples" in camp or "sample_seed" in camp):
        raise SpecError("campaign.samples and campaign.sample_seed need sampling = 'random'")
    if sampling == "random" and "samples" not in camp:
        raise SpecError("campaign.samples (runs per controller) is required with sampling = 'random'")
    axes, per_controller = _sweep_axes(sweep, gains, random=sampling == "random")
    if sampling == "grid":
        runs = list(_grid(axes, per_controller))
    else:
        rng = np.random.default_rng(_int("campaign.sample_seed", camp.get("sample_seed", 0), 0))
        runs = list(_random(axes, per_controller, _int("campaign.samples", camp["samples"], 1), rng))
    runs = _select_mcap(runs, camp.get("mcap", 0))
    return CampaignSpec(name=name, sampling=sampling, runs=tuple(runs),
                        chunk_runs=_int("campaign.chunk_runs", camp.get("chunk_runs", DEFAULT_CHUNK_RUNS), 1))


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
    if key.endswith("seed"):
        _unknown(f"{key}.", raw, ("count", "start"))
        count = _int(f"{key}.count", raw.get("count"), 1)
        start = _int(f"{key}.start", raw.get("start", 0), 0)
        return Axis(values=tuple(range(start, start + count)))
    if check is CHECKERS["controller"] or check is CHECKERS["weights"]:
        raise SpecError(f"{key} must be a string or a list of strings, got a table")
    _unknown(f"{key}.", raw, ("low", "high", "log"))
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


def _sweep_axes(sweep: dict, gains: dict, *, random: bool) -> tuple[dict[str, Axis], dict[str, dict[str, Axis]]]:
    """The common axes and, per controller, its gain axes."""
    _unknown("sweep.", sweep, tuple(CHECKERS))
    if "controller" not in sweep:
        raise SpecError(f"sweep.controller is required: one or a list of {list(CONTROLLER_NAMES)}")
    axes = {k: _axis(f"sweep.{k}", sweep[k], CHECKERS[k], random=random, vector=k in VECTOR_LENGTHS)
            for k in CHECKERS if k in sweep}
    names = axes["controller"].values
    for option in ("weights", "w"):
        if option in axes and not any(accepts(n, option) for n in names):
            takers = [n for n in CONTROLLER_NAMES if accepts(n, option)]
            raise SpecError(f"sweep.{option} applies to {takers}; none of sweep.controller {list(names)} takes it")
    _unknown("gains.", gains, names)
    per_controller = {}
    for name in names:
        table = gains.get(name, {})
        if not isinstance(table, dict):
            raise SpecError(f"gains.{name} must be a table ([gains.{name}])")
        _unknown(f"gains.{name}.", table, gain_names(name))
        per_controller[name] = {k: _axis(f"gains.{name}.{k}", v, non_negative, random=random, vector=False)
                                for k, v in sorted(table.items())}
    return axes, per_controller


def _make_run(controller: str, values: dict[str, Any], gains: dict[str, float], tag: str = "") -> RunSpec:
    """A RunSpec with a stable id: a hash of its parameters (and ``tag``, a random sample's index)."""
    params = {k: v for k, v in values.items() if k != "controller" and (k not in ("weights", "w")
                                                                         or accepts(controller, k))}
    if accepts(controller, "weights"):
        params.setdefault("weights", "model")
    key = json.dumps({"controller": controller, **params, "gains": gains, "tag": tag}, sort_keys=True)
    run_id = f"{controller}-{hashlib.sha1(key.encode()).hexdigest()[:12]}"
    return RunSpec(run_id=run_id, controller=controller, gains=dict(gains), **params)


def _grid(axes: dict[str, Axis], per_controller: dict[str, dict[str, Axis]]) -> Iterator[RunSpec]:
    common = [k for k in axes if k != "controller"]
    for name in axes["controller"].values:
        keys = [k for k in common if k not in ("weights", "w") or accepts(name, k)]
        gain_keys = list(per_controller[name])
        count = np.prod([len(axes[k].values) for k in keys] + [len(a.values) for a in per_controller[name].values()])
        if count > MAX_RUNS:
            raise SpecError(f"the grid for controller {name!r} has {int(count)} runs; at most {MAX_RUNS} allowed")
        for combo in itertools.product(*(axes[k].values for k in keys),
                                       *(per_controller[name][g].values for g in gain_keys)):
            values = dict(zip(keys, combo[:len(keys)]))
            yield _make_run(name, values, dict(zip(gain_keys, combo[len(keys):])))


def _random(axes: dict[str, Axis], per_controller: dict[str, dict[str, Axis]], samples: int,
            rng: np.random.Generator) -> Iterator[RunSpec]:
    if samples * len(axes["controller"].values) > MAX_RUNS:
        raise SpecError(f"campaign.samples = {samples} gives more than {MAX_RUNS} runs")
    for name in axes["controller"].values:
        keys = [k for k in axes if k != "controller" and (k not in ("weights", "w") or accepts(name, k))]
        for i in range(samples):
            values = {k: axes[k].draw(rng) for k in keys}
            values.setdefault("seed", i)
            gains = {g: a.draw(rng) for g, a in per_controller[name].items()}
            yield _make_run(name, values, gains, tag=f"sample {i}")


def _select_mcap(runs: list[RunSpec], mcap: Any) -> list[RunSpec]:
    """Mark ``mcap`` runs per controller (evenly spaced, the first included), or ``"all"``."""
    if mcap == "all":
        return [RunSpec(**{**r.__dict__, "mcap": True}) for r in runs]
    count = _int("campaign.mcap (a count per controller, or 'all')", mcap, 0)
    by_controller: dict[str, list[int]] = {}
    for i, r in enumerate(runs):
        by_controller.setdefault(r.controller, []).append(i)
    chosen = set()
    for idx in by_controller.values():
        picks = np.unique(np.round(np.linspace(0, len(idx) - 1, min(count, len(idx)))).astype(int))
        if count:
            chosen.update(idx[p] for p in picks)
    return [RunSpec(**{**r.__dict__, "mcap": True}) if i in chosen else r for i, r in enumerate(runs)]

"""Expanding a validated spec's axes into runs: the grid, the random samples and the MCAP marks.

Every axis is a :class:`Axis`: the values of a list (a seed range ``{count, start}`` is a
``range``, never listed) or a continuous range. A grid is the product of a controller's axes; a
random sample draws one value per axis. When every axis of a controller is a list, seed
included, its samples are distinct index tuples of that product, drawn without replacement, so
``samples`` runs are ``samples`` different parameter sets (more than the product is an error).
"""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .runspec import RunSpec
from .spec_limits import product
from .spec_values import SpecError, accepts

__all__ = ["Axis", "controller_axes", "grid", "random_samples", "select_mcap"]

#: Largest product drawn without replacement; beyond it a repeat is too unlikely to matter.
_EXACT_SPACE = 2**62


@dataclass(frozen=True)
class Axis:
    """The values one parameter takes: a list (or ``range``), or a uniform (or log-uniform) range."""

    values: Sequence | None = None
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


def controller_axes(name: str, axes: dict[str, Axis], gains: dict[str, Axis]) -> tuple[list[str], list[str]]:
    """The common parameters controller ``name`` takes (``weights`` and ``w`` only if it accepts them)
    and its gain names, in expansion order."""
    keys = [k for k in axes if k != "controller" and (k not in ("weights", "w") or accepts(name, k))]
    return keys, list(gains)


#: The JSON a run id hashes: ``json.dumps(..., sort_keys=True)``'s, one encoder for every run.
_KEY_JSON = json.JSONEncoder(sort_keys=True)


def make_run(controller: str, values: dict[str, Any], gains: dict[str, float], tag: str = "") -> RunSpec:
    """A RunSpec with a stable id: a hash of its parameters (and ``tag``, a random sample's index).

    The id is ``<controller>-`` and the first 12 hex digits of the SHA-1 of the UTF-8 JSON text
    ``json.dumps({"controller": controller, **params, "gains": gains, "tag": tag}, sort_keys=True)``, where
    ``params`` is ``values`` without ``controller`` and without ``weights`` or ``w`` for a controller that
    does not take them, with ``weights`` ``"model"`` by default for one that does. ``--resume`` matches runs
    by this id: changing what it hashes makes every earlier campaign's runs unknown.
    """
    takes_weights, takes_w = accepts(controller, "weights"), accepts(controller, "w")
    params = {k: v for k, v in values.items() if k != "controller" and (takes_weights if k == "weights" else
                                                                         takes_w if k == "w" else True)}
    if takes_weights:
        params.setdefault("weights", "model")
    key = _KEY_JSON.encode({"controller": controller, **params, "gains": gains, "tag": tag})
    run_id = f"{controller}-{hashlib.sha1(key.encode()).hexdigest()[:12]}"
    return RunSpec(run_id=run_id, controller=controller, gains=dict(gains), **params)


def grid(axes: dict[str, Axis], per_controller: dict[str, dict[str, Axis]]) -> Iterator[RunSpec]:
    """Every controller's product of the axes it takes."""
    for name in axes["controller"].values:
        keys, gain_keys = controller_axes(name, axes, per_controller[name])
        for combo in itertools.product(*(axes[k].values for k in keys),
                                       *(per_controller[name][g].values for g in gain_keys)):
            yield make_run(name, dict(zip(keys, combo[:len(keys)])), dict(zip(gain_keys, combo[len(keys):])))


def random_samples(axes: dict[str, Axis], per_controller: dict[str, dict[str, Axis]], samples: int,
                   rng: np.random.Generator) -> Iterator[RunSpec]:
    """``samples`` runs per controller, each a draw of every axis it takes (seed: the sample's index
    unless swept). Without start noise (``noise_rad`` absent or every value 0) the seed changes
    nothing, so it does not count towards the distinct parameter sets.

    Raises:
        SpecError: If a controller whose axes are all lists has fewer parameter sets than ``samples``.
    """
    noise = axes.get("noise_rad")
    seedless = noise is None or (noise.values is not None and not any(np.any(np.asarray(v)) for v in noise.values))
    for name in axes["controller"].values:
        keys, gain_keys = controller_axes(name, axes, per_controller[name])
        chosen = [axes[k] for k in keys] + [per_controller[name][g] for g in gain_keys]
        counted = [a is not axes.get("seed") or not seedless for a in chosen]
        finite = ("seed" in axes or seedless) and all(a.values is not None for a, c in zip(chosen, counted) if c)
        space = product(len(a.values) for a, c in zip(chosen, counted) if c) if finite else None
        if space is not None and space < samples:
            raise SpecError(f"campaign.samples = {samples}, but {name!r} has only {space} distinct parameter sets "
                            "(every parameter is a list" + (", and without noise_rad the seed changes nothing"
                                                             if seedless else "") +
                            "); use sampling = 'grid', fewer samples, or a {low, high} range")
        exact = space is not None and space <= _EXACT_SPACE
        picks = iter(_indices(rng, space, samples, [len(a.values) for a, c in zip(chosen, counted) if c])) \
            if exact else None
        for i in range(samples):
            pick = iter(next(picks)) if exact else None
            drawn = [a.values[next(pick)] if exact and c else a.draw(rng) for a, c in zip(chosen, counted)]
            values = dict(zip(keys, drawn[:len(keys)]))
            values.setdefault("seed", i)
            yield make_run(name, values, dict(zip(gain_keys, drawn[len(keys):])), tag=f"sample {i}")


def _indices(rng: np.random.Generator, space: int, samples: int, lengths: list[int]) -> list[tuple[int, ...]]:
    """``samples`` distinct index tuples of the product of ``lengths`` (``space`` of them), in draw order."""
    out = []
    for flat in rng.choice(space, size=samples, replace=False).tolist():
        digits = []
        for n in reversed(lengths):  # the last axis varies fastest, as in itertools.product
            flat, j = divmod(flat, n)
            digits.append(j)
        out.append(tuple(reversed(digits)))
    return out


def select_mcap(runs: list[RunSpec], count: int | str) -> list[RunSpec]:
    """Mark ``count`` runs per controller (evenly spaced, the first included), or all for ``"all"``."""
    if count == "all":
        return [RunSpec(**{**r.__dict__, "mcap": True}) for r in runs]
    by_controller: dict[str, list[int]] = {}
    for i, r in enumerate(runs):
        by_controller.setdefault(r.controller, []).append(i)
    chosen = set()
    for idx in by_controller.values() if count else ():  # (np.unique's first call imports numpy.ma: 17 ms)
        picks = set(np.round(np.linspace(0, len(idx) - 1, min(count, len(idx)))).astype(int).tolist())
        chosen.update(idx[p] for p in picks)
    return [RunSpec(**{**r.__dict__, "mcap": True}) if i in chosen else r for i, r in enumerate(runs)]

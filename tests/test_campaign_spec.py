"""Campaign specs: expansion (grid, random), stable run ids, chunking, and every kind of bad spec."""

from __future__ import annotations

import hashlib
import json
import tomllib
from collections import Counter
from pathlib import Path

import pytest

from arm4dof.experiments.campaign.driver import make_chunks
from arm4dof.experiments.campaign.spec import SpecError, load_spec, parse_spec
from arm4dof.experiments.cli import main

SPECS = Path(__file__).resolve().parents[1] / "experiments" / "specs"


def spec(text: str, name: str = "t"):
    """Parse TOML text as a spec."""
    return parse_spec(tomllib.loads(text), default_name=name)


GRID = """
[sweep]
controller = ["geometric", "velocity", "energy"]
weights = ["model", "paper"]
w = [[1, 1, 1, 1], [2, 1, 1, 1]]
duration_s = [0.5, 1.0]
seed = { count = 3 }
[gains.velocity]
kx = [25.0, 50.0]
"""


def test_grid_is_a_product_per_controller_of_the_axes_it_takes() -> None:
    runs = spec(GRID).runs
    counts = Counter(r.controller for r in runs)
    # geometric takes neither weights nor w; energy takes w only; velocity takes both and kx.
    assert counts == {"geometric": 2 * 3, "velocity": 2 * 2 * 2 * 3 * 2, "energy": 2 * 2 * 3}
    assert {r.weights for r in runs if r.controller == "geometric"} == {None}
    assert {r.w for r in runs if r.controller == "energy"} == {(1.0,) * 4, (2.0, 1.0, 1.0, 1.0)}
    assert {r.gains["kx"] for r in runs if r.controller == "velocity"} == {25.0, 50.0}
    assert {r.seed for r in runs} == {0, 1, 2}


def test_run_ids_are_unique_and_stable_under_reordering() -> None:
    ids = [r.run_id for r in spec(GRID).runs]
    assert len(set(ids)) == len(ids)
    reordered = GRID.replace('duration_s = [0.5, 1.0]', 'duration_s = [1.0, 0.5]').replace(
        'controller = ["geometric", "velocity", "energy"]', 'controller = ["energy", "geometric", "velocity"]')
    assert sorted(r.run_id for r in spec(reordered).runs) == sorted(ids)
    assert {r.run_id for r in spec("[campaign]\nmcap = 2\n" + GRID).runs} == set(ids)


def _documented_id(run, tag: str = "") -> str:
    """The run id as :func:`~arm4dof.experiments.campaign.spec_expand.make_run` documents it, recomputed
    from the RunSpec of a spec that sets duration_s and seed and sweeps weights, w and gains where taken."""
    params = {"duration_s": run.duration_s, "seed": run.seed}
    params.update({} if run.weights is None else {"weights": run.weights})
    params.update({} if run.w is None else {"w": list(run.w)})
    text = json.dumps({"controller": run.controller, **params, "gains": run.gains, "tag": tag}, sort_keys=True)
    return f"{run.controller}-{hashlib.sha1(text.encode('utf-8')).hexdigest()[:12]}"


def test_run_ids_are_the_documented_hash_and_what_earlier_versions_gave() -> None:
    """Resume matches runs by id: the ids of every run are the documented SHA-1, and a few are pinned as
    the code at 24d64d3 computed them (a change here orphans every earlier campaign)."""
    runs = spec(GRID).runs
    assert [_documented_id(r) for r in runs] == [r.run_id for r in runs]
    assert [runs[i].run_id for i in (0, 7, 65)] == ["geometric-67d8581169c2", "velocity-b6ad5cb83272",
                                                    "energy-57621a69c712"]
    sampled = spec('[campaign]\nsampling = "random"\nsamples = 4\n[sweep]\ncontroller = "energy_regularised"\n'
                   'duration_s = { low = 0.5, high = 1.5 }').runs
    assert [_documented_id(r, f"sample {i}") for i, r in enumerate(sampled)] == [r.run_id for r in sampled]
    assert (sampled[0].run_id, sampled[3].run_id) == ("energy_regularised-4998d98be200",
                                                      "energy_regularised-0f3d7df78c82")


def test_scalars_fix_and_defaults_fill() -> None:
    (run,) = spec('[sweep]\ncontroller = "acceleration"\nstart_m = [1.0, 1.1, 0.9]\nmotor_scale = 1.2').runs
    assert run.start_m == (1.0, 1.1, 0.9) and run.motor_scale == 1.2
    assert run.weights == "model" and run.end_m == (1.2, 0.6, 1.1) and run.duration_s == 1.0


def test_random_samples_are_reproducible_and_in_range() -> None:
    text = """
[campaign]
sampling = "random"
samples = 20
sample_seed = 3
[sweep]
controller = ["velocity", "acceleration"]
duration_s = { low = 0.5, high = 1.5 }
motor_scale = { low = 0.5, high = 2.0, log = true }
end_m = { low = [1.1, 0.5, 1.0], high = [1.3, 0.7, 1.2] }
weights = ["model", "paper"]
[gains.acceleration]
kp = { low = 100.0, high = 1000.0 }
"""
    a, b = spec(text).runs, spec(text).runs
    assert a == b and len(a) == 40 and len({r.run_id for r in a}) == 40
    assert all(0.5 <= r.duration_s <= 1.5 and 0.5 <= r.motor_scale <= 2.0 for r in a)
    assert all(1.1 <= r.end_m[0] <= 1.3 and 0.5 <= r.end_m[1] <= 0.7 for r in a)
    assert all(100 <= r.gains["kp"] <= 1000 for r in a if r.controller == "acceleration")
    assert [r.seed for r in a if r.controller == "velocity"] == list(range(20))
    assert {r.weights for r in a} == {"model", "paper"}
    other = spec(text.replace("sample_seed = 3", "sample_seed = 4")).runs
    assert [r.duration_s for r in other] != [r.duration_s for r in a]


def test_mcap_marks_runs_per_controller() -> None:
    runs = spec("[campaign]\nmcap = 2\n" + GRID).runs
    assert Counter(r.controller for r in runs if r.mcap) == {"geometric": 2, "velocity": 2, "energy": 2}
    assert all(r.mcap for r in spec('[campaign]\nmcap = "all"\n' + GRID).runs)
    assert not any(r.mcap for r in spec(GRID).runs)


def test_chunks_hold_one_group_balanced_and_cover_every_run_once() -> None:
    runs = list(spec(GRID).runs)
    chunks = make_chunks(runs, 5)
    assert sorted(r.run_id for _, c in chunks for r in c) == sorted(r.run_id for r in runs)
    assert all(len({r.group for r in c}) == 1 and 1 <= len(c) <= 5 for _, c in chunks)
    assert len({cid for cid, _ in chunks}) == len(chunks)
    sizes = Counter(len(c) for _, c in make_chunks([r for r in runs if r.controller == "geometric"], 4))
    assert sizes == {3: 2}, "6 runs in chunks of at most 4 split 3 + 3"


@pytest.mark.parametrize("path", sorted(SPECS.glob("*.toml")), ids=lambda p: p.name)
def test_example_specs_load(path: Path) -> None:
    loaded = load_spec(path)
    assert loaded.runs and len({r.run_id for r in loaded.runs}) == len(loaded.runs)


BAD = [
    ("[sweeps]\ncontroller = 'velocity'", "unknown key 'sweeps'"),
    ("[sweep]\ncontroller = 'velocity'\nduration = 1.0", "unknown key 'sweep.duration'"),
    ("[sweep]\nduration_s = 1.0", "sweep.controller is required"),
    ("[sweep]\ncontroller = 'fast'", "sweep.controller must be one of"),
    ("[sweep]\ncontroller = ['velocity', 'fast']", "sweep.controller[1] must be one of"),
    ("[sweep]\ncontroller = 'velocity'\nduration_s = '1'", "sweep.duration_s must be a number"),
    ("[sweep]\ncontroller = 'velocity'\nduration_s = [1.0, -1.0]", "sweep.duration_s[1] must be > 0"),
    ("[sweep]\ncontroller = 'velocity'\nduration_s = []", "sweep.duration_s must not be an empty list"),
    ("[sweep]\ncontroller = 'velocity'\nduration_s = [1.0, 1]", "sweep.duration_s lists a value twice"),
    ("[sweep]\ncontroller = 'velocity'\nmotor_scale = 0", "sweep.motor_scale must be > 0"),
    ("[sweep]\ncontroller = 'velocity'\nnoise_rad = -0.1", "sweep.noise_rad must be >= 0"),
    ("[sweep]\ncontroller = 'velocity'\nseed = 1.5", "sweep.seed must be an integer >= 0"),
    ("[sweep]\ncontroller = 'velocity'\nseed = { count = 0 }", "sweep.seed.count must be an integer >= 1"),
    ("[sweep]\ncontroller = 'velocity'\nweights = 'mine'", "sweep.weights must be one of ['model', 'paper']"),
    ("[sweep]\ncontroller = 'geometric'\nweights = 'paper'", "sweep.weights applies to"),
    ("[sweep]\ncontroller = 'velocity'\nw = [1, 1, 1]", "sweep.w must be a list of 4 numbers"),
    ("[sweep]\ncontroller = 'velocity'\nstart_m = [[1, 1, 1], [1, 1]]", "sweep.start_m[1] must be a list of 3"),
    ("[sweep]\ncontroller = 'velocity'\nend_m = [1, 1, 'x']", "sweep.end_m[2] must be a number"),
    ("[sweep]\ncontroller = 'velocity'\nduration_s = { low = 0.5, high = 1.0 }", "needs campaign.sampling = 'random'"),
    ("[campaign]\nsampling = 'random'\nsamples = 2\n[sweep]\ncontroller = 'velocity'\n"
     "motor_scale = { low = 0.0, high = 1.0, log = true }", "sweep.motor_scale.low must be > 0"),
    ("[campaign]\nsampling = 'random'\nsamples = 2\n[sweep]\ncontroller = 'velocity'\n"
     "duration_s = { low = 2.0, high = 1.0 }", "sweep.duration_s needs low <= high"),
    ("[campaign]\nsampling = 'random'\nsamples = 2\n[sweep]\ncontroller = 'velocity'\n"
     "duration_s = { low = 1.0, top = 2.0 }", "unknown key 'sweep.duration_s.top'"),
    ("[campaign]\nsampling = 'random'\n[sweep]\ncontroller = 'velocity'", "campaign.samples"),
    ("[campaign]\nsampling = 'latin'\n[sweep]\ncontroller = 'velocity'", "campaign.sampling must be 'grid' or 'random'"),
    ("[campaign]\nsamples = 3\n[sweep]\ncontroller = 'velocity'", "need sampling = 'random'"),
    ("[campaign]\nchunk_runs = 0\n[sweep]\ncontroller = 'velocity'", "campaign.chunk_runs must be an integer >= 1"),
    ("[campaign]\nmcap = 'some'\n[sweep]\ncontroller = 'velocity'", "campaign.mcap"),
    ("[campaign]\nworkers = 2\n[sweep]\ncontroller = 'velocity'", "unknown key 'campaign.workers'"),
    ("[campaign]\nname = 'a/b'\n[sweep]\ncontroller = 'velocity'", "campaign.name"),
    ("[sweep]\ncontroller = 'velocity'\n[gains.energy]\nkp = 1.0", "unknown key 'gains.energy'"),
    ("[sweep]\ncontroller = 'velocity'\n[gains.velocity]\nkp = 1.0", "unknown key 'gains.velocity.kp'; allowed: kq, kv, kx"),
    ("[sweep]\ncontroller = 'velocity'\n[gains.velocity]\nkx = -1.0", "gains.velocity.kx must be >= 0"),
    ("[sweep]\ncontroller = 'velocity'\ngains = 1", "unknown key 'sweep.gains'"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[m for _, m in BAD])
def test_bad_specs_name_the_key_and_what_is_allowed(text: str, message: str) -> None:
    with pytest.raises(SpecError) as info:
        spec(text)
    assert message in str(info.value)


def test_bad_spec_on_the_command_line_is_one_line_and_exit_2(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[sweep]\ncontroller = 'velocity'\nmotor_scale = -2\n")
    assert main(["campaign", str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "sweep.motor_scale must be > 0" in err
    bad.write_text("[sweep\n")
    assert main(["campaign", str(bad)]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    assert main(["campaign", str(tmp_path / "missing.toml")]) == 1  # a missing file: a runtime failure
    assert not (tmp_path / "out").exists()

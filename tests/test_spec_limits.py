"""Limits of a campaign spec, refused when the spec is read: size, seeds, durations, memory, name, encoding."""

from __future__ import annotations

import time
import tomllib
import tracemalloc
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from arm4dof.experiments.campaign import driver, spec_expand, spec_limits
from arm4dof.experiments.campaign.batch_runner import run_chunk
from arm4dof.experiments.campaign.dataset import RunDataset
from arm4dof.experiments.campaign.spec import SpecError, load_spec, parse_spec
from arm4dof.experiments.cli import main


def spec(text: str):
    return parse_spec(tomllib.loads(text), default_name="t")


def _no_expansion(monkeypatch) -> None:
    def refuse(*args, **kwargs):
        raise AssertionError("a run was expanded before the size was checked")
    monkeypatch.setattr(spec_expand, "make_run", refuse)


def test_the_size_is_counted_exactly_before_anything_is_expanded(monkeypatch) -> None:
    values = [float(v) for v in range(1, 257)]
    text = (f"[sweep]\ncontroller = 'velocity'\nduration_s = {values}\nmotor_scale = {values}\n"
            f"noise_rad = {values}\nseed = {{ count = 256 }}\n[gains.velocity]\n"
            f"kq = {values}\nkv = {values}\nkx = {values}\nsr_max_damping = {values}\n")
    _no_expansion(monkeypatch)
    start = time.perf_counter()
    with pytest.raises(SpecError, match=f"expands to {256 ** 8} runs"):  # np.prod wrapped this to 0
        spec(text)
    assert time.perf_counter() - start < 5.0


def test_runs_are_counted_over_all_controllers_together(monkeypatch) -> None:
    _no_expansion(monkeypatch)
    with pytest.raises(SpecError, match=r"1200000 runs \(velocity 600000, geometric 600000\)"):
        spec("[sweep]\ncontroller = ['velocity', 'geometric']\nseed = { count = 600000 }\n")
    with pytest.raises(SpecError, match="1200000 runs"):
        spec("[campaign]\nsampling = 'random'\nsamples = 600000\n[sweep]\ncontroller = ['velocity', 'geometric']\n")


def test_a_huge_seed_range_is_refused_without_allocating_it() -> None:
    tracemalloc.start()
    try:
        with pytest.raises(SpecError, match="expands to 1000000000000 runs"):
            spec("[sweep]\ncontroller = 'velocity'\nseed = { count = 1000000000000 }\n")
        # A random sample picks from the range without listing it, and the picks are distinct.
        runs = spec("[campaign]\nsampling = 'random'\nsamples = 5\n[sweep]\ncontroller = 'velocity'\n"
                    "seed = { count = 1000000000000, start = 7 }\nnoise_rad = 0.01\n").runs
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 50e6
    assert len({r.seed for r in runs}) == 5 and all(7 <= r.seed < 7 + 10**12 for r in runs)


def test_random_samples_are_distinct_parameter_sets_or_refused() -> None:
    head = "[campaign]\nsampling = 'random'\nsamples = {}\n[sweep]\ncontroller = 'velocity'\nnoise_rad = 0.01\n"
    with pytest.raises(SpecError, match="samples = 50, but 'velocity' has only 2 distinct parameter sets"):
        spec(head.format(50) + "seed = 0\nduration_s = [1.0, 2.0]\n")
    runs = spec(head.format(6) + "seed = [0, 1, 2]\nduration_s = [1.0, 2.0]\n").runs
    assert sorted((r.seed, r.duration_s) for r in runs) == [(s, d) for s in range(3) for d in (1.0, 2.0)]
    for sample_seed in range(20):  # with replacement, 3 draws of 4 sets would repeat one most of the time
        runs = spec(head.format(3).replace("samples = 3", f"samples = 3\nsample_seed = {sample_seed}")
                    + "seed = [0, 1]\nduration_s = [1.0, 2.0]\n").runs
        assert len({(r.seed, r.duration_s) for r in runs}) == 3


@pytest.mark.parametrize("seeds", ["", "seed = [0, 1, 2]\n"], ids=["seed-by-sample", "seeds-listed"])
def test_without_start_noise_a_seed_makes_no_sample_distinct(seeds: str) -> None:
    """50 samples over motor_scale = [1, 2] were 50 runs with 2 distinct results: with noise_rad 0 (or
    absent) the seed changes nothing, so only the 2 motor scales count."""
    text = ("[campaign]\nsampling = 'random'\nsamples = {}\n[sweep]\ncontroller = 'velocity'\n"
            "motor_scale = [1.0, 2.0]\n" + seeds)
    for noise in ("", "noise_rad = 0.0\n", "noise_rad = [0.0]\n"):
        with pytest.raises(SpecError, match="only 2 distinct parameter sets.*the seed changes nothing"):
            spec(text.format(50) + noise)
    runs = spec(text.format(2)).runs  # as many samples as sets: each set once
    assert sorted(r.motor_scale for r in runs) == [1.0, 2.0]
    with_noise = 6 if seeds else 50  # with noise the seed counts: 3 listed x 2 scales, or one per sample
    assert len(spec(text.format(with_noise) + "noise_rad = 0.01\n").runs) == with_noise


@pytest.mark.parametrize("value, message", [
    ("1e-4", r"sweep.duration_s must be at least one physics step \(0.001 s\)"),
    ("[1.0, 0.0005]", r"sweep.duration_s\[1\] must be at least one physics step"),
    ("1e9", r"sweep.duration_s = 1000000000.0 s is 1e\+12 physics steps"),
    ("{ low = 1e-5, high = 1.0 }", r"sweep.duration_s.low must be at least one physics step"),
])
def test_durations_outside_one_step_to_the_step_limit_are_refused(value: str, message: str) -> None:
    head = "[campaign]\nsampling = 'random'\nsamples = 2\n" if value.startswith("{") else ""
    with pytest.raises(SpecError, match=message):
        spec(head + f"[sweep]\ncontroller = 'velocity'\nduration_s = {value}\n")


@pytest.mark.parametrize("value, message", [
    ("0.2005", r"sweep.duration_s = 0.2005 s is not a whole number of physics steps of 0.001 s .*0.2 s"),
    ("[1.0, 0.002, 0.2005]", r"sweep.duration_s\[2\] = 0.2005 s is not a whole number"),
    ("1000.0005", r"sweep.duration_s = 1000.0005 s is not a whole number"),  # half a step, however long the run
])
def test_a_duration_that_is_not_whole_steps_is_refused(value: str, message: str) -> None:
    """As ``arm4dof run`` and ``paper`` refuse it: a run of T = 0.2005 s at h = 1 ms ended at 0.2 s while its row
    and log said 0.2005 s. A random range's bounds need not be whole steps (they are not run lengths)."""
    with pytest.raises(SpecError, match=message):
        spec(f"[sweep]\ncontroller = 'velocity'\nduration_s = {value}\n")
    head = "[campaign]\nsampling = 'random'\nsamples = 2\n"
    assert spec(head + "[sweep]\ncontroller = 'velocity'\nduration_s = { low = 0.2005, high = 0.5005 }\n").runs


LONG_LOGS = "[campaign]\nmcap = 'all'\n[sweep]\ncontroller = 'velocity'\nduration_s = 50000.0\nseed = { count = 64 }\n"


def test_a_campaign_beyond_the_memory_is_refused_with_the_estimate(monkeypatch, tmp_path: Path, capsys) -> None:
    monkeypatch.setattr(spec_limits, "memory_budget_bytes", lambda: 8 * 2**30)
    # 64 open logs of 5e7 steps at 16 bytes each, plus 64 runs and the start: 51.5 GB
    with pytest.raises(SpecError, match=r"needs about 51.5 GB per worker \(.*64 open MCAP logs of 50000000 steps"):
        spec(LONG_LOGS)
    assert len(spec(LONG_LOGS.replace("mcap = 'all'", "mcap = 0")).runs) == 64  # without logs memory is flat
    monkeypatch.setattr(spec_limits, "memory_budget_bytes", lambda: 350e6)  # runs alone: 0.3 GB + 512 x 0.2 MB
    with pytest.raises(SpecError, match=r"needs about 0.4 GB per worker \(.*512 runs in a chunk"):
        spec("[sweep]\ncontroller = 'velocity'\nseed = { count = 512 }\n")
    assert spec("[campaign]\nchunk_runs = 128\n[sweep]\ncontroller = 'velocity'\nseed = { count = 512 }\n").runs
    monkeypatch.setattr(spec_limits, "memory_budget_bytes", lambda: 8 * 2**30)
    path = tmp_path / "long.toml"
    path.write_text(LONG_LOGS)
    monkeypatch.chdir(tmp_path)
    assert main(["campaign", str(path)]) == 2
    assert "GB per worker" in capsys.readouterr().err and not (tmp_path / "results").exists()
    assert spec_limits.MAX_LOGGED_PER_CHUNK == driver.MAX_LOGGED_PER_CHUNK


@pytest.mark.parametrize("name", [".", "..", "a/b", "a\\b", "a\x00b", "a\nb", "   "], ids=repr)
def test_a_campaign_name_is_a_file_name(name: str) -> None:
    with pytest.raises(SpecError, match="campaign.name must be a file name"):
        parse_spec({"campaign": {"name": name}, "sweep": {"controller": "velocity"}})


def test_a_campaign_name_too_long_for_a_file_system_is_refused() -> None:
    with pytest.raises(SpecError, match="at most 200 bytes, got 300"):
        parse_spec({"campaign": {"name": "n" * 300}, "sweep": {"controller": "velocity"}})
    parse_spec({"campaign": {"name": "é" * 100}, "sweep": {"controller": "velocity"}})  # 200 bytes: fine


def test_a_campaign_named_dotdot_writes_nothing(monkeypatch, tmp_path: Path, capsys) -> None:
    (tmp_path / "work").mkdir()
    monkeypatch.chdir(tmp_path / "work")
    path = tmp_path / "up.toml"
    path.write_text("[campaign]\nname = '..'\n[sweep]\ncontroller = 'velocity'\nduration_s = 0.01\n")
    assert main(["campaign", str(path)]) == 2
    assert "campaign.name" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["up.toml", "work"]


@pytest.mark.parametrize("value", ["9223372036854775808", "[0, 9223372036854775808]",
                                   "{ start = 9223372036854775807, count = 2 }"])
def test_seeds_beyond_int64_are_refused_when_the_spec_is_read(value: str) -> None:
    with pytest.raises(SpecError, match="9223372036854775807"):
        spec(f"[sweep]\ncontroller = 'velocity'\nseed = {value}\n")


def test_the_largest_seed_reaches_the_dataset(tmp_path: Path) -> None:
    (run,) = spec("[sweep]\ncontroller = 'velocity'\nduration_s = 0.01\nnoise_rad = 0.01\n"
                  "seed = 9223372036854775807\n").runs
    rows = run_chunk([run], nthread=1)
    RunDataset(tmp_path / "runs").write_chunk("c", [{**r, "chunk_id": "c", "chunk_wall_time_s": 0.0} for r in rows])
    assert pq.read_table(tmp_path / "runs").column("seed").to_pylist() == [2**63 - 1]


def test_a_spec_that_is_not_utf8_is_one_line_and_exit_2(tmp_path: Path, capsys) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes("[campaign]\nname = 'café'\n[sweep]\ncontroller = 'velocity'\n".encode("latin-1"))
    with pytest.raises(SpecError, match=r"not UTF-8 text \(byte 0xe9 at offset"):
        load_spec(path)
    assert main(["campaign", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "not UTF-8" in err and not (tmp_path / "out").exists()


def _model_with_timestep(tmp_path: Path, timestep_s: float) -> Path:
    from arm4dof.assets import __file__ as assets_init

    text = (Path(assets_init).parent / "arm4dof.xml").read_text()
    assert 'timestep="0.001"' in text
    path = tmp_path / "arm.xml"
    path.write_text(text.replace('timestep="0.001"', f'timestep="{timestep_s}"'))
    return path


def test_durations_and_memory_are_checked_against_the_campaign_models_timestep(tmp_path, monkeypatch) -> None:
    """A spec's model sets the physics step h: a duration below it is refused when the spec is read (not a
    failed run), the message giving that h; the memory estimate counts the logged steps of that h."""
    coarse = _model_with_timestep(tmp_path, 0.01)
    with pytest.raises(SpecError, match=r"sweep.duration_s\[0\] must be at least one physics step \(0.01 s\)"):
        spec(f"[campaign]\nmodel = '{coarse}'\n[sweep]\ncontroller = 'velocity'\nduration_s = [0.005, 0.3]\n")
    assert spec(f"[campaign]\nmodel = '{coarse}'\n[sweep]\ncontroller = 'velocity'\nduration_s = 0.3\n").timestep_s \
        == 0.01
    fine = _model_with_timestep(tmp_path, 0.0001)
    monkeypatch.setattr(spec_limits, "memory_budget_bytes", lambda: spec_limits.BASE_BYTES + 10**8)
    with pytest.raises(SpecError, match="10000000 steps"):  # 1000 s of 0.1 ms: 160 MB of log index (16 MB at 1 ms)
        spec(f"[campaign]\nmodel = '{fine}'\nmcap = 1\n[sweep]\ncontroller = 'velocity'\nduration_s = 1000.0\n")

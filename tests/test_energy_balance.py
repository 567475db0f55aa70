"""The energy balance of a run (envs/core/energy.py), checked against a plain mj_step loop written here,
its residual's order in h, and where it is reported (run, paper summary, campaign Parquet)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.envs.core import DataStepper, MetricsSink, PathTask, Rollout
from arm4dof.envs.core.actions import ActionPolicy
from arm4dof.envs.core.energy import ENERGY_TERMS
from arm4dof.experiments.feedback_study import balance_ratio, observed_order
from arm4dof.experiments.reach import run_reach

# The motor data typed in from assets/arm4dof.xml (maxon RE 40 + GP 42 C), not read through Robot.
R_OHM, L_H, GEAR, ROTOR_DAMPING = 1.16, 0.33e-3, 156.0, 5.24e-6
Q0 = np.array([0.3, -0.4, 0.5, -0.6])
STEPS = 400


def _voltage(t: float) -> np.ndarray:
    """A smooth voltage per motor [V], out of phase, small enough that no current saturates."""
    return 4.0 * np.sin(2 * np.pi * 3.0 * t + np.arange(4))


class _SineVoltage(ActionPolicy):
    """The rollout's policy for the check: the voltages of :func:`_voltage` at the state's time."""

    def __call__(self, state, ref):
        self.set(_voltage(float(state.time_s[0]))[None])
        return super().__call__(state, ref)


def _truth(model: mujoco.MjModel) -> dict[str, float]:
    """Every term by a plain loop: mj_step with the same voltages, KE and PE from MuJoCo's energy (mjENBL_ENERGY)."""
    m = model
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    d = mujoco.MjData(m)
    d.qpos[:] = Q0
    mujoco.mj_forward(m, d)
    h, k_motor = m.opt.timestep, m.actuator_gainprm[0, 1]
    e0, i0 = d.energy.copy(), d.act.copy()
    elec = copper = friction = 0.0
    for _ in range(STEPS):
        u = _voltage(d.time)
        d.ctrl[:] = u
        mujoco.mj_step(m, d)
        i = d.actuator_force / k_motor  # the current that acted during the step [A]
        elec += h * float(u @ i)
        copper += h * R_OHM * float(i @ i)
        friction += h * GEAR**2 * ROTOR_DAMPING * float(d.qvel @ d.qvel)
    mujoco.mj_forward(m, d)  # M and the energies at the final state (mj_step leaves them at the last step's start)
    inductive = 0.5 * L_H * float(d.act @ d.act - i0 @ i0)
    t = {"electrical_j": elec, "kinetic_j": d.energy[1] - e0[1], "potential_j": d.energy[0] - e0[0],
         "copper_loss_j": copper, "friction_loss_j": friction, "inductive_j": inductive}
    t["residual_j"] = elec - sum(t[k] for k in ENERGY_TERMS[1:-1])
    return t


def test_every_term_matches_a_plain_mj_step_loop() -> None:
    model = load_model()
    robot = controllers.Robot(model)
    task = PathTask(lambda t: (np.zeros(3), np.zeros(3), np.zeros(3)), timestep_s=model.opt.timestep,
                    duration_s=STEPS * model.opt.timestep, q0_rad=Q0)
    sink = MetricsSink.for_task(task, robot)
    Rollout(DataStepper(model, robot), task, _SineVoltage(robot, 1), sinks=[sink]).run()
    got, want = sink.metrics()[0]["energy_balance"], _truth(load_model())
    assert list(got) == list(ENERGY_TERMS)
    assert all(abs(want[k]) > 1e-6 for k in ENERGY_TERMS)  # every term is exercised
    for k in ENERGY_TERMS:
        assert got[k] == pytest.approx(want[k], rel=1e-9, abs=1e-12), k


@pytest.fixture(scope="module")
def residuals() -> dict[float, dict[str, float]]:
    """The velocity criterion's balance on a 0.25 s reach at h = 1, 0.5 and 0.25 ms."""
    return {h: run_reach("velocity", duration_s=0.25, timestep_s=h).summary["energy_balance"]
            for h in (1e-3, 5e-4, 2.5e-4)}


def test_the_residual_is_first_order_in_h_and_small(residuals) -> None:
    """The residual shrinks like h (Euler); at 1 ms it is below 1 % of the terms. Dropping a term that
    the run exercises more than the residual (all but the inductive one, which the loop test pins)
    leaves an error that does not shrink with h, which both checks refuse."""
    hs = sorted(residuals)
    res = [balance_ratio(residuals[h])[0] for h in hs]
    assert 0.8 < observed_order(hs, res) < 1.4
    r1, total = balance_ratio(residuals[1e-3])
    assert r1 < 1e-2 * total
    for term in ("kinetic_j", "potential_j", "copper_loss_j", "friction_loss_j"):
        dropped = [abs(residuals[h]["residual_j"] + residuals[h][term]) for h in hs]
        assert not (0.8 < observed_order(hs, dropped) < 1.4 and dropped[-1] < 1e-2 * total), term


def test_the_balance_is_in_every_output(tmp_path) -> None:
    from arm4dof.experiments.paper import run_paper
    from arm4dof.experiments.paper_outputs import write_comparison, write_summary

    summary = write_summary(tmp_path, run_paper(horizon_s=0.01, image_hz=0.0), weights="model")
    for m in summary["controllers"].values():
        assert list(m["energy_balance"]) == list(ENERGY_TERMS) and m["start"] == "consistent"
    write_comparison(tmp_path, summary)
    text = (tmp_path / "comparison.md").read_text()
    assert "## Energy balance" in text and "draws the least electrical energy (" not in text.split("By losses")[0]


def test_the_parquet_column_reads_back(tmp_path) -> None:
    from arm4dof.experiments.campaign.batch_runner import run_chunk
    from arm4dof.experiments.campaign.dataset import RunDataset
    from arm4dof.experiments.campaign.runspec import RunSpec

    runs = [RunSpec(run_id=f"r{i}", controller="velocity", duration_s=0.02 * (i + 1)) for i in range(2)]
    rows = run_chunk(runs, nthread=1)
    data = RunDataset(tmp_path / "runs")
    data.write_chunk("c1", rows)
    back = {r["run_id"]: r["energy_balance"] for r in data.read().to_pylist()}
    for row in rows:
        assert back[row["run_id"]] == row["energy_balance"] and list(back[row["run_id"]]) == list(ENERGY_TERMS)


def test_the_losses_sentence_follows_the_numbers() -> None:
    from arm4dof.experiments.energy_section import losses_sentence

    def m(elec, ke, copper, friction):
        return {"energy_balance": {"electrical_j": elec, "kinetic_j": ke, "copper_loss_j": copper,
                                   "friction_loss_j": friction}}

    text = losses_sentence({"a": m(-3.0, -7.0, 3.5, 0.5), "b": m(1.0, -1.0, 1.5, 0.1), "c": m(0.5, -2.0, 2.0, 0.2)})
    assert text.startswith("By losses `b` is the most economical (1.600 J) and `a` the most wasteful (4.000 J).")
    assert "`a` draws the least electrical energy (-3.000 J) because 7.000 J" in text
    assert "draws" not in losses_sentence({"a": m(0.0, 0.0, 1.0, 0.0), "b": m(1.0, 0.0, 2.0, 0.0)})
    # without the kinetic energy it handed back `a` would still draw the least: no "because"
    text = losses_sentence({"a": m(-3.0, -0.5, 3.5, 0.5), "b": m(1.0, -1.0, 1.5, 0.1)})
    assert "`a` draws the least electrical energy (-3.000 J) while 0.500 J" in text


def test_the_losses_sentence_names_the_runs_that_saturated() -> None:
    """A saturated run's losses leave out what the current limit dissipates (its residual holds it): the
    sentence that ranks the criteria by losses says which runs that is, from their saturated_steps."""
    from arm4dof.experiments.energy_section import losses_sentence

    def m(copper, saturated, residual=0.0):
        return {"saturated_steps": saturated,
                "energy_balance": {"electrical_j": 1.0, "kinetic_j": 0.0, "copper_loss_j": copper,
                                   "friction_loss_j": 0.0, "residual_j": residual}}

    text = losses_sentence({"a": m(1.0, 11, residual=2.5), "b": m(2.0, 0)})
    assert "Not like for like: `a` (11 saturated steps, residual +2.500 J) saturates its drives" in text
    assert "`b`" not in text.split("Not like for like")[1]
    text = losses_sentence({"a": m(1.0, 3), "b": m(2.0, 4)})
    assert "`a` (3 saturated steps" in text and "`b` (4 saturated steps" in text and "saturate their drives" in text
    assert "like for like" not in losses_sentence({"a": m(1.0, 0), "b": m(2.0, 0)})

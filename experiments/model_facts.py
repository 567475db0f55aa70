"""Facts of a model file that ``arm4dof model`` prints and ``arm4dof paper`` records: M(q0),
S and W of eqs 96-97, the motor table and eq 12's margins."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from arm4dof.controllers.dynamics import Covariant
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.weights import PAPER_S, synergy_weight

__all__ = ["EQ12_SEARCH", "model_facts", "declared_motorconst", "motor_table", "eq12_margins"]

#: The search for eq 12's g (:meth:`~arm4dof.controllers.dynamics.Covariant.controllability`): random samples over
#: the joint space, its seed, then gradient-ascent steps from the best sample; g is a lower bound of the sup.
EQ12_SEARCH = {"samples": 4000, "seed": 0, "ascent_iterations": 60}


def model_facts(model: mujoco.MjModel, *, path: Path, site: str = "H",
                declared: dict[int, tuple[float, float]] | None = None) -> dict[str, Any]:
    """Collect every fact ``arm4dof model`` prints, in SI units.

    Args:
        model: The compiled model.
        path: The MJCF file it came from (read again for the declared Kt, Ke).
        site: Name of the tip site.
        declared: Kt, Ke by actuator index, when they come from elsewhere (an attached datasheet).
    """
    robot = Robot(model, site=site)
    cov = Covariant(robot)
    q0 = np.zeros(model.nv)
    m_arm = cov.metric(q0, with_rotors=False)
    s_model = np.diag(m_arm).copy()
    facts: dict[str, Any] = {
        "model_file": str(Path(path).resolve()),
        "timestep_s": model.opt.timestep,
        "integrator": mujoco.mjtIntegrator(model.opt.integrator).name.removeprefix("mjINT_"),
        "gravity_m_s2": model.opt.gravity.copy(),
        "joints": [model.joint(j).name for j in model.dof_jntid],
        "bodies": [{"name": model.body(b).name, "mass_kg": float(model.body_mass[b])}
                   for b in range(1, model.nbody)],
        "rotor_inertia_at_joint_kg_m2": cov.armature.copy(),
        "mass_matrix_q0_with_rotors_kg_m2": cov.metric(q0, with_rotors=True),
        "mass_matrix_q0_arm_kg_m2": m_arm,
        "S_model_kg_m2": s_model,
        "S_model_includes_rotor_inertia": False,
        "S_paper_kg_m2": np.diag(PAPER_S).copy() if model.nv == PAPER_S.shape[0] else None,
        "motors": motor_table(robot, declared_motorconst(Path(path)) if declared is None else declared),
        "eq12": eq12_margins(cov),
        "eq12_search": {**EQ12_SEARCH, "g_is": "a lower bound of the sup"},
    }
    w = np.ones(model.nv)  # the example's synergy vector, w_a = 1 (section 4)
    facts["W_model_kg_m2"] = synergy_weight(np.diag(s_model), w)
    facts["W_paper_kg_m2"] = synergy_weight(PAPER_S, w) if facts["S_paper_kg_m2"] is not None else None
    return facts


def motor_table(robot: Robot, declared: dict[int, tuple[float, float]]) -> list[dict[str, Any]]:
    """One row per actuator: electrical constants and what they give at the joint.

        stall torque = |N| K U_max / R,   no-load speed = U_max / (K |N|),   tau_e = L / R

    (magnitudes: a negative gear N only turns the joint the other way)

    Args:
        robot: Motor constants read from the model.
        declared: ``{actuator index: (Kt, Ke)}`` as written in the MJCF; missing
            entries report MuJoCo's single K for both.
    """
    m = robot.model
    rows, limit_nm = [], robot.joint_torque_limit_nm[robot.act_dof]  # h = |N| K i_max, per actuator
    for a in range(m.nu):
        r, k, n = robot.resistance_ohm[a], robot.motorconst[a], robot.gear[a]
        u_max = robot.ctrlrange_v[a, 1] if m.actuator_ctrllimited[a] else math.inf
        kt, ke = declared.get(a, (k, k))
        rows.append({
            "name": m.actuator(a).name, "joint": m.joint(m.actuator_trnid[a, 0]).name,
            "resistance_ohm": r, "inductance_h": robot.inductance_h[a],
            "kt_nm_a": kt, "ke_v_s_rad": ke, "k_nm_a": k, "gear": n,
            "rotor_inertia_kg_m2": m.actuator_armature[a], "viscous_friction_nm_s_rad": m.actuator_damping[a],
            "voltage_max_v": u_max, "current_limit_a": robot.current_limit_a[a],
            "stall_torque_joint_nm": abs(n) * k * u_max / r,
            "torque_limit_joint_nm": limit_nm[a],
            "no_load_speed_joint_rad_s": u_max / (k * abs(n)),
            "electrical_time_constant_s": robot.tau_e_s[a],
        })
    return rows


def eq12_margins(cov: Covariant) -> list[dict[str, Any]]:
    """Eq 12 per joint: g = the largest |Q^a| (gravity at rest) the search :data:`EQ12_SEARCH` found, h, h - g and
    h / g [N m], the joint's domain of that search [rad] (its range where limited, else [-pi, pi]) and the q where
    g was found [rad]."""
    m = cov.model
    c = cov.controllability(samples=EQ12_SEARCH["samples"], seed=EQ12_SEARCH["seed"],
                            iters=EQ12_SEARCH["ascent_iterations"])
    return [
        {"joint": m.joint(jnt).name, "sup_noncontrol_nm": g, "limit_nm": h, "margin_nm": h - g,
         "ratio": h / g if g > 0 else math.inf,
         "domain_rad": [float(x) for x in m.jnt_range[jnt]] if m.jnt_limited[jnt] else [-math.pi, math.pi],
         "argmax_q_rad": [float(x) for x in q]}
        for jnt, g, h, q in zip(m.dof_jntid, c.sup_noncontrol_nm, c.limit_nm, c.argmax_q)
    ]


def declared_motorconst(path: Path) -> dict[int, tuple[float, float]]:
    """Kt and Ke as written in ``<dcmotor motorconst="Kt Ke">``, by actuator index.

    MuJoCo compiles both into one K = sqrt(Kt Ke), so the declared pair is read
    from the file, following ``class`` defaults. Best effort: a file that uses
    ``<include>`` or ``nominal`` instead of ``motorconst`` yields fewer entries.
    """
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return {}
    classes: dict[str, dict[str, str]] = {}

    def walk(node: ET.Element, inherited: dict[str, str]) -> None:
        for child in node.findall("default"):
            own = child.find("dcmotor")
            attrs = {**inherited, **(own.attrib if own is not None else {})}
            classes[child.get("class", "main")] = attrs
            walk(child, attrs)

    walk(root, {})
    actuators = [a for section in root.findall("actuator") for a in section]
    out = {}
    for index, act in enumerate(actuators):
        if act.tag != "dcmotor":
            continue
        text = act.get("motorconst") or classes.get(act.get("class", "main"), {}).get("motorconst")
        values = [float(v) for v in text.split()] if text else []
        if len(values) == 2:
            out[index] = (values[0], values[1])
    return out

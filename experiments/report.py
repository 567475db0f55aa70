"""Plain-text and JSON rendering for the command line: aligned tables, matrices, safe JSON.

Numbers go through :func:`jsonable`, which turns numpy values into Python ones,
paths into strings and non-finite floats (an unlimited voltage, h / 0) into ``null``
so that the output is strict JSON; :func:`print_json` writes it as one line.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Sequence
from typing import Any, TextIO

import numpy as np

__all__ = ["jsonable", "print_json", "format_table", "format_matrix", "format_facts"]


def jsonable(obj: Any) -> Any:
    """Convert numpy arrays and scalars to lists and floats, paths to strings; inf and NaN to ``None``."""
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def print_json(obj: Any, stream: TextIO | None = None) -> None:
    """Write ``jsonable(obj)`` as one line of strict JSON to ``stream`` (default ``sys.stdout``)."""
    out = sys.stdout if stream is None else stream
    print(json.dumps(jsonable(obj), allow_nan=False), file=out, flush=True)


def _num(value: float, fmt: str) -> str:
    return "inf" if value is None or not math.isfinite(value) else format(value, fmt)


def format_table(headers: Sequence[str], rows: Sequence[Sequence[str]], *, indent: str = "  ") -> str:
    """Align columns: the first left-aligned, the others right-aligned."""
    cols = list(zip(headers, *rows))
    widths = [max(len(c) for c in col) for col in cols]

    def line(cells: Sequence[str]) -> str:
        parts = [c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths))]
        return indent + "  ".join(parts).rstrip()

    return "\n".join([line(headers)] + [line(r) for r in rows])


def format_matrix(matrix: np.ndarray, *, fmt: str = "10.6f", indent: str = "  ") -> str:
    """One row per line, fixed-width entries."""
    return "\n".join(indent + " ".join(_num(v, fmt) for v in row) for row in np.atleast_2d(matrix))


def _vector(values: Sequence[float], fmt: str = ".6f") -> str:
    return "(" + ", ".join(_num(v, fmt) for v in values) + ")"


def _motor_rows(motors: list[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    headers = ["motor", "joint", "R[Ohm]", "L[H]", "Kt[Nm/A]", "Ke[Vs/rad]", "K[Nm/A]", "N",
               "Umax[V]", "imax[A]", "stall[Nm]", "limit[Nm]", "no-load[rad/s]", "L/R[ms]"]
    rows = [[m["name"], m["joint"], _num(m["resistance_ohm"], ".3f"), _num(m["inductance_h"], ".3e"),
             _num(m["kt_nm_a"], ".5f"), _num(m["ke_v_s_rad"], ".5f"), _num(m["k_nm_a"], ".5f"),
             _num(m["gear"], ".0f"), _num(m["voltage_max_v"], ".1f"), _num(m["current_limit_a"], ".2f"),
             _num(m["stall_torque_joint_nm"], ".2f"), _num(m["torque_limit_joint_nm"], ".2f"),
             _num(m["no_load_speed_joint_rad_s"], ".3f"), _num(1e3 * m["electrical_time_constant_s"], ".4f")]
            for m in motors]
    return headers, rows


def _eq12_rows(eq12: list[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    """The eq 12 table: g, h, h - g, h / g, the joint's search domain and the q where g was found."""
    headers = ["joint", "g=sup|Q^a|[Nm]", "h[Nm]", "h-g[Nm]", "h/g", "domain[rad]", "g found at q[rad]"]
    rows = [[e["joint"], _num(e["sup_noncontrol_nm"], ".4f"), _num(e["limit_nm"], ".4f"),
             _num(e["margin_nm"], ".4f"), _num(e["ratio"], ".3f"),
             "[" + ", ".join(_num(x, ".3f") for x in e["domain_rad"]) + "]", _vector(e["argmax_q_rad"], ".3f")]
            for e in eq12]
    return headers, rows


def _eq12_search(f: dict[str, Any]) -> str:
    """How g was found (the facts' ``eq12_search``): over which domain, with which samples, seed and steps."""
    s = f["eq12_search"]
    return (f"  g found over each joint's range where limited, else [-pi, pi]: {s['samples']} random samples "
            f"(seed {s['seed']}), then {s['ascent_iterations']} gradient-ascent steps: {s['g_is']}")


def format_facts(f: dict[str, Any]) -> str:
    """The text report of ``arm4dof model``."""
    masses = [[b["name"], _num(b["mass_kg"], ".6f")] for b in f["bodies"]]
    out = [
        f"model {f['model_file']}",
        f"  integrator {f['integrator']}, timestep {f['timestep_s']} s, gravity {_vector(f['gravity_m_s2'], '.3f')}"
        f" m/s^2, joints {', '.join(f['joints'])}",
        "", "Body masses [kg]", format_table(["body", "mass"], masses),
        "", "Rotor inertia reflected to the joints, N^2 I_rotor [kg m^2]: "
        + _vector(f["rotor_inertia_at_joint_kg_m2"]),
        "", "M(q0), q0 = 0, arm only (rotor inertia NOT included) [kg m^2]",
        format_matrix(f["mass_matrix_q0_arm_kg_m2"]),
        "", "M(q0) with rotor inertia (= mj_fullM: arm + diag N^2 I_rotor) [kg m^2]",
        format_matrix(f["mass_matrix_q0_with_rotors_kg_m2"]),
        "", "S = diag M(q0), the model's, arm only, rotor inertia NOT included (eq 96) [kg m^2]",
        "  " + _vector(f["S_model_kg_m2"]),
    ]
    if f["S_paper_kg_m2"] is not None:
        out += ["S as printed in the paper, eq 96: diag(8/3, 49/12, 4/3, 1/3) [kg m^2]",
                "  " + _vector(f["S_paper_kg_m2"])]
    out += ["", "W = w w^T + S (eq 97), w = (1, ..., 1), with the model's S", format_matrix(f["W_model_kg_m2"])]
    if f["W_paper_kg_m2"] is not None:
        out += ["W = w w^T + S (eq 97) with the paper's printed S", format_matrix(f["W_paper_kg_m2"])]
    out += ["", "Motors at the joint (MuJoCo's dcmotor uses one K = sqrt(Kt Ke) for torque and back-EMF;",
            "stall = N K Umax / R, limit = N K imax (current saturation), no-load = Umax / (K N))",
            format_table(*_motor_rows(f["motors"])),
            "", "Eq 12 controllability: g = sup over joint space of |Q^a| (gravity at rest) < h", _eq12_search(f),
            format_table(*_eq12_rows(f["eq12"]))]
    return "\n".join(out)

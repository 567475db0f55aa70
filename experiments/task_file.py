"""Task files (``arm4dof run --task FILE``): a reach in TOML, validated key by key.

Schema (every key optional; a missing one keeps the model's default reach,
:func:`~arm4dof.envs.core.model_reach.model_reach`)::

    [reach]
    start_m = [1.0, 1.0, 1.0]    # x0 [m]; a foreign model then starts from IK of x0 (from its keyframe)
    end_m = [1.2, 0.6, 1.1]      # xk [m], within the arm's reach
    duration_s = 1.0             # T [s], > 0
    bump_m = [0.0, 2.0, -1.0]    # b of eq 90 [m]; the paper's arm (0, 2, -1), other models 0

Points are also accepted on the command line (``--start X,Y,Z``, ``--end X,Y,Z``, ``--duration-s T``),
which override the file's values.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from arm4dof.assets.toml_file import check_keys, number, read_toml, vector

__all__ = ["TASK_KEYS", "load_task", "parse_task"]

#: Keys of the ``[reach]`` table.
TASK_KEYS = ("start_m", "end_m", "duration_s", "bump_m")


def parse_task(doc: dict[str, Any], source: str = "task file") -> dict[str, Any]:
    """The reach a task document gives: the keys of :data:`TASK_KEYS` it sets, points as 3-tuples [m].

    Raises:
        ConfigFileError: On an unknown table or key, a point that is not 3 finite numbers, or a
            duration that is not a finite number > 0; the message names the file and the key.
    """
    check_keys(source, doc, ("reach",))
    reach = check_keys(source, doc.get("reach", {}), TASK_KEYS, at="reach")
    out: dict[str, Any] = {}
    for key, value in reach.items():
        where = f"{source}: reach.{key}"
        out[key] = number(where, value, minimum=0.0, strict=True) if key == "duration_s" else vector(where, value, 3)
    return out


def load_task(path: str | Path) -> dict[str, Any]:
    """Read and validate a task file (:func:`parse_task`).

    Raises:
        ConfigFileError: If it is not TOML or malformed, naming the file (exit 2).
        InputFileError: If it is missing or unreadable, naming the file (exit 1).
    """
    return parse_task(read_toml(path, "task file"), source=str(path))

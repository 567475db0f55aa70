"""Public names that module splits moved out of a module: importing one from its old module says where it is.

``from arm4dof.envs.logs.mcap_io import run_info`` was a plain "cannot import name" after the split of
``mcap_io.py`` (this suite's own wrapper test still imported it so); now it raises
:class:`~arm4dof.errors.MovedNameError` (an ``ImportError``) naming the module the name lives in.
"""

from __future__ import annotations

import importlib

import pytest

from arm4dof.errors import Arm4dofError

MOVED = [
    ("arm4dof.envs.logs.mcap_io", "run_info", "arm4dof.envs.logs.log_summary"),
    ("arm4dof.envs.logs.mcap_io", "read_trajectory", "arm4dof.envs.logs.logged_trajectory"),
    ("arm4dof.envs.logs.mcap_io", "Trajectory", "arm4dof.envs.logs.logged_trajectory"),
    ("arm4dof.envs.logs.mcap_io", "MAX_SAMPLE_ABS", "arm4dof.envs.logs.logged_trajectory"),
    ("arm4dof.envs.logs.recorder", "Flusher", "arm4dof.envs.logs.recorder_safety"),
    ("arm4dof.envs.logs.recorder", "RecordingInterrupted", "arm4dof.envs.logs.recorder_safety"),
    ("arm4dof.envs.render.offscreen", "gl_context_made", "arm4dof.envs.render.gl_backend"),
    ("arm4dof.envs.render.offscreen", "APT_PACKAGES", "arm4dof.envs.render.gl_check"),
    ("arm4dof.envs.render.offscreen", "GLBackendError", "arm4dof.errors"),
    ("arm4dof.controllers.extended_jacobian", "finger_coupling", "arm4dof.controllers.synergy_constraint"),
    ("arm4dof.controllers.extended_jacobian", "held_joints", "arm4dof.controllers.synergy_constraint"),
]


@pytest.mark.parametrize("old, name, new", MOVED)
def test_a_moved_name_imported_from_its_old_module_names_its_new_one(old, name, new) -> None:
    assert hasattr(importlib.import_module(new), name)  # it is where the message sends the reader
    with pytest.raises(ImportError, match=rf"^{name} moved from {old} to {new}: import it from there$") as raised:
        exec(f"from {old} import {name}", {})
    assert isinstance(raised.value, Arm4dofError) and type(raised.value).__name__ == "MovedNameError"
    with pytest.raises(ImportError):  # what ``except ImportError`` around an import expects
        getattr(importlib.import_module(old), name)


def test_any_other_missing_name_is_still_an_attribute_error() -> None:
    module = importlib.import_module("arm4dof.envs.logs.mcap_io")
    assert not hasattr(module, "no_such_name")
    with pytest.raises(AttributeError, match="has no attribute 'no_such_name'"):
        module.no_such_name  # noqa: B018

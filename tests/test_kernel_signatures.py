"""Every numba kernel a run reaches is compiled for one signature only.

Each further signature of a kernel (another array layout, dtype or read-only flag) is a whole
compile again on a fresh clone (docs/performance.md, "Numba's first compile on a fresh clone").
"""

from __future__ import annotations

import json
import subprocess
import sys

#: Runs every criterion for two steps in a fresh process and prints each arm4dof kernel's signatures.
_SIGNATURES = """
import json, sys, contextlib, io
from numba.core.registry import CPUDispatcher
from arm4dof.controllers import CONTROLLERS
from arm4dof.experiments.cli import main
for name in CONTROLLERS:
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["run", "--controller", name, "--duration-s", "0.002"]) == 0, name
out = {}
for modname, mod in list(sys.modules.items()):
    for attr, value in vars(mod).items() if modname.startswith("arm4dof.") else ():
        if isinstance(value, CPUDispatcher) and value.py_func.__module__ == modname and value.signatures:
            out[modname + ":" + attr] = [str(sig) for sig in value.signatures]
print(json.dumps(out))
"""


def test_every_kernel_a_run_of_each_criterion_calls_has_one_signature():
    out = subprocess.run([sys.executable, "-c", _SIGNATURES], check=True, capture_output=True, text=True).stdout
    compiled = json.loads(out.splitlines()[-1])
    # the probe sees the kernels: every run builds its states with this one (motor's are Cython now)
    assert "arm4dof.controllers.state:_batch_state" in compiled
    many = {k: v for k, v in compiled.items() if len(v) > 1}
    assert not many, f"kernels compiled for more than one signature: {many}"

"""Python frames between the command line and MuJoCo's step, for ``run --mcap`` and ``campaign``.

    python benchmarks/call_depth.py

Runs ``arm4dof run --controller velocity --duration-s 0.01 --mcap F`` and a one-run
``arm4dof campaign --workers 0`` in this process under ``sys.setprofile``, and prints, at the
first call of ``mj_step2`` (run) and of ``Batch.step`` (campaign), the chain of Python frames
from ``arm4dof.experiments.cli.main`` down to the caller, and its length.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from arm4dof.experiments.cli import main as cli_main

SPEC = '[campaign]\nname = "depth"\n[sweep]\ncontroller = "velocity"\nduration_s = 0.01\n'


def chain_to(c_function: str, argv: list[str]) -> list[str]:
    """The frames from ``cli.main`` to the first Python caller of the C function named ``c_function``."""
    found: list[str] = []

    def profile(frame, event, arg) -> None:
        if found or event != "c_call" or getattr(arg, "__name__", "") != c_function:
            return
        names = []
        while frame is not None:
            names.append(f"{Path(frame.f_code.co_filename).stem}.{frame.f_code.co_name}")
            if frame.f_code is cli_main.__code__:
                break
            frame = frame.f_back
        found.extend(reversed(names))

    sys.setprofile(profile)
    try:
        cli_main(argv)
    finally:
        sys.setprofile(None)
    return found


def main() -> int:
    """Print both chains."""
    with tempfile.TemporaryDirectory() as d:
        spec = Path(d) / "depth.toml"
        spec.write_text(SPEC)
        cases = {
            "run --mcap": ("mj_step2", ["run", "--controller", "velocity", "--duration-s", "0.01",
                                        "--mcap", str(Path(d) / "run.mcap"), "--image-hz", "0", "--json"]),
            "campaign": ("step", ["campaign", str(spec), "--out", str(Path(d) / "c"), "--workers", "0", "--json"]),
        }
        for label, (function, argv) in cases.items():
            chain = chain_to(function, argv)
            print(f"{label}: {len(chain)} frames from cli.main to the caller of {function}: "
                  + " > ".join(chain), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Mutation runs for the criteria tests (issue 13, item 7): apply a known error, run tests, restore.

Each mutation is an exact text replacement in one source file. The file is restored in a
``finally`` block (and the script refuses to start on a file with uncommitted changes), so a
mutation is never left behind. For each mutation it prints the tests that failed and their
assertion messages; a mutation that no test catches is reported as such.

Usage::

    PYTHONPATH=... python benchmarks/mutation_runs.py [--tests PATH ...] [--only NAME ...] [pytest options]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: name -> (file, original text, mutated text).
MUTATIONS = {
    "rotor_inertia_in_S": ("controllers/weights.py",
                           "Covariant(robot).metric(q, with_rotors=False)",
                           "Covariant(robot).metric(q, with_rotors=True)"),
    "eq52_null_term_sign": ("controllers/velocity.py",
                            "            offset[s, j] = -acc\n",
                            "            offset[s, j] = acc\n"),
    "acceleration_damping_sign": ("controllers/acceleration.py",
                                  "offset = self.null_damping * np.einsum",
                                  "offset = -self.null_damping * np.einsum"),
}

DEFAULT_TESTS = ("tests/test_criteria_truth.py", "tests/test_paper_misprints.py")


def run_tests(tests: list[str]) -> tuple[int, list[str]]:
    """Run pytest on ``tests``; its exit code and the ``FAILED id - message`` summary lines."""
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rf", "-p", "no:cacheprovider", *tests],
                          cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "COLUMNS": "400"})  # wide: keep the messages
    return proc.returncode, [line for line in proc.stdout.splitlines() if line.startswith("FAILED ")]


def mutate(name: str, tests: list[str]) -> list[str]:
    """Apply mutation ``name``, run ``tests``, restore the file; the failure lines."""
    rel, old, new = MUTATIONS[name]
    path = ROOT / rel
    if subprocess.run(["git", "diff", "--quiet", "--", rel], cwd=ROOT).returncode != 0:
        raise SystemExit(f"{rel} has uncommitted changes: refusing to mutate it")
    text = path.read_text()
    if text.count(old) != 1:
        raise SystemExit(f"mutation {name}: the original text occurs {text.count(old)} times in {rel}")
    try:
        path.write_text(text.replace(old, new))
        _, failed = run_tests(tests)
    finally:
        path.write_text(text)
    return failed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tests", nargs="+", default=list(DEFAULT_TESTS))
    parser.add_argument("--only", choices=sorted(MUTATIONS), nargs="+", default=sorted(MUTATIONS))
    args, extra = parser.parse_known_args(argv)  # anything else goes to pytest (--ignore=..., -k ...)
    args.tests += extra
    code, failed = run_tests(args.tests)
    print(f"unmutated: exit {code}, {len(failed)} failed")
    for line in failed:
        print("  " + line)
    caught = True
    for name in args.only:
        rel, old, new = MUTATIONS[name]
        failed = mutate(name, args.tests)
        print(f"\nmutation {name} ({rel}: {old.strip()!r} -> {new.strip()!r}): {len(failed)} failed")
        for line in failed:
            print("  " + re.sub(r"\s+", " ", line)[:400])
        caught &= bool(failed)
    return 0 if caught and code == 0 else 1


if __name__ == "__main__":
    sys.exit(main())

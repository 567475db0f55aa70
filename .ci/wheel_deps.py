"""Link into a directory exactly the installed distributions a wheel depends on, and nothing else.

    python .ci/wheel_deps.py WHEEL DIR        (run by the interpreter whose packages are to be linked)

CI's wheel check installs the wheel into a venv without packages of its own and gives it this
directory (by a ``.pth`` file) for its dependencies, instead of installing them all again. Only the
distributions the wheel's ``Requires-Dist`` names, with theirs in turn (extras followed, markers
evaluated for this interpreter), are linked: a package the code imports that the wheel does not
declare is then missing there, as in a fresh install, and ``pip check`` sees the wheel's metadata
only (not the editable install's, nor the test extras'). A top-level folder that several
distributions share (a namespace package such as ``google``) is linked whole, so the others' parts
of it are visible too. Exits 1 naming a dependency that is not installed here.
"""

from __future__ import annotations

import sys
import zipfile
from email.parser import Parser
from importlib import metadata
from pathlib import Path

try:
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name
except ImportError:  # pip's copy, in a venv without packaging
    from pip._vendor.packaging.requirements import Requirement
    from pip._vendor.packaging.utils import canonicalize_name


def wheel_requirements(wheel: Path) -> list[str]:
    """The ``Requires-Dist`` lines of the wheel's METADATA."""
    with zipfile.ZipFile(wheel) as archive:
        name = next(n for n in archive.namelist() if n.count("/") == 1 and n.endswith(".dist-info/METADATA"))
        return Parser().parsestr(archive.read(name).decode()).get_all("Requires-Dist") or []


def wanted(requirement: str, extras: set[str]) -> Requirement | None:
    """The requirement if it applies here with one of ``extras`` (or none) selected, else None."""
    req = Requirement(requirement)
    if req.marker is None or any(req.marker.evaluate({"extra": e}) for e in extras | {""}):
        return req
    return None


def closure(requirements: list[str]) -> dict[str, metadata.Distribution]:
    """Every installed distribution the requirements need, by canonical name; exits naming a missing one."""
    found: dict[str, metadata.Distribution] = {}
    todo, seen = [(r, set()) for r in requirements], set()
    while todo:
        text, extras = todo.pop()
        req = wanted(text, extras)
        if req is None:
            continue
        key = canonicalize_name(req.name)
        try:
            found[key] = found.get(key) or metadata.distribution(req.name)
        except metadata.PackageNotFoundError:
            sys.exit(f"wheel_deps: {req} (needed by the wheel) is not installed in {sys.prefix}")
        if (key, frozenset(req.extras)) not in seen:
            seen.add((key, frozenset(req.extras)))
            todo += [(r, set(req.extras)) for r in found[key].requires or []]
    return found


def top_level(dist: metadata.Distribution) -> set[Path]:
    """The entries of the site-packages folder that ``dist`` installed (packages, modules, its .dist-info)."""
    entries = set()
    for file in dist.files or []:
        parts = Path(file).parts
        if parts and parts[0] not in ("..", "__pycache__") and not parts[0].endswith(".pth"):
            entries.add(Path(dist.locate_file(parts[0])))
    return entries


def main() -> int:
    """Link the closure's entries into the directory given."""
    wheel, out = Path(sys.argv[1]), Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    dists = closure(wheel_requirements(wheel))
    for dist in dists.values():
        for entry in top_level(dist):
            link = out / entry.name
            if entry.exists() and not link.exists():
                link.symlink_to(entry)
    print(f"wheel_deps: {len(dists)} distributions linked into {out}: {', '.join(sorted(dists))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

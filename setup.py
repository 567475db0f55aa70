"""Build step of arm4dof: the compiled kernels, ahead of time.

Every ``*.pyx`` file under the package folders listed in :data:`KERNEL_DIRS` is a Cython module of
kernels; it is translated to C and compiled here, when the package is installed (``pip install``,
editable or not, and ``pip wheel``), so that no kernel is compiled when a run starts. This needs a
C compiler and the Python headers (Debian: ``gcc`` and ``python3-dev``). The rest of the package
metadata is in ``pyproject.toml``.
"""

import hashlib
import importlib.util
import json
import os
import shlex
import shutil
import sysconfig
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
#: Package folders (relative to the repository root, which is the package ``arm4dof``) with kernels.
KERNEL_DIRS = ("controllers", "envs/core", "envs/gym")
# The source hash built into each module (controllers/source_hash.py, loaded by path: the package is not built yet).
_spec = importlib.util.spec_from_file_location("source_hash", ROOT / "controllers" / "source_hash.py")
source_hash = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(source_hash)
#: The files besides its .pyx that every module's hash covers: a module older than one of them is rebuilt.
_HASHED = [p.relative_to(ROOT).as_posix() for p in (*source_hash.SHARED_PXD, source_hash.SETUP_PY)]
#: Cython options of every kernel module: no bounds or negative-index checks (the Python wrappers check
#: shapes), C division (a float divided by zero gives inf or NaN, as numpy does).
DIRECTIVES = {"language_level": 3, "boundscheck": False, "wraparound": False, "cdivision": True,
              "initializedcheck": False, "embedsignature": True}


def check_toolchain() -> None:
    """Stop with what to install when there is no C compiler or no Python headers, before a long build
    that would fail with a compiler's own message."""
    compiler = shlex.split(os.environ.get("CC") or sysconfig.get_config_var("CC") or "gcc")[0]
    missing = [] if shutil.which(compiler) else [f"a C compiler ({compiler!r} is not on PATH)"]
    if not (Path(sysconfig.get_paths()["include"]) / "Python.h").is_file():
        missing.append(f"the Python headers (no Python.h in {sysconfig.get_paths()['include']})")
    if missing:
        raise SystemExit("arm4dof compiles its kernels when it is installed and needs " + " and ".join(missing)
                         + "; on Debian: apt-get install gcc python3-dev")


def kernel_extensions() -> list[Extension]:
    """One extension ``arm4dof.<folder>.<stem>`` per ``*.pyx`` in :data:`KERNEL_DIRS`, carrying its
    source hash (``SOURCE_SHA256``). Cython and numpy are imported here, after :func:`check_toolchain`:
    pip installs both into the build's environment (pyproject.toml's build requirements)."""
    import numpy
    from Cython.Build import cythonize

    found = []
    for folder in KERNEL_DIRS:
        for pyx in sorted((ROOT / folder).glob("*.pyx")):
            rel = pyx.relative_to(ROOT)
            macros = [("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION"),
                      ("ARM4DOF_SOURCE_SHA256", f'"{source_hash.source_sha256(pyx)}"')]
            found.append(Extension("arm4dof." + ".".join(rel.with_suffix("").parts), [rel.as_posix()],
                                   include_dirs=[numpy.get_include(), str(ROOT / "controllers")],
                                   define_macros=macros, depends=_HASHED))  # newer than the module: rebuilt
    if not found:
        raise SystemExit(f"no kernel sources (*.pyx) under {', '.join(KERNEL_DIRS)} in {ROOT}: this tree cannot be "
                         "built (a source distribution made without MANIFEST.in?)")
    return cythonize(found, compiler_directives=DIRECTIVES, include_path=[str(ROOT / "controllers")], quiet=True,
                     nthreads=_CPUS)


class ReusingBuildExt(build_ext):
    """``build_ext`` that takes a module already built in place (next to its .pyx, by an earlier install or
    ``setup.py build_ext --inplace``) when its stamp (the ``.so.build`` file beside it) names what this build
    would compile it from and with, and the file's own bytes.

    pip builds every install in a new temporary directory, so without this each ``pip install -e .`` and
    ``pip wheel .`` compiles every kernel again. The stamp records the hash of the module's sources (its .pyx,
    the shared .pxd files and this script: :mod:`controllers.source_hash`), the compiler and linker commands
    (CC, CFLAGS, LDFLAGS, ... as this build would run them), the numpy and Cython versions, and the SHA-256
    of the module file; a module built otherwise, changed or cut short since, or unreadable is compiled again.
    ``--force`` compiles anyway."""

    def in_place(self, ext: Extension) -> Path:
        """Where ``--inplace`` puts the module: beside its .pyx (the repository root is the package)."""
        return ROOT.joinpath(*Path(self.get_ext_filename(ext.name)).parts[1:])

    def build_key(self, ext: Extension) -> dict:
        """What shapes the module: its sources' hash, compile and link commands, numpy and Cython versions."""
        import Cython
        import numpy

        commands = [getattr(self.compiler, name, None) for name in ("compiler_so", "linker_so")]
        key = {"sources": dict(ext.define_macros)["ARM4DOF_SOURCE_SHA256"].strip('"'), "commands": commands,
               "extra": [ext.extra_compile_args, ext.extra_link_args],
               "numpy": numpy.__version__, "cython": Cython.__version__}
        return json.loads(json.dumps(key))  # as a stamp file reads back (tuples become lists)

    def build_extension(self, ext: Extension) -> None:
        target = Path(self.get_ext_fullpath(ext.name))
        built_in_place = self.in_place(ext)
        if not self.force and built_in_place != target.resolve() and _stamped(built_in_place, self.build_key(ext)):
            self.mkpath(str(target.parent))
            self.copy_file(str(built_in_place), str(target))
            return
        super().build_extension(ext)

    def copy_extensions_to_source(self) -> None:
        """``--inplace`` and editable installs: put each built module beside its .pyx as a new file renamed over
        the old one, so that a process importing it meanwhile finds the old module or the new one, whole
        (setuptools deletes the old file, then writes the new one), then its stamp; a module already there
        byte for byte is left as it is."""
        for ext in self.extensions:
            built, in_place = Path(self.build_lib, self.get_ext_filename(ext.name)), self.in_place(ext)
            data = built.read_bytes()
            if _read_or_none(in_place) != data:
                _replace(in_place, data, built.stat().st_mode)
            stamp = _stamp(self.build_key(ext), data)
            if _recorded(in_place) != stamp:
                _replace(_stamp_path(in_place), json.dumps(stamp, sort_keys=True).encode(), 0o644)


class BuildPyWithoutSetup(build_py):
    """``build_py`` that leaves this script out: the repository root is the package ``arm4dof``, so it would
    ship as the module ``arm4dof.setup``, whose import starts a build."""

    def find_package_modules(self, package: str, package_dir: str) -> list[tuple[str, str, str]]:
        found = super().find_package_modules(package, package_dir)
        return [m for m in found if not (m[0] == "arm4dof" and m[1] == "setup")]


def _read_or_none(path: Path) -> bytes | None:
    """The bytes of ``path``, or None when it is missing or cannot be read (permissions, a directory)."""
    try:
        return path.read_bytes()
    except OSError:
        return None


def _replace(path: Path, data: bytes, mode: int) -> None:
    """Write ``data`` to a new file beside ``path`` and rename it over ``path`` (one step for a reader)."""
    staged = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    staged.write_bytes(data)
    staged.chmod(mode)
    os.replace(staged, path)


def _stamp_path(module: Path) -> Path:
    """The stamp of an in-place module: beside it, its name plus ``.build``."""
    return module.with_name(module.name + ".build")


def _stamp(key: dict, data: bytes) -> dict:
    """The stamp of a module file with bytes ``data`` built as ``key`` says."""
    return {"build": key, "sha256": hashlib.sha256(data).hexdigest()}


def _recorded(module: Path) -> dict | None:
    """The stamp beside ``module`` as written, or None when there is none or it cannot be read or parsed."""
    stamp = _read_or_none(_stamp_path(module))
    try:
        return None if stamp is None else json.loads(stamp)
    except ValueError:
        return None


def _stamped(module: Path, key: dict) -> bool:
    """Whether ``module``'s stamp names the build ``key`` and the module's bytes as they are now."""
    data = _read_or_none(module)
    return data is not None and _recorded(module) == _stamp(key, data)


#: Modules translated and compiled side by side, one per CPU.
_CPUS = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)

check_toolchain()
setup(ext_modules=kernel_extensions(), cmdclass={"build_ext": ReusingBuildExt, "build_py": BuildPyWithoutSetup},
      options={"build_ext": {"parallel": _CPUS}})

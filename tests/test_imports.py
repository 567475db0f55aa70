"""The package's import structure, read from the source with ``ast`` (nothing is imported).

Every ``.py`` file of ``arm4dof`` (the repository root and its package folders) is parsed
(a compiled kernel module, ``_name.pyx``, is a module that imports nothing); each import
statement, wherever it sits (module level, inside a function, under ``if TYPE_CHECKING:``),
becomes an edge A -> B to the module B it names:

    import arm4dof.x.y             -> arm4dof.x.y
    from arm4dof.x import y        -> arm4dof.x.y if that is a module, else arm4dof.x
    from .y import z (in arm4dof.x.w) -> arm4dof.x.y.z or arm4dof.x.y, the same way

Only the module named counts: importing ``arm4dof.errors`` runs the root ``__init__`` first,
but that is the import system loading a parent, not an import between modules, so no
edge to parent packages is added. The checks:

- the module graph has no cycle;
- library code never imports a command-line module (``experiments.cli``, ``experiments.cmd_*``);
- layers: ``controllers`` imports neither ``envs`` nor ``experiments`` nor gymnasium/mcap,
  ``assets`` neither ``controllers``, ``envs`` nor ``experiments``, ``errors`` and
  ``version`` nothing of the package.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "arm4dof"
SUBPACKAGES = ("assets", "controllers", "envs", "experiments")


def _module_files() -> dict[str, Path]:
    """Module name -> file, for every ``.py`` and ``.pyx`` of the package (packages by their ``__init__``)."""
    files = {PACKAGE: ROOT / "__init__.py"}
    for path in sorted(ROOT.glob("*.py")):
        if path.name != "__init__.py":
            files[f"{PACKAGE}.{path.stem}"] = path
    for sub in SUBPACKAGES:
        for path in sorted([*(ROOT / sub).rglob("*.py"), *(ROOT / sub).rglob("*.pyx")]):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if any(not (ROOT.joinpath(*parts[:i]) / "__init__.py").exists() for i in range(1, len(parts))):
                continue  # not inside a package
            if parts[-1] == "__init__":
                parts = parts[:-1]
            files[".".join((PACKAGE, *parts))] = path
    return files


MODULES = _module_files()


def _is_package(module: str) -> bool:
    return MODULES[module].name == "__init__.py"


def _imported(module: str, tree: ast.AST) -> list[str]:
    """Fully qualified names of everything ``module`` imports, in source order."""
    out: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if _is_package(module) else module.split(".")[:-1]
                base = base[:len(base) - node.level + 1]
                pkg = ".".join(base + ([node.module] if node.module else []))
            else:
                pkg = node.module or ""
            for alias in node.names:
                child = f"{pkg}.{alias.name}"
                out.append(child if child in MODULES else pkg)
    return out


def _graph() -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """(edges between package modules, every top-level external name each module imports)."""
    edges: dict[str, set[str]] = {m: set() for m in MODULES}
    external: dict[str, set[str]] = {m: set() for m in MODULES}
    for module, path in MODULES.items():
        if path.suffix == ".pyx":  # a compiled kernel module: no Python imports
            continue
        for name in _imported(module, ast.parse(path.read_text(), str(path))):
            if name == PACKAGE or name.startswith(PACKAGE + "."):
                target = name
                while target not in MODULES:  # ``import arm4dof.x.Name`` style: the module holding it
                    target = target.rpartition(".")[0]
                if target != module:
                    edges[module].add(target)
            else:
                external[module].add(name.split(".")[0])
    return edges, external


EDGES, EXTERNAL = _graph()


def find_cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """One cycle through each strongly connected component with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                components.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return [_cycle_in(comp, edges) for comp in components]


def _cycle_in(component: list[str], edges: dict[str, set[str]]) -> list[str]:
    """A shortest cycle through the component's first module (breadth-first search)."""
    start, members = component[0], set(component)
    parent: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(edges[v] & members):
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(parent[path[-1]])
                    return [start, *reversed(path[:-1]), start]
                if w not in parent:
                    parent[w] = v
                    nxt.append(w)
        frontier = nxt
    return component


def _short(module: str) -> str:
    return module.removeprefix(PACKAGE + ".")


def test_every_package_folder_was_read():
    assert {"arm4dof", "arm4dof.errors", "arm4dof.version", "arm4dof.controllers.base",
            "arm4dof.envs.core.simulate", "arm4dof.envs.gym.policy", "arm4dof.envs.logs.recorder",
            "arm4dof.envs.render.video", "arm4dof.experiments.cli", "arm4dof.experiments.campaign.driver",
            } <= set(MODULES)
    assert not any(".tests" in m or ".benchmarks" in m for m in MODULES)


def test_the_graph_sees_relative_function_level_and_type_checking_imports():
    assert "arm4dof.controllers.base" in EDGES["arm4dof.controllers"]  # from .base import ...
    assert "arm4dof.controllers.dynamics" in EDGES["arm4dof.controllers.weights"]  # inside a function
    assert "arm4dof.envs.gym.registration" in EDGES["arm4dof"]
    assert "arm4dof" not in EDGES["arm4dof.controllers.errors"]  # no edge to the parent package


def test_cycle_finder_reports_a_cycle():
    edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert find_cycles(edges) == [["a", "b", "c", "a"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    cycles = find_cycles(EDGES)
    listing = "\n".join(" -> ".join(map(_short, c)) for c in cycles)
    if cycles:
        print(f"import cycles:\n{listing}")
    assert not cycles, f"{len(cycles)} import cycle(s):\n{listing}"


def _is_cli(module: str) -> bool:
    """``experiments.cli`` and the ``experiments.cmd_*`` modules."""
    last = module.rpartition(".")[2]
    return module.startswith(f"{PACKAGE}.experiments.") and module.count(".") == 2 and (
        last == "cli" or last.startswith("cmd_"))


def test_library_code_never_imports_a_command_line_module():
    """``__main__`` (``python -m arm4dof.experiments``) is an entry point too, not library code."""
    entry = {m for m in MODULES if _is_cli(m) or m.endswith(".__main__")}
    bad = sorted(f"{_short(a)} -> {_short(b)}" for a in MODULES if a not in entry for b in EDGES[a] if _is_cli(b))
    assert not bad, "library modules import CLI modules:\n" + "\n".join(bad)


#: Layer -> the package folders and external distributions it must not import.
FORBIDDEN = {
    "controllers": ({"envs", "experiments"}, {"gymnasium", "mcap"}),
    "assets": ({"controllers", "envs", "experiments"}, {"gymnasium", "mcap"}),
    "envs": ({"experiments"}, set()),
}


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_layers_import_nothing_above_them(layer):
    folders, externals = FORBIDDEN[layer]
    bad = []
    for module in (m for m in MODULES if _layer(m) == layer):
        bad += [f"{_short(module)} -> {_short(t)}" for t in sorted(EDGES[module]) if _layer(t) in folders]
        bad += [f"{_short(module)} -> {name}" for name in sorted(EXTERNAL[module])
                if name in externals or ("mcap" in externals and name.startswith("mcap_"))]
    assert not bad, f"{layer} imports from above its layer:\n" + "\n".join(bad)


@pytest.mark.parametrize("module", ["arm4dof.errors", "arm4dof.version"])
def test_bottom_modules_import_nothing_of_the_package(module):
    assert not EDGES[module], sorted(EDGES[module])

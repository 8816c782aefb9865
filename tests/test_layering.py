"""The import layering of the tree (docs/ARCHITECTURE.md), read from the source with ast
(nothing is imported or run):

    schemas  <  runtime  <  {camera, vo, fusion, mpc, sim, bridge, mocap}  <  {profiler, experiment, recorder}

- no module imports a package of a higher layer;
- the services (layer 2) import none of each other: they talk over the bus only (so
  services/vo imports neither services/sim nor the experiment or the profiler);
- the packages' import graph has no cycle (same-layer imports of the top layer are allowed,
  loops are not);
- zenoh is imported only by services/runtime/* and a service's node.py (core/adapter split).

An import is every ``import``/``from ... import`` statement anywhere in a module (in a
function, under ``if TYPE_CHECKING``, relative ones resolved) and every
``importlib.import_module("literal")``. Command tables that name modules as strings for a
lazy import (services/runtime/cli.py) are dispatch data, not imports, and are not read.
"""
from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCE_TOPS = ("schemas", "services", "bridge", "deploy")

#: package -> layer; a package missing here fails the test until it is given a layer
LAYERS: dict[str, int] = {
    "schemas": 0, "deploy": 0, "services": 0,
    "runtime": 1,
    "camera": 2, "vo": 2, "fusion": 2, "mpc": 2, "sim": 2, "bridge": 2, "mocap": 2,
    "profiler": 3, "experiment": 3, "recorder": 3,
}
ZENOH_ALLOWED_PACKAGES = {"runtime"}
ZENOH_ALLOWED_FILE = "node.py"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def package_of(module: str) -> str | None:
    """The layering package of a dotted module name; None outside the project."""
    parts = module.split(".")
    if parts[0] == "services":
        return parts[1] if len(parts) > 1 else "services"
    return parts[0] if parts[0] in SOURCE_TOPS else None


def source_package(path: Path) -> str:
    """The layering package of a source file of the project."""
    pkg = package_of(module_name(path))
    assert pkg is not None, path
    return pkg


def _resolve(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    if node.level == 0:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(path: Path) -> list[tuple[int, str]]:
    """(line, imported module) of every import in a source file (module doc)."""
    module, is_package = module_name(path), path.name == "__init__.py"
    found: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(node, module, is_package)
            found.append((node.lineno, base))
            # `from services import vo` imports the subpackage services.vo
            found += [(node.lineno, f"{base}.{a.name}") for a in node.names
                      if package_of(f"{base}.{a.name}") != package_of(base)]
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr == "import_module" and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            found.append((node.lineno, node.args[0].value))
    return found


def source_files() -> list[Path]:
    files = [p for top in SOURCE_TOPS for p in sorted((ROOT / top).rglob("*.py"))]
    return [p for p in files if "__pycache__" not in p.parts]


@pytest.fixture(scope="module")
def edges() -> list[tuple[Path, int, str, str, str]]:
    """(file, line, importing package, imported package, imported module) for project imports."""
    out = []
    for path in source_files():
        src = source_package(path)
        for line, target in imports_of(path):
            dst = package_of(target)
            if dst is not None and dst != src:
                out.append((path, line, src, dst, target))
    return out


def _where(path: Path, line: int) -> str:
    return f"{path.relative_to(ROOT)}:{line}"


def test_the_walker_sees_relative_nested_and_dynamic_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "services" / "vo"
    pkg.mkdir(parents=True)
    f = pkg / "core.py"
    f.write_text("from . import deadline\nfrom ..sim import physics\n"
                 "def g():\n    import zenoh\n    importlib.import_module('services.experiment.flight')\n"
                 "from services import profiler\n")
    monkeypatch.setattr(__import__(__name__, fromlist=["ROOT"]), "ROOT", tmp_path)
    got = {t for _, t in imports_of(f)}
    assert {"services.vo", "services.sim", "zenoh", "services.experiment.flight",
            "services.profiler"} <= got


def test_every_package_has_a_layer():
    unknown = {source_package(p) for p in source_files()} - set(LAYERS)
    assert not unknown, f"give these packages a layer in LAYERS: {sorted(unknown)}"


def test_no_module_imports_a_higher_layer(edges):
    bad = [f"{_where(p, line)}: {src} (layer {LAYERS[src]}) imports {target} (layer {LAYERS[dst]})"
           for p, line, src, dst, target in edges
           if src in LAYERS and dst in LAYERS and LAYERS[dst] > LAYERS[src]]
    assert not bad, "upward imports:\n" + "\n".join(bad)


SERVICE_LAYER = 2


def test_no_service_imports_another_service(edges):
    bad = [f"{_where(p, line)}: {src} imports {target}"
           for p, line, src, dst, target in edges
           if LAYERS.get(src) == SERVICE_LAYER and LAYERS.get(dst) == SERVICE_LAYER]
    assert not bad, "services talk over the bus, not by import:\n" + "\n".join(bad)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one package (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    comps: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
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
                comps.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return comps


def test_cycle_finder_finds_a_loop_and_only_a_loop():
    g: dict[str, set[str]] = defaultdict(set, {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}})
    g["e"] = set()
    assert _cycles(g) == [["a", "b", "c"]]


def test_no_import_cycle_between_packages(edges):
    graph: dict[str, set[str]] = defaultdict(set)
    for _, _, src, dst, _ in edges:
        graph[src].add(dst)
        graph[dst]
    cycles = _cycles(graph)
    detail = [f"{_where(p, line)}: {src} -> {target}" for p, line, src, dst, target in edges
              if any(src in c and dst in c for c in cycles)]
    assert not cycles, f"import cycles {cycles}:\n" + "\n".join(detail)


def test_zenoh_is_imported_only_by_the_runtime_and_node_files():
    bad = [f"{_where(p, line)}: imports {target}"
           for p in source_files() for line, target in imports_of(p)
           if target.split(".")[0] == "zenoh"
           and source_package(p) not in ZENOH_ALLOWED_PACKAGES and p.name != ZENOH_ALLOWED_FILE]
    assert not bad, "zenoh outside services/runtime/* and */node.py:\n" + "\n".join(bad)

"""The package's shape: imports run one way (no cycle between fbgfilter's modules, lazy
imports inside functions included), filterpy and gtsam each sit behind exactly one adapter
module, and ``import fbgfilter`` loads neither."""

import ast
import subprocess
import sys
from pathlib import Path

import fbgfilter

PACKAGE = Path(fbgfilter.__file__).parent


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in PACKAGE.rglob("*.py")}


def _imports(name: str, path: Path, known: set[str]) -> tuple[set[str], set[str]]:
    """(fbgfilter modules imported, top-level third-party packages imported) by a module,
    at module level or inside functions."""
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    internal, external = set(), set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "fbgfilter":
                    internal.add(alias.name)
                else:
                    external.add(alias.name.split(".")[0])
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                mod = node.module or ""
                if mod.split(".")[0] != "fbgfilter":
                    external.add(mod.split(".")[0])
                    continue
                base = mod
            else:
                parts = package.split(".")
                if node.level > 1:
                    parts = parts[: len(parts) - (node.level - 1)]
                base = ".".join(parts + ([node.module] if node.module else []))
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                internal.add(sub if sub in known else base)
    return internal & known, external


def _graph():
    mods = _modules()
    known = set(mods)
    return {m: _imports(m, p, known) for m, p in mods.items()}


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle_inside_the_package():
    graph = _graph()
    # the package's __init__ is the façade at the top: a module below it that imports
    # "fbgfilter" itself would close a cycle through it, which the check catches too
    edges = {m: {t for t in internal if t != m} for m, (internal, _) in graph.items()}
    assert _cycles(edges) == []


def test_filterpy_and_gtsam_each_behind_one_adapter_module():
    graph = _graph()
    for package, adapter in (("filterpy", "fbgfilter.estimators.kalman"),
                             ("gtsam", "fbgfilter.estimators.graph")):
        users = sorted(m for m, (_, external) in graph.items() if package in external)
        assert users == [adapter], f"{package} imported by {users}"


def test_import_fbgfilter_loads_neither_filterpy_nor_gtsam():
    code = ("import sys, fbgfilter; "
            "print(sorted(m for m in ('filterpy', 'gtsam') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]"


def test_cycle_finder_finds_a_cycle():
    # the checker itself: a → b → c → a is one cycle, d is outside it
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]

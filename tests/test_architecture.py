"""The shape of the tree (shared/DESIGN.md): imports point downward, hands/ → transfer/ → retarget/, no cycles.

Every module of the three packages is parsed with ``ast`` (nothing is imported); an import anywhere in a module
counts, at the top or inside a function, because a cycle through a function-local import is still a cycle of the
design (it only hides from the interpreter until the function runs).
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("hands", "transfer", "retarget")  # bottom to top: a package may import only itself and those before it
# (importer, imported) pairs that break the layer rule and are accepted for now, each with its reason; empty today
LAYER_EXCEPTIONS: dict[tuple[str, str], str] = {}
# The C++ extension modules (cpp_ext/CMakeLists.txt installs each beside its users): leaves of the graph.
EXTENSIONS = ("hands._core", "retarget._core")


def _modules() -> dict[str, Path | None]:
    mods = {}
    for pkg in LAYERS:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            mods[name] = path
    for name in EXTENSIONS:
        mods[name] = None
    return mods


def _imported(module: str, is_package: bool, node: ast.Import | ast.ImportFrom, mods: dict) -> set[str]:
    """The modules of the three packages that one import statement loads (the deepest module each name is)."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        if node.level:
            base = module.split(".")[: len(module.split(".")) - node.level + (1 if is_package else 0)]
            prefix = ".".join(base + ([node.module] if node.module else []))
        else:
            prefix = node.module or ""
        names = [f"{prefix}.{a.name}" for a in node.names]
    out = set()
    for name in names:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        if name and name != module:
            out.add(name)
    return out


def import_graph() -> dict[str, set[str]]:
    mods = _modules()
    graph = {}
    for name, path in mods.items():
        if path is None:  # compiled: imports nothing of ours
            graph[name] = set()
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        edges = set()
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                edges |= _imported(name, path.name == "__init__.py", node, mods)
        graph[name] = edges
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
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
    return out


def test_the_graph_sees_the_packages():
    graph = import_graph()
    assert len(graph) > 100
    assert "hands.robot.hand" in graph["hands.robot"]  # a package's __init__ importing its module
    assert "hands.errors" in graph["hands.robot.hand"]  # a relative import two levels up


def test_each_extension_is_used_from_its_own_layer_or_above():
    """hands._core (geometry) serves every layer; retarget._core (the solvers) only retarget/."""
    users = {ext: sorted(m for m, targets in import_graph().items() if ext in targets) for ext in EXTENSIONS}
    assert "hands.collision" in users["hands._core"] and "transfer.objects" in users["hands._core"]
    assert users["retarget._core"] and all(m.startswith("retarget.") for m in users["retarget._core"])
    assert "retarget.mapping.solvers" in users["retarget._core"]
    assert "retarget.validation.force_closure" in users["retarget._core"]


def test_no_import_cycles():
    found = cycles(import_graph())
    assert not found, "import cycles (each a set of modules that import each other): " + "; ".join(
        " <-> ".join(c) for c in found)


def test_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_imports_point_downward():
    rank = {pkg: i for i, pkg in enumerate(LAYERS)}
    bad = []
    for module, targets in import_graph().items():
        for target in targets:
            a, b = module.split(".")[0], target.split(".")[0]
            if rank[b] > rank[a] and (module, target) not in LAYER_EXCEPTIONS:
                bad.append(f"{module} imports {target}")
    assert not bad, "imports against the layer rule (hands/ < transfer/ < retarget/): " + "; ".join(sorted(bad))


LOADERS = ("spec_from_file_location", "run_path", "sys.path", "import_module", "SourceFileLoader")


@pytest.mark.parametrize("path", sorted(p for p in (ROOT / "tests").rglob("*.py") if p.name != Path(__file__).name),
                         ids=lambda p: str(p.relative_to(ROOT / "tests")))
def test_tests_do_not_import_bench(path):
    """The tests use the library (and tests/ support modules), never a bench script: by import or by path."""
    text = path.read_text(encoding="utf-8")
    for node in ast.walk(ast.parse(text, str(path))):
        if isinstance(node, ast.ImportFrom) and not node.level:
            assert (node.module or "").split(".")[0] != "bench", f"{path.name}:{node.lineno} imports from bench/"
        elif isinstance(node, ast.Import):
            assert all(a.name.split(".")[0] != "bench" for a in node.names), f"{path.name}:{node.lineno}"
    for n, line in enumerate(text.splitlines(), 1):
        assert not ("bench" in line and any(k in line for k in LOADERS)), f"{path.name}:{n} loads bench/ by path"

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



FRONT_ENDS = ("retarget.cli", "retarget.commands")  # the command line: it uses the library, never the other way


def test_the_library_does_not_import_the_command_line():
    bad = sorted(f"{m} imports {t}" for m, targets in import_graph().items() for t in targets
                 if not m.startswith(FRONT_ENDS) and t.startswith(FRONT_ENDS))
    assert not bad, "library modules importing the CLI layer: " + "; ".join(bad)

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


# ------------------------------------------------------------------------------ function-local imports
# Third-party packages whose import costs a process tens of milliseconds to seconds (measured with
# `python -X importtime`); a module of ours that does not load one at its own import may defer it to the function
# that needs it, so that `import retarget`, the command line and every dataset worker start without it. Every
# other function-local import belongs at the top (the previous attempt to hoist them all: 0.26 -> 2.6 s per process).
HEAVY_PACKAGES = {
    "numpy": "arrays (`import retarget` and `import retarget.cli` start without it; building the parser does not)",
    "mujoco": "simulation", "trimesh": "mesh files", "casadi": "symbolic kinematics", "scipy": "optimisation",
    "coal": "collision", "pinocchio": "numeric kinematics", "ray": "distributed datasets (optional extra)",
    "matplotlib": "plots", "mpl_toolkits": "plots", "igl": "winding numbers", "coacd": "convex decomposition",
    "pyarrow": "Parquet", "qpsolvers": "QP solvers", "tqdm": "progress bars", "PIL": "images",
    "multiprocessing": "process pools (stdlib, with concurrent.futures ~45 ms)", "concurrent": "process pools",
}
DEFERRED = "# deferred:"  # the comment that names what a function-local import defers, e.g. `# deferred: mujoco`


def _runs_at_import(tree: ast.Module):
    """The import statements a module executes when it is imported: not those in a function (nor under
    ``if TYPE_CHECKING:``); class bodies and module-level ``try``/``if`` blocks run."""
    todo = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            continue
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            todo.extend(node.orelse)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        todo.extend(ast.iter_child_nodes(node))


def _catches_import_error(node: ast.AST) -> bool:
    return isinstance(node, ast.Try) and any(
        h.type is None or "ImportError" in ast.unparse(h.type) for h in node.handlers)


def function_local_imports(tree: ast.Module):
    """(import node, enclosing function, guarded) of every import inside a function; ``guarded``: inside a ``try``
    that catches ImportError within the function (a part that may be missing, and what then)."""
    def visit(node, func, guarded):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)) and func is not None:
                yield child, func, guarded
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield from visit(child, child, False)
            else:
                yield from visit(child, func, guarded or (func is not None and _catches_import_error(child)))
    yield from visit(tree, None, False)


def _third_party(node: ast.Import | ast.ImportFrom) -> set[str]:
    """The heavy third-party modules one statement loads (dotted, as written: ``scipy.spatial.transform``)."""
    if isinstance(node, ast.ImportFrom):
        names = [] if node.level else [node.module or ""]
    else:
        names = [a.name for a in node.names]
    return {n for n in names if n.split(".")[0] in HEAVY_PACKAGES}


def _parents(name: str, mods: dict) -> set[str]:
    """A module and the packages above it: importing ``a.b.c`` runs ``a`` and ``a.b`` first."""
    parts = name.split(".")
    return {".".join(parts[:k]) for k in range(1, len(parts) + 1)} & set(mods)


def heavy_closure() -> tuple[dict[str, set[str]], dict]:
    """Per module of ours, the heavy third-party modules that importing it loads (through the imports it runs at
    import time, its own and those of every module and package of ours they load); and the parsed modules."""
    mods = _modules()
    trees = {name: ast.parse(path.read_text(encoding="utf-8"), str(path)) for name, path in mods.items() if path}
    direct, edges = {}, {}
    for name, tree in trees.items():
        is_pkg = mods[name].name == "__init__.py"
        direct[name], edges[name] = set(), set()
        for node in _runs_at_import(tree):
            direct[name] |= _third_party(node)
            for target in _imported(name, is_pkg, node, mods):
                edges[name] |= _parents(target, mods) - {name}
    for name in EXTENSIONS:
        direct[name], edges[name] = set(), set()
    heavy: dict[str, set[str]] = {}
    for name in mods:  # depth-first over the (acyclic, test_no_import_cycles) graph of import-time imports
        stack, seen = [name], {name}
        found = set()
        while stack:
            m = stack.pop()
            found |= direct[m]
            for t in edges[m] - seen:
                seen.add(t)
                stack.append(t)
        heavy[name] = found
    return heavy, trees


def deferred_by(module: str, node: ast.Import | ast.ImportFrom, heavy: dict, mods: dict, is_pkg: bool) -> set[str]:
    """What a function-local import in ``module`` loads that the module's own import does not: the reason it may
    stay in the function (empty: it should be at the top)."""
    loads = set(_third_party(node))
    for target in _imported(module, is_pkg, node, mods):
        for m in _parents(target, mods):
            loads |= heavy[m]
    return loads - heavy[module]


def test_function_local_imports_only_defer_heavy_modules():
    """An import inside a function is there only to defer a heavy dependency (HEAVY_PACKAGES, directly or through
    a module of ours that imports one at its top) that the module itself does not load, and says which one in a
    ``# deferred: <module>`` comment on the statement; or it is the guarded import of a part that may be missing
    (in a ``try`` that catches ImportError and says what happens then)."""
    heavy, trees = heavy_closure()
    mods = _modules()
    bad = []
    for module, tree in trees.items():
        path = mods[module]
        lines = path.read_text(encoding="utf-8").splitlines()
        for node, func, guarded in function_local_imports(tree):
            if guarded:
                continue
            where = f"{path.relative_to(ROOT)}:{node.lineno} ({func.name})"
            reason = deferred_by(module, node, heavy, mods, path.name == "__init__.py")
            text = " ".join(lines[node.lineno - 1:node.end_lineno])
            if not reason:
                bad.append(f"{where}: {ast.unparse(node)!r} loads nothing heavy the module lacks: import it at the top")
            elif DEFERRED not in text:
                bad.append(f"{where}: add `{DEFERRED} {', '.join(sorted(reason))}` to the import")
            elif not any(r.split(".")[0] in text.split(DEFERRED, 1)[1] for r in reason):
                bad.append(f"{where}: the comment names none of what it defers ({', '.join(sorted(reason))})")
    assert not bad, "function-local imports:\n" + "\n".join(bad)


def test_heavy_closure_sees_chains():
    heavy, _ = heavy_closure()
    assert "mujoco" in heavy["retarget.validation.mujoco_scene"]
    assert heavy["hands.arrays"] == {"numpy"}
    assert not heavy["retarget"] and not heavy["retarget.cli"]  # the front door and the CLI load names lazily


def test_building_the_command_line_parser_loads_no_heavy_package():
    """Every `retarget` process builds the parser of every subcommand: it loads no heavy package beyond NumPy
    (the mapping's, MuJoCo's, trimesh's imports are ~0.9 s of CPU a process; the suite starts dozens), and the
    names the parser offers are the library's."""
    import subprocess
    import sys

    from retarget.commands.refine import GRASP_TYPE_NAMES
    from retarget.refinement.intent import GRASP_TYPES

    assert GRASP_TYPE_NAMES == tuple(GRASP_TYPES)
    code = ("import sys; from retarget.cli import build_parser; build_parser(); "
            "print(' '.join(sorted({m.split('.')[0] for m in sys.modules} & set(sys.argv[1:]))))")
    heavy = sorted(set(HEAVY_PACKAGES) - {"numpy"})
    out = subprocess.run([sys.executable, "-c", code, *heavy], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [], f"building the parser loads {out.stdout.strip()}"

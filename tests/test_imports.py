"""The Python modules import one way: no circle among training/*.py and python/safemerge/**/*.py.

Every import statement counts, a function's lazy one too (a lazy import hides a circle from the
interpreter, not from a reader). `from P import N` is an import of the module P.N when that is a
module (a .py file, a package, or the compiled `_core`), else of P."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_ROOTS = (ROOT / "python", ROOT)  # safemerge lives in python/, training at the top
SOURCES = sorted((ROOT / "python" / "safemerge").rglob("*.py")) + sorted((ROOT / "training").glob("*.py"))


def _module_name(path: Path) -> str:
    base = ROOT / "python" if (ROOT / "python") in path.parents else ROOT
    parts = list(path.relative_to(base).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_module(name: str) -> bool:
    """A module or package of the repository (compiled ones by their stub or library)."""
    for base in PACKAGE_ROOTS:
        path = base.joinpath(*name.split("."))
        if path.with_suffix(".py").is_file() or (path / "__init__.py").is_file() or path.with_suffix(".pyi").is_file():
            return True
    return False


def imports_of(path: Path, name: str) -> set[str]:
    """The repository modules that the module `name` (file `path`) imports."""
    is_package = path.name == "__init__.py"
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                package = name.split(".") if is_package else name.split(".")[:-1]
                base = ".".join(package[: len(package) - node.level + 1] + ([node.module] if node.module else []))
            else:
                base = node.module
            for alias in node.names:
                found.add(f"{base}.{alias.name}" if _is_module(f"{base}.{alias.name}") else base)
    return {m for m in found if m.split(".")[0] in ("safemerge", "training") and _is_module(m)}


def import_graph(sources=SOURCES) -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in sources}
    return {m: imports_of(p, m) & modules.keys() for m, p in modules.items()}


def find_cycle(graph: dict[str, set[str]]):
    """One import circle as a list of modules (its first one repeated at the end), or None."""
    state, stack = {}, []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == "open":
                return stack[stack.index(n):] + [n]
            if n not in state:
                cycle = visit(n)
                if cycle:
                    return cycle
        state[m] = "done"
        stack.pop()
        return None

    for m in sorted(graph):
        if m not in state:
            cycle = visit(m)
            if cycle:
                return cycle
    return None


def test_the_sources_are_found():
    graph = import_graph()
    assert {"safemerge", "safemerge.envs", "safemerge.experiments.report", "training.evaluate", "training.ray_eval", "training.policies", "training.rllib_policy"} <= graph.keys()
    # Lazy and relative imports are seen: evaluate imports ray_eval inside a function.
    assert "training.ray_eval" in graph["training.evaluate"]
    assert "safemerge.experiments.lookahead" in graph["safemerge.experiments.report"]


def test_no_module_imports_itself_through_others():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_the_cycle_finder_finds_a_circle(tmp_path):
    # The check can fail: two modules that import each other, one of them lazily, are a circle.
    evaluate, policies = tmp_path / "evaluate.py", tmp_path / "policies.py"
    evaluate.write_text("from training.policies import make_policy\n")
    policies.write_text("def load():\n    from training.evaluate import run_cell\n")
    graph = {"training.evaluate": imports_of(evaluate, "training.evaluate"), "training.policies": imports_of(policies, "training.policies")}
    assert find_cycle(graph) == ["training.evaluate", "training.policies", "training.evaluate"]

"""`_core.pyi` lists exactly what the compiled module has: every public class, method, attribute
and function, no more and no fewer (a stub that drifts misleads type checkers and IDEs)."""

import ast
import inspect
from pathlib import Path

import safemerge
from safemerge import _core

STUB = Path(safemerge.__file__).with_name("_core.pyi")


def _stub_names():
    tree = ast.parse(STUB.read_text())
    classes, functions = {}, set()
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            names = set()
            for item in node.body:
                if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    names.add(item.name)
                elif isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
                    names.add(item.target.id)
            classes[node.name] = {n for n in names if not n.startswith("_")}
        elif isinstance(node, ast.FunctionDef):
            functions.add(node.name)
    return classes, functions


def test_stub_matches_the_compiled_module():
    classes, functions = _stub_names()
    module_classes = {n for n, o in vars(_core).items() if inspect.isclass(o) and not n.startswith("_")}
    module_functions = {n for n, o in vars(_core).items() if callable(o) and not inspect.isclass(o) and not n.startswith("_")}
    assert set(classes) == module_classes
    assert functions == module_functions
    for name, stub_members in classes.items():
        real = {m for m in dir(getattr(_core, name)) if not m.startswith("_")}
        assert stub_members == real, f"{name}: only in stub {stub_members - real}, only in module {real - stub_members}"

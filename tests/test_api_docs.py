"""`help()` of the compiled module explains itself: every public class, method, property and
function of `safemerge._core` has a docstring, and every signature shows its real defaults."""

import inspect

import pytest

import safemerge as sm
from safemerge import _core

CLASSES = [o for n, o in vars(_core).items() if inspect.isclass(o) and not n.startswith("_")]
FUNCTIONS = [o for n, o in vars(_core).items() if callable(o) and not inspect.isclass(o) and not n.startswith("_")]


def _members(cls):
    """The public methods and properties a class defines, and the copy protocol it adds."""
    for name, obj in vars(cls).items():
        if not name.startswith("_") or name in ("__init__", "__deepcopy__", "__reduce__", "_from_state"):
            yield name, obj


def test_the_module_has_the_classes_and_functions_it_should():
    names = {c.__name__ for c in CLASSES}
    assert {"SafetyFilter", "Simulator", "MergeEnv", "BatchEnv", "FilterResult"} <= names
    assert {f.__name__ for f in FUNCTIONS} >= {"trace", "validity_study", "load_scenario", "configs_from_keywords"}


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_every_class_and_member_has_a_docstring(cls):
    assert (cls.__doc__ or "").strip(), cls.__name__
    missing = [name for name, obj in _members(cls) if name != "__init__" and not (getattr(obj, "__doc__", None) or "").strip()]
    assert not missing, f"{cls.__name__}: no docstring for {missing}"


@pytest.mark.parametrize("fn", FUNCTIONS, ids=lambda f: f.__name__)
def test_every_function_has_a_docstring(fn):
    assert (fn.__doc__ or "").strip(), fn.__name__


def _signatures():
    for cls in CLASSES:
        if cls.__text_signature__ is not None or cls is not _core.FilterResult:
            yield cls.__name__, cls
        for name, obj in _members(cls):
            if callable(obj) and name != "__init__":
                yield f"{cls.__name__}.{name}", obj
    for fn in FUNCTIONS:
        yield fn.__name__, fn


@pytest.mark.parametrize("name, obj", list(_signatures()), ids=lambda x: x if isinstance(x, str) else "")
def test_signatures_show_the_real_defaults(name, obj):
    sig = inspect.signature(obj)  # raises if there is no signature to show
    assert "..." not in str(sig), f"{name}{sig}"


def test_the_defaults_shown_are_the_defaults_used():
    """The text signatures are written by hand: each default shown is what the call uses."""
    sig = inspect.signature(sm.SafetyFilter)
    shown = {k: p.default for k, p in sig.parameters.items()}
    assert shown == sm.SafetyFilter().config
    # seed=None: fresh entropy (tests/test_sim.py checks that two such objects differ).
    assert inspect.signature(sm.Simulator).parameters["seed"].default is None
    assert inspect.signature(sm.MergeEnv).parameters["seed"].default is None
    p = inspect.signature(sm.BatchEnv).parameters
    assert p["seed"].default is None and p["autoreset"].default == "next_step"
    p = inspect.signature(_core.validity_study).parameters
    assert (p["seed"].default, p["chunk"].default, p["alpha_range"].default) == (0, 500, (0.1, 1.0))
    p = inspect.signature(_core.trace).parameters
    assert (p["seed"].default, p["stop_at_collision"].default, p["stop_at_end"].default) == (0, True, False)

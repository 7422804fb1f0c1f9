"""The public API is annotated in full: every parameter and every return of what a notebook calls.

mypy checks the annotations that are there; this test checks that they are there, for the entry points
the README and the package docstrings name (``kamlog.read``, ``kamlog.sampler.sample``, everything public in
``kamlog.analysis`` and its modules, ``GraspEvaluator``).
"""

from __future__ import annotations

import importlib
import inspect

import pytest

ANALYSIS_MODULES = [
    "kamlog.analysis.executors",
    "kamlog.analysis.experiments",
    "kamlog.outputs",
    "kamlog.analysis.paper",
    "kamlog.analysis.ray_backend",
    "kamlog.analysis.replay",
    "kamlog.analysis.run_rows",
    "kamlog.analysis.stats",
    "kamlog.analysis.tasks",
]


def _public_callables():
    """(qualified name, function) of every public function and public method in scope."""
    import kamlog
    import kamlog.analysis
    import kamlog.sampler
    from kamlog.sim.grasp import GraspEvaluator

    found = {"kamlog.read": kamlog.read, "kamlog.sampler.sample": kamlog.sampler.sample}
    for name in kamlog.analysis.__all__:
        found[f"kamlog.analysis.{name}"] = getattr(kamlog.analysis, name)
    classes = {"kamlog.sim.grasp.GraspEvaluator": GraspEvaluator}
    for module_name in ANALYSIS_MODULES:
        module = importlib.import_module(module_name)
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != module_name:
                continue
            if inspect.isfunction(obj):
                found[f"{module_name}.{name}"] = obj
            elif inspect.isclass(obj):
                classes[f"{module_name}.{name}"] = obj
    for class_name, cls in classes.items():
        for name, member in vars(cls).items():
            if isinstance(member, property):
                member = member.fget
            if inspect.isfunction(member) and (name == "__init__" or not name.startswith("_")):
                found[f"{class_name}.{name}"] = member
    return sorted(found.items())


def _missing(function) -> list[str]:
    signature = inspect.signature(function)
    missing = [
        name
        for name, parameter in signature.parameters.items()
        if name not in ("self", "cls") and parameter.annotation is inspect.Parameter.empty
    ]
    if signature.return_annotation is inspect.Signature.empty:
        missing.append("return")
    return missing


def test_the_public_api_is_found():
    names = {name for name, _ in _public_callables()}
    # A check over an empty set passes whatever the code says: make sure it sees the entry points.
    for expected in (
        "kamlog.read",
        "kamlog.sampler.sample",
        "kamlog.analysis.stats_table",
        "kamlog.sim.grasp.GraspEvaluator.evaluate",
        "kamlog.sim.grasp.GraspEvaluator.__init__",
        "kamlog.analysis.replay.replay",
        "kamlog.analysis.executors.execute",
    ):
        assert expected in names


@pytest.mark.parametrize(("name", "function"), _public_callables(), ids=lambda v: v if isinstance(v, str) else "")
def test_public_function_is_annotated(name, function):
    assert _missing(function) == [], f"{name}: not annotated: {', '.join(_missing(function))}"


def test_the_check_fails_on_a_bare_function():
    def bare(x, y: int = 0):
        return x

    assert _missing(bare) == ["x", "return"]

"""The docstring examples of every module of the four packages run and give what they show.

Reference: each example's printed output, written by hand in the docstring (numpydoc
``Examples``). The modules are found by walking the packages, so a new module's examples run
without being listed here.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

PACKAGES = ("acc_controller", "analysis", "sumo_scenarios", "runner")


def _modules() -> list[str]:
    names = []
    for package in PACKAGES:
        names.append(package)
        path = importlib.import_module(package).__path__
        names += [m.name for m in pkgutil.walk_packages(path, prefix=f"{package}.")]
    return sorted(names)


MODULES = _modules()


def _examples(module: str) -> list[doctest.DocTest]:
    finder = doctest.DocTestFinder(exclude_empty=True)
    return [t for t in finder.find(importlib.import_module(module)) if t.examples]


@pytest.mark.parametrize("module", MODULES)
def test_docstring_examples_run(module):
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    for test in _examples(module):
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples of {module} failed"


def test_the_walk_finds_the_modules_with_examples():
    """The walk is not empty by accident: modules known to hold examples are among those run."""
    with_examples = {m for m in MODULES if _examples(m)}
    assert {
        "acc_controller.delay_line",
        "acc_controller.anticipation",
        "analysis.measures.batch_report",
        "analysis.spectrum.lambertw",
        "runner.sumo.manoeuvres",
    } <= with_examples

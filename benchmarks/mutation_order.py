"""A pytest plugin for the mutation runs (benchmarks/mutation.py loads it with ``-p``): the gap
tests (``*_gaps*.py``, hand values, no flights) run before the others.

mutmut hands each mutant's tests to pytest as an unordered set and stops at the first failure
(``-x``), so a mutant that a 0.1 s gap test kills often paid a flying test's 10-20 s fixture
first. The order changes which test kills a mutant, never whether one does.
"""

from __future__ import annotations


def pytest_collection_modifyitems(session, config, items) -> None:  # noqa: ARG001
    items.sort(key=lambda item: "_gaps" not in item.nodeid.split("::")[0])  # stable: the rest keep their order

"""Older checkpoint layouts read as today's, so that runs written before a format change resume."""

from __future__ import annotations

import typing
from typing import Any

from stabletracker import records
from stabletracker.dynamics import QuadState


def listed_task_state(ts: dict[str, Any], counters: dict[str, Any]) -> dict[str, Any]:
    """A checkpoint written before the state was saved as a tree (its records as tensor lists,
    in field order) as the tree :func:`stabletracker.records.from_tree` reads, so older runs resume."""
    from stabletracker.task.perception import PerceptionState
    from stabletracker.task.randomisation import AgentWorld

    # A field with a default (PerceptionState.draw) came after this layout and is absent from it.
    def tree(cls: type, flat: list[Any]) -> dict[str, Any]:
        out, rest = {}, list(flat)
        hints = typing.get_type_hints(cls)
        for name in _listed_fields(cls):
            sub = records.record_type(hints[name])
            if sub is None:
                out[name] = rest.pop(0)
            else:
                n = _leaf_count(sub)
                out[name], rest = tree(sub, rest[:n]), rest[n:]
        return out

    def _listed_fields(cls: type) -> list[str]:
        return [name for name in cls._fields if name not in cls._field_defaults]

    def _leaf_count(cls: type) -> int:
        hints = typing.get_type_hints(cls)
        return sum(_leaf_count(sub) if (sub := records.record_type(hints[name])) else 1 for name in _listed_fields(cls))

    old = dict(ts)
    old["quad"] = tree(QuadState, ts["quad"])
    # The oldest checkpoints kept the re-draw counter on the task.
    old["redraw_step"] = int(ts.get("redraw_step", counters.get("steps_since_redraw", 0)))
    for name, cls in (("perception", PerceptionState), ("world", AgentWorld)):
        old[name] = None if ts.get(name) is None else tree(cls, ts[name])
    return old

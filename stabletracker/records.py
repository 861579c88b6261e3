"""State records: NamedTuples of tensors (possibly nested, fields possibly None), handled generically.

Every state record of the project (``QuadState``, ``TaskState``, the perception and world states)
is a NamedTuple, so that a step is a pure function from one record to the next. The operations
that touch every field (cut from the graph, select rows, save and load) are written once here
instead of once per record: a new field needs no edit anywhere but its declaration.

A leaf is a tensor, or a plain value (int, float, str, tuple of those) kept as it is; ``None``
stands for an absent sub-record and stays None.
"""

from __future__ import annotations

import typing
from collections.abc import Callable
from types import UnionType
from typing import Any

import torch
from torch import Tensor


def is_record(value: Any) -> bool:
    """Whether ``value`` is a NamedTuple instance (a record, not a plain tuple)."""
    return isinstance(value, tuple) and hasattr(type(value), "_fields")


def map_tensors(fn: Callable[..., Tensor], first: Any, *others: Any) -> Any:
    """``first`` rebuilt with ``fn(t, *t_others)`` at every tensor leaf (records of one shape);
    plain values and None are kept from ``first``."""
    if is_record(first):
        fields = zip(first, *others, strict=True)
        return type(first)(*(map_tensors(fn, *values) for values in fields))
    if isinstance(first, Tensor):
        return fn(first, *others)
    return first


def tensors(record: Any) -> list[Tensor]:
    """The record's tensor leaves in field order (depth first)."""
    if is_record(record):
        return [t for value in record for t in tensors(value)]
    return [record] if isinstance(record, Tensor) else []


def detach(record: Any) -> Any:
    """The record cut from the autograd graph (every tensor detached)."""
    return map_tensors(Tensor.detach, record)


def to(record: Any, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> Any:
    """The record on ``device``, its floating-point tensors in ``dtype`` (integer ones keep theirs)."""
    return map_tensors(lambda t: t.to(device=device, dtype=dtype if t.is_floating_point() else None), record)


def select_rows(mask: Tensor, a: Any, b: Any) -> Any:
    """``a``'s rows where ``mask`` (N,) bool, else ``b``'s, at every tensor leaf (masked selects,
    differentiable; the mask broadcasts over each leaf's trailing dimensions)."""

    def pick(x: Tensor, y: Tensor) -> Tensor:
        return torch.where(mask.reshape(-1, *([1] * (x.dim() - 1))), x, y)

    return map_tensors(pick, a, b)


def to_tree(record: Any) -> Any:
    """Nested plain dicts of the record's fields (what ``torch.load(weights_only=True)`` reads)."""
    if is_record(record):
        return {name: to_tree(value) for name, value in zip(record._fields, record, strict=True)}
    return record


def from_tree(cls: type, tree: Any) -> Any:
    """The ``cls`` record of a :func:`to_tree` dict; nested records are rebuilt from the field
    annotations. A missing field takes its default (records grow); an unknown one is an error."""
    if tree is None:
        return None
    hints = typing.get_type_hints(cls)
    unknown = set(tree) - set(cls._fields)
    if unknown:
        raise ValueError(f"{cls.__name__} has no field(s) {', '.join(sorted(unknown))}")
    values = {}
    for name in cls._fields:
        if name not in tree:
            if name not in cls._field_defaults:
                raise ValueError(f"{cls.__name__} lacks field '{name}'")
            continue
        sub = record_type(hints[name])
        values[name] = from_tree(sub, tree[name]) if sub is not None and tree[name] is not None else tree[name]
    return cls(**values)


def record_type(hint: Any) -> type | None:
    """The NamedTuple class a field annotation names (``X`` or ``X | None``), else None."""
    union = isinstance(hint, UnionType) or typing.get_origin(hint) is typing.Union
    options = typing.get_args(hint) if union else (hint,)
    for option in options:
        if isinstance(option, type) and issubclass(option, tuple) and hasattr(option, "_fields"):
            return option
    return None

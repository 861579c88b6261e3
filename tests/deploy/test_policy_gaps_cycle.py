"""Gap tests for deploy/policy.py found by mutation testing (2026-12-25): the trace check pairs
the eager module's outputs with the trace's one for one, and a module whose number of outputs
is not the one it was traced with is refused loudly (``zip(strict=True)``) rather than its trace
kept on the strength of the outputs the two happen to share."""

import re

import pytest
import torch

from stabletracker.deploy.policy import _trace


class _Growing(torch.nn.Module):
    """Returns one output more on each call: traced on its first call it has one output, on the
    trace check's (second) call the eager module has two, the first of them equal to the trace's."""

    def __init__(self) -> None:
        super().__init__()
        self.calls = 0

    def forward(self, x: torch.Tensor):
        self.calls += 1
        return tuple(x + k for k in range(self.calls))


class _Shrinking(torch.nn.Module):
    """Two outputs when traced, one (the same first one) on every later call."""

    def __init__(self) -> None:
        super().__init__()
        self.calls = 0

    def forward(self, x: torch.Tensor):
        self.calls += 1
        return (x, x + 1.0) if self.calls == 1 else (x,)


@pytest.mark.parametrize(
    ("module_class", "message"),
    [(_Growing, "zip() argument 2 is shorter than argument 1"), (_Shrinking, "zip() argument 2 is longer")],
    ids=["more-outputs", "fewer-outputs"],
)
def test_a_trace_with_another_number_of_outputs_than_the_module_is_refused(module_class: type, message: str) -> None:
    """The outputs both have agree exactly (x + 0 in each), so only the count tells them apart:
    the check refuses the pair instead of comparing the shared ones and keeping the trace."""
    module = module_class()
    example = (torch.zeros(1, 3),)
    with pytest.raises(ValueError, match=re.escape(message)):
        _trace(module, example)
    assert module.calls == 2  # traced once, then the check's eager call: no other call was made

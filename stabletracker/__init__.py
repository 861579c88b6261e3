"""StableTracker: quadrotor target tracking with CTBR policies trained through a differentiable simulator.

Layers (each imports only from the ones before it):
``errors``/``config`` -> ``dynamics`` -> ``targets`` -> ``task`` -> ``algorithms``/``baselines``
-> ``evaluation`` -> ``report`` -> ``cli``.
"""

__version__ = "0.1.0"

"""StableTracker: quadrotor target tracking with CTBR policies trained through a differentiable simulator.

Layers (each imports only from the ones before it):
``errors``/``config`` -> ``dynamics`` -> ``targets`` -> ``task`` -> ``algorithms``/``baselines``
-> ``evaluation`` -> ``report`` -> ``cli``.
"""

__version__ = "0.1.0"

# The Gymnasium id (stabletracker/envs.py). Registered by name only, so that importing the package
# imports neither Gymnasium's environments nor torch; without Gymnasium installed, nothing happens.
ENV_ID = "stabletracker/Tracking-v0"


def _register_gymnasium_env() -> None:
    try:
        import gymnasium
    except ImportError:  # the core package does not need it
        return
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(ENV_ID, entry_point="stabletracker.envs:TrackingEnv",
                           vector_entry_point="stabletracker.envs:make_vector_env")


_register_gymnasium_env()

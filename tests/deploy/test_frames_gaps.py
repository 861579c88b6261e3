"""The frame maps' gaps left by tests/deploy/test_frames.py (mutation group `deploy`, deploy/frames.py).

Each map returns float64 whatever the dtype of a valid input: an integer vector (whole metres)
or a float32 one (a policy-side array) comes back as float64 with the same, exact, values.
"""

from __future__ import annotations

import math

import numpy as np

from stabletracker.deploy.frames import frd_flu, ned_enu, quat_ned_enu

S = 1 / math.sqrt(2)


def test_world_map_returns_float64_for_integer_and_float32_vectors() -> None:
    for v in (np.array([1, 2, 3]), np.array([1.5, -2.25, 3.0], dtype=np.float32)):
        out = ned_enu(v)
        assert out.dtype == np.float64, v.dtype
        np.testing.assert_array_equal(out, [float(v[1]), float(v[0]), -float(v[2])])


def test_body_map_returns_float64_for_integer_and_float32_vectors() -> None:
    for v in (np.array([1, 2, 3]), np.array([0.5, -0.25, 3.0], dtype=np.float32)):
        out = frd_flu(v)
        assert out.dtype == np.float64, v.dtype
        np.testing.assert_array_equal(out, [float(v[0]), -float(v[1]), -float(v[2])])


def test_attitude_map_returns_float64_for_a_float32_quaternion() -> None:
    # nose east in ENU/FLU (the identity) is NED yaw +90 deg: (S, 0, 0, S)
    out = quat_ned_enu(np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32))
    assert out.dtype == np.float64
    np.testing.assert_allclose(out, [S, 0.0, 0.0, S], rtol=1e-7)
    out = quat_ned_enu(np.array([1, 0, 0, 0]))  # integers too
    assert out.dtype == np.float64
    np.testing.assert_allclose(out, [S, 0.0, 0.0, S], rtol=1e-15)

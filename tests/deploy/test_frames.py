"""NED/FRD <-> ENU/FLU against hand-computed cases (stabletracker/deploy/frames.py)."""

import math

import numpy as np
import pytest

from stabletracker.deploy.frames import frd_flu, geodetic_to_ned, ned_enu, quat_ned_enu, rotate_wxyz

S = 1 / math.sqrt(2)


def test_world_vectors_swap_x_y_and_flip_z() -> None:
    # 1 m north, 2 m east, 3 m down = 2 m east, 1 m north, 3 m below (ENU z = -3)
    np.testing.assert_array_equal(ned_enu(np.array([1.0, 2.0, 3.0])), [2.0, 1.0, -3.0])
    np.testing.assert_array_equal(ned_enu(ned_enu(np.array([1.0, 2.0, 3.0]))), [1.0, 2.0, 3.0])


def test_body_rates_yaw_right_in_frd_is_negative_yaw_in_flu() -> None:
    # Yaw right (clockwise seen from above) is +r about FRD's down axis and -r about FLU's up axis;
    # right wing down is +p in both; nose up is +q about FRD's right axis, -q about FLU's left axis.
    np.testing.assert_array_equal(frd_flu(np.array([0.0, 0.0, 0.5])), [0.0, 0.0, -0.5])
    np.testing.assert_array_equal(frd_flu(np.array([0.3, 0.0, 0.0])), [0.3, 0.0, 0.0])
    np.testing.assert_array_equal(frd_flu(np.array([0.0, 0.2, 0.0])), [0.0, -0.2, 0.0])


@pytest.mark.parametrize(
    ("q_enu", "q_ned"),
    [
        ((1.0, 0.0, 0.0, 0.0), (S, 0.0, 0.0, S)),  # nose east: NED yaw +90 deg
        ((S, 0.0, 0.0, S), (1.0, 0.0, 0.0, 0.0)),  # nose north (ENU yaw +90): NED identity
        ((0.0, 0.0, 0.0, 1.0), (S, 0.0, 0.0, -S)),  # nose west (ENU yaw 180): NED yaw -90 deg
    ],
)
def test_headings_by_hand(q_enu, q_ned) -> None:
    np.testing.assert_allclose(quat_ned_enu(np.array(q_enu)), q_ned, atol=1e-12)
    np.testing.assert_allclose(quat_ned_enu(np.array(q_ned)), q_enu, atol=1e-12)  # its own inverse


def test_nose_up_pitch_by_hand() -> None:
    # Nose north, pitched 30 deg nose up. NED/FRD: +30 deg about body y (right): (cos 15, 0, sin 15, 0).
    # ENU/FLU: yaw +90 then -30 deg about body y (left): (cos45, 0, 0, sin45) x (cos15, 0, -sin15, 0).
    c, s = math.cos(math.radians(15)), math.sin(math.radians(15))
    q_ned = np.array([c, 0.0, s, 0.0])
    q_enu = quat_ned_enu(q_ned)
    nose_enu = rotate_wxyz(q_enu, np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(nose_enu, [0.0, math.cos(math.radians(30)), 0.5], atol=1e-12)  # north and up
    np.testing.assert_allclose(q_enu, [S * c, S * s, -S * s, S * c], atol=1e-12)


def test_any_attitude_rotates_the_same_physical_vector() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        v_flu = rng.normal(size=3)
        lhs = rotate_wxyz(quat_ned_enu(q), frd_flu(v_flu))  # the body vector in NED
        np.testing.assert_allclose(lhs, ned_enu(rotate_wxyz(q, v_flu)), atol=1e-12)
        np.testing.assert_allclose(quat_ned_enu(quat_ned_enu(q)), q, atol=1e-15)  # same sign back


def test_geodetic_to_local_ned() -> None:
    origin = (47.0, 8.0, 400.0)
    # 1e-5 deg of latitude = 6378137 * 1e-5 * pi / 180 = 1.1132 m north; 10 m higher = -10 m down
    np.testing.assert_allclose(geodetic_to_ned(47.00001, 8.0, 410.0, origin), [1.11319, 0.0, -10.0], atol=1e-4)
    east = geodetic_to_ned(47.0, 8.00001, 400.0, origin)[1]
    assert east == pytest.approx(1.11319 * math.cos(math.radians(47.0)), abs=1e-4)

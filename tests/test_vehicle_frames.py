"""ENU/FLU <-> NED/FRD conversions on hand-made cases and random round trips."""
import math

import numpy as np
import pytest

from vehicle import frames

S = math.sqrt(0.5)


def ned_euler_of_enu(roll, pitch, yaw):
    q_ned = frames.quat_enu_flu_to_ned_frd(frames.euler_to_quat(roll, pitch, yaw))
    return np.array(frames.quat_to_euler(q_ned))


def test_enu_yaw_zero_is_ned_yaw_ninety():
    """Facing east (ENU yaw 0) is NED yaw +90 deg; facing north (ENU yaw 90) is NED yaw 0."""
    assert ned_euler_of_enu(0.0, 0.0, 0.0) == pytest.approx((0.0, 0.0, math.pi / 2))
    assert ned_euler_of_enu(0.0, 0.0, math.pi / 2) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert frames.euler_enu_to_ned(0.0, 0.0, 0.0) == pytest.approx((0.0, 0.0, math.pi / 2))


def test_positive_enu_pitch_is_nose_down_and_negative_ned_pitch():
    q = frames.euler_to_quat(0.0, 0.2, 0.0)
    nose_world_enu = frames.quat_rotate(q, (1.0, 0.0, 0.0))
    assert nose_world_enu[2] < 0.0  # nose down
    assert ned_euler_of_enu(0.0, 0.2, 0.0)[1] == pytest.approx(-0.2)
    # and in NED the nose points down, i.e. +d
    q_ned = frames.quat_enu_flu_to_ned_frd(q)
    assert frames.quat_rotate(q_ned, (1.0, 0.0, 0.0))[2] > 0.0


def test_positive_roll_is_right_side_down_in_both():
    q = frames.euler_to_quat(0.2, 0.0, 0.0)
    right_enu = frames.quat_rotate(q, (0.0, -1.0, 0.0))  # FLU: right is -y
    assert right_enu[2] < 0.0
    q_ned = frames.quat_enu_flu_to_ned_frd(q)
    right_ned = frames.quat_rotate(q_ned, (0.0, 1.0, 0.0))  # FRD: right is +y
    assert right_ned[2] > 0.0  # down is +d
    assert ned_euler_of_enu(0.2, 0.0, 0.0)[0] == pytest.approx(0.2)


def test_vectors():
    assert frames.enu_to_ned((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    assert frames.ned_to_enu((2.0, 1.0, -3.0)) == (1.0, 2.0, 3.0)
    assert frames.flu_to_frd((1.0, 2.0, 3.0)) == (1.0, -2.0, -3.0)


def test_quaternion_conversion_is_the_product_of_MODEL_md():
    """q_NED<-FRD = q_NED<-ENU * q * q_FLU<-FRD, q_NED<-ENU = (0, s, s, 0), q_FLU<-FRD = (0, 1, 0, 0)."""
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = frames.quat_normalise(tuple(rng.normal(size=4)))
        product = frames.quat_mul(frames.quat_mul((0.0, S, S, 0.0), q), (0.0, 1.0, 0.0, 0.0))
        closed = frames.quat_enu_flu_to_ned_frd(q)
        sign = np.sign(np.dot(product, closed))
        assert np.allclose(np.multiply(product, sign), closed, atol=1e-15)


def test_random_round_trips_and_consistency():
    rng = np.random.default_rng(2)
    for _ in range(200):
        v = tuple(rng.normal(size=3))
        assert frames.ned_to_enu(frames.enu_to_ned(v)) == v
        assert frames.frd_to_flu(frames.flu_to_frd(v)) == v
        q = frames.quat_normalise(tuple(rng.normal(size=4)))
        back = frames.quat_ned_frd_to_enu_flu(frames.quat_enu_flu_to_ned_frd(q))
        assert np.allclose(back, q, atol=1e-15)
        # a body vector seen in both world frames is the same physical vector
        b_flu = tuple(rng.normal(size=3))
        w_enu = frames.quat_rotate(q, b_flu)
        w_ned = frames.quat_rotate(frames.quat_enu_flu_to_ned_frd(q), frames.flu_to_frd(b_flu))
        assert np.allclose(frames.enu_to_ned(w_enu), w_ned, atol=1e-12)
        # Euler angles: the quaternion route and the closed form agree
        e = (rng.uniform(-3, 3), rng.uniform(-1.5, 1.5), rng.uniform(-3, 3))
        q_e = frames.euler_to_quat(*e)
        assert np.allclose(frames.quat_to_euler(q_e), e, atol=1e-9)
        ned = frames.euler_enu_to_ned(*e)
        assert np.allclose(frames.wrap_pi(np.subtract(ned_euler_of_enu(*e), ned)), 0.0, atol=1e-9)
        assert np.allclose(frames.wrap_pi(np.subtract(frames.euler_ned_to_enu(*ned), e)), 0.0, atol=1e-12)

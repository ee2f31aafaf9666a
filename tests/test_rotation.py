"""Rotation conventions of docs/conventions.md, "Frames", checked against their definitions."""

import numpy as np
import pytest

from sim_core import rotation as rot


def rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


@pytest.fixture
def euler():
    rng = np.random.default_rng(7)
    e = rng.uniform(-np.pi, np.pi, (200, 3))
    e[:, 1] = rng.uniform(-1.5, 1.5, 200)  # away from gimbal lock
    return e


def test_matrix_is_rz_rx_ry(euler):
    r = rot.euler_to_matrix(euler)
    for e, m in zip(euler[:20], r[:20], strict=True):
        np.testing.assert_allclose(m, rz(e[0]) @ rx(e[1]) @ ry(e[2]), atol=1e-15)


def test_right_handed_positive_angles():
    # heading +90 deg turns body forward (Y) to nav -X (west): counter-clockwise from above
    r = rot.euler_to_matrix(np.array([np.pi / 2, 0, 0]))
    np.testing.assert_allclose(r @ [0, 1, 0], [-1, 0, 0], atol=1e-15)
    # pitch +90 deg about X lifts the nose: forward (Y) goes to up (Z)
    r = rot.euler_to_matrix(np.array([0, np.pi / 2, 0]))
    np.testing.assert_allclose(r @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    # roll +90 deg about Y: right wing (X) goes down (-Z)
    r = rot.euler_to_matrix(np.array([0, 0, np.pi / 2]))
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 0, -1], atol=1e-15)


def test_round_trips(euler):
    r = rot.euler_to_matrix(euler)
    np.testing.assert_allclose(rot.matrix_to_euler(r), euler, atol=1e-12)
    q = rot.euler_to_quat(euler)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(rot.quat_to_matrix(q), r, atol=1e-14)
    np.testing.assert_allclose(rot.matrix_to_quat(r), rot.quat_normalize(q), atol=1e-13)  # same sign
    np.testing.assert_allclose(rot.quat_to_euler(q), euler, atol=1e-12)


def test_quaternion_product_composes_rotations(euler):
    q1, q2 = rot.euler_to_quat(euler[:100]), rot.euler_to_quat(euler[100:])
    lhs = rot.quat_to_matrix(rot.quat_multiply(q1, q2))
    rhs = rot.quat_to_matrix(q1) @ rot.quat_to_matrix(q2)
    np.testing.assert_allclose(lhs, rhs, atol=1e-14)


def test_rotvec_round_trip_and_small_angles():
    rng = np.random.default_rng(1)
    v = rng.normal(scale=0.5, size=(100, 3))  # angles below pi (no wrap)
    v[:10] *= 1e-9  # the Taylor branch
    np.testing.assert_allclose(rot.quat_to_rotvec(rot.rotvec_to_quat(v)), v, rtol=1e-9, atol=1e-15)


def test_cumulative_product_equals_sequential():
    rng = np.random.default_rng(2)
    dq = rot.rotvec_to_quat(rng.normal(scale=0.3, size=(37, 3)))
    acc = np.array([1.0, 0, 0, 0])
    seq = []
    for d in dq:
        acc = rot.quat_multiply(acc, d)
        seq.append(acc)
    np.testing.assert_allclose(rot.cumulative_quat_product(dq), np.array(seq), atol=1e-14)


def test_skew_is_cross_product():
    a, b = np.array([1.0, 2, 3]), np.array([-2.0, 0.5, 4])
    np.testing.assert_allclose(rot.skew(a) @ b, np.cross(a, b))

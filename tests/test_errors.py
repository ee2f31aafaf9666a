"""The error model: Kholopov's equations term by term."""

import math

import numpy as np
import pytest

from sim_core.errors import AccelErrors, GyroErrors, apply_accel_errors, apply_gyro_errors

F = np.array([[1.0, -2.0, 9.8], [0.5, 0.3, -9.0]])
W = np.array([[0.1, -0.2, 0.3], [1.0, 0.0, -1.0]])
Z2 = np.zeros(2)


def test_zero_errors_are_identity():
    np.testing.assert_array_equal(apply_accel_errors(AccelErrors(), F, Z2, np.zeros(3)), F)
    np.testing.assert_array_equal(apply_gyro_errors(GyroErrors(), W, F, Z2, np.zeros(3)), W)


def test_accel_misalignment_matrix_is_papers_T():
    a_yz, a_zy, a_zx = 0.01, -0.02, 0.015
    err = AccelErrors(misalignment_rad=(a_yz, a_zy, a_zx), scale_error=(0.01, -0.02, 0.03),
                      bias_m_s2=(0.1, 0.2, 0.3))
    t = np.array([[1, -a_yz, a_zy], [0, 1, -a_zx], [0, 0, 1]])
    k = np.diag([1.01, 0.98, 1.03])
    # Kholopov: a = k T^-1 f + b
    expected = (k @ np.linalg.inv(t) @ F.T).T + [0.1, 0.2, 0.3]
    np.testing.assert_allclose(apply_accel_errors(err, F, Z2, np.zeros(3)), expected, atol=1e-14)


def test_gyro_nonorthogonality_matrix_is_papers_N():
    g = (0.01, 0.02, -0.01, 0.03, -0.02, 0.005)  # g_xz, g_xy, g_yz, g_yx, g_zy, g_zx
    err = GyroErrors(nonorthogonality_rad=g)
    n = err.n_matrix()
    c, s = math.cos, math.sin
    assert n[0, 0] == pytest.approx(c(g[0]) * c(g[1]))
    assert n[0, 2] == pytest.approx(s(g[1]))
    assert n[1, 0] == pytest.approx(s(g[2]))
    assert n[1, 2] == pytest.approx(s(g[3]) * c(g[2]))
    assert n[2, 0] == pytest.approx(s(g[4]) * c(g[5]))
    assert n[2, 1] == pytest.approx(s(g[5]))
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-15)  # unit rows
    np.testing.assert_allclose(apply_gyro_errors(err, W, F, Z2, np.zeros(3)), W @ n.T)


def test_bias_and_scale_linear_in_temperature():
    err = GyroErrors(bias_rad_s=(0.01, 0, 0), bias_tempco_rad_s_per_degc=(0.001, 0, 0),
                     scale_tempco_per_degc=(0, 0.01, 0))
    dtemp = np.array([0.0, 10.0])
    w = apply_gyro_errors(err, np.array([[0, 1.0, 0]] * 2), F, dtemp, np.zeros(3))
    # B(T) = B(T0) + K_T (T - T0); K(T) = 1 + 0.01 (T - T0)
    np.testing.assert_allclose(w[:, 0], [0.01, 0.02])
    np.testing.assert_allclose(w[:, 1], [1.0, 1.1])


def test_g_sensitivity_and_turn_on_bias_and_nonlinearity():
    g = ((0.001, 0, 0), (0, 0, 0.002), (0, 0, 0))
    err = GyroErrors(g_sensitivity_rad_s_per_m_s2=g, nonlinearity_per_rad_s=(0.1, 0, 0))
    w = apply_gyro_errors(err, W, F, Z2, np.array([0, 0, 0.5]))
    np.testing.assert_allclose(w[:, 0], W[:, 0] + 0.1 * W[:, 0] ** 2 + 0.001 * F[:, 0])
    np.testing.assert_allclose(w[:, 1], W[:, 1] + 0.002 * F[:, 2])
    np.testing.assert_allclose(w[:, 2], W[:, 2] + 0.5)


def test_validation_names_the_field():
    with pytest.raises(ValueError, match=r"bias_m_s2\[1\] must be finite"):
        AccelErrors(bias_m_s2=(0, float("nan"), 0))
    with pytest.raises(ValueError, match="nonorthogonality_rad must have 6"):
        GyroErrors(nonorthogonality_rad=(0.0, 0.0, 0.0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="g_sensitivity"):
        GyroErrors(g_sensitivity_rad_s_per_m_s2=((0, 0, 0),))  # type: ignore[arg-type]


def test_turn_on_bias_sigma_must_be_non_negative():
    with pytest.raises(ValueError, match="turn_on_bias_sigma_rad_s is a standard deviation"):
        GyroErrors(turn_on_bias_sigma_rad_s=(-1e-3, 0, 0))
    with pytest.raises(ValueError, match="turn_on_bias_sigma_m_s2"):
        AccelErrors(turn_on_bias_sigma_m_s2=(0, -1.0, 0))

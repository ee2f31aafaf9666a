"""Ideal signals: the paper's equations, the physical sign and the identities of docs/conventions.md."""

import math

import numpy as np
import pytest

from sim_core import rotation as rot
from sim_core.environment import (
    EARTH_RATE_RAD_S,
    STANDARD_GRAVITY_M_S2,
    Environment,
    wgs84_normal_gravity_m_s2,
)
from sim_core.ideal import Mounting, gravity_projection_b, ideal_signals
from sim_core.motion import (
    EulerProfileLaw,
    Motion,
    constant_rates_law,
    euler_accels_to_body_accels,
    euler_rates_to_body_rates,
    integrate_body_rates,
)
from sim_core.profiles import Profile, Sinusoid

G = STANDARD_GRAVITY_M_S2


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def _drz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, -c, 0], [c, -s, 0], [0, 0, 0.0]])


def _drx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[0.0, 0, 0], [0, -s, -c], [0, c, -s]])


def _dry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, 0, c], [0, 0.0, 0], [-c, 0, -s]])


def _rest_kinematics(euler):
    q = rot.euler_to_quat(euler)
    n = len(euler)
    from sim_core.motion import Kinematics

    z = np.zeros((n, 3))
    return Kinematics(t_s=np.zeros(n), q_nb=q, omega_b_rad_s=z, alpha_b_rad_s2=z, a_n_m_s2=z)


@pytest.fixture
def attitudes():
    rng = np.random.default_rng(11)
    e = rng.uniform(-np.pi, np.pi, (500, 3))
    e[:, 1] = rng.uniform(-np.pi / 2, np.pi / 2, 500)
    return e


def test_paper_gravity_projection_is_rt_g(attitudes):
    # Kholopov eq. (1) equals r_nb.T @ g_n with g_n = [0, 0, -g] (docs/conventions.md, "Ideal signals").
    r = rot.euler_to_matrix(attitudes)
    rt_g = np.einsum("nji,j->ni", r, np.array([0, 0, -G]))
    np.testing.assert_allclose(gravity_projection_b(attitudes, G), rt_g, atol=1e-12)


def test_specific_force_is_minus_projection_and_unit_g_at_rest(attitudes):
    _, f = ideal_signals(_rest_kinematics(attitudes), Environment(), Mounting())
    # the accelerometer reads the opposite of the paper's projection: physical sign
    np.testing.assert_allclose(f, -gravity_projection_b(attitudes, G), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), G, rtol=1e-14)


def test_level_chip_reads_plus_one_g_on_z():
    _, f = ideal_signals(_rest_kinematics(np.zeros((1, 3))), Environment(), Mounting())
    np.testing.assert_allclose(f[0], [0, 0, G], atol=1e-15)


def test_kinematic_equations_equal_rt_drdt(attitudes):
    rng = np.random.default_rng(5)
    rates = rng.normal(size=attitudes.shape)
    w = euler_rates_to_body_rates(attitudes, rates)
    for e, d, wi in zip(attitudes, rates, w, strict=True):
        f, t, p = e
        r = _rz(f) @ _rx(t) @ _ry(p)
        dr = (_drz(f) @ _rx(t) @ _ry(p) * d[0] + _rz(f) @ _drx(t) @ _ry(p) * d[1]
              + _rz(f) @ _rx(t) @ _dry(p) * d[2])
        s = r.T @ dr
        np.testing.assert_allclose(s, -s.T, atol=1e-12)  # skew-symmetric
        np.testing.assert_allclose([s[2, 1], s[0, 2], s[1, 0]], wi, atol=1e-9)


def test_body_angular_acceleration_is_derivative_of_rate():
    law = EulerProfileLaw(
        heading=Profile(segments=(Sinusoid(amplitude=1.0, frequency_hz=0.3, duration_s=100),)),
        pitch=Profile(segments=(Sinusoid(amplitude=0.5, frequency_hz=0.7, duration_s=100, phase_rad=1),)),
        roll=Profile(segments=(Sinusoid(amplitude=0.8, frequency_hz=0.2, duration_s=100),)),
    )
    t = np.linspace(1, 9, 50)
    h = 1e-5
    e, d1, d2 = law.euler(t)
    ep, d1p, _ = law.euler(t + h)
    em, d1m, _ = law.euler(t - h)
    numeric = (euler_rates_to_body_rates(ep, d1p) - euler_rates_to_body_rates(em, d1m)) / (2 * h)
    # central difference error ~ h^2 * w''' ~ 1e-10 * O(10)
    np.testing.assert_allclose(euler_accels_to_body_accels(e, d1, d2), numeric, atol=1e-7)


def test_integrating_ideal_gyro_reproduces_attitude():
    law = EulerProfileLaw(
        heading=Profile(segments=(Sinusoid(amplitude=2.0, frequency_hz=0.25, duration_s=1e3),)),
        pitch=Profile(segments=(Sinusoid(amplitude=0.6, frequency_hz=0.5, duration_s=1e3),)),
        roll=Profile(segments=(Sinusoid(amplitude=1.0, frequency_hz=0.4, duration_s=1e3, phase_rad=0.3),)),
    )
    fs = 200.0
    t = np.arange(1, 2001) / fs
    q_true, _, _, _ = law.attitude(t, None)
    q0 = law.attitude(np.zeros(1), None)[0][0]

    def omega(tt):
        return law.attitude(np.atleast_1d(tt), None)[1]

    q_int = integrate_body_rates(q0, omega, t, 0.0)
    err = rot.quat_to_rotvec(rot.quat_multiply(rot.quat_conjugate(q_true), q_int))
    # 4th-order Magnus at h = 5 ms with rates ~ 3 rad/s: global error well under 1e-6 rad
    assert np.max(np.linalg.norm(err, axis=1)) < 1e-6


def test_paper_experiment_constant_rates():
    rates = (0.3, -0.2, 0.5)
    law = constant_rates_law(euler_rates_rad_s=rates)
    t = np.linspace(0, 3, 31)
    e, d1, _ = law.euler(t)
    np.testing.assert_allclose(d1, np.broadcast_to(rates, d1.shape))
    np.testing.assert_allclose(e, np.outer(t, rates), atol=1e-14)


def test_lever_arm_centripetal_and_tangential():
    omega, alpha, r = 3.0, 2.0, 0.1
    # heading rate ramping up: w = (omega + alpha t) about Z, level
    from sim_core.profiles import ConstantSlope

    law = EulerProfileLaw(heading=Profile(segments=(
        ConstantSlope(slope=0.0, duration_s=1e-9),)))
    kin, _ = Motion(attitude=law).evaluate(np.zeros(1), None)
    from sim_core.motion import Kinematics

    kin = Kinematics(t_s=kin.t_s, q_nb=kin.q_nb, omega_b_rad_s=np.array([[0, 0, omega]]),
                     alpha_b_rad_s2=np.array([[0, 0, alpha]]), a_n_m_s2=np.zeros((1, 3)))
    _, f = ideal_signals(kin, Environment(), Mounting(lever_arm_b_m=(r, 0, 0)))
    # centripetal -omega^2 r along the arm, tangential alpha r perpendicular, gravity on Z
    np.testing.assert_allclose(f[0], [-omega**2 * r, alpha * r, G], atol=1e-12)


def test_mounting_rotation_maps_signals_into_sensor_frame():
    # sensor turned +90 deg about body Z: body X (right) is sensor -Y
    kin = _rest_kinematics(np.zeros((1, 3)))
    from sim_core.motion import Kinematics

    kin = Kinematics(t_s=kin.t_s, q_nb=kin.q_nb, omega_b_rad_s=np.array([[1.0, 0, 0]]),
                     alpha_b_rad_s2=np.zeros((1, 3)), a_n_m_s2=np.zeros((1, 3)))
    w, f = ideal_signals(kin, Environment(), Mounting(sensor_euler_rad=(math.pi / 2, 0, 0)))
    np.testing.assert_allclose(w[0], [0, -1, 0], atol=1e-15)
    np.testing.assert_allclose(f[0], [0, 0, G], atol=1e-15)


def test_earth_rate_at_rest():
    lat = math.radians(45.0)
    env = Environment(earth_rotation=True, latitude_rad=lat)
    w, _ = ideal_signals(_rest_kinematics(np.zeros((1, 3))), env, Mounting())
    # level, heading 0: body = ENU; Earth rate is north and up components
    np.testing.assert_allclose(
        w[0], EARTH_RATE_RAD_S * np.array([0, math.cos(lat), math.sin(lat)]), atol=1e-18)


def test_wgs84_normal_gravity_reference_values():
    # NIMA TR8350.2 table 3.4: gamma_e = 9.7803253359, gamma_p = 9.8321849378 m/s^2
    assert wgs84_normal_gravity_m_s2(0.0, 0.0) == pytest.approx(9.7803253359, abs=1e-9)
    assert wgs84_normal_gravity_m_s2(math.pi / 2, 0.0) == pytest.approx(9.8321849378, abs=1e-9)
    # free-air gradient about -3.086e-6 s^-2
    dg = wgs84_normal_gravity_m_s2(0.8, 1000.0) - wgs84_normal_gravity_m_s2(0.8, 0.0)
    assert dg == pytest.approx(-3.086e-3, rel=0.01)
    assert Environment(gravity_model="wgs84", latitude_rad=0.8).g_m_s2 == pytest.approx(
        wgs84_normal_gravity_m_s2(0.8, 0.0))


def test_environment_rejects_bad_values():
    with pytest.raises(ValueError, match="latitude_rad"):
        Environment(latitude_rad=2.0)
    with pytest.raises(ValueError, match="gravity_model"):
        Environment(gravity_model="moon")  # type: ignore[arg-type]

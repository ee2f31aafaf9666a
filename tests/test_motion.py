"""Motion laws: segment profiles, body-rate integration, recorded trajectories, linear motion."""

import math

import numpy as np
import pytest

from sim_core import rotation as rot
from sim_core.motion import (
    BodyRateLaw,
    LinearAccelLaw,
    Motion,
    RecordedAccelLaw,
    RecordedAttitudeLaw,
    RecordedPositionLaw,
)
from sim_core.profiles import ConstantSlope, Hold, Profile, RampTo, Sinusoid


def test_profile_segments_values_and_derivatives():
    p = Profile(initial=1.0, segments=(
        Hold(duration_s=1.0),
        ConstantSlope(slope=2.0, duration_s=1.0),      # 1 -> 3
        RampTo(target=0.0, slope_limit=1.5),           # 3 -> 0 in 2 s
        Sinusoid(amplitude=0.5, frequency_hz=1.0, duration_s=1.0, offset=0.2),
    ))
    t = np.array([-1.0, 0.5, 1.5, 2.0, 3.0, 4.0, 4.25, 10.0])
    v, d1, d2 = p.evaluate(t)
    np.testing.assert_allclose(v, [1.0, 1.0, 2.0, 3.0, 1.5, 0.2, 0.7, 0.2], atol=1e-12)
    np.testing.assert_allclose(d1[:5], [0, 0, 2.0, -1.5, -1.5])
    np.testing.assert_allclose(d1[5], 0.5 * 2 * math.pi)  # a*omega*cos(0)
    np.testing.assert_allclose(d2[6], -0.5 * (2 * math.pi) ** 2, rtol=1e-12)
    assert p.duration_s == pytest.approx(5.0)


def test_ramp_with_duration_holds_at_target_and_rejects_too_short():
    p = Profile(segments=(RampTo(target=1.0, slope_limit=0.5, duration_s=5.0),
                          ConstantSlope(slope=1.0, duration_s=1.0)))
    v, d1, _ = p.evaluate(np.array([1.0, 3.0, 5.5]))
    np.testing.assert_allclose(v, [0.5, 1.0, 1.5])
    np.testing.assert_allclose(d1, [0.5, 0.0, 1.0])
    with pytest.raises(ValueError, match=r"segments\[0\].duration_s"):
        Profile(segments=(RampTo(target=1.0, slope_limit=0.5, duration_s=1.0),))


def test_profile_derivatives_match_finite_differences():
    p = Profile(initial=0.3, segments=(
        Sinusoid(amplitude=0.4, frequency_hz=0.5, duration_s=2.0, phase_rad=0.2, offset=0.3),
        ConstantSlope(slope=-0.1, duration_s=3.0)))
    t = np.array([0.3, 1.1, 1.9, 2.5, 4.0])
    h = 1e-6
    v, d1, _ = p.evaluate(t)
    num = (p.evaluate(t + h)[0] - p.evaluate(t - h)[0]) / (2 * h)
    np.testing.assert_allclose(d1, num, atol=1e-8)


@pytest.mark.parametrize("bad", [
    dict(slope=float("nan"), duration_s=1.0),
    dict(slope=1.0, duration_s=0.0),
    dict(slope=1.0, duration_s=-2.0),
])
def test_segment_validation_names_field(bad):
    with pytest.raises(ValueError, match="slope|duration_s"):
        ConstantSlope(**bad)


def test_segment_after_infinite_is_rejected():
    with pytest.raises(ValueError, match=r"segments\[1\]"):
        Profile(segments=(Hold(duration_s=math.inf), Hold(duration_s=1.0)))


def _coning(omega, beta, t):
    """Closed form coning: R(t) = Rz(Wt) Rx(b) Rz(-Wt); body rate W [-sb sWt, sb cWt, cb - 1]."""
    e1 = np.stack([omega * t, np.zeros_like(t), np.zeros_like(t)], axis=1)
    a = rot.euler_to_matrix(e1)
    b = rot.euler_to_matrix(np.array([0.0, beta, 0.0]))
    return np.einsum("nij,jk,nlk->nil", a, b, a)


def test_body_rate_law_matches_closed_form_coning():
    big_w, beta = 2 * math.pi * 2.0, 0.2
    amp = big_w * math.sin(beta)
    law = BodyRateLaw(
        rate_x=Profile(segments=(Sinusoid(amplitude=amp, frequency_hz=2.0, duration_s=math.inf,
                                          phase_rad=math.pi),)),
        rate_y=Profile(segments=(Sinusoid(amplitude=amp, frequency_hz=2.0, duration_s=math.inf,
                                          phase_rad=math.pi / 2),)),
        rate_z=Profile(initial=big_w * (math.cos(beta) - 1.0)),
        initial_euler_rad=(0.0, beta, 0.0),
    )
    def max_error(fs):
        t = np.arange(1, int(20 * fs) + 1) / fs  # 20 s, 40 cones
        state = law.initial_state()
        qs = []
        for k in range(0, t.size, 4096):  # in blocks, as the simulation does
            q, _, _, state = law.attitude(t[k:k + 4096], state)
            qs.append(q)
        r_int = rot.quat_to_matrix(np.concatenate(qs))
        r_true = _coning(big_w, beta, t)
        rel = np.einsum("nji,njk->nik", r_true, r_int)
        return np.max(np.linalg.norm(rot.quat_to_rotvec(rot.matrix_to_quat(rel)), axis=1))

    e1, e2 = max_error(500.0), max_error(1000.0)
    # coning drift of a 4th-order scheme: halving h divides the error by ~16
    assert e1 / e2 > 12.0
    # and the absolute error after 40 cones at 1 kHz is a few nrad
    assert e2 < 5e-9


def test_body_rate_constant_axis_is_exact():
    law = BodyRateLaw(rate_z=Profile(initial=0.5))
    t = np.arange(1, 1001) / 100.0
    q, _, _, _ = law.attitude(t, law.initial_state())
    np.testing.assert_allclose(rot.quat_to_euler(q)[:, 0],
                               np.angle(np.exp(1j * 0.5 * t)), atol=1e-11)


def _smooth_euler(t):
    return np.stack([0.8 * np.sin(0.7 * t), 0.3 * np.sin(1.1 * t + 0.2),
                     0.5 * np.cos(0.9 * t)], axis=1)


def test_recorded_attitude_is_smooth_and_rates_are_body_frame():
    t_rec = np.arange(0, 10.001, 0.02)
    law = RecordedAttitudeLaw.from_euler(t_rec, _smooth_euler(t_rec))
    t = np.linspace(1.0, 9.0, 97)
    q, w, a, _ = law.attitude(t, None)
    # spline attitude close to the true smooth trajectory between knots
    q_true = rot.euler_to_quat(_smooth_euler(t))
    err = rot.quat_to_rotvec(rot.quat_multiply(rot.quat_conjugate(q_true), q))
    assert np.max(np.linalg.norm(err, axis=1)) < 1e-5
    # its rate is R^T dR/dt of its own attitude (body frame), by central differences
    h = 1e-5
    rp = rot.quat_to_matrix(law.attitude(t + h, None)[0])
    rm = rot.quat_to_matrix(law.attitude(t - h, None)[0])
    r = rot.quat_to_matrix(q)
    s = np.einsum("nji,njk->nik", r, (rp - rm) / (2 * h))
    np.testing.assert_allclose(np.stack([s[:, 2, 1], s[:, 0, 2], s[:, 1, 0]], 1), w, atol=1e-6)
    wp = law.attitude(t + h, None)[1]
    wm = law.attitude(t - h, None)[1]
    np.testing.assert_allclose((wp - wm) / (2 * h), a, atol=1e-5)


@pytest.mark.parametrize("times,quats,match", [
    ([0.0, 2.0, 1.0], [[1, 0, 0, 0]] * 3, "strictly increasing"),
    ([0.0, 1.0, float("nan")], [[1, 0, 0, 0]] * 3, "times_s has NaN"),
    ([0.0, 1.0, 2.0], [[1, 0, 0, 0], [float("nan"), 0, 0, 0], [1, 0, 0, 0]], "q_nb has NaN"),
    ([0.0, 1.0, 2.0], [[1, 0, 0, 0], [1, 0.1, 0, 0], [1, 0, 0, 0]], "unit quaternions; row 1"),
    ([0.0, 1.0, 2.0], [[1, 0, 0, 0]] * 2, "shape"),
])
def test_recorded_attitude_rejects_bad_input(times, quats, match):
    with pytest.raises(ValueError, match=match):
        RecordedAttitudeLaw(times_s=np.array(times), q_nb=np.array(quats, dtype=float))


def test_linear_laws():
    law = LinearAccelLaw(accel_y=Profile(initial=0.0, segments=(
        ConstantSlope(slope=1.0, duration_s=2.0), Hold(duration_s=1.0))),
        vibration=((2, 0.5, 10.0, 0.0),))
    t = np.array([1.0, 2.5, 0.025])
    a = law.accel(t)
    np.testing.assert_allclose(a[:, 1], [1.0, 2.0, 0.025])
    np.testing.assert_allclose(a[2, 2], 0.5 * math.sin(2 * math.pi * 10 * 0.025))
    # positions p = 0.5 c t^2 -> acceleration c
    tt = np.linspace(0, 10, 101)
    pos = np.stack([0.5 * 0.3 * tt**2, np.zeros_like(tt), np.zeros_like(tt)], 1)
    acc = RecordedPositionLaw(times_s=tt, p_n_m=pos).accel(np.array([3.0, 5.0]))
    np.testing.assert_allclose(acc[:, 0], 0.3, atol=1e-9)
    rec = RecordedAccelLaw(times_s=tt, a_n_m_s2=pos).accel(np.array([3.05]))
    np.testing.assert_allclose(rec[0, 0], 0.15 * 3.05**2, rtol=1e-6)


def test_motion_combines_attitude_and_linear():
    m = Motion(linear=LinearAccelLaw(accel_x=Profile(initial=2.0)))
    kin, _ = m.evaluate(np.array([0.0, 1.0]), m.initial_state())
    np.testing.assert_allclose(kin.a_n_m_s2[:, 0], 2.0)
    np.testing.assert_allclose(kin.q_nb, [[1, 0, 0, 0]] * 2)

"""Ideal sensor signals: what a perfect gyro and accelerometer measure.

Conventions: docs/conventions.md, "Ideal signals"."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from sim_core import rotation as rot
from sim_core.environment import Environment
from sim_core.motion import Kinematics

Array = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class Mounting:
    """How the sensor sits on the body.

    ``sensor_euler_rad``: fixed rotation sensor to body, as Euler angles of the same
    convention (``r_bs = Rz Rx Ry``). ``lever_arm_b_m``: the sensor's position relative to
    the rotation centre, in B (m). Zero and zero: the sensor is the body.
    """

    sensor_euler_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lever_arm_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    _r_bs: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("sensor_euler_rad", "lever_arm_b_m"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(float(x)) for x in v):
                raise ValueError(f"{name} must be three finite numbers, got {v!r}")
        object.__setattr__(self, "_r_bs", rot.euler_to_matrix(np.asarray(self.sensor_euler_rad)))

    @property
    def r_bs(self) -> Array:
        """(3, 3) rotation sensor frame to body frame."""
        return self._r_bs


def gravity_projection_b(euler_rad: Array, g_m_s2: float) -> Array:
    """Kholopov eq. (1): projection of gravity on the body axes, (N, 3).

    ``g_x = g cos(theta) sin(psi), g_y = -g sin(theta), g_z = -g cos(psi) cos(theta)``;
    equal to ``r_nb.T @ [0, 0, -g]``. The accelerometer reads minus this at rest.
    """
    th, ps = euler_rad[:, 1], euler_rad[:, 2]
    return g_m_s2 * np.stack(
        [np.cos(th) * np.sin(ps), -np.sin(th), -np.cos(ps) * np.cos(th)], axis=1
    )


def ideal_signals(
    kin: Kinematics, env: Environment, mounting: Mounting
) -> tuple[Array, Array]:
    """True angular rate and specific force in the sensor frame.

    Returns ``(omega_s_rad_s, f_s_m_s2)``, each (N, 3):

    * ``omega_s = r_bs.T @ (omega_b + r_nb.T @ omega_ie_n)`` (Earth rate when enabled);
    * ``f_s = r_bs.T @ (r_nb.T @ (a_n - g_n) + alpha_b x r + omega_b x (omega_b x r))``:
      specific force at the sensor, lever-arm terms from the body rate relative to N
      (the Earth's rate is too small to matter for a lever arm of a bench setup).
    """
    w_b = kin.omega_b_rad_s
    g_n = env.g_n_m_s2
    a_n = kin.a_n_m_s2
    w_ie = env.omega_ie_n_rad_s
    if np.any(a_n) or np.any(w_ie):
        r_nb = rot.quat_to_matrix(kin.q_nb)
        f_b = np.einsum("nji,nj->ni", r_nb, a_n - g_n)
        if np.any(w_ie):
            w_b = w_b + np.einsum("nji,j->ni", r_nb, w_ie)
    else:
        # at no linear acceleration only gravity (nav Z) matters: f_b = g * (row 2 of r_nb)
        f_b = rot.quat_to_matrix_rows(kin.q_nb, (2,))[:, 0, :] * (-g_n[2])
    r = np.asarray(mounting.lever_arm_b_m, dtype=np.float64)
    if np.any(r != 0.0):
        f_b = f_b + np.cross(kin.alpha_b_rad_s2, r) + np.cross(w_b, np.cross(w_b, r))
    r_bs = mounting.r_bs
    if np.array_equal(r_bs, np.eye(3)):
        return w_b, f_b
    return w_b @ r_bs, f_b @ r_bs

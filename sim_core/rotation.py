"""Rotations: Euler-Krylov angles (Z-X-Y), rotation matrices and scalar-first quaternions.

Conventions (docs/conventions.md, "Frames"):

* Navigation frame N: X east, Y north, Z up. Body frame B: X right, Y forward, Z up.
* Euler angles are stacked as ``euler_rad[..., 0] = heading phi`` (about Z),
  ``[..., 1] = pitch theta`` (about X), ``[..., 2] = roll psi`` (about Y).
* ``r_nb = Rz(phi) @ Rx(theta) @ Ry(psi)`` maps a body vector to N: ``v_n = r_nb @ v_b``.
* Quaternions are scalar-first ``(w, x, y, z)``, Hamilton product, ``q_nb`` body to nav:
  ``v_n = q_nb * v_b * conj(q_nb)``; kinematics ``dq/dt = 0.5 * q * (0, omega_b)``.

Every function is pure and vectorised over leading axes.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def skew(v: Array) -> Array:
    """Cross-product matrix: ``skew(a) @ b == a x b``. ``v`` (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=np.float64)
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(
        [
            np.stack([z, -w, y], axis=-1),
            np.stack([w, z, -x], axis=-1),
            np.stack([-y, x, z], axis=-1),
        ],
        axis=-2,
    )


def euler_to_matrix(euler_rad: Array) -> Array:
    """``r_nb = Rz(phi) Rx(theta) Ry(psi)`` from ``euler_rad`` (..., 3) [heading, pitch, roll]."""
    e = np.asarray(euler_rad, dtype=np.float64)
    cf, sf = np.cos(e[..., 0]), np.sin(e[..., 0])
    ct, st = np.cos(e[..., 1]), np.sin(e[..., 1])
    cp, sp = np.cos(e[..., 2]), np.sin(e[..., 2])
    # Rz(phi) @ Rx(theta) @ Ry(psi), multiplied out.
    r = np.empty(e.shape[:-1] + (3, 3))
    r[..., 0, 0] = cf * cp - sf * st * sp
    r[..., 0, 1] = -sf * ct
    r[..., 0, 2] = cf * sp + sf * st * cp
    r[..., 1, 0] = sf * cp + cf * st * sp
    r[..., 1, 1] = cf * ct
    r[..., 1, 2] = sf * sp - cf * st * cp
    r[..., 2, 0] = -ct * sp
    r[..., 2, 1] = st
    r[..., 2, 2] = ct * cp
    return r


def matrix_to_euler(r_nb: Array) -> Array:
    """Inverse of :func:`euler_to_matrix`: (..., 3, 3) -> (..., 3) [heading, pitch, roll].

    Pitch is returned in [-pi/2, pi/2]; heading and roll in (-pi, pi]. At pitch = +/-90 deg
    (gimbal lock) the split between heading and roll is not unique.
    """
    r = np.asarray(r_nb, dtype=np.float64)
    theta = np.arcsin(np.clip(r[..., 2, 1], -1.0, 1.0))
    psi = np.arctan2(-r[..., 2, 0], r[..., 2, 2])
    phi = np.arctan2(-r[..., 0, 1], r[..., 1, 1])
    return np.stack([phi, theta, psi], axis=-1)


def quat_multiply(p: Array, q: Array) -> Array:
    """Hamilton product ``p * q`` of scalar-first quaternions (..., 4)."""
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_conjugate(q: Array) -> Array:
    """Conjugate (the inverse of a unit quaternion), (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q: Array) -> Array:
    """Unit quaternion with a non-negative scalar part, (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def quat_to_matrix(q_nb: Array) -> Array:
    """Rotation matrix of a unit quaternion: (..., 4) -> (..., 3, 3)."""
    q = np.asarray(q_nb, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def matrix_to_quat(r_nb: Array) -> Array:
    """Unit quaternion (scalar >= 0) of a rotation matrix: (..., 3, 3) -> (..., 4).

    Shepperd's method: the largest of the four candidate pivots is used, so the result is
    accurate for every rotation.
    """
    r = np.asarray(r_nb, dtype=np.float64)
    tr = r[..., 0, 0] + r[..., 1, 1] + r[..., 2, 2]
    cand = np.stack([tr, r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]], axis=-1)
    k = np.argmax(cand, axis=-1)
    q = np.empty(r.shape[:-2] + (4,))
    # k == 0: w is largest
    s0 = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2.0
    q0 = np.stack(
        [0.25 * s0, (r[..., 2, 1] - r[..., 1, 2]) / s0, (r[..., 0, 2] - r[..., 2, 0]) / s0,
         (r[..., 1, 0] - r[..., 0, 1]) / s0], axis=-1)
    s1 = np.sqrt(np.maximum(1.0 + r[..., 0, 0] - r[..., 1, 1] - r[..., 2, 2], 1e-300)) * 2.0
    q1 = np.stack(
        [(r[..., 2, 1] - r[..., 1, 2]) / s1, 0.25 * s1, (r[..., 0, 1] + r[..., 1, 0]) / s1,
         (r[..., 0, 2] + r[..., 2, 0]) / s1], axis=-1)
    s2 = np.sqrt(np.maximum(1.0 + r[..., 1, 1] - r[..., 0, 0] - r[..., 2, 2], 1e-300)) * 2.0
    q2 = np.stack(
        [(r[..., 0, 2] - r[..., 2, 0]) / s2, (r[..., 0, 1] + r[..., 1, 0]) / s2, 0.25 * s2,
         (r[..., 1, 2] + r[..., 2, 1]) / s2], axis=-1)
    s3 = np.sqrt(np.maximum(1.0 + r[..., 2, 2] - r[..., 0, 0] - r[..., 1, 1], 1e-300)) * 2.0
    q3 = np.stack(
        [(r[..., 1, 0] - r[..., 0, 1]) / s3, (r[..., 0, 2] + r[..., 2, 0]) / s3,
         (r[..., 1, 2] + r[..., 2, 1]) / s3, 0.25 * s3], axis=-1)
    kk = k[..., None]
    q = np.where(kk == 0, q0, np.where(kk == 1, q1, np.where(kk == 2, q2, q3)))
    return quat_normalize(q)


def euler_to_quat(euler_rad: Array) -> Array:
    """``q_nb`` from Euler angles (..., 3): ``qz(phi) * qx(theta) * qy(psi)``, multiplied out.

    The result is unit by construction; its scalar part may be negative (both signs are the
    same rotation).
    """
    e = np.asarray(euler_rad, dtype=np.float64)
    h = 0.5 * e
    cz, sz = np.cos(h[..., 0]), np.sin(h[..., 0])
    cx, sx = np.cos(h[..., 1]), np.sin(h[..., 1])
    cy, sy = np.cos(h[..., 2]), np.sin(h[..., 2])
    q = np.empty(e.shape[:-1] + (4,))
    czcx, szsx, czsx, szcx = cz * cx, sz * sx, cz * sx, sz * cx
    q[..., 0] = czcx * cy - szsx * sy
    q[..., 1] = czsx * cy - szcx * sy
    q[..., 2] = czcx * sy + szsx * cy
    q[..., 3] = szcx * cy + czsx * sy
    return q


def quat_to_euler(q_nb: Array) -> Array:
    """Euler angles (..., 3) [heading, pitch, roll] of a unit ``q_nb`` (..., 4).

    Only the five matrix elements :func:`matrix_to_euler` reads are formed.
    """
    q = np.asarray(q_nb, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r21 = 2 * (y * z + w * x)
    r20 = 2 * (x * z - w * y)
    r22 = 1 - 2 * (x * x + y * y)
    r01 = 2 * (x * y - w * z)
    r11 = 1 - 2 * (x * x + z * z)
    theta = np.arcsin(np.clip(r21, -1.0, 1.0))
    return np.stack([np.arctan2(-r01, r11), theta, np.arctan2(-r20, r22)], axis=-1)


def quat_to_matrix_rows(q_nb: Array, rows: tuple[int, ...]) -> Array:
    """Selected rows of the rotation matrix of ``q_nb``: (..., 4) -> (..., len(rows), 3).

    Row ``i`` of ``r_nb`` holds the body-frame components of nav axis ``i``, so
    ``r_nb.T @ v_n`` for a ``v_n`` with only those components needs only those rows.
    """
    q = np.asarray(q_nb, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (len(rows), 3))
    for k, i in enumerate(rows):
        if i == 0:
            out[..., k, 0] = 1 - 2 * (y * y + z * z)
            out[..., k, 1] = 2 * (x * y - w * z)
            out[..., k, 2] = 2 * (x * z + w * y)
        elif i == 1:
            out[..., k, 0] = 2 * (x * y + w * z)
            out[..., k, 1] = 1 - 2 * (x * x + z * z)
            out[..., k, 2] = 2 * (y * z - w * x)
        else:
            out[..., k, 0] = 2 * (x * z - w * y)
            out[..., k, 1] = 2 * (y * z + w * x)
            out[..., k, 2] = 1 - 2 * (x * x + y * y)
    return out


def rotvec_to_quat(rotvec_rad: Array) -> Array:
    """Quaternion ``exp(rotvec / 2)`` of a rotation vector (..., 3), accurate near zero."""
    v = np.asarray(rotvec_rad, dtype=np.float64)
    angle = np.linalg.norm(v, axis=-1)
    half = 0.5 * angle
    # sin(half)/angle with its Taylor series for small angles (no 0/0).
    small = angle < 1e-4
    a2 = angle * angle
    safe = np.where(small, 1.0, angle)
    k = np.where(small, 0.5 - a2 / 48.0 + a2 * a2 / 3840.0, np.sin(half) / safe)
    return np.concatenate([np.cos(half)[..., None], v * k[..., None]], axis=-1)


def quat_to_rotvec(q: Array) -> Array:
    """Rotation vector (..., 3) of a unit quaternion (..., 4), angle in [0, pi]."""
    q = quat_normalize(q)
    vn = np.linalg.norm(q[..., 1:], axis=-1)
    angle = 2.0 * np.arctan2(vn, q[..., 0])
    small = vn < 1e-12
    k = np.where(small, 2.0, angle / np.where(small, 1.0, vn))
    return q[..., 1:] * k[..., None]


def rotate(q_nb: Array, v_b: Array) -> Array:
    """``v_n = r(q_nb) @ v_b`` for (..., 4) and (..., 3)."""
    r = quat_to_matrix(q_nb)
    return np.einsum("...ij,...j->...i", r, v_b)


def cumulative_quat_product(dq: Array) -> Array:
    """Inclusive prefix products ``P_k = dq_0 * dq_1 * ... * dq_k`` of (N, 4) quaternions.

    A Hillis-Steele scan: log2(N) vectorised passes, no per-sample Python loop. Each pass
    multiplies every element by the partial product ``offset`` places before it, so the
    left-to-right order of the Hamilton product is kept.
    """
    p = np.array(dq, dtype=np.float64, copy=True)
    n = p.shape[0]
    offset = 1
    while offset < n:
        p[offset:] = quat_multiply(p[:-offset], p[offset:])
        offset *= 2
    return p

"""Attitude maths in Modified Rodrigues Parameters (MRP), vectorised over leading axes.

Every convention lives here and nowhere else:

* MuJoCo quaternions are scalar-first ``(w, x, y, z)`` and rotate body vectors into the world frame.
* Pinocchio and Rerun quaternions are scalar-last ``(x, y, z, w)``.
* A MuJoCo free joint stores ``qvel = [v_world (3), omega_body (3)]``: linear velocity in the world
  frame, angular velocity in the body frame.
* MRP ``q = e tan(phi/4)`` with the kinematics of eq. (19), ``q_dot = Z(q) omega`` (omega in the
  body frame). Both ``q`` and its shadow ``-q/|q|^2`` describe the same attitude; the controller needs a
  continuous ``q(t)``, so conversions take a reference and return the branch nearest to it instead of
  switching at ``|q| = 1``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .kernels import nearer_branch_into

Array = NDArray[np.float64]


def skew(v: ArrayLike) -> Array:
    """S(v) of Section 4: the matrix with S(v) w = v x w, for v of shape (..., 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape + (3,))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def _outer(a: Array, b: Array) -> Array:
    return a[..., :, None] * b[..., None, :]


def _dot(a: Array, b: Array) -> Array:
    return np.einsum("...i,...i->...", a, b)


def Z(q: ArrayLike) -> Array:
    """Z(q) of eq. (19): q_dot = Z(q) omega."""
    q = np.asarray(q, dtype=float)
    qq = _dot(q, q)[..., None, None]
    return 0.5 * ((1.0 - qq) / 2.0 * np.eye(3) + _outer(q, q) + skew(q))


def Z_inv(q: ArrayLike) -> Array:
    """Closed-form inverse of Z(q): Z^-1 = 16 Z^T / (1 + q^T q)^2 (since B^T B = (1+q^T q)^2 I)."""
    q = np.asarray(q, dtype=float)
    qq = _dot(q, q)[..., None, None]
    return 16.0 * np.swapaxes(Z(q), -1, -2) / (1.0 + qq) ** 2


def Z_dot(q: ArrayLike, q_dot: ArrayLike) -> Array:
    """Time derivative of Z along q_dot: 1/2 (-(q^T q_dot) I + S(q_dot) + q_dot q^T + q q_dot^T)."""
    q = np.asarray(q, dtype=float)
    qd = np.asarray(q_dot, dtype=float)
    qqd = _dot(q, qd)[..., None, None]
    return 0.5 * (-qqd * np.eye(3) + skew(qd) + _outer(qd, q) + _outer(q, qd))


def omega_to_qdot(q: ArrayLike, omega: ArrayLike) -> Array:
    """Eq. (19): MRP rate from the body-frame angular velocity."""
    return np.einsum("...ij,...j->...i", Z(q), omega)


def qdot_to_omega(q: ArrayLike, q_dot: ArrayLike) -> Array:
    """Inverse of eq. (19): body-frame angular velocity from the MRP rate."""
    return np.einsum("...ij,...j->...i", Z_inv(q), q_dot)


def shadow(q: ArrayLike) -> Array:
    """The shadow MRP -q/|q|^2, the same attitude on the other branch."""
    q = np.asarray(q, dtype=float)
    return -q / _dot(q, q)[..., None]


def quat_to_mrp(quat_wxyz: ArrayLike, reference: ArrayLike | None = None) -> Array:
    """MuJoCo quaternion (w, x, y, z) to MRP.

    Without a reference the branch with |q| <= 1 is returned. With a reference (same shape as the
    result), the branch nearest to it is returned, so that a trajectory stays continuous through
    |q| = 1 (the 180-degree rotation) instead of jumping to the shadow set.
    """
    quat = np.asarray(quat_wxyz, dtype=float)
    quat = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
    w, v = quat[..., :1], quat[..., 1:]
    # q = v/(1+w) and -v/(1-w) are the two branches; the one with w >= 0 has |q| <= 1.
    sign = np.where(w >= 0.0, 1.0, -1.0)
    q = sign * v / (1.0 + sign * w)
    if reference is None:
        return q
    # The shadow of the identity (q = 0) lies at infinity: never choose it (and do not divide by 0).
    identity = _dot(q, q) == 0.0
    other = shadow(np.where(identity[..., None], 1.0, q))
    ref = np.asarray(reference, dtype=float)
    closer = ~identity & (_dot(other - ref, other - ref) < _dot(q - ref, q - ref))
    return np.where(closer[..., None], other, q)


def mrp_series(quat_wxyz: ArrayLike, reference: ArrayLike) -> Array:
    """``quat_to_mrp`` along a sequence of rows (R, ..., 4): each row's branch nearest the row before, the
    first nearest ``reference``; the branches of every row at once, the choice row by row compiled."""
    quat = np.asarray(quat_wxyz, dtype=float)
    q = quat_to_mrp(quat)
    identity = _dot(q, q) == 0.0
    other = shadow(np.where(identity[..., None], 1.0, q))
    shape = q.shape
    flat = (shape[0], int(np.prod(shape[1:-1], dtype=int)), 3)
    out = np.empty(flat)
    nearer_branch_into(q.reshape(flat), other.reshape(flat), identity.reshape(flat[:2]),
                       np.asarray(reference, dtype=float).reshape(flat[1], 3), out)
    return out.reshape(shape)


def mrp_to_quat(q: ArrayLike) -> Array:
    """MRP to a unit MuJoCo quaternion (w, x, y, z); both branches give the same rotation."""
    q = np.asarray(q, dtype=float)
    qq = _dot(q, q)[..., None]
    quat = np.concatenate([(1.0 - qq) / (1.0 + qq), 2.0 * q / (1.0 + qq)], axis=-1)
    # Keep w >= 0 so a quaternion sequence has no sign flips of its own.
    return np.where(quat[..., :1] < 0.0, -quat, quat)


def mrp_unwrap(q_seq: ArrayLike) -> Array:
    """Make an MRP sequence (time on axis 0) continuous by choosing, at each sample, the branch
    nearest to the previous one."""
    q_seq = np.asarray(q_seq, dtype=float)
    out = np.empty_like(q_seq)
    out[0] = q_seq[0]
    for k in range(1, len(q_seq)):
        out[k] = quat_to_mrp(mrp_to_quat(q_seq[k]), reference=out[k - 1])
    return out


def mrp_to_rotation(q: ArrayLike) -> Array:
    """Rotation matrix (body to world) of an MRP."""
    q = np.asarray(q, dtype=float)
    qq = _dot(q, q)[..., None, None]
    S = skew(q)
    return np.eye(3) + (8.0 * S @ S + 4.0 * (1.0 - qq) * S) / (1.0 + qq) ** 2


def wxyz_to_xyzw(quat: ArrayLike) -> Array:
    """MuJoCo quaternion order to the Pinocchio/Rerun order."""
    return np.roll(np.asarray(quat, dtype=float), -1, axis=-1)


def xyzw_to_wxyz(quat: ArrayLike) -> Array:
    """Pinocchio/Rerun quaternion order to the MuJoCo order."""
    return np.roll(np.asarray(quat, dtype=float), 1, axis=-1)


def freejoint_attitude(qpos: ArrayLike, qvel: ArrayLike, n: int) -> tuple[Array, Array]:
    """Split MuJoCo ``qpos``/``qvel`` of ``n`` free bodies into quaternions (n, 4) and body rates (n, 3)."""
    qpos = np.asarray(qpos).reshape(n, 7)
    qvel = np.asarray(qvel).reshape(n, 6)
    return qpos[:, 3:7], qvel[:, 3:6]


def quat_multiply(a: ArrayLike, b: ArrayLike) -> Array:
    """Hamilton product a * b of wxyz quaternions (rotation b first, then a)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    aw, av = a[..., :1], a[..., 1:]
    bw, bv = b[..., :1], b[..., 1:]
    return np.concatenate(
        [aw * bw - _dot(av, bv)[..., None], aw * bv + bw * av + np.cross(av, bv)], axis=-1
    )


def axis_angle_to_quat(axis: ArrayLike, angle: ArrayLike) -> Array:
    """Unit wxyz quaternion of a rotation by ``angle`` [rad] about ``axis``."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    half = 0.5 * np.asarray(angle, dtype=float)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)


def rotation_angle_between(qa: ArrayLike, qb: ArrayLike) -> Array:
    """Angle [rad] of the rotation taking attitude qb to qa (wxyz quaternions)."""
    qa, qb = np.asarray(qa, dtype=float), np.asarray(qb, dtype=float)
    c = np.abs(_dot(qa, qb)) / (np.linalg.norm(qa, axis=-1) * np.linalg.norm(qb, axis=-1))
    return 2.0 * np.arccos(np.clip(c, -1.0, 1.0))


def small_rotation(rotvec: ArrayLike) -> Array:
    """Unit wxyz quaternion of a rotation vector (rad), exact for any size."""
    rotvec = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(rotvec, axis=-1)
    half = 0.5 * angle[..., None]
    scale = np.where(angle[..., None] > 1e-12, np.sin(half) / np.where(angle[..., None] > 0, angle[..., None], 1.0),
                     0.5)
    return np.concatenate([np.cos(half), scale * rotvec], axis=-1)

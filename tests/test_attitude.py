"""MRP maths of ppc_mj.attitude against MuJoCo's and Pinocchio's quaternion maths and finite differences.

Every tolerance below is the largest error measured on these seeds times a stated margin; the measured
value is in the docstring and is recorded as the ``max_err`` property of the test (``--junitxml``).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from ppc_mj.maths.attitude import (
    Z,
    Z_dot,
    Z_inv,
    mrp_to_quat,
    mrp_to_rotation,
    mrp_unwrap,
    omega_to_qdot,
    qdot_to_omega,
    quat_to_mrp,
    shadow,
    skew,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
)

I3 = np.eye(3)


def _random_quat(rng: np.random.Generator, n: int) -> np.ndarray:
    """Uniform random unit quaternions (w, x, y, z), both signs of w."""
    quat = rng.normal(size=(n, 4))
    return quat / np.linalg.norm(quat, axis=-1, keepdims=True)


def _quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle between unit quaternions a and b (wxyz), insensitive to their signs and accurate
    for small angles (2 atan2(|v|, |w|) of the relative quaternion, not arccos of a dot product)."""
    wa, va, wb, vb = a[..., 0], a[..., 1:], b[..., 0], b[..., 1:]
    w = wa * wb + np.einsum("...i,...i->...", va, vb)
    v = wa[..., None] * vb - wb[..., None] * va - np.cross(va, vb)
    return 2.0 * np.arctan2(np.linalg.norm(v, axis=-1), np.abs(w))


def test_skew_is_cross_product(record_property):
    """S(v) w = v x w and S(v)^T = -S(v). Measured 0 (the same products as np.cross); tolerance 1e-14."""
    rng = np.random.default_rng(101)
    v, w = rng.normal(size=(2, 200, 3))
    S = skew(v)
    err = max(
        np.abs(np.einsum("nij,nj->ni", S, w) - np.cross(v, w)).max(),
        np.abs(S + np.swapaxes(S, -1, -2)).max(),
    )
    record_property("max_err", err)
    assert err < 1e-14


def test_quat_to_mrp_to_quat_is_the_same_rotation(record_property):
    """quaternion -> MRP (no reference) -> quaternion gives the same rotation (angle between them), and
    the unreferenced MRP lies on the |q| <= 1 branch. Measured 5.9e-16 rad; tolerance 1e-13 (~170x, the
    angle of two equal rotations is pure round-off)."""
    rng = np.random.default_rng(102)
    quat = _random_quat(rng, 2000)
    q = quat_to_mrp(quat)
    assert np.all(np.linalg.norm(q, axis=-1) <= 1.0 + 1e-15)
    err = _quat_angle(mrp_to_quat(q), quat).max()
    record_property("max_err", err)
    assert err < 1e-13


def test_mrp_to_quat_to_mrp_keeps_the_referenced_branch(record_property, random_mrp):
    """MRP (|q| up to 3) -> quaternion -> MRP with reference q returns q itself, on either branch; the
    shadow -q/|q|^2 is the same rotation. Measured relative error 4.8e-16 (MRP), 4.4e-16 rad (shadow);
    tolerance 1e-13 (~200x)."""
    rng = np.random.default_rng(103)
    q = random_mrp(rng, 2000)
    assert (np.linalg.norm(q, axis=-1) > 1.0).sum() > 500
    back = quat_to_mrp(mrp_to_quat(q), reference=q)
    rel = (np.linalg.norm(back - q, axis=-1) / np.linalg.norm(q, axis=-1)).max()
    shadow_angle = _quat_angle(mrp_to_quat(shadow(q)), mrp_to_quat(q)).max()
    record_property("max_err", rel)
    record_property("shadow_angle", shadow_angle)
    assert rel < 1e-13
    assert shadow_angle < 1e-13
    # A reference on the other branch selects the shadow.
    np.testing.assert_allclose(quat_to_mrp(mrp_to_quat(q), reference=shadow(q)), shadow(q), rtol=1e-12)
    # The identity has no shadow: it is returned whatever the reference, without a 0/0 on the way.
    with np.errstate(all="raise"):
        identity = quat_to_mrp(np.array([[1.0, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0]]),
                               reference=np.array([[0.0, 0.0, 9.0], [0.0, 0.0, 0.0]]))
    assert np.all(identity == 0.0)


def test_mrp_stays_continuous_through_180_degrees(record_property):
    """A rotation about a fixed axis e through phi = 90..350 degrees (|q| = tan(phi/4) crosses 1 at 180
    degrees) tracked with reference=previous gives q = e tan(phi/4) exactly and small steps; without a
    reference it jumps to the shadow at 180 degrees (a step of about 2). Measured relative error 5.4e-16;
    tolerance 1e-13 (~200x)."""
    e = np.array([2.0, -1.0, 2.0]) / 3.0
    phi = np.deg2rad(np.arange(90.0, 350.5, 0.5))
    quat = np.concatenate([np.cos(phi / 2)[:, None], np.sin(phi / 2)[:, None] * e], axis=-1)
    exact = np.tan(phi / 4)[:, None] * e
    tracked = [quat_to_mrp(quat[0])]
    for k in range(1, len(phi)):
        tracked.append(quat_to_mrp(quat[k], reference=tracked[-1]))
    tracked = np.array(tracked)
    rel = (np.linalg.norm(tracked - exact, axis=-1) / np.linalg.norm(exact, axis=-1)).max()
    record_property("max_err", rel)
    assert rel < 1e-13
    # Steps are bounded by |dq/dphi| * dphi <= (1 + tan^2(87.5 deg)) / 4 * dphi: continuous.
    step = np.linalg.norm(np.diff(tracked, axis=0), axis=-1)
    assert step.max() < (1 + np.tan(phi[-1] / 4) ** 2) / 4 * np.deg2rad(0.5) * 1.01
    # mrp_unwrap does the same on a whole sequence given on the short branch.
    np.testing.assert_allclose(mrp_unwrap(quat_to_mrp(quat)), exact, rtol=1e-12)
    # Without a reference the sequence switches to the shadow set at 180 degrees.
    jumps = np.linalg.norm(np.diff(quat_to_mrp(quat), axis=0), axis=-1)
    assert jumps.max() > 1.9
    assert np.all(np.linalg.norm(quat_to_mrp(quat), axis=-1) <= 1.0 + 1e-15)


def test_Z_times_Z_inv_is_identity(record_property, random_mrp):
    """Z(q) Z^-1(q) = Z^-1(q) Z(q) = I for |q| up to 3 (Z^-1 = 16 Z^T / (1 + q^T q)^2). Measured 6.7e-16;
    tolerance 1e-13 (~150x)."""
    q = random_mrp(np.random.default_rng(104), 2000)
    err = max(np.abs(Z(q) @ Z_inv(q) - I3).max(), np.abs(Z_inv(q) @ Z(q) - I3).max())
    record_property("max_err", err)
    assert err < 1e-13


def test_Z_dot_matches_central_differences(record_property, random_mrp):
    """Z_dot(q, q_dot) = (Z(q + h q_dot) - Z(q - h q_dot)) / 2h. Z is quadratic in q, so the central
    difference is exact up to round-off (eps |Z| / h with h = 1e-3). Measured 1.3e-12 relative to |Z_dot|;
    tolerance 1e-10 (~80x)."""
    rng = np.random.default_rng(105)
    q = random_mrp(rng, 1000)
    qd = rng.normal(size=(1000, 3))
    h = 1e-3
    fd = (Z(q + h * qd) - Z(q - h * qd)) / (2 * h)
    exact = Z_dot(q, qd)
    err = (np.abs(fd - exact).max(axis=(-1, -2)) / np.abs(exact).max(axis=(-1, -2))).max()
    record_property("max_err", err)
    assert err < 1e-10


def test_omega_to_qdot_and_back(record_property, random_mrp):
    """qdot_to_omega(q, omega_to_qdot(q, omega)) = omega and the reverse. Measured relative 6.2e-16;
    tolerance 1e-13 (~150x)."""
    rng = np.random.default_rng(106)
    q = random_mrp(rng, 1000)
    w = rng.normal(size=(1000, 3))
    qd = omega_to_qdot(q, w)
    err = max(
        (np.linalg.norm(qdot_to_omega(q, qd) - w, axis=-1) / np.linalg.norm(w, axis=-1)).max(),
        (np.linalg.norm(omega_to_qdot(q, qdot_to_omega(q, qd)) - qd, axis=-1)
         / np.linalg.norm(qd, axis=-1)).max(),
    )
    record_property("max_err", err)
    assert err < 1e-13


def test_Z_is_the_kinematics_of_mujoco_quaternions(record_property, random_mrp):
    """q_dot = Z(q) omega (eq. 19, omega in the body frame) equals the central difference of the MRP of
    the MuJoCo quaternion integrated by +-h omega (mju_quatIntegrate, body frame), h = 1e-5, on the
    branch of q. Measured 5.5e-10 relative to |q_dot| (O(h^2) truncation plus eps/h round-off);
    tolerance 3e-8 (~50x)."""
    rng = np.random.default_rng(107)
    q = random_mrp(rng, 300)
    w = rng.normal(size=(300, 3))
    h = 1e-5
    err = 0.0
    for qk, wk in zip(q, w, strict=True):
        ends = []
        for sign in (1.0, -1.0):
            quat = mrp_to_quat(qk)
            mujoco.mju_quatIntegrate(quat, wk, sign * h)
            ends.append(quat_to_mrp(quat, reference=qk))
        fd = (ends[0] - ends[1]) / (2 * h)
        exact = Z(qk) @ wk
        err = max(err, np.linalg.norm(fd - exact) / np.linalg.norm(exact))
    record_property("max_err", err)
    assert err < 3e-8


def test_mrp_to_rotation_matches_mujoco_and_pinocchio(record_property, random_mrp):
    """mrp_to_rotation(q) = mju_quat2Mat(mrp_to_quat(q)) (body to world) = Pinocchio's rotation of the
    same quaternion in xyzw order, on both branches. Measured 8.9e-16; tolerance 1e-13 (~100x)."""
    q = random_mrp(np.random.default_rng(108), 500)
    R = mrp_to_rotation(q)
    err = 0.0
    mat = np.empty(9)
    for qk, Rk in zip(q, R, strict=True):
        quat = mrp_to_quat(qk)
        mujoco.mju_quat2Mat(mat, quat)
        R_pin = pin.Quaternion(wxyz_to_xyzw(quat)).toRotationMatrix()
        err = max(err, np.abs(mat.reshape(3, 3) - Rk).max(), np.abs(R_pin - Rk).max())
    err = max(err, np.abs(mrp_to_rotation(shadow(q)) - R).max())
    record_property("max_err", err)
    assert err < 1e-13
    quat = mrp_to_quat(q)
    np.testing.assert_array_equal(xyzw_to_wxyz(wxyz_to_xyzw(quat)), quat)
    assert np.all(quat[:, 0] >= 0.0)

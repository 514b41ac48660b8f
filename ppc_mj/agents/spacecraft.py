"""The spacecraft kind of agent: attitude in MRP coordinates (P = 3, D = G = 0), the paper's case study.

Lagrangian attitude model in MRP coordinates (eq. 20), backed by Pinocchio.

The spacecraft MJCF is parsed by Pinocchio; its free-flyer body-frame dynamics give the inertia
(``crba``), the Coriolis term (``rnea``) and the body regressor (``computeJointTorqueRegressor``).
They are mapped to MRP coordinates through Z(q).

Parameters: theta are the six distinct entries of J in the order of ``THETA_NAMES`` (MJCF
``fullinertia`` order). Pinocchio stores them as [Ixx, Ixy, Iyy, Ixz, Iyz, Izz]; conversion happens
only in this module.

Coriolis matrix: we use the Christoffel-symbol C of M(q) = Z^-T J Z^-1, which is the unique C that is
symmetric in its two velocity arguments, C(q, a) b = C(q, b) a. It satisfies C(q, q_dot) q_dot = true
Coriolis term and skew-symmetry of M_dot - 2C (Property 2), so by polarisation
C(q, a) b = (Q(q, a + b) - Q(q, a - b)) / 4 with Q(q, x) = C(q, x) x, and Q's regressor is Pinocchio's.
(The paper's printed C of eq. (20) is wrong; see ``closed_form_coriolis`` for the corrected one.)

The corrected C of eq. (20), ``coriolis="paper"``, is another valid factorisation: the same C q_dot, a
different C v for v != q_dot, hence a different controller, since the controller evaluates C(x, x_dot) v_d.
Its regressor needs no polarisation: with b = Z^-1 v, a = Z^-1 (v_dot - Z_dot b) and w = Z^-1 q_dot,
M v_dot + C v = Z^-T (J a + b x J w), and J a, J w are Pinocchio body regressors at zero velocity.

The kind (``SpacecraftKind``): one free body ``spacecraft`` of ``models/spacecraft.xml`` with three body-frame
torque motors; x is the MRP of its attitude on the continuous branch, read from the free joint's quaternion,
x_dot = Z(x) omega_B; a generalised torque tau becomes the body torque u_B = Z(x)^T tau (tau = Z^-T u_B).
"""

from __future__ import annotations

from pathlib import Path

import numba
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..errors import ModelError
from ..maths.attitude import Array, Z_dot, Z_inv, omega_to_qdot, quat_to_mrp, skew
from ..maths.kernels import JIT, Z_entries, Z_inv_entries
from .base import AGENT_KINDS, MODELS_DIR, AgentKind, LagrangianModel

MODEL_PATH = MODELS_DIR / "spacecraft.xml"

THETA_NAMES: tuple[str, ...] = ("Jxx", "Jyy", "Jzz", "Jxy", "Jxz", "Jyz")
# The factorisations of C the model offers; the first (the paper's own, eq. 20 corrected) is the default.
CORIOLIS_FORMS: tuple[str, ...] = ("paper", "christoffel")
# Pinocchio dynamic parameters: [m, mcx, mcy, mcz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz].
_PIN_COLUMNS = np.array([4, 6, 9, 5, 7, 8])  # columns of Pinocchio's regressor in THETA_NAMES order


def inertia_from_theta(theta: ArrayLike) -> Array:
    """J (..., 3, 3) from theta (..., 6) in THETA_NAMES order."""
    t = np.asarray(theta, dtype=float)
    xx, yy, zz, xy, xz, yz = np.moveaxis(t, -1, 0)
    return np.stack(
        [np.stack([xx, xy, xz], -1), np.stack([xy, yy, yz], -1), np.stack([xz, yz, zz], -1)], -2
    )


def theta_from_inertia(J: ArrayLike) -> Array:
    """theta (..., 6) in THETA_NAMES order from J (..., 3, 3)."""
    J = np.asarray(J, dtype=float)
    return np.stack(
        [J[..., 0, 0], J[..., 1, 1], J[..., 2, 2], J[..., 0, 1], J[..., 0, 2], J[..., 1, 2]], -1
    )


MIN_MOMENT = 1e-9  # [kg m^2] smallest principal moment (MuJoCo refuses near-singular inertias)
MIN_MOMENT_RATIO = 1e-9  # of the largest one


def check_inertia(theta: ArrayLike, where: str = "inertia") -> Array:
    """Reject an inertia that is not a physical rigid body (symmetric positive definite with
    principal moments obeying the triangle inequality), before MuJoCo or Pinocchio see it."""
    t = np.asarray(theta, dtype=float)
    if t.shape != (6,) or not np.all(np.isfinite(t)):
        raise ModelError(f"{where}: expected six finite numbers {THETA_NAMES}, got {t.tolist()}")
    eig = np.linalg.eigvalsh(inertia_from_theta(t))
    if eig[0] <= max(MIN_MOMENT, MIN_MOMENT_RATIO * eig[2]):
        raise ModelError(
            f"{where}: J is not positive definite (principal moments {np.round(eig, 6).tolist()}; the smallest "
            f"must exceed {MIN_MOMENT:g} kg m^2 and {MIN_MOMENT_RATIO:g} of the largest); make the diagonal "
            "dominate the products of inertia"
        )
    if eig[0] + eig[1] < eig[2] * (1.0 - 1e-12):
        raise ModelError(
            f"{where}: principal moments {np.round(eig, 6).tolist()} violate the triangle inequality "
            f"(I1 + I2 >= I3 for a rigid body); raise the two smaller moments"
        )
    return t


DEFAULT_MASS = 10.0  # [kg]; rotational dynamics do not depend on it (the free body's translation does)
# A controller's model knows the structure of the dynamics, not the true inertia: the regressor does not depend
# on theta, so any valid inertia serves for the Pinocchio body.
NOMINAL_THETA = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])


class AttitudeModel(LagrangianModel):
    """M(q), C(q, q_dot) and the regressor Y(q, q_dot, v, v_dot) of eq. (20), batched over agents; no friction
    and no gravity (D = G = 0).

    Body-frame dynamics of a free body do not depend on its configuration, so every call evaluates
    Pinocchio at the neutral configuration with the body-frame velocity and acceleration that the MRP
    arguments map to. One single-body Pinocchio model is reused for all agents (a model with N bodies
    would allocate nv^3).
    """

    P = 3
    theta_names = THETA_NAMES

    def __init__(self, theta: ArrayLike, mass: float = DEFAULT_MASS, path: Path = MODEL_PATH) -> None:
        self.pin_model = pin.buildModelFromMJCF(str(path))
        self.pin_model.gravity = pin.Motion.Zero()
        self.pin_data = self.pin_model.createData()
        self.set_parameters(theta, mass)
        self._q0 = pin.neutral(self.pin_model)

    def set_parameters(self, theta: ArrayLike, mass: float) -> None:
        """Set the true inertia (THETA_NAMES order) and mass of the Pinocchio body."""
        theta = check_inertia(theta)
        self.theta = theta
        self.mass = float(mass)
        body = self.pin_model.joints[-1].id
        self.pin_model.inertias[body] = pin.Inertia(self.mass, np.zeros(3), inertia_from_theta(theta))

    # --- body frame (Pinocchio) ---------------------------------------------------------------
    def body_regressor(self, omega: ArrayLike, alpha: ArrayLike) -> Array:
        """Rows of Pinocchio's joint-torque regressor for the rotation: R(omega, alpha) theta =
        J alpha + omega x J omega, shape (N, 3, 6)."""
        omega = np.atleast_2d(np.asarray(omega, dtype=float))
        va = np.zeros((2, len(omega), 6))  # the free-flyer velocities and accelerations, angular part
        va[0, :, 3:] = omega
        va[1, :, 3:] = alpha
        m, d, q0, regressor = self.pin_model, self.pin_data, self._q0, pin.computeJointTorqueRegressor
        full = np.stack([regressor(m, d, q0, v6, a6) for v6, a6 in zip(*map(list, va), strict=True)])
        return full[:, 3:, _PIN_COLUMNS]

    def body_inertia(self) -> Array:
        """J from Pinocchio's composite-rigid-body algorithm (angular block of the 6x6 inertia)."""
        return pin.crba(self.pin_model, self.pin_data, self._q0)[3:, 3:].copy()

    # --- MRP coordinates ----------------------------------------------------------------------
    def mass_matrix(self, q: ArrayLike) -> Array:
        """M(q) = Z^-T J Z^-1 of eq. (20), shape (N, 3, 3)."""
        Zi = Z_inv(q)
        return np.swapaxes(Zi, -1, -2) @ self.body_inertia() @ Zi

    def _coriolis_regressor(self, q: Array, x: Array, accel: Array, Zi: Array) -> Array:
        """Regressor of Z^T-mapped body dynamics at MRP rate x plus MRP acceleration term:
        Q(q, x) + M(q) accel = Z^-T (J alpha + omega x J omega), with Zi = Z^-1(q)."""
        omega = np.einsum("...ij,...j->...i", Zi, x)
        # q_ddot = accel  =>  omega_dot = Z^-1 (accel - Z_dot omega)
        alpha = np.einsum(
            "...ij,...j->...i", Zi, accel - np.einsum("...ij,...j->...i", Z_dot(q, x), omega)
        )
        R = self.body_regressor(omega.reshape(-1, 3), alpha.reshape(-1, 3))
        return np.swapaxes(Zi, -1, -2) @ R.reshape(omega.shape[:-1] + (3, 6))

    def _paper_regressor(self, q: Array, qd: Array, v: Array, vd: Array) -> Array:
        """Corrected eq. (20): Y theta = M v_dot + C v = Z^-T (J a + b x J w), b = Z^-1 v,
        a = Z^-1 (v_dot - Z_dot b), w = Z^-1 q_dot; J a and J w from one Pinocchio batch of 2N."""
        Zi, b, a, w = _paper_frame(q, qd, v, vd)
        # At zero body rate the body regressor is R(0, alpha) theta = J alpha, linear in alpha.
        Ja, Jw = self.body_regressor(np.zeros((2 * len(q), 3)), np.concatenate([a, w])).reshape(2, -1, 3, 6)
        return np.swapaxes(Zi, -1, -2) @ (Ja + skew(b) @ Jw)

    def regressor(self, q: ArrayLike, q_dot: ArrayLike, v: ArrayLike, v_dot: ArrayLike,
                  coriolis: str = "christoffel") -> Array:
        """Property 1 with four arguments: Y(q, q_dot, v, v_dot) theta = M(q) v_dot + C(q, q_dot) v,
        shape (N, 3, 6), with C the Christoffel C or the corrected C of eq. (20) (``coriolis="paper"``)."""
        q, qd, v, vd = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, q_dot, v, v_dot))
        if _coriolis_form(coriolis) == "paper":
            return self._paper_regressor(q, qd, v, vd)
        # Polarisation of the quadratic Coriolis term; M v_dot is split evenly across both halves, which
        # go through one batch of 2N (one NumPy call per step, not two).
        n = len(q)
        q2 = np.broadcast_to(q, (2,) + q.shape)
        both = self._coriolis_regressor(q2, np.stack([qd + v, qd - v]), np.stack([2.0 * vd, -2.0 * vd]),
                                        np.broadcast_to(Z_inv(q), (2, n, 3, 3)))
        return 0.25 * (both[0] - both[1])

    def coriolis_matrix(self, q: ArrayLike, q_dot: ArrayLike, coriolis: str = "christoffel") -> Array:
        """C(q, q_dot) of eq. (20) (Christoffel symbols, or the corrected paper form), shape (N, 3, 3):
        column k is Y(q, q_dot, e_k, 0) theta."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        qd = np.atleast_2d(np.asarray(q_dot, dtype=float))
        zero = np.zeros_like(q)
        cols = [
            self.regressor(q, qd, np.broadcast_to(e, q.shape), zero, coriolis) @ self.theta for e in np.eye(3)
        ]
        return np.stack(cols, axis=-1)

    def gravity(self, q: ArrayLike) -> Array:
        """G = 0: no gravity acts on the attitude (the gravity gradient is a disturbance the model does not know)."""
        return np.zeros(np.shape(np.atleast_2d(q)))

    def friction(self, q_dot: ArrayLike) -> Array:
        """D = 0: a free body in space has no viscous friction."""
        return np.zeros(np.shape(np.atleast_2d(q_dot)))

    def forward_dynamics(self, q: ArrayLike, q_dot: ArrayLike, tau: ArrayLike) -> Array:
        """q_ddot = M^-1 (tau - C q_dot) of eq. (20)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        qd = np.atleast_2d(np.asarray(q_dot, dtype=float))
        coriolis = self.regressor(q, qd, qd, np.zeros_like(q)) @ self.theta
        rhs = np.asarray(tau, dtype=float) - coriolis
        # Explicit trailing axis: NumPy 2 treats a 2-D right-hand side as a matrix, not a stack of vectors.
        return np.linalg.solve(self.mass_matrix(q), rhs[..., None])[..., 0]

    def regressor_tensors(self) -> tuple[Array, Array]:
        """Exact tensors of the body regressor, extracted from Pinocchio on basis vectors:
        R(omega, alpha) = sum_l alpha_l L[l] + sum_{l,m} omega_l omega_m G[l, m] (G symmetric).
        For compiled backends that cannot call Pinocchio."""
        E = np.eye(3)
        zero = np.zeros((1, 3))
        L = np.stack([self.body_regressor(zero, e[None])[0] for e in E])
        diag = np.stack([self.body_regressor(e[None], zero)[0] for e in E])
        G = np.zeros((3, 3, 3, 6))
        for i in range(3):
            G[i, i] = diag[i]
            for j in range(i + 1, 3):
                both = self.body_regressor((E[i] + E[j])[None], zero)[0]
                G[i, j] = G[j, i] = 0.5 * (both - diag[i] - diag[j])
        return L, G

    def paper_regressor_tensors(self) -> tuple[Array, Array]:
        """Exact tensors of the corrected eq. (20)'s body regressor, from Pinocchio at zero velocity:
        J a + b x J w = (sum_l a_l L[l] + sum_{l,m} b_l w_m K[l, m]) theta, K[l, m] = S(e_l) L[m]."""
        L = self.body_regressor(np.zeros((3, 3)), np.eye(3))  # R(0, e_l) theta = J e_l
        return L, np.einsum("lij,mjk->lmik", skew(np.eye(3)), L)


def _coriolis_form(coriolis: str) -> str:
    if coriolis not in CORIOLIS_FORMS:
        raise ModelError(f"coriolis must be one of {CORIOLIS_FORMS}, got {coriolis!r}")
    return coriolis


def regressor_from_tensors(tensors: tuple[Array, Array], q: ArrayLike, q_dot: ArrayLike, v: ArrayLike,
                           v_dot: ArrayLike, coriolis: str = "christoffel") -> Array:
    """Y(q, q_dot, v, v_dot) of Property 1 from extracted tensors, NumPy only (the compiled backends'
    reference): ``tensors`` is ``regressor_tensors()`` (L, G) for the Christoffel C, evaluated by
    polarisation as in ``AttitudeModel.regressor``, or ``paper_regressor_tensors()`` (L, K) for the
    corrected eq. (20)."""
    q, qd, v, vd = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, q_dot, v, v_dot))
    L, quadratic = tensors
    Zi = Z_inv(q)

    def mv(A: Array, x: Array) -> Array:
        return np.einsum("...ij,...j->...i", A, x)

    if _coriolis_form(coriolis) == "paper":
        _, b, a, w = _paper_frame(q, qd, v, vd)
        R = np.einsum("nl,lij->nij", a, L) + np.einsum("nl,nm,lmij->nij", b, w, quadratic)
        return np.swapaxes(Zi, -1, -2) @ R

    def half(x: Array, accel: Array) -> Array:  # Z^-T R(omega, alpha) at MRP rate x, acceleration accel
        omega = mv(Zi, x)
        alpha = mv(Zi, accel - mv(Z_dot(q, x), omega))
        R = np.einsum("nl,lij->nij", alpha, L) + np.einsum("nl,nm,lmij->nij", omega, omega, quadratic)
        return np.swapaxes(Zi, -1, -2) @ R

    return 0.25 * (half(qd + v, 2.0 * vd) - half(qd - v, -2.0 * vd))


def _paper_frame(q: Array, qd: Array, v: Array, vd: Array) -> tuple[Array, Array, Array, Array]:
    """The body-frame arguments of the corrected eq. (20): Z^-1, b = Z^-1 v, a = Z^-1 (v_dot - Z_dot b) and
    w = Z^-1 q_dot (the closed form below writes them out again, as an independent check)."""
    Zi = Z_inv(q)
    b = np.einsum("...ij,...j->...i", Zi, v)
    a = np.einsum("...ij,...j->...i", Zi, vd - np.einsum("...ij,...j->...i", Z_dot(q, qd), b))
    return Zi, b, a, np.einsum("...ij,...j->...i", Zi, qd)


def closed_form_mass_matrix(q: ArrayLike, J: ArrayLike) -> Array:
    """Eq. (20): M(q) = Z^-T J Z^-1, written out independently of Pinocchio."""
    Zi = Z_inv(q)
    return np.swapaxes(Zi, -1, -2) @ np.asarray(J) @ Zi


def closed_form_coriolis(q: ArrayLike, q_dot: ArrayLike, J: ArrayLike) -> Array:
    """Corrected eq. (20): C = -Z^-T J Z^-1 Z_dot Z^-1 - Z^-T S(J omega) Z^-1, omega = Z^-1 q_dot."""
    q = np.asarray(q, dtype=float)
    Zi = Z_inv(q)
    ZiT = np.swapaxes(Zi, -1, -2)
    J = np.asarray(J)
    omega = np.einsum("...ij,...j->...i", Zi, q_dot)
    return -ZiT @ J @ Zi @ Z_dot(q, q_dot) @ Zi - ZiT @ skew(np.einsum("ij,...j->...i", J, omega)) @ Zi


def closed_form_paper_regressor(q: ArrayLike, q_dot: ArrayLike, v: ArrayLike, v_dot: ArrayLike) -> Array:
    """Corrected eq. (20) written out without Pinocchio: Y theta = Z^-T (J a + b x J w) with J x = E(x) theta
    (E(x) the 3x6 map in THETA_NAMES order), b = Z^-1 v, a = Z^-1 (v_dot - Z_dot b), w = Z^-1 q_dot."""
    q = np.asarray(q, dtype=float)
    Zi = Z_inv(q)

    def E(x: Array) -> Array:  # J x = E(x) theta for theta = (Jxx, Jyy, Jzz, Jxy, Jxz, Jyz)
        x0, x1, x2 = np.moveaxis(x, -1, 0)
        o = np.zeros_like(x0)
        return np.stack([np.stack([x0, o, o, x1, x2, o], -1), np.stack([o, x1, o, x0, o, x2], -1),
                         np.stack([o, o, x2, o, x0, x1], -1)], -2)

    b = np.einsum("...ij,...j->...i", Zi, v)
    a = np.einsum("...ij,...j->...i", Zi, np.asarray(v_dot) - np.einsum("...ij,...j->...i", Z_dot(q, q_dot), b))
    w = np.einsum("...ij,...j->...i", Zi, q_dot)
    return np.swapaxes(Zi, -1, -2) @ (E(a) + skew(b) @ E(w))


# --- the kind ---------------------------------------------------------------------------------------------
@numba.njit(inline="always", **JIT)
def store_coordinate_map(zi: tuple, A: Array, i: int) -> None:
    """Row i of A from the entries of Z^-1 (row-major, ``kernels.Z_inv_entries``)."""
    for r in range(3):
        for c in range(3):
            A[i, r, c] = zi[3 * r + c]


@numba.njit(inline="always", **JIT)
def coordinate_map_into(x: Array, A: Array) -> None:
    """A = Z(x)^-1 (N, 3, 3): the regressor factors as Y = A^T Rb with Rb its body-frame part (``ppc_law``)."""
    for i in range(x.shape[0]):
        store_coordinate_map(Z_inv_entries(Z_entries(x[i, 0], x[i, 1], x[i, 2]), x[i, 0], x[i, 1], x[i, 2]), A, i)


@numba.njit(inline="always", **JIT)
def body_torque_into(x: Array, tau: Array, u_B: Array) -> None:
    """u_B = Z(x)^T tau (tau = Z^-T u_B of eq. 20): the body torque that applies the MRP torque tau, (N, 3)."""
    for i in range(x.shape[0]):
        z = Z_entries(x[i, 0], x[i, 1], x[i, 2])
        t0, t1, t2 = tau[i, 0], tau[i, 1], tau[i, 2]
        u_B[i, 0] = z[0] * t0 + z[3] * t1 + z[6] * t2
        u_B[i, 1] = z[1] * t0 + z[4] * t1 + z[7] * t2
        u_B[i, 2] = z[2] * t0 + z[5] * t1 + z[8] * t2


@AGENT_KINDS.register("spacecraft")
class SpacecraftKind(AgentKind):
    """The spacecraft of ``models/spacecraft.xml``: a free body, x its MRP (module docstring)."""

    name = "spacecraft"
    mjcf = MODEL_PATH
    root = "spacecraft"
    P = 3
    coordinate_names = ("axis x", "axis y", "axis z")
    theta_names = THETA_NAMES
    command = "u_B"  # its controllers return the body torque

    def __init__(self, mass: float = DEFAULT_MASS) -> None:
        self.mass = float(mass)

    def describe(self) -> str:
        """What the agents are, for messages."""
        return "a spacecraft's MRP (x, y, z)"

    def structure(self) -> AttitudeModel:
        """A controller's model: the attitude model with a unit inertia (its regressor does not depend on it)."""
        return AttitudeModel(NOMINAL_THETA)

    def model(self, theta: ArrayLike | None = None) -> AttitudeModel:
        """The attitude model with inertia ``theta`` (THETA_NAMES order); the spacecraft has no true inertia
        of its own (the scenario gives it), so ``theta`` is required."""
        if theta is None:
            raise ModelError("spacecraft: the inertia is the scenario's (spacecraft.inertia); give theta")
        return AttitudeModel(theta, self.mass)

    def state(self, qpos: ArrayLike, qvel: ArrayLike, reference: ArrayLike | None = None) -> tuple[Array, Array]:
        """x: the MRP of the free joint's quaternion (qpos[:, 3:7], wxyz) on the branch nearest ``reference``;
        x_dot = Z(x) omega_B with the body rate qvel[:, 3:6]."""
        qpos, qvel = np.atleast_2d(np.asarray(qpos, dtype=float)), np.atleast_2d(np.asarray(qvel, dtype=float))
        x = quat_to_mrp(qpos[:, 3:7], reference)
        return x, omega_to_qdot(x, qvel[:, 3:6])

    @staticmethod
    def actuator_commands(x: ArrayLike, tau: ArrayLike) -> Array:
        """The three body-frame torque motors' controls: u_B = Z(x)^T tau."""
        x, tau = (np.ascontiguousarray(np.atleast_2d(a), dtype=float) for a in (x, tau))
        u_B = np.empty_like(tau)
        body_torque_into(x, tau, u_B)
        return u_B

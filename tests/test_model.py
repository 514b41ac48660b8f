"""The Pinocchio-backed MRP attitude model (eq. 20) against closed forms written out independently.

Errors are relative to the size of the compared quantity unless a docstring says otherwise; each
tolerance is the largest error measured on these seeds times a stated margin (recorded as the
``max_err`` property).
"""

from __future__ import annotations

import numpy as np
import pytest

from ppc_mj.errors import ModelError
from ppc_mj.maths.attitude import Z_dot, Z_inv, skew
from ppc_mj.maths.model import (
    THETA_NAMES,
    AttitudeModel,
    check_inertia,
    closed_form_coriolis,
    closed_form_mass_matrix,
    closed_form_paper_regressor,
    inertia_from_theta,
    regressor_from_tensors,
    theta_from_inertia,
)

# An asymmetric inertia with products of inertia, different from the paper's (THETA_NAMES order).
ASYM_THETA = np.array([2.0, 3.0, 4.0, 0.3, -0.2, 0.4])


def _mv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...j->...i", A, x)


def _T(A: np.ndarray) -> np.ndarray:
    return np.swapaxes(A, -1, -2)


def _ratio(a: np.ndarray, b: np.ndarray) -> float:
    """Largest per-agent |a| / |b| (Frobenius or Euclidean norm over the axes after the first)."""
    axes = tuple(range(1, a.ndim))
    return float((np.sqrt((a**2).sum(axis=axes)) / np.sqrt((b**2).sum(axis=axes))).max())


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """Largest per-agent relative error |a - b| / |b|."""
    return _ratio(a - b, b)


def _states(rng: np.random.Generator, random_mrp, n: int) -> tuple[np.ndarray, ...]:
    """Random (q, q_dot, v, v_dot) of n agents, |q| up to 3."""
    return random_mrp(rng, n), *rng.normal(size=(3, n, 3))


def euler_coriolis(q: np.ndarray, q_dot: np.ndarray, J: np.ndarray) -> np.ndarray:
    """The true Coriolis term from Euler's equation J w_dot + w x J w = u with q_ddot = 0:
    w = Z^-1 q_dot, w_dot = -Z^-1 Z_dot w, so C q_dot = Z^-T (-J Z^-1 Z_dot w + w x J w)."""
    Zi = Z_inv(q)
    w = _mv(Zi, q_dot)
    u = -_mv(J @ Zi @ Z_dot(q, q_dot), w) + np.cross(w, _mv(J, w))
    return _mv(_T(Zi), u)


def christoffel_coriolis(q: np.ndarray, q_dot: np.ndarray, J: np.ndarray) -> np.ndarray:
    """C(q, q_dot) of the Christoffel symbols of M = Z^-T J Z^-1, from the exact derivative of M
    (dM[d] = -A^T J Z^-1 - Z^-T J A, A = Z^-1 Z_dot(q, d) Z^-1):
    C_ij = 1/2 sum_k (dM_ij/dq_k q_dot_k + dM_ik/dq_j q_dot_k - dM_jk/dq_i q_dot_k)."""
    Zi = Z_inv(q)

    def dM(d: np.ndarray) -> np.ndarray:
        A = Zi @ Z_dot(q, d) @ Zi
        return -_T(A) @ J @ Zi - _T(Zi) @ J @ A

    dMk = np.stack([dM(np.broadcast_to(e, q.shape)) for e in np.eye(3)], axis=-1)  # [..., i, j, k]
    term1 = np.einsum("...ijk,...k->...ij", dMk, q_dot)
    term2 = np.einsum("...ikj,...k->...ij", dMk, q_dot)
    term3 = np.einsum("...jki,...k->...ij", dMk, q_dot)
    return 0.5 * (term1 + term2 - term3)


def paper_printed_coriolis(q: np.ndarray, q_dot: np.ndarray, J: np.ndarray) -> np.ndarray:
    """Eq. (20) as printed: C = -Z^-T J Z^-1 Z_dot Z^-1 - Z^-T S(q) J Z^-1 (wrong second term)."""
    Zi = Z_inv(q)
    return -_T(Zi) @ J @ Zi @ Z_dot(q, q_dot) @ Zi - _T(Zi) @ skew(q) @ J @ Zi


def _M_dot(q: np.ndarray, q_dot: np.ndarray, J: np.ndarray, h: float = 1e-4) -> np.ndarray:
    """M_dot along the flow q(t) = q + t q_dot by the fourth-order central difference
    (8 (M(+h) - M(-h)) - (M(+2h) - M(-2h))) / 12h; truncation O(h^4), round-off O(eps / h)."""

    def M(t: float) -> np.ndarray:
        return closed_form_mass_matrix(q + t * q_dot, J)

    return (8.0 * (M(h) - M(-h)) - (M(2 * h) - M(-2 * h))) / (12.0 * h)


def _skew_residuals(q: np.ndarray, q_dot: np.ndarray, C: np.ndarray, J: np.ndarray) -> np.ndarray:
    """Per agent |N + N^T| / |M_dot| with N = M_dot - 2C (0 when N is skew-symmetric)."""
    M_dot = _M_dot(q, q_dot, J)
    N = M_dot - 2.0 * C
    return np.linalg.norm(N + _T(N), axis=(-2, -1)) / np.linalg.norm(M_dot, axis=(-2, -1))


def test_pinocchio_inertia_is_the_given_J(record_property):
    """crba's angular block equals the J given (paper and asymmetric inertia), and theta <-> J in
    THETA_NAMES order round-trips. Measured 0 (exact); tolerance 1e-14."""
    err = 0.0
    for theta in (np.array([4.0, 3.5, 4.5, 0.5, 0.25, 0.35]), ASYM_THETA):
        J = inertia_from_theta(theta)
        err = max(err, np.abs(AttitudeModel(theta).body_inertia() - J).max())
        np.testing.assert_array_equal(theta_from_inertia(J), theta)
        assert J[0, 1] == theta[THETA_NAMES.index("Jxy")] and J[1, 2] == theta[THETA_NAMES.index("Jyz")]
    record_property("max_err", err)
    assert err < 1e-14


def test_mass_matrix_matches_closed_form(record_property, model, J, random_mrp):
    """AttitudeModel.mass_matrix(q) = Z^-T J Z^-1 (closed_form_mass_matrix), 200 agents batched, |q| up
    to 3. Measured 0 (the same arithmetic); tolerance 1e-13."""
    q = random_mrp(np.random.default_rng(201), 200)
    err = _rel(model.mass_matrix(q), closed_form_mass_matrix(q, J))
    record_property("max_err", err)
    assert err < 1e-13


def test_mass_matrix_is_symmetric_positive_definite(record_property, model, J, random_mrp):
    """M(q) = M(q)^T to round-off and its eigenvalues lie in [lmin(J), lmax(J)] / sigma(Z)^2 with
    sigma(Z) = (1 + |q|^2) / 4 for every singular value of Z. Measured asymmetry 1.7e-16 relative;
    tolerance 1e-14 (~60x); eigenvalue bounds to 1e-12 relative."""
    q = random_mrp(np.random.default_rng(202), 500)
    M = model.mass_matrix(q)
    err = _ratio(M - _T(M), M)
    record_property("max_err", err)
    assert err < 1e-14
    eig = np.linalg.eigvalsh(M)
    sigma2 = ((1.0 + (q**2).sum(-1)) / 4.0) ** 2
    eig_J = np.linalg.eigvalsh(J)
    assert np.all(eig[:, 0] > 0.0)
    assert np.all(eig[:, 0] * sigma2 > eig_J[0] * (1 - 1e-12))
    assert np.all(eig[:, -1] * sigma2 < eig_J[-1] * (1 + 1e-12))
    np.linalg.cholesky(M)


def test_coriolis_term_matches_closed_form_and_euler(record_property, model, J, random_mrp):
    """C(q, q_dot) q_dot of the model (Christoffel C) = closed_form_coriolis (corrected eq. 20) q_dot =
    the Coriolis term of Euler's equation mapped by Z^-T, and = Y(q, q_dot, q_dot, 0) theta; 200 agents.
    The matrices themselves differ (different but valid C). Measured relative 4.4e-15; tolerance 4e-13
    (~90x)."""
    rng = np.random.default_rng(203)
    q, qd, _, _ = _states(rng, random_mrp, 200)
    truth = euler_coriolis(q, qd, J)
    C_model = model.coriolis_matrix(q, qd)
    C_closed = closed_form_coriolis(q, qd, J)
    err = max(
        _rel(_mv(C_model, qd), truth),
        _rel(_mv(C_closed, qd), truth),
        _rel(model.regressor(q, qd, qd, np.zeros_like(q)) @ model.theta, truth),
    )
    record_property("max_err", err)
    assert err < 4e-13
    assert _rel(C_model, C_closed) > 1e-3  # two different factorisations of the same Coriolis term


def test_regressor_is_M_vdot_plus_C_v(record_property, model, J, random_mrp):
    """Property 1 with four arguments: Y(q, q_dot, v, v_dot) theta = M(q) v_dot + C(q, q_dot) v for random
    (q, q_dot, v, v_dot), 200 agents batched, with C the Christoffel C of M written out from the exact
    dM/dq (independent of Pinocchio); the model's coriolis_matrix is that C. Y does not depend on the
    model's own theta. Measured relative 1.9e-15; tolerance 1e-13 (~50x)."""
    rng = np.random.default_rng(204)
    q, qd, v, vd = _states(rng, random_mrp, 200)
    Y = model.regressor(q, qd, v, vd)
    assert Y.shape == (200, 3, 6)
    C = christoffel_coriolis(q, qd, J)
    truth = _mv(closed_form_mass_matrix(q, J), vd) + _mv(C, v)
    err = max(_rel(Y @ model.theta, truth), _rel(model.coriolis_matrix(q, qd), C))
    record_property("max_err", err)
    assert err < 1e-13
    Y_other = AttitudeModel(ASYM_THETA).regressor(q, qd, v, vd)
    assert _rel(Y_other, Y) < 1e-14
    # The Christoffel C is symmetric in its velocity arguments: C(q, a) b = C(q, b) a.
    assert _rel(_mv(christoffel_coriolis(q, v, J), qd), _mv(C, v)) < 1e-13


@pytest.mark.parametrize("which", ["model", "model_paper", "closed_form"])
def test_M_dot_minus_2C_is_skew(record_property, model, J, random_mrp, which):
    """Property 2: M_dot - 2C is skew-symmetric, M_dot by central differences of M along the flow
    (fourth-order stencil, h = 1e-4), for the model's Christoffel C, the model's paper-form C and
    closed_form_coriolis; 200 agents. Measured |N + N^T| / |M_dot|: 7.8e-11 for all three, all
    finite-difference error (6e-9 at h = 1e-3, 4e-10 at h = 1e-5; the second-order stencil gives 7e-7 at
    h = 1e-4); tolerance 5e-9 (~60x)."""
    rng = np.random.default_rng(205)
    q, qd, _, _ = _states(rng, random_mrp, 200)
    C = closed_form_coriolis(q, qd, J) if which == "closed_form" else model.coriolis_matrix(
        q, qd, "paper" if which == "model_paper" else "christoffel")
    err = float(_skew_residuals(q, qd, C, J).max())
    record_property("max_err", err)
    assert err < 5e-9


def test_paper_printed_coriolis_is_wrong(record_property, J, random_mrp):
    """Regression for erratum 1: the C printed in eq. (20), second term -Z^-T S(q) J Z^-1, fails both
    identities that the corrected C meets, on each of 200 random states: C q_dot = true Coriolis term
    (measured relative error >= 3.3e-2, median 0.97; required > 1e-2 everywhere, median > 0.3) and
    skew-symmetry of M_dot - 2C (residual >= 2.6e-2, median 0.52, against <= 8e-11 for a valid C; required
    > 1e-2 everywhere). The smallest errors are at |q| ~ 0.06, where S(q) nearly vanishes."""
    rng = np.random.default_rng(205)
    q, qd, _, _ = _states(rng, random_mrp, 200)
    C = paper_printed_coriolis(q, qd, J)
    truth = euler_coriolis(q, qd, J)
    coriolis_err = np.linalg.norm(_mv(C, qd) - truth, axis=-1) / np.linalg.norm(truth, axis=-1)
    skew_err = _skew_residuals(q, qd, C, J)
    record_property("min_err", float(coriolis_err.min()))
    record_property("median_err", float(np.median(coriolis_err)))
    record_property("min_skew_residual", float(skew_err.min()))
    record_property("median_skew_residual", float(np.median(skew_err)))
    assert coriolis_err.min() > 1e-2 and np.median(coriolis_err) > 0.3
    assert skew_err.min() > 1e-2


def test_regressor_tensors_reproduce_body_regressor(record_property, model):
    """regressor_tensors: R(w, a) = sum_l a_l L[l] + sum_lm w_l w_m G[l, m] equals Pinocchio's body
    regressor for 200 random (w, a), and R theta = J a + w x J w. Measured 2.8e-15 relative; tolerance
    2e-13 (~70x)."""
    rng = np.random.default_rng(207)
    w, a = rng.normal(size=(2, 200, 3)) * 3.0
    L, G = model.regressor_tensors()
    assert L.shape == (3, 3, 6) and G.shape == (3, 3, 3, 6)
    np.testing.assert_array_equal(G, np.swapaxes(G, 0, 1))
    R = np.einsum("nl,lij->nij", a, L) + np.einsum("nl,nm,lmij->nij", w, w, G)
    R_pin = model.body_regressor(w, a)
    J = inertia_from_theta(model.theta)
    euler = _mv(J, a) + np.cross(w, _mv(J, w))
    err = max(_rel(R, R_pin), _rel(R_pin @ model.theta, euler))
    record_property("max_err", err)
    assert err < 2e-13


# --- the corrected eq. (20) factorisation ("paper") -------------------------------------------------
def test_paper_coriolis_is_the_corrected_eq_20(record_property, model, J, random_mrp):
    """coriolis_matrix(q, q_dot, "paper") = closed_form_coriolis (C = -Z^-T J Z^-1 Z_dot Z^-1
    - Z^-T S(J omega) Z^-1), and its C q_dot = the Coriolis term of Euler's equation mapped by Z^-T; 200
    agents, |q| up to 3. Measured relative 3.0e-16 (matrix) and 3.1e-15 (C q_dot); tolerance 1e-13
    (~30x)."""
    rng = np.random.default_rng(211)
    q, qd, _, _ = _states(rng, random_mrp, 200)
    C = model.coriolis_matrix(q, qd, "paper")
    err_matrix = _rel(C, closed_form_coriolis(q, qd, J))
    err_euler = _rel(_mv(C, qd), euler_coriolis(q, qd, J))
    record_property("max_err_matrix", err_matrix)
    record_property("max_err_euler", err_euler)
    assert max(err_matrix, err_euler) < 1e-13


def test_paper_regressor_is_M_vdot_plus_C_v(record_property, model, J, random_mrp):
    """Property 1 for the corrected eq. (20): Y(q, q_dot, v, v_dot, "paper") theta = M v_dot + C v with
    C = closed_form_coriolis, for random (q, q_dot, v, v_dot), 200 agents batched; Y equals
    closed_form_paper_regressor (J x written as E(x) theta, no Pinocchio) and does not depend on the model's
    own theta. Measured relative 1.2e-15 (identity) and 0 (closed form: Pinocchio's zero-velocity regressor
    is the same products); tolerance 1e-13."""
    rng = np.random.default_rng(212)
    q, qd, v, vd = _states(rng, random_mrp, 200)
    Y = model.regressor(q, qd, v, vd, coriolis="paper")
    assert Y.shape == (200, 3, 6)
    truth = _mv(closed_form_mass_matrix(q, J), vd) + _mv(closed_form_coriolis(q, qd, J), v)
    err = max(_rel(Y @ model.theta, truth), _rel(Y, closed_form_paper_regressor(q, qd, v, vd)))
    record_property("max_err", err)
    assert err < 1e-13
    assert _rel(AttitudeModel(ASYM_THETA).regressor(q, qd, v, vd, coriolis="paper"), Y) < 1e-14


def test_the_two_factorisations_agree_on_C_qdot_only(record_property, model, random_mrp):
    """Christoffel and paper C give the same C(q, q_dot) q_dot (measured relative 2.0e-15; tolerance
    1e-13) but different C(q, q_dot) v for v != q_dot: on 200 random states with v, q_dot ~ N(0, I) the
    relative difference |C_paper v - C_chr v| / |C_chr v| is at least 0.085, median 1.7 (required > 0.05
    everywhere, median > 0.5). The difference is (C_paper - C_chr)(q, q_dot) v, which vanishes at v = q_dot."""
    rng = np.random.default_rng(213)
    q, qd, v, _ = _states(rng, random_mrp, 200)
    C_chr = model.coriolis_matrix(q, qd)
    C_paper = model.coriolis_matrix(q, qd, "paper")
    same = _rel(_mv(C_paper, qd), _mv(C_chr, qd))
    diff = np.linalg.norm(_mv(C_paper - C_chr, v), axis=-1) / np.linalg.norm(_mv(C_chr, v), axis=-1)
    record_property("max_err_C_qdot", same)
    record_property("min_C_v_difference", float(diff.min()))
    record_property("median_C_v_difference", float(np.median(diff)))
    assert same < 1e-13
    assert diff.min() > 0.05 and np.median(diff) > 0.5


def test_default_regressor_is_the_christoffel_one(model, random_mrp):
    """The positional four-argument call (used across the package) is bit-identical to
    coriolis="christoffel"; an unknown factorisation name is refused."""
    q, qd, v, vd = _states(np.random.default_rng(214), random_mrp, 7)
    np.testing.assert_array_equal(model.regressor(q, qd, v, vd), model.regressor(q, qd, v, vd, coriolis="christoffel"))
    np.testing.assert_array_equal(model.coriolis_matrix(q, qd), model.coriolis_matrix(q, qd, "christoffel"))
    with pytest.raises(ModelError, match="coriolis must be one of"):
        model.regressor(q, qd, v, vd, coriolis="printed")


def test_paper_regressor_tensors_are_J_and_the_cross_product(record_property, model):
    """paper_regressor_tensors: sum_l a_l L[l] theta = J a and sum_lm b_l w_m K[l, m] theta = b x J w for
    200 random (a, b, w). Measured relative 3.8e-15; tolerance 5e-14 (~13x)."""
    rng = np.random.default_rng(215)
    a, b, w = rng.normal(size=(3, 200, 3)) * 3.0
    L, K = model.paper_regressor_tensors()
    assert L.shape == (3, 3, 6) and K.shape == (3, 3, 3, 6)
    J = inertia_from_theta(model.theta)
    err = max(_rel(np.einsum("nl,lij->nij", a, L) @ model.theta, _mv(J, a)),
              _rel(np.einsum("nl,nm,lmij->nij", b, w, K) @ model.theta, np.cross(b, _mv(J, w))))
    record_property("max_err", err)
    assert err < 5e-14


@pytest.mark.parametrize("coriolis", ["christoffel", "paper"])
def test_regressor_from_tensors_is_the_pinocchio_regressor(record_property, model, random_mrp, coriolis):
    """regressor_from_tensors (NumPy contraction of the extracted tensors, the compiled backends'
    reference) equals AttitudeModel.regressor for both factorisations on 200 random states, |q| up to 3.
    Measured relative 0 (christoffel) and 1.3e-16 (paper); tolerance 1e-13."""
    rng = np.random.default_rng(216)
    q, qd, v, vd = _states(rng, random_mrp, 200)
    tensors = model.paper_regressor_tensors() if coriolis == "paper" else model.regressor_tensors()
    err = _rel(regressor_from_tensors(tensors, q, qd, v, vd, coriolis), model.regressor(q, qd, v, vd, coriolis))
    record_property("max_err", err)
    assert err < 1e-13


@pytest.mark.parametrize("n", [1, 3, 5])
def test_forward_dynamics_solves_eq_20(record_property, model, J, random_mrp, n):
    """q_ddot = forward_dynamics(q, q_dot, tau) satisfies M q_ddot + C q_dot = tau per agent, for N = 1, 3
    (square batch: a 2-D right-hand side must not be taken for a matrix) and 5. Measured relative
    residual 5.5e-14 (N = 1); tolerance 5e-12 (~90x)."""
    rng = np.random.default_rng(208 + n)
    q, qd, tau, _ = _states(rng, random_mrp, n)
    qdd = model.forward_dynamics(q, qd, tau)
    assert qdd.shape == (n, 3)
    residual = _mv(closed_form_mass_matrix(q, J), qdd) + euler_coriolis(q, qd, J)
    err = _rel(residual, tau)
    record_property("max_err", err)
    assert err < 5e-12


@pytest.mark.parametrize(
    ("theta", "message"),
    [
        ([1.0, 1.0, 1.0, 2.0, 0.0, 0.0], "not positive definite"),
        ([-1.0, 2.0, 2.0, 0.0, 0.0, 0.0], "not positive definite"),
        ([1.0, 1.0, 3.0, 0.0, 0.0, 0.0], "triangle inequality"),
        ([4.0, 3.5, np.nan, 0.5, 0.25, 0.35], "six finite numbers"),
        ([4.0, 3.5, 4.5, np.inf, 0.25, 0.35], "six finite numbers"),
        ([4.0, 3.5, 4.5, 0.5, 0.25], "six finite numbers"),
    ],
)
def test_impossible_inertia_is_rejected(theta, message):
    """check_inertia and AttitudeModel raise ModelError naming the problem for an inertia that is not
    positive definite, violates the triangle inequality of principal moments, or is not six finite
    numbers."""
    with pytest.raises(ModelError, match=message):
        check_inertia(np.array(theta), "spacecraft.inertia")
    with pytest.raises(ModelError, match=f"^inertia: .*{message}"):
        AttitudeModel(np.array(theta))


def test_valid_inertias_are_accepted():
    """The paper's inertia, the asymmetric one and a thin rod limit (I1 + I2 = I3 exactly) pass."""
    for theta in ([4.0, 3.5, 4.5, 0.5, 0.25, 0.35], ASYM_THETA, [1.0, 2.0, 3.0, 0.0, 0.0, 0.0]):
        np.testing.assert_array_equal(check_inertia(np.array(theta)), theta)

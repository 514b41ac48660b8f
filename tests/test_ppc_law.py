"""Eqs. (7a)-(7d) as the compiled functions both PPC backends call, each against the equation written
out in NumPy here: (7a) as printed, its derivative by complex step, the envelope rho(t), and one
period of (7b)-(7d) for a given factored regressor Y = A^T Rb: the spacecraft's (A = Z^-1, Rb its body-frame
part) and, for x of any width P, a chain's (A = I)."""

from __future__ import annotations

import numpy as np
import pytest

from ppc_mj.agents.spacecraft import body_torque_into, coordinate_map_into
from ppc_mj.controllers.ppc_law import envelope_velocity_into, reference_velocity, torque_and_estimator_into
from ppc_mj.maths.attitude import Z, Z_inv


def _eq_7a(e, rho, kp):
    """v_d = -(2 k_p / rho) / (1 - xi^2) ln((1 + xi)/(1 - xi)), xi = e / rho."""
    xi = e / rho
    return -(2.0 * kp / rho) / (1.0 - xi**2) * np.log((1.0 + xi) / (1.0 - xi))


@pytest.mark.parametrize("kp", [0.5, 1.0, 3.0])
def test_reference_velocity_is_eq_7a(kp):
    rng = np.random.default_rng(0)
    rho = rng.uniform(0.02, 2.0, size=(50, 3))
    e = rho * rng.uniform(-0.995, 0.995, size=rho.shape)
    xi, v_d, _ = reference_velocity(e, rng.normal(size=e.shape), rho, -rng.uniform(size=e.shape), kp)
    np.testing.assert_allclose(xi, e / rho, rtol=1e-15)
    np.testing.assert_allclose(v_d, _eq_7a(e, rho, kp), rtol=1e-12)
    assert np.all(np.sign(v_d) == -np.sign(e))  # it always points back into the envelope


def test_v_d_is_odd_and_grows_without_bound_at_the_envelope():
    rho = np.full(4, 0.5)
    e = np.array([0.1, 0.3, 0.45, 0.4999])
    _, up, _ = reference_velocity(e, 0 * e, rho, 0 * e, 1.0)
    _, down, _ = reference_velocity(-e, 0 * e, rho, 0 * e, 1.0)
    np.testing.assert_allclose(down, -up, rtol=1e-15)
    assert np.all(np.diff(np.abs(up)) > 0) and abs(up[-1]) > 1e4


def test_v_d_dot_is_the_exact_time_derivative_by_complex_step():
    """Im v_d(e + i h e_dot, rho + i h rho_dot) / h = d v_d / dt to rounding for an analytic v_d."""
    rng = np.random.default_rng(1)
    rho = rng.uniform(0.05, 2.0, size=(40, 3))
    e = rho * rng.uniform(-0.95, 0.95, size=rho.shape)
    e_dot, rho_dot = rng.normal(size=e.shape), -rng.uniform(0, 0.5, size=e.shape)
    h = 1e-30
    for kp in (0.7, 2.0):
        _, _, v_d_dot = reference_velocity(e, e_dot, rho, rho_dot, kp)
        cs = _eq_7a(e + 1j * h * e_dot, rho + 1j * h * rho_dot, kp).imag / h
        np.testing.assert_allclose(v_d_dot, cs, rtol=1e-10, atol=1e-12 * np.abs(cs).max())


def _envelope_case(seed: int, n: int = 5, p: int = 3):
    rng = np.random.default_rng(seed)
    span = rng.uniform(0.5, 2.0, size=(n, p))
    e = span * rng.uniform(-0.8, 0.8, size=(n, p))
    e_dot = rng.normal(size=(n, p))
    outs = [np.zeros((n, p)) for _ in range(4)]
    return e, e_dot, span, outs


@pytest.mark.parametrize("p", [1, 2, 3, 6])
@pytest.mark.parametrize("t", [0.0, 0.7, 12.0])
def test_envelope_velocity_into_is_the_envelope_and_eq_7a(t, p):
    """For x of width P = 1, 2, 3 (the spacecraft) and 6."""
    e, e_dot, span, (rho, xi, v_d, v_d_dot) = _envelope_case(2, p=p)
    rho_inf, decay, kp = 0.05, 0.16, 1.3
    e = e * np.exp(-decay * t)  # keep |xi| < 1 as the envelope shrinks
    worst, xi_worst, best = envelope_velocity_into(e, e_dot, span, rho_inf, decay, t, kp, rho, xi, v_d, v_d_dot)
    rho_ref = span * np.exp(-decay * t) + rho_inf
    rho_dot_ref = -decay * span * np.exp(-decay * t)
    np.testing.assert_allclose(rho, rho_ref, rtol=1e-15)
    ref = reference_velocity(e, e_dot, rho_ref, rho_dot_ref, kp)
    for got, want in zip((xi, v_d, v_d_dot), ref, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)
    assert worst == int(np.argmax(np.abs(xi)))
    assert xi_worst == xi.flat[worst] and best == np.max(np.abs(xi))


def test_envelope_velocity_into_reports_the_first_nan_as_numpy_argmax_does():
    e, e_dot, span, (rho, xi, v_d, v_d_dot) = _envelope_case(3)
    e[1, 2] = e[3, 0] = np.nan
    e[4, 1] = 0.99 * (span[4, 1] + 0.01)  # a larger |xi| after the NaN
    worst, xi_worst, _ = envelope_velocity_into(e, e_dot, span, 0.01, 0.1, 0.0, 1.0, rho, xi, v_d, v_d_dot)
    assert worst == int(np.argmax(np.abs(xi))) == 3 * 1 + 2
    assert np.isnan(xi_worst)


@pytest.mark.parametrize("p", [2, 3, 6])
def test_a_breach_gives_a_nan_velocity_and_is_the_worst(p):
    """The flat index of the worst entry is P i + j for x of width P."""
    e, e_dot, span, (rho, xi, v_d, v_d_dot) = _envelope_case(4, p=p)
    e[2, 1] = 1.5 * (span[2, 1] + 0.01)
    worst, xi_worst, best = envelope_velocity_into(e, e_dot, span, 0.01, 0.1, 0.0, 1.0, rho, xi, v_d, v_d_dot)
    assert worst == p * 2 + 1 and divmod(worst, p) == (2, 1)
    assert xi_worst == pytest.approx(1.5) and best == pytest.approx(1.5)
    assert np.isnan(v_d[2, 1])


def _law_case(seed: int, n: int, p: int, q: int):
    """Random rates, v_d, Rb, estimates and a ring with one extra edge and one link down: agent i receives
    from the agents in nbrs[i], what it received is nb_theta."""
    rng = np.random.default_rng(seed)
    x_dot, v_d = rng.normal(size=(n, p)), rng.normal(size=(n, p))
    Rb = rng.normal(size=(n, p, q))
    theta_hat = rng.uniform(0.5, 4.0, size=(n, q))
    Gamma = rng.uniform(0.01, 0.1, size=q)
    nbrs = {0: [3], 1: [0, 3], 2: [1], 3: [2]}
    ptr = np.cumsum([0] + [len(nbrs[i]) for i in range(n)]).astype(np.int64)
    weight = np.array([1.0, 1.0, 0.0, 1.0, 1.0])
    nb_theta = np.array([theta_hat[j] + rng.normal(scale=0.1, size=q) for i in range(n) for j in nbrs[i]])
    return rng, x_dot, v_d, Rb, theta_hat, Gamma, ptr, weight, nb_theta


def _law_reference(Y, x_dot, v_d, theta_hat, Gamma, ptr, weight, nb_theta, kv, gamma):
    """(7b)-(7d) written out per agent with the full regressor Y (N, P, Q)."""
    s = x_dot - v_d  # (7b)
    tau_ref, dot_ref = np.zeros_like(s), np.zeros_like(theta_hat)
    for i in range(len(s)):
        tau_ref[i] = Y[i] @ theta_hat[i] - kv * s[i]  # (7c)
        cons = sum(weight[k] * (theta_hat[i] - nb_theta[k]) for k in range(ptr[i], ptr[i + 1]))
        dot_ref[i] = -Gamma * (Y[i].T @ s[i] + gamma * cons)  # (7d)
    return tau_ref, dot_ref


def test_torque_and_estimator_is_eqs_7b_to_7d():
    """The spacecraft: Y = Z^-T Rb with A = Z^-1 from coordinate_map_into, and u_B = Z^T tau."""
    n, q, dt, kv, gamma = 4, 6, 0.01, 4.0, 0.7
    rng, x_dot, v_d, Rb, theta_hat, Gamma, ptr, weight, nb_theta = _law_case(5, n, 3, q)
    x = rng.normal(scale=0.6, size=(n, 3))
    A = np.zeros((n, 3, 3))
    coordinate_map_into(x, A)
    np.testing.assert_allclose(A, np.linalg.inv(Z(x)), rtol=1e-13, atol=1e-14)
    th = theta_hat.copy()
    tau, u_B, theta_dot = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, q))
    torque_and_estimator_into(Rb, A, x_dot, v_d, th, nb_theta, weight, ptr, kv, gamma, Gamma, dt, tau, theta_dot,
                              np.zeros(6))
    body_torque_into(x, tau, u_B)

    Y = np.swapaxes(np.linalg.inv(Z(x)), -1, -2) @ Rb  # Y = Z^-T Rb
    tau_ref, dot_ref = _law_reference(Y, x_dot, v_d, theta_hat, Gamma, ptr, weight, nb_theta, kv, gamma)
    np.testing.assert_allclose(tau, tau_ref, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(theta_dot, dot_ref, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(u_B, np.einsum("nji,nj->ni", Z(x), tau_ref), rtol=1e-11, atol=1e-12)  # u = Z^T tau
    np.testing.assert_allclose(np.einsum("nji,nj->ni", Z_inv(x), u_B), tau_ref, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(th, theta_hat + dt * dot_ref, rtol=1e-13)  # one explicit Euler period


@pytest.mark.parametrize(("p", "q"), [(1, 12), (2, 24), (3, 36), (6, 72)])
def test_torque_and_estimator_in_P_with_the_identity_factor(p, q):
    """A chain's law: A = I, Rb = Y (N, P, Q), for P = 1, 2, 3 and 6 joints with Q = 10 P + 2 P parameters."""
    n, dt, kv, gamma = 4, 0.002, 3.0, 0.4
    _, x_dot, v_d, Y, theta_hat, Gamma, ptr, weight, nb_theta = _law_case(7 + p, n, p, q)
    A = np.broadcast_to(np.eye(p), (n, p, p)).copy()
    th = theta_hat.copy()
    tau, theta_dot = np.zeros((n, p)), np.zeros((n, q))
    torque_and_estimator_into(Y, A, x_dot, v_d, th, nb_theta, weight, ptr, kv, gamma, Gamma, dt, tau, theta_dot,
                              np.zeros(2 * p))
    tau_ref, dot_ref = _law_reference(Y, x_dot, v_d, theta_hat, Gamma, ptr, weight, nb_theta, kv, gamma)
    np.testing.assert_allclose(tau, tau_ref, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(theta_dot, dot_ref, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(th, theta_hat + dt * dot_ref, rtol=1e-13)


def test_estimator_reads_its_neighbours_estimates_from_before_the_period():
    """Agents update after all rates are formed: with the inbox a view of the estimates themselves, agent 1
    still sees agent 0's estimate from before the period, not the one just advanced."""
    n, q = 2, 6
    rng = np.random.default_rng(6)
    theta_hat = rng.uniform(1, 2, size=(n, q))
    th = theta_hat.copy()
    ptr = np.array([0, 1, 2], dtype=np.int64)
    nb = th[::-1]  # agent 0 holds agent 1's row and vice versa, as a view of the estimates themselves
    zeros = np.zeros((n, 3))
    theta_dot = np.zeros((n, q))
    torque_and_estimator_into(np.zeros((n, 3, q)), np.zeros((n, 3, 3)), zeros, zeros, th, nb, np.ones(2), ptr, 1.0,
                              1.0, np.ones(q), 0.1, np.zeros((n, 3)), theta_dot, np.zeros(6))
    np.testing.assert_allclose(theta_dot[0], -(theta_hat[0] - theta_hat[1]), rtol=1e-14)
    np.testing.assert_allclose(theta_dot[1], -(theta_hat[1] - theta_hat[0]), rtol=1e-14)

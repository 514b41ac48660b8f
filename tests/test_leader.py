"""Leader trajectories: the paper's cone, multisine and constant, with analytic derivatives checked
against central finite differences of the trajectory itself."""

from __future__ import annotations

import numpy as np
import pytest

from ppc_mj.maths.leader import Cone, Constant, MultiSine, SineTerm

T = np.linspace(0.0, 40.0, 57)
H = 1e-4  # central differences: truncation ~ H^2 |x'''| / 6, round-off ~ 1e-16 / H


def _fd(f, t: np.ndarray, h: float = H) -> np.ndarray:
    return (f(t + h) - f(t - h)) / (2.0 * h)


def _fd2(f, t: np.ndarray, h: float = 1e-3) -> np.ndarray:
    return (f(t + h) - 2.0 * f(t) + f(t - h)) / (h * h)


LEADERS = [
    Cone(),  # scenario 1
    Cone(np.pi / 6, 1.0, 1.0),  # scenario 2
    Cone(0.9, 2.3, 0.4),
    MultiSine((SineTerm((0.40, 0.35, 0.30), (1.1, 1.7, 1.3), (0.0, 0.5, 1.0)),
               SineTerm((0.20, 0.25, 0.25), (2.3, 0.7, 2.9), (1.5, 0.0, 2.0))), (0.1, -0.2, 0.05)),
]


@pytest.mark.parametrize("leader", LEADERS, ids=lambda lead: repr(lead)[:40])
def test_derivatives_match_finite_differences(leader):
    """x0_dot = d x0/dt and x0_ddot = d x0_dot/dt = d^2 x0/dt^2 along 40 s of trajectory."""
    x, xd, xdd = leader.evaluate(T)
    assert x.shape == xd.shape == xdd.shape == (len(T), 3)

    def pos(t):
        return leader.evaluate(t)[0]

    def vel(t):
        return leader.evaluate(t)[1]

    scale_d = np.abs(xd).max() + 1e-12
    scale_dd = np.abs(xdd).max() + 1e-12
    np.testing.assert_allclose(_fd(pos, T), xd, atol=1e-7 * scale_d + 1e-10)
    np.testing.assert_allclose(_fd(vel, T), xdd, atol=1e-7 * scale_dd + 1e-10)
    np.testing.assert_allclose(_fd2(pos, T), xdd, atol=1e-5 * scale_dd + 1e-8)


def test_cone_is_the_papers_formula_and_stays_on_the_sphere():
    """q_d(t) = [sin(a sin wt) cos(a cos wt), sin(a sin wt) sin(a cos wt), cos(a sin wt)] * scale,
    so |q_d| = scale (tan(pi/4) = 1: a 180-degree rotation in the paper)."""
    a, w = np.pi / 6, 0.1
    for scale in (1.0, np.tan(np.pi / 8)):
        x = Cone(a, w, scale).evaluate(T)[0]
        paper = np.stack([np.sin(a * np.sin(w * T)) * np.cos(a * np.cos(w * T)),
                          np.sin(a * np.sin(w * T)) * np.sin(a * np.cos(w * T)),
                          np.cos(a * np.sin(w * T))], -1) * scale
        np.testing.assert_allclose(x, paper, rtol=0, atol=1e-15)
        np.testing.assert_allclose(np.linalg.norm(x, axis=-1), scale, rtol=1e-14)
    # On the sphere the velocity is tangent: d|x|^2/dt = 2 x . x_dot = 0.
    x, xd, _ = Cone(a, 1.0).evaluate(T)
    np.testing.assert_allclose(np.einsum("ti,ti->t", x, xd), 0.0, atol=1e-14)


def test_scalar_time_and_shapes():
    """A scalar t gives (3,) vectors; a (T,) array gives (T, 3)."""
    for leader in [*LEADERS, Constant((0.1, 0.2, 0.3))]:
        for arr in leader.evaluate(2.5):
            assert arr.shape == (3,)
        for arr in leader.evaluate(np.zeros((4, 2))):
            assert arr.shape == (4, 2, 3)


def test_multisine_value_and_constant():
    """The multisine is offset + sum of A sin(w t + p) per axis; a constant leader does not move."""
    ms = LEADERS[-1]
    t = 1.7
    A, w, p = (np.asarray([getattr(term, k) for term in ms.terms]) for k in ("amplitude", "frequency", "phase"))
    expected = np.asarray(ms.offset) + (A * np.sin(w * t + p)).sum(0)
    np.testing.assert_allclose(ms.evaluate(t)[0], expected, rtol=1e-14)
    x, xd, xdd = Constant((0.1, -0.3, 0.2)).evaluate(T)
    np.testing.assert_array_equal(x, np.tile([0.1, -0.3, 0.2], (len(T), 1)))
    assert not xd.any() and not xdd.any()

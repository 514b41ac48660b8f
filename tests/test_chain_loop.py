"""The compiled law of eqs. (3), (7a)-(7d) drives P = 2 chains: six planar two-link arms under gravity and joint
damping on the paper's scenario 1 graph, in the minimal closed loop of ``chain_loop.py`` (MuJoCo, the law, the
referee; no scenario file). Horizons are short here (1.5 s, with the envelope shrinking at l = 4/s to within 4 %
of rho_inf); ``benchmarks/chain_loop.py`` runs long ones."""

from __future__ import annotations

import numpy as np
import pytest
from chain_loop import ChainLoop, exact, run, setup

from ppc_mj.agents.chain import ChainKind

CFG = ChainLoop(duration=1.5, decay=4.0, control_rate=4000.0)


@pytest.fixture(scope="module")
def adaptive():
    """The run with estimates up to 30 % off the truth, adapted by (7d)."""
    return run(CFG)


def test_the_envelope_holds_at_a_faithful_rate(adaptive):
    """At 4 kHz, which the control-rate rule (``maths.feasibility``, kappa sampled over the arm's configurations)
    says holds to the end, the referee finds every |e_ij| < rho_ij at every period on the true state; the error
    converges with the envelope (at the end |xi| < 0.2 with rho within 10 % of rho_inf); the estimates move and
    stay finite. Measured max |xi| 0.54 (at the start)."""
    r = adaptive
    assert r.feasibility.feasible and r.feasibility.kappa > 1.0
    assert r.breach is None and r.figures["first_outside"] is None
    assert r.figures["max_abs_xi"] < 1.0 and np.abs(r.xi).max() == pytest.approx(r.figures["max_abs_xi"], abs=0.02)
    assert r.t[-1] == pytest.approx(CFG.duration)
    envelope = setup(CFG)[2]
    assert envelope.rho(CFG.duration).max() < 1.1 * CFG.rho_inf and np.abs(r.xi[-1]).max() < 0.2
    assert np.all(np.isfinite(r.theta_hat)) and np.abs(r.theta_hat[-1] - r.theta_hat[0]).max() > 1e-4
    assert np.all(np.isfinite(r.tau)) and np.abs(r.tau).max() < 50.0


def test_at_an_unfaithful_rate_the_envelope_is_lost_after_the_predicted_time():
    """At 500 Hz the rule predicts that the sampled loop loses stability at t_f (0.68 s here); the envelope is
    breached after t_f and within 0.5 s of it (measured 0.92 s), while it holds at 4 kHz."""
    r = run(ChainLoop(duration=1.5, decay=4.0, control_rate=500.0))
    t_f = r.feasibility.predicted_failure_time
    assert not r.feasibility.feasible and t_f is not None
    assert r.breach is not None and t_f < r.breach.t < t_f + 0.5
    assert r.figures["first_outside"] == pytest.approx(r.breach.t)  # the referee saw it at the same instant
    assert "joint" in str(r.breach)


def test_with_the_true_parameters_and_no_adaptation_the_loop_is_deterministic():
    """theta_hat(0) = theta and Gamma = 0: two runs give bit-identical series; the estimates stay the truth; and,
    the feedforward being exact, the velocity error's energy V = 1/2 s^T M s obeys the closed loop
    M s_dot + (C + K_v) s = 0: it decreases at every period and by K_v int |s|^2 dt (skew-symmetry), to 1 % of
    V(0) (measured 0.36 %, the zero-order hold's error)."""
    cfg = exact(ChainLoop(duration=0.5, decay=4.0, control_rate=4000.0, record_every=1))
    first, second = run(cfg), run(cfg)
    assert first.breach is None
    for a, b in zip(first.series(), second.series(), strict=True):
        assert a.tobytes() == b.tobytes()
    np.testing.assert_array_equal(first.theta_hat, np.broadcast_to(first.theta, first.theta_hat.shape))
    model = ChainKind(cfg.model).model()
    K, n, P = first.x.shape
    M = model.mass_matrix(first.x.reshape(-1, P)).reshape(K, n, P, P)
    V = 0.5 * np.einsum("kni,knij,knj->k", first.s, M, first.s)
    power = cfg.kv * np.einsum("kni,kni->k", first.s, first.s)
    dt = np.diff(first.t)
    predicted = V[0] - np.concatenate([[0.0], np.cumsum(0.5 * dt * (power[1:] + power[:-1]))])
    assert np.all(np.diff(V) < 0.0) and V[-1] < 1e-3 * V[0]
    assert np.abs(V - predicted).max() < 0.01 * V[0]

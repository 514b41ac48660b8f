"""The chain's model evaluated for a batch of agents on one Pinocchio model of several copies of the chain
(``ChainModel._replica``) against Pinocchio's own algorithms called on the single chain, one agent at a time:
M by ``crba``, G by ``computeGeneralizedGravity``, C by ``computeCoriolisMatrix``, and Y theta by ``rnea``'s
M d + C c + G plus the damping, with different parameters per agent as the estimator holds them.

Errors are relative to the largest entry of the compared quantity; the batch is the per-agent arithmetic on
block-diagonal data, so the bound is round-off (1e-12)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from ppc_mj.agents.chain import ChainKind, ChainModel

N = 3
TOL = 1e-12


@pytest.fixture(scope="module", params=["arm2.xml", "arm3.xml"])
def kind(request) -> ChainKind:
    return ChainKind(request.param)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def _single(kind: ChainKind, theta: np.ndarray) -> tuple[pin.Model, pin.Data]:
    """One chain's Pinocchio model from the MJCF with the parameters theta written into it."""
    model = pin.buildModelFromMJCF(str(kind.mjcf))
    for k in range(model.njoints - 1):
        model.inertias[k + 1] = pin.Inertia.FromDynamicParameters(theta[10 * k:10 * k + 10])
    links = 10 * (model.njoints - 1)
    model.armature = theta[links:links + kind.P].copy()
    return model, model.createData()


def _per_agent(kind: ChainKind, theta: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray,
               d: np.ndarray) -> dict[str, np.ndarray]:
    """M(a), G(a), C(a, b) and M(a) d + C(a, b) c + D(b) + G(a) of agent i with parameters theta[i], one call
    per agent on the single chain."""
    out: dict[str, list] = {"M": [], "G": [], "C": [], "tau": []}
    damping = theta[:, -kind.P:]
    for i in range(len(a)):
        model, data = _single(kind, theta[i])
        M = pin.crba(model, data, a[i])
        M = np.triu(M) + np.triu(M, 1).T
        C = pin.computeCoriolisMatrix(model, data, a[i], b[i]).copy()
        G = pin.computeGeneralizedGravity(model, data, a[i]).copy()
        out["M"].append(M)
        out["G"].append(G)
        out["C"].append(C)
        out["tau"].append(M @ d[i] + C @ c[i] + damping[i] * b[i] + G)
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize("copies", [None, 2, 1])
def test_batched_model_is_each_agents_pinocchio_evaluation(kind, copies):
    """N = 3 agents at random states, all copies in one call (default), in chunks of 2 (a full and a partial
    chunk) and one per call; the model's parameters (one set) and, through Y, a different set per agent."""
    rng = np.random.default_rng(7)
    P = kind.P
    a = rng.uniform(-np.pi, np.pi, size=(N, P))
    b, c, d = 2.0 * rng.normal(size=(3, N, P))
    truth = kind.model()
    theta_i = np.stack([truth.perturbed(0.5, rng) for _ in range(N)])  # a different estimate per agent
    for theta in (kind.theta_true, theta_i[0]):
        model = kind.model(theta)
        if copies is not None:
            model.copies = copies
        ref = _per_agent(kind, np.tile(theta, (N, 1)), a, b, c, d)
        assert model.mass_matrix(a).shape == (N, P, P)
        assert _rel(model.mass_matrix(a), ref["M"]) <= TOL
        assert _rel(model.gravity(a), ref["G"]) <= TOL
        assert _rel(model.coriolis_matrix(a, b), ref["C"]) <= TOL  # two algorithms, the same matrix (~1e-15)
        assert _rel(model.friction(b), theta[-P:] * b) <= TOL
    Y = kind.structure().regressor(a, b, c, d)  # the controller's: its regressor holds no parameter
    Y_theta = np.einsum("npq,nq->np", Y, theta_i)
    assert _rel(Y_theta, _per_agent(kind, theta_i, a, b, c, d)["tau"]) <= TOL


def test_new_parameters_reach_every_copy(kind):
    """set_parameters after the copies were built (and used) changes M and G of every agent in the batch."""
    rng = np.random.default_rng(3)
    a = rng.uniform(-np.pi, np.pi, size=(N, kind.P))
    model = kind.model()
    model.copies = 2
    model.mass_matrix(a), model.gravity(a)
    theta = model.perturbed(0.5, rng)
    model.set_parameters(theta)
    ref = _per_agent(kind, np.tile(theta, (N, 1)), a, a, a, a)
    assert _rel(model.mass_matrix(a), ref["M"]) <= TOL
    assert _rel(model.gravity(a), ref["G"]) <= TOL


def test_the_batch_is_one_agent_at_a_time_to_the_bit(kind):
    """Agent i of a batch of 3 gives the bits agent i alone gives (the same arithmetic per copy), and a model
    that crossed a process boundary (pickled, its copies rebuilt) the same."""
    import pickle

    rng = np.random.default_rng(5)
    a = rng.uniform(-np.pi, np.pi, size=(N, kind.P))
    b, c, d = rng.normal(size=(3, N, kind.P))
    model: ChainModel = kind.model()
    Y, M = model.regressor(a, b, c, d), model.mass_matrix(a)
    for i in range(N):
        assert np.array_equal(Y[i], model.regressor(a[i], b[i], c[i], d[i])[0])
        assert np.array_equal(M[i], model.mass_matrix(a[i])[0])
    assert np.array_equal(pickle.loads(pickle.dumps(model)).regressor(a, b, c, d), Y)

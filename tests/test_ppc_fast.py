"""The compiled PPC backend (controllers/ppc_fast.py) against the reference backend (NumPy + Pinocchio):
the regressor it builds from Pinocchio's tensors, one control period at a time on random states and
graphs, and whole closed-loop runs through the runner, with and without sensor and link impairments.

Tolerances: round-off of the same formulas evaluated in a different order, measured at ~3e-14 relative
on these seeds; the bounds leave a margin of at least 100x.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PAPER_GRAPHS, PAPER_THETA, paper_raw

from ppc_mj.api import scenario_from_dict, simulate
from ppc_mj.controllers import ppc_fast
from ppc_mj.controllers.base import NOMINAL_THETA, ControllerSetup, Inbox, LeaderView, Measurement
from ppc_mj.controllers.ppc import PPCController, PPCGains
from ppc_mj.controllers.ppc_fast import FastPPCController
from ppc_mj.errors import EnvelopeBreach, ModelError
from ppc_mj.loop.sensors import Sensors
from ppc_mj.maths.attitude import mrp_to_quat
from ppc_mj.maths.envelope import Envelope
from ppc_mj.maths.graph import Graph
from ppc_mj.maths.leader import Cone
from ppc_mj.maths.model import AttitudeModel, inertia_from_theta

MODEL = AttitudeModel(NOMINAL_THETA)


def _close(actual: np.ndarray, desired: np.ndarray, rel: float) -> None:
    """|actual - desired| <= rel * max(1, max|desired|), elementwise, NaN where both are NaN."""
    scale = max(1.0, float(np.nanmax(np.abs(desired)))) if np.size(desired) else 1.0
    np.testing.assert_allclose(actual, desired, rtol=0.0, atol=rel * scale, equal_nan=True)


def _random_graph(rng: np.random.Generator, n: int) -> dict[int, list[int]]:
    """A balanced, strongly connected digraph: the union of two random Hamiltonian cycles (the second one
    only where its edges are new), with the leader seen by one to three agents."""
    nb: dict[int, set[int]] = {i: set() for i in range(1, n + 1)}
    first = rng.permutation(n) + 1
    for a, b in zip(first, np.roll(first, 1), strict=True):
        nb[int(a)].add(int(b))
    second = rng.permutation(n) + 1
    pairs = [(int(a), int(b)) for a, b in zip(second, np.roll(second, 1), strict=True)]
    if all(b not in nb[a] for a, b in pairs):
        for a, b in pairs:
            nb[a].add(b)
    for i in rng.choice(n, size=rng.integers(1, 4), replace=False):
        nb[int(i) + 1].add(0)
    return {i: sorted(js) for i, js in nb.items()}


def _graphs() -> list[tuple[str, Graph]]:
    rng = np.random.default_rng(7)
    out = [(f"paper{k}", Graph.from_neighbors(PAPER_GRAPHS[k], 6)) for k in (1, 2)]
    for n in (5, 11):
        nb = _random_graph(rng, n)
        c = rng.normal(scale=0.1, size=(n, 3))  # a feasible formation: c_ij = c_i - c_j, c_i0 = c_i
        offsets = {(i, j): (c[i - 1] - (0.0 if j == 0 else c[j - 1])).tolist() for i, js in nb.items() for j in js}
        out.append((f"random{n}", Graph.from_neighbors(nb, n, offsets)))
    return out


GRAPHS = _graphs()


CORIOLIS = ["paper", "christoffel"]  # controller.coriolis: both factorisations, each in both backends


def _pair(graph: Graph, rng: np.random.Generator, dt: float = 2e-3, rho0: float = 6.0,
          coriolis: str = "paper") -> tuple:
    """The reference and the fast controller built from the same setup."""
    n = graph.n
    env = Envelope(np.full((n, 3), rho0) * rng.uniform(0.8, 1.2, size=(n, 3)), 0.01, 0.16)
    gains = PPCGains(kp=1.3, kv=4.0, Gamma=(0.06, 0.05, 0.07, 0.02, 0.03, 0.04), gamma=0.7)
    theta_hat = PAPER_THETA * (1.0 + rng.uniform(-0.5, 0.5, size=(n, 6)))
    setup = ControllerSetup(n, graph, graph.a0 > 0, dt, gains, {"coriolis": coriolis}, MODEL, theta_hat, env)
    return PPCController(setup), FastPPCController(setup)


def _leader(graph: Graph, t: float) -> LeaderView:
    """The cone leader at t as the agents with a_i0 > 0 see it (other rows 0)."""
    sees = graph.a0 > 0
    x0, x0_dot, x0_ddot = (np.broadcast_to(np.asarray(a, dtype=float).reshape(-1, 3)[0], (graph.n, 3))
                           * sees[:, None] for a in Cone(np.pi / 6, 1.0).evaluate(t))
    return LeaderView(x0, x0_dot, x0_ddot, sees)


def _inbox(graph: Graph, x: np.ndarray, x_dot: np.ndarray, theta_hat: np.ndarray,
           weight: np.ndarray | None = None) -> Inbox:
    """What the agents' broadcasts (x, x_dot, theta_hat) deliver without delay, one row per edge."""
    w = np.ones(len(graph.src)) if weight is None else weight
    return Inbox(w, {"x": x[graph.src], "x_dot": x_dot[graph.src], "theta_hat": theta_hat[graph.src]})


def _fast_xi(fast: FastPPCController) -> np.ndarray:
    """xi (N, 3) as the compiled law last wrote it into its state buffer."""
    return ppc_fast.FAST.view(fast.F, "xi", (fast.setup.n, 3))


@pytest.mark.parametrize("coriolis", CORIOLIS)
def test_regressor_from_pinocchio_tensors_equals_the_model_regressor(record_property, random_mrp, coriolis):
    """Y(q, q_dot, v, v_dot) of the kernel (the body regressor contracted from the tensors Pinocchio gives
    on basis vectors) equals AttitudeModel.regressor (Pinocchio called at the state) on random states,
    on both MRP branches, to 1e-12 of the regressor's size, for either factorisation of C."""
    rng = np.random.default_rng(3)
    fast = _pair(GRAPHS[0][1], rng, coriolis=coriolis)[1]
    worst = 0.0
    for scale in (0.1, 1.0, 10.0):
        q = random_mrp(rng, 200)
        q_dot, v, v_dot = (scale * rng.normal(size=(200, 3)) for _ in range(3))
        Y_ref = MODEL.regressor(q, q_dot, v, v_dot, coriolis)
        Y = fast.regressor(q, q_dot, v, v_dot)
        err = np.abs(Y - Y_ref).max() / max(1.0, np.abs(Y_ref).max())
        worst = max(worst, err)
        assert err <= 1e-12, (scale, err)
    record_property("max_rel_err", worst)


@pytest.mark.parametrize("coriolis", CORIOLIS)
def test_feature_terms_sum_to_the_dense_contraction_bit_for_bit(coriolis):
    """The law sums only the nonzero terms of Pinocchio's feature tensor, padded with zeros to TERMS: on
    random features spanning 12 decades, 0.0 plus those terms in order equals the left-to-right sum over all
    12 features of the dense tensor (the contraction before the terms were extracted), exactly; and the
    terms hold every nonzero entry of the tensor."""
    tensors = MODEL.paper_regressor_tensors() if coriolis == "paper" else MODEL.regressor_tensors()
    T = ppc_fast.feature_tensor(*tensors)
    feature, value = ppc_fast.feature_terms(T)
    rebuilt = np.zeros_like(T)
    np.add.at(rebuilt, (feature, np.arange(T.shape[1])[:, None]), value)
    np.testing.assert_array_equal(rebuilt, T)
    rng = np.random.default_rng(11)
    for _ in range(200):
        f = rng.normal(size=12) * 10.0 ** rng.uniform(-6, 6, size=12)
        for j in range(T.shape[1]):
            dense = f[0] * T[0, j]
            for k in range(1, 12):
                dense = dense + f[k] * T[k, j]
            sparse = 0.0
            for k, c in zip(feature[j], value[j], strict=True):
                sparse = sparse + f[k] * c
            assert sparse == dense, (j, sparse, dense)


def test_feature_terms_refuse_a_tensor_with_more_terms_than_the_law_sums():
    """A feature tensor with an entry of Rb made of more than TERMS features is refused, naming the entry."""
    T = np.zeros((12, ppc_fast.RB))
    T[: ppc_fast.TERMS + 1, 4] = 1.0
    with pytest.raises(ModelError, match="entry 4 of Rb has 4 terms"):
        ppc_fast.feature_terms(T)


@pytest.mark.parametrize("coriolis", CORIOLIS)
@pytest.mark.parametrize("index", range(len(GRAPHS)), ids=[g[0] for g in GRAPHS])
def test_backends_agree_call_by_call(record_property, index, random_mrp, coriolis):
    """command() of the two backends, five consecutive control periods (the estimates carry over) with
    random sensor readings, neighbour broadcasts unlike the own states, links going down and up, formation
    offsets where the graph has them: the same e, rho, xi, tau, u_B and theta_hat to 1e-10, for either
    factorisation of C."""
    graph = GRAPHS[index][1]
    rng = np.random.default_rng(100 + index)
    ref, fast = _pair(graph, rng, coriolis=coriolis)
    sensors = Sensors(rng.normal(scale=0.5, size=(graph.n, 3)))
    worst = 0.0
    for k in range(5):
        t = 0.3 + 0.002 * k
        quat = mrp_to_quat(random_mrp(rng, graph.n))
        quat *= rng.uniform(0.9, 1.1, size=(graph.n, 1))  # the sensor's quaternion need not be unit
        omega = rng.normal(scale=0.5, size=(graph.n, 3))
        meas = sensors.read(quat, omega)
        x, x_dot = meas.x, meas.x_dot
        # the neighbours' broadcasts are not the agents' own states (as after a delay)
        theta_hat = ref.theta_hat + rng.normal(scale=0.1, size=ref.theta_hat.shape)
        weight = (rng.uniform(size=len(graph.src)) > 0.2).astype(float)
        inbox = _inbox(graph, x + rng.normal(scale=0.05, size=x.shape), x_dot, theta_hat, weight)
        leader = _leader(graph, t)
        cmd = ref.command(t, meas, inbox, leader)
        cmdf = fast.command(t, meas, inbox, leader)
        d, df = cmd.diagnostics, cmdf.diagnostics
        for a, b, tol in ((cmdf.u_B, cmd.u_B, 1e-10), (df["tau"], d["tau"], 1e-10),
                          (fast.theta_hat, ref.theta_hat, 1e-12), (df["theta_hat"], d["theta_hat"], 1e-12),
                          (df["e"], d["e"], 1e-13), (df["rho"], d["rho"], 1e-14), (df["xi"], d["xi"], 1e-13)):
            _close(a, b, tol)
            worst = max(worst, float(np.abs(a - b).max() / max(1.0, np.abs(b).max())))
    record_property("max_rel_err", worst)


def test_backends_raise_the_same_breach():
    """A state with |xi| >= 1 raises EnvelopeBreach naming the same agent, axis and xi in both backends,
    and neither advances its estimates."""
    rng = np.random.default_rng(5)
    graph = GRAPHS[0][1]
    ref, fast = _pair(graph, rng, rho0=0.05)
    x = rng.normal(scale=0.3, size=(6, 3))
    x_dot = rng.normal(scale=0.3, size=(6, 3))
    meas = Measurement(x, x_dot, rng.normal(size=(6, 3)))
    inbox = _inbox(graph, x, x_dot, ref.theta_hat)
    leader = _leader(graph, 0.1)
    before = fast.theta_hat.copy()
    before_ref = ref.theta_hat.copy()
    errors = []
    for ctl in (ref, fast):
        with pytest.raises(EnvelopeBreach) as info:
            ctl.command(0.1, meas, inbox, leader)
        errors.append(info.value)
    assert (errors[0].agent, errors[0].axis) == (errors[1].agent, errors[1].axis)
    assert errors[1].xi == pytest.approx(errors[0].xi, rel=1e-13)
    assert str(errors[0]) == str(errors[1])
    np.testing.assert_array_equal(fast.theta_hat, before)
    np.testing.assert_array_equal(ref.theta_hat, before_ref)
    _close(_fast_xi(fast), ref.xi, 1e-13)


def _runs(overrides: dict) -> tuple:
    raw = paper_raw(1, overrides)
    out = []
    for backend in ("reference", "fast"):
        raw["controller"]["backend"] = backend
        out.append(simulate(scenario_from_dict(raw)))
    return tuple(out)


def _compare_runs(ref, fast, record_property) -> None:
    assert fast.status == ref.status and fast.message == ref.message
    assert fast.series.keys() == ref.series.keys()
    worst = 0.0
    for key, a in ref.series.items():
        b = fast.series[key]
        assert b.shape == a.shape, key
        if a.dtype.kind == "f":
            _close(b, a, 1e-9)
            worst = max(worst, float(np.nanmax(np.abs(b - a), initial=0.0) / max(1.0, np.nanmax(np.abs(a)))))
        else:
            np.testing.assert_array_equal(b, a)
    for key in ("max_abs_xi", "max_abs_u_B", "end_time", "final_max_abs_error", "parameter_error",
                "max_norm_u_B", "control_effort", "torque_total_variation"):
        assert fast.metrics[key] == pytest.approx(ref.metrics[key], rel=1e-9), key
    record_property("max_rel_err", worst)


@pytest.mark.parametrize("coriolis", CORIOLIS)
def test_compiled_loop_reproduces_the_reference_closed_loop(record_property, coriolis):
    """Scenario 1 for 1 s at 1 kHz (RK4): the runner's series and metrics with the compiled control
    period equal those of the reference backend (Python period: sensors, exchange, law, actuators, log),
    for either factorisation of C."""
    ref, fast = _runs({"controller.coriolis": coriolis})
    assert ref.status == "completed" and len(ref.series["t"]) == 100
    _compare_runs(ref, fast, record_property)


def test_compiled_loop_reproduces_the_reference_with_impairments(record_property):
    """The same with seeded sensor noise, two links lost for a while, a 5-period delay on the
    neighbours' broadcasts and agent 3's actuators failing at 0.6 s: both paths read the same impairment
    tables, so the runs coincide. The faults did act: the run differs from the clean one, and agent 3
    tumbles torque-free after its failure (its kinetic energy stays constant while agent 1's changes)."""
    faults = {"sensor_noise": {"attitude": 0.002, "rate": 0.001}, "delay": 0.005,
              "agent_failure": [{"agent": 3, "time": 0.6}],
              "link_loss": [{"start": 0.2, "end": 0.5, "links": ["2,1", "5,4"]}]}
    ref, fast = _runs({"faults": faults})
    clean, _ = _runs({})
    assert ref.status == "completed", ref.message
    assert fast.status == "completed", fast.message
    assert np.abs(ref.series["u"] - clean.series["u"]).max() > 1e-3
    J = inertia_from_theta(PAPER_THETA)
    after = ref.series["t"] > 0.605
    for run in (ref, fast):
        w = run.series["omega"][after]
        energy = 0.5 * np.einsum("ti,ij,tj->t", w[:, 2], J, w[:, 2])
        assert np.ptp(energy) <= 1e-9 * energy.max()
        driven = 0.5 * np.einsum("ti,ij,tj->t", w[:, 0], J, w[:, 0])
        assert np.ptp(driven) > 1e-3 * driven.max()
    _compare_runs(ref, fast, record_property)


def test_compiled_loop_breach_ends_the_run_like_the_reference(record_property):
    """Actuators saturated far too low and an envelope that shrinks fast: both paths end the run with
    the same breach (time, agent, axis, |xi|) and the same partial series."""
    ref, fast = _runs({"faults": {"torque_limit": 1e-4}, "controller.performance.decay": 3.0})
    assert ref.status == "breach" and 0.0 < ref.metrics["end_time"] < 1.0
    assert fast.metrics["first_violation_time"] == ref.metrics["first_violation_time"]
    _compare_runs(ref, fast, record_property)



"""The native period (loop/native.py) in the native callback of a real plant: a non-finite torque halts it
unpowered, and many periods allocate nothing, hold each torque over its step and log it."""

from __future__ import annotations

import tracemalloc

import numpy as np
from conftest import PAPER_THETA, paper_raw
from test_ppc_fast import GRAPHS, _fast_xi, _pair

from ppc_mj.api import scenario_from_dict
from ppc_mj.controllers import build_controller
from ppc_mj.controllers.ppc_fast import FastPPCController
from ppc_mj.loop.compiled import CompiledPeriod
from ppc_mj.loop.layout import LOOP, NONFINITE, OK
from ppc_mj.loop.log import Log
from ppc_mj.loop.referee import Referee
from ppc_mj.maths.leader import Cone
from ppc_mj.physics.plant import Plant
from ppc_mj.scenario.faults import Impairments


def _native(ctrl: FastPPCController, periods: int = 3) -> tuple:
    """The loop's compiled period around ``ctrl`` in the native callback of a plant stepped at the control
    period (Euler), no impairments, the leader loaded for ``periods`` periods, a log row every period."""
    n, graph, dt = ctrl.setup.n, ctrl.setup.graph, ctrl.setup.control_period
    plant = Plant.build(n, PAPER_THETA, timestep=dt, integrator="Euler")
    plant.set_attitude(np.random.default_rng(0).normal(scale=0.5, size=(n, 3)), np.zeros((n, 3)))
    log = Log.allocate(periods, n)
    imp = Impairments(scenario_from_dict(paper_raw(1)).faults, graph, n, dt, 0)
    assert not imp.active
    referee = Referee(graph, ctrl.setup.envelope, plant.mrp())
    period = CompiledPeriod(ctrl, plant, graph, plant.mrp(), graph.a0 > 0, dt, imp, log, 1, referee)
    t = np.arange(periods) * dt
    imp.chunk(t)
    period.load_chunk(0, np.concatenate(Cone().evaluate(t), axis=1))
    return period, plant, log, referee


def test_native_callback_halts_on_a_non_finite_torque():
    """An estimate that is not finite makes the torque non-finite: the native callback records NONFINITE at
    that instant, leaves the motors unpowered and runs no further period."""
    fast = _pair(GRAPHS[0][1], np.random.default_rng(2))[1]
    fast.theta_hat[2, 0] = np.inf
    period, plant, log, _ = _native(fast)
    plant.torque[:] = 7.0
    with period.installed():
        plant.step(3)
    assert period.sync() == (NONFINITE, 0.0)
    np.testing.assert_array_equal(plant.torque, 0.0)
    assert log.rows == 0


def test_native_callback_allocates_nothing_and_holds_the_torque():
    """Many control periods in the native callback leave Python's traced memory where it was; each period's
    torque is held over its step, logged at its row, and the running maxima follow every period."""
    fast = _pair(GRAPHS[0][1], np.random.default_rng(4), dt=1e-4)[1]
    period, plant, log, referee = _native(fast, periods=2000)
    u_max, xi_max = np.zeros(2000), np.zeros(2000)
    with period.installed():
        tracemalloc.start()
        before = tracemalloc.get_traced_memory()[0]
        for k in range(2000):
            plant.step(1)
            u_max[k], xi_max[k] = np.abs(plant.torque).max(), np.abs(_fast_xi(fast)).max()
        grown = tracemalloc.get_traced_memory()[0] - before
        tracemalloc.stop()
    assert grown < 2048, grown
    assert period.sync()[0] == OK and log.rows == 2000
    np.testing.assert_array_equal(np.abs(log.u).max(axis=(1, 2)), u_max)
    assert period.effort()["max_abs_u_B"] == u_max.max()
    # The referee judges the same true state the law measures (no noise): the same max |xi| to round-off.
    assert referee.figures()["max_abs_xi"] == xi_max.max()
    assert np.all(u_max[1:] != u_max[:-1])  # a new torque every period


def test_a_down_link_delivers_nothing_on_the_compiled_path():
    """Under link loss the native period's inbox row of the down edge keeps the broadcast delivered last (its
    age counting the periods since), and the edge delivers the sender's broadcast again once it is up."""
    raw = paper_raw(2, {"controller.backend": "fast", "timestep": 0.001, "integrator": "Euler",
                        "faults.link_loss": [{"start": 0.003, "end": 0.006, "links": ["2,1"]}]})
    scn = scenario_from_dict(raw)
    ctrl = build_controller(scn)
    n, graph, dt = scn.n, scn.graph, scn.control_period
    plant = Plant.build(n, PAPER_THETA, timestep=dt, integrator="Euler")
    plant.set_attitude(scn.x_init, scn.omega_init)
    log, imp = Log.allocate(10, n), Impairments(scn.faults, graph, n, dt, 0)
    period = CompiledPeriod(ctrl, plant, graph, scn.x_init, graph.a0 > 0, dt, imp, log, 1,
                            Referee(graph, ctrl.setup.envelope, scn.x_init))
    t = np.arange(9) * dt
    imp.chunk(t)
    period.load_chunk(0, np.concatenate(scn.leader.evaluate(t), axis=1))
    k, bw, ne = int(graph.ptr[1]), ctrl.broadcast_width, len(graph.src)  # agent 2's edge from agent 1
    rows, ages, sent = [], [], []
    with period.installed():
        for _ in range(9):
            plant.step(1)
            rows.append(LOOP.view(period.L, "inbox", (ne, bw))[k].copy())
            ages.append(LOOP.view(period.L, "age", ne).copy())
            sent.append(LOOP.view(period.L, "send", (n, bw))[0].copy())
    assert period.sync()[0] == OK
    rows, ages = np.array(rows), np.array(ages)
    for j in range(9):
        down = 3 <= j < 6
        np.testing.assert_array_equal(rows[j], sent[2] if down else sent[j])
        assert ages[j, k] == (j - 2 if down else 0) and np.all(np.delete(ages[j], k) == 0)
    assert not np.array_equal(sent[2], sent[3])  # what it would have delivered did change

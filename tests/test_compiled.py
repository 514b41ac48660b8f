"""The control instant by time (loop/compiled.py ``control_due``, shared by the native and the Python
callback): on the exact call sequences MuJoCo makes for Euler and RK4, and on a closed loop into which an
extra ``mj_forward`` is injected, which a schedule that counted callbacks would get wrong."""

from __future__ import annotations

import mujoco
import numba
import numpy as np
import pytest
from conftest import paper_raw

from ppc_mj.api import scenario_from_dict, simulate
from ppc_mj.controllers.base import Command, Controller, ControllerSetup
from ppc_mj.loop import compiled
from ppc_mj.loop.log import DW
from ppc_mj.physics.plant import Plant


@pytest.mark.parametrize("backend", ["fast", "reference"])
def test_injected_mj_forward_leaves_the_closed_loop_unchanged(monkeypatch, backend):
    """A closed loop (RK4, control every other step) in which every chunk is stepped in two parts with an
    extra mj_forward between them gives the very same series as without: MuJoCo calls the controller's
    callback once more per chunk, and the schedule by time ignores it (the native callback for the fast
    backend, the Python one for the reference backend)."""
    raw = paper_raw(1, {"duration": 0.06, "control_rate": 500.0, "log_rate": 100.0})
    raw["controller"]["backend"] = backend
    raw["controller"]["type"] = "ppc"
    clean = simulate(scenario_from_dict(raw))
    step = Plant.step
    extra = []

    def interrupted(self, nstep=1):
        step(self, nstep // 2)
        mujoco.mj_forward(self.model, self.data)  # an extra callback at a step start
        extra.append(self.data.time)
        step(self, nstep - nstep // 2)

    monkeypatch.setattr(Plant, "step", interrupted)
    injected = simulate(scenario_from_dict(raw))
    assert clean.status == injected.status == "completed"
    assert len(extra) >= 2 and extra[0] == pytest.approx(0.005)  # chunks of one, then more, log periods
    for name in ("q", "omega", "u", "xi", "theta_hat"):
        np.testing.assert_array_equal(injected.series[name], clean.series[name], err_msg=name)


@numba.njit(cache=False)
def _pd_broadcast(F, x, x_dot, out):
    out[:, 0:3] = x
    out[:, 3:6] = x_dot


@numba.njit(cache=False)
def _pd_law(F, x, x_dot, inbox, weight, x0, x0_dot, t, u_B, diag):
    """Each agent to the identity attitude: u_B = -kp x - kd x_dot (gains in F)."""
    u_B[:] = -F[0] * x - F[1] * x_dot
    diag[:] = np.nan
    return 0


class _PythonPD(Controller):
    """The law above through the Python path (no kernels)."""

    def __init__(self, setup):
        super().__init__(setup)
        self.F = np.array([3.0, 5.0])
        self.broadcast_width = 6

    def command(self, t, meas, inbox, leader):
        u_B, diag = np.empty_like(meas.x), np.empty((len(meas.x), DW))
        _pd_law(self.F, meas.x, meas.x_dot, None, None, None, None, t, u_B, diag)
        return Command(u_B, {"xi": diag[:, 6:9]})


class _CompiledPD(_PythonPD):
    """The same law as kernels: the native callback runs it through a generated copy of loop.native."""

    def kernels(self):
        return _pd_broadcast, _pd_law


def test_other_kernels_run_natively_like_their_python_path():
    """A controller with kernels of its own runs in the native callback through a generated copy of
    loop.native (compiled once, then cached like the rest) and steps the plant exactly as the same law
    through the Python path. A user's kernels run natively in the testbed's process only where the scenario
    says so (controller.isolation: none); in its own process a controller runs its Python methods."""
    scn = scenario_from_dict(paper_raw(1, {"duration": 0.05, "controller.isolation": "none"}))
    setup = ControllerSetup(scn.n, scn.graph, scn.graph.a0 > 0, scn.control_period, None, {}, None, None, None)
    native_run, python_run = simulate(scn, _CompiledPD(setup)), simulate(scn, _PythonPD(setup))
    assert native_run.status == python_run.status == "completed"
    assert native_run.loop["steps"] == scn.steps
    copies = [p for p in compiled._cache_dir().glob("period_*.py") if "'_pd_law'" in p.read_text()]
    assert len(copies) == 1
    for name in ("q", "omega", "u"):
        np.testing.assert_array_equal(native_run.series[name], python_run.series[name], err_msg=name)
    assert np.abs(native_run.series["u"]).max() > 0

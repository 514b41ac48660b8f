"""The closed loop in MuJoCo's control callback: one controller update per control period under RK4's
four calls per step, zero-order hold, determinism, clean ends (breach, controller error) with partial
results on disk, and the control-period feasibility estimate against what the simulation does."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
from conftest import fastest_backend, paper_raw

import ppc_mj.loop.runner as runner
from ppc_mj.api import load_scenario, scenario_from_dict, simulate
from ppc_mj.controllers.base import Command
from ppc_mj.controllers.ppc import PPCController
from ppc_mj.maths.envelope import Envelope
from ppc_mj.maths.feasibility import STABILITY_LIMIT, assess, closed_loop_rate, kappa
from ppc_mj.maths.graph import Graph
from ppc_mj.maths.model import inertia_from_theta
from ppc_mj.outputs.files import save
from ppc_mj.scenario.analysis import feasibility
from ppc_mj.scenario.build import initial_envelope

SERIES_SHAPES = {"q": (6, 3), "omega": (6, 3), "q_leader": (3,), "e": (6, 3), "rho": (6, 3), "u": (6, 3),
                 "tau": (6, 3), "theta_hat": (6, 6)}


@pytest.fixture
def recorded(monkeypatch):
    """Records every MuJoCo control-callback call (time, ctrl after the call) and every controller
    update (t, u, theta_hat) of the next simulate()."""
    calls, updates = [], []
    install = runner.control_callback

    def counting(callback):
        def wrapped(m, d):
            callback(m, d)
            calls.append((d.time, d.ctrl.copy()))

        return install(wrapped)

    command = PPCController.command

    def counted_command(self, t, *args, **kwargs):
        cmd = command(self, t, *args, **kwargs)
        updates.append((t, cmd.u_B.copy(), self.theta_hat.copy()))
        return cmd

    monkeypatch.setattr(runner, "control_callback", counting)
    monkeypatch.setattr(PPCController, "command", counted_command)
    return calls, updates


@pytest.mark.parametrize(("integrator", "calls_per_step", "control_rate"),
                         [("RK4", 4, 1000.0), ("RK4", 4, 500.0), ("Euler", 1, 500.0), ("implicitfast", 1, 200.0)])
def test_one_update_per_control_period(paper_scenario, recorded, integrator, calls_per_step, control_rate):
    """MuJoCo calls the callback calls_per_step times per step (RK4 on three trial states too); the
    controller and its estimator advance exactly once per control period, at the period's start
    state (plant time = controller time), and the torque is held over the whole period."""
    calls, updates = recorded
    scn = paper_scenario(1, {"duration": 0.05, "integrator": integrator, "control_rate": control_rate})
    result = simulate(scn)
    assert result.status == "completed", result.message
    steps, spc = scn.steps, scn.steps_per_control
    assert steps == 50 and spc == round(1000.0 / control_rate)
    assert len(calls) == calls_per_step * steps
    periods = steps // spc
    assert len(updates) == periods
    per_period = calls_per_step * spc
    for k, (t, u, _) in enumerate(updates):
        assert t == pytest.approx(k * scn.control_period, abs=1e-12)
        group = calls[k * per_period:(k + 1) * per_period]
        assert group[0][0] == pytest.approx(t, abs=1e-12)  # the update sees the real state, not a trial one
        for _, ctrl in group:  # zero-order hold over the period, including RK4's trial stages
            np.testing.assert_array_equal(ctrl, u.ravel())
    # The estimator moved at every update and only there: consecutive estimates all differ.
    thetas = np.array([th for _, _, th in updates])
    assert np.all(np.any(thetas[1:] != thetas[:-1], axis=(1, 2)))
    assert mujoco.get_mjcb_control() is None  # the process-global callback is removed afterwards


@pytest.mark.parametrize(("backend", "noise"), [("reference", False), ("reference", True), (fastest_backend(), True)])
def test_same_seed_same_arrays(paper_scenario, backend, noise):
    """Two runs of one scenario give identical arrays (also with seeded sensor noise); another seed
    gives other initial conditions and other series."""
    extra = {"faults.sensor_noise": {"attitude": 1e-4, "rate": 1e-4}} if noise else {}
    runs = [simulate(paper_scenario(2, {"duration": 0.3, "seed": seed, "controller.backend": backend, **extra}))
            for seed in (4, 4, 5)]
    a, b, c = (r.series for r in runs)
    assert a.keys() == b.keys()
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    assert not np.array_equal(a["q"], c["q"]) and not np.array_equal(a["u"], c["u"])
    for key in ("max_abs_xi", "max_abs_u_B", "consensus_spread", "parameter_error", "final_max_abs_error"):
        assert runs[0].metrics[key] == runs[1].metrics[key]


def test_logged_series_are_consistent_with_the_plant(paper_scenario):
    """Logged neighbourhood errors equal eq. (4) on the logged true attitudes (MuJoCo's, as MRPs) and
    leader, and logged body torques map to the logged MRP torques by tau = Z^-T u."""
    from ppc_mj.maths.attitude import Z_inv

    scn = paper_scenario(1, {"duration": 0.5})
    s = simulate(scn).series
    assert len(s["t"]) == 50
    np.testing.assert_allclose(s["t"], np.arange(50) * 0.01, atol=1e-12)
    W = scn.graph.L_plus_A0
    np.testing.assert_allclose(s["e"], W @ (s["q"] - s["q_leader"][:, None, :]), atol=1e-12)
    np.testing.assert_allclose(s["q_leader"], scn.leader.evaluate(s["t"])[0], atol=1e-15)
    tau = np.einsum("tnji,tnj->tni", Z_inv(s["q"]), s["u"])
    np.testing.assert_allclose(tau, s["tau"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(s["q"][0], scn.x_init, atol=1e-12)


def _check_partial(result, scn, out_dir):
    """A run that ended early: finite partial series up to its end time, saved and reloadable."""
    m, s = result.metrics, result.series
    end = m["end_time"]
    assert 0.0 < end < scn.duration
    rows = len(s["t"])
    # every log instant before the end was logged (the failing instant itself is not)
    assert rows == int(np.ceil(end * scn.log_rate - 1e-9)) and s["t"][-1] < end
    for key, shape in SERIES_SHAPES.items():
        assert s[key].shape == (rows, *shape), key
        assert np.all(np.isfinite(s[key])), key
    save(result, scn, out_dir)
    with np.load(out_dir / "timeseries.npz") as npz:
        for key in s:
            np.testing.assert_array_equal(npz[key], s[key])
    saved = json.loads((out_dir / "metrics.json").read_text())
    assert saved["status"] == result.status and saved["end_time"] == end
    again = load_scenario(out_dir / "scenario.yaml")
    np.testing.assert_array_equal(again.x_init, scn.x_init)
    np.testing.assert_array_equal(again.controller.theta_hat0, scn.controller.theta_hat0)
    assert mujoco.get_mjcb_control() is None
    return saved


def test_breach_from_a_torque_limit_ends_cleanly(paper_scenario, tmp_path):
    """Motors saturated at 1e-3 N m cannot follow an envelope that halves in 0.7 s: the run stops
    at the first |xi| >= 1 with status 'breach' and its partial results are saved."""
    scn = paper_scenario(1, {"duration": 3.0, "faults.torque_limit": 1e-3, "controller.performance.decay": 1.0})
    result = simulate(scn)
    assert result.status == "breach" and "envelope breached at t =" in result.message
    saved = _check_partial(result, scn, tmp_path / "run")
    assert saved["first_violation_time"] == saved["end_time"]
    assert saved["envelope_violated"] is True and saved["max_abs_xi"] >= 1.0
    # The last logged sample is still inside the envelope; the breach came after it.
    assert np.all(np.abs(result.series["e"]) < result.series["rho"])


def test_controller_exception_ends_cleanly(paper_scenario, monkeypatch, tmp_path):
    """An exception inside the control callback stops the run with status 'error', its type and the
    time in the metrics, and partial results."""
    command = PPCController.command

    def failing(self, t, *args, **kwargs):
        if t >= 0.2:
            raise RuntimeError("sensor bus fault")
        return command(self, t, *args, **kwargs)

    monkeypatch.setattr(PPCController, "command", failing)
    scn = paper_scenario(1, {"duration": 1.0})
    result = simulate(scn)
    assert result.status == "error"
    assert "controller.type 'ppc': command at t = 0.200000 s raised RuntimeError: sensor bus fault" in result.message
    assert f"{__file__}:" in result.message  # the frame in the user's code: here, this test's failing()
    assert result.metrics["end_time"] == pytest.approx(0.2)
    saved = _check_partial(result, scn, tmp_path / "run")
    assert saved["first_violation_time"] is None and saved["envelope_violated"] is False


# --- control-period feasibility ------------------------------------------------------------------
def test_closed_loop_rate_is_the_linearised_model(paper_scenario):
    """lambda(t) = 4 kp kappa max_j |eig((L + A0) diag(1/rho_j(t)^2))| and kappa = lambda_max(J^-1 J_hat),
    evaluated independently; the predicted failure time is where dt * lambda first reaches 2."""
    scn = paper_scenario(1)
    env = initial_envelope(scn)
    kap = kappa(scn.theta, scn.controller.theta_hat0)
    J = inertia_from_theta(scn.theta)
    expected_kappa = max(np.max(np.real(np.linalg.eigvals(np.linalg.inv(J) @ inertia_from_theta(th))))
                         for th in scn.controller.theta_hat0)
    assert kap == pytest.approx(expected_kappa, rel=1e-12)
    t = np.array([0.0, 5.0, 20.0])
    lam = closed_loop_rate(scn.graph, env, 1.0, kap, t)
    W = scn.graph.L_plus_A0
    for k, tk in enumerate(t):
        rho = env.rho(tk)
        fastest = max(np.max(np.abs(np.linalg.eigvals(W @ np.diag(1.0 / rho[:, j] ** 2)))) for j in range(3))
        assert lam[k] == pytest.approx(4.0 * kap * fastest, rel=1e-10)
    f = feasibility(scn.__class__(**{**scn.__dict__, "duration": 30.0}))
    assert not f.feasible
    t_fail = f.predicted_failure_time
    dense = closed_loop_rate(scn.graph, env, 1.0, kap, np.array([t_fail - 0.02, t_fail]))
    assert dense[0] * 1e-3 < STABILITY_LIMIT <= dense[1] * 1e-3
    assert f.rho_at_failure == pytest.approx(float(np.min(env.rho(t_fail))), rel=1e-12)


def test_suggestions_make_the_loop_feasible():
    """Each remedy the estimate suggests (rate, rho_inf, kp) makes the same mission feasible, and
    feasibility only improves with a faster rate."""
    graph = Graph.from_neighbors({1: [0, 2, 6], 2: [1, 3], 3: [2, 4], 4: [0, 3, 5], 5: [4, 6], 6: [1, 5]}, 6)
    rho0 = np.full((6, 3), 1.0)
    f = assess(graph, Envelope(rho0, 0.01, 0.16), 1.0, 1.3, 1e-3, 60.0)
    assert not f.feasible and f.required_control_rate_hz > 1000.0
    assert assess(graph, Envelope(rho0, 0.01, 0.16), 1.0, 1.3, 1.0 / f.suggested_control_rate_hz, 60.0).feasible
    assert assess(graph, Envelope(rho0, f.suggested_rho_inf, 0.16), 1.0, 1.3, 1e-3, 60.0).feasible
    assert assess(graph, Envelope(rho0, 0.01, 0.16), f.suggested_kp, 1.3, 1e-3, 60.0).feasible
    periods = [1e-3, 1e-4, 3e-5, 4e-6]
    times = [assess(graph, Envelope(rho0, 0.01, 0.16), 1.0, 1.3, dt, 60.0).predicted_failure_time for dt in periods]
    assert times[0] < times[1] < times[2] < 60.0 and times[3] is None


@pytest.fixture(scope="module")
def breach_1khz():
    """Scenario 1 with the paper's rho_inf = 0.01 and a 1 kHz controller, run until it breaks."""
    scn = scenario_from_dict(paper_raw(1, {"duration": 25.0, "controller.backend": fastest_backend()}))
    return scn, feasibility(scn), simulate(scn)


def test_1khz_with_paper_rho_inf_is_predicted_infeasible_and_breaches_near_the_prediction(breach_1khz, tmp_path):
    """The estimate warns before the run; the run then ends with status 'breach' (the log barrier's
    domain left, not a NaN or a traceback) within 30 % of the predicted time, with partial results."""
    scn, feas, result = breach_1khz
    assert not feas.feasible and "too low" in feas.message()
    assert f"t = {feas.predicted_failure_time:.1f} s" in feas.message()
    assert feas.required_control_rate_hz > 1000.0
    assert result.status == "breach", result.message
    observed = result.metrics["end_time"]
    assert abs(observed - feas.predicted_failure_time) < 0.3 * feas.predicted_failure_time, (
        observed, feas.predicted_failure_time)
    saved = _check_partial(result, scn, tmp_path / "run")
    assert saved["first_violation_time"] == observed and saved["envelope_violated"] is True
    assert saved["required_control_rate_hz"] == pytest.approx(feas.required_control_rate_hz)
    # Up to a few seconds before the predicted time the envelope held at every logged sample.
    s = result.series
    held = s["t"] < feas.predicted_failure_time - 2.0
    assert np.all(np.abs(s["e"][held]) < s["rho"][held])


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_mujoco_instability_ends_the_run_as_diverged_with_its_text(paper_scenario, monkeypatch, capfd):
    """A controller that commands an absurd (finite) torque after 0.2 s: MuJoCo flags the control as
    unstable; the run ends "diverged" at that instant with MuJoCo's own message, which is captured (not
    printed, no MUJOCO_LOG.TXT) and kept in metrics.json, and no row is logged after it."""
    original = PPCController.command

    def absurd(self, t, *args, **kwargs):
        cmd = original(self, t, *args, **kwargs)
        return Command(cmd.u_B * 1e200, cmd.diagnostics) if t > 0.2 else cmd

    monkeypatch.setattr(PPCController, "command", absurd)
    scn = paper_scenario(1, {"duration": 0.5, "controller.backend": "reference",
                             "controller.performance.rho_inf": 0.2})
    result = simulate(scn)
    assert result.status == "diverged"
    assert result.message.startswith("MuJoCo: ") and "CTRL" in result.message
    assert 0.2 < result.metrics["end_time"] <= 0.202
    assert result.series["t"][-1] <= result.metrics["end_time"]
    assert result.metrics["mujoco_warnings"] and "unstable" in result.metrics["mujoco_warnings"][0]
    assert np.all(np.isfinite(result.series["q"]))
    assert "WARNING" not in capfd.readouterr().err

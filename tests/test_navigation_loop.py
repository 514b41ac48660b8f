"""The navigation block in the closed loop: the same compiled functions on both loop paths, the
estimator's series logged, the referee judging the truth, noise-free sensors leaving no estimation error on
the physics engine's motion, and the run without sensors unchanged."""

from __future__ import annotations

import numpy as np
from conftest import paper_raw
from test_compiled import _CompiledPD, _PythonPD

from ppc_mj.api import scenario_from_dict, simulate
from ppc_mj.controllers.base import ControllerSetup
from ppc_mj.envs.engine import Engine
from ppc_mj.loop.navigation import NAV_SERIES
from ppc_mj.maths.attitude import Z, quat_to_mrp
from ppc_mj.maths.formation import neighbourhood_error
from ppc_mj.scenario.sensors import ARCSEC

SENSORS = {"spacecraft.sensors": {"star_tracker": {"rate_hz": 10.0, "latency": 0.02, "outages": [
    {"start": 0.3, "end": 0.5}]}, "gyro": {"initial_bias": 50.0}}, "navigation.estimator": "mekf"}


def test_both_loop_paths_navigate_alike_and_log_the_estimate():
    """One law through the native callback and the Python path: the same series bit for bit, the
    navigation's included; the estimation error logged is what the controller's measurement misses of the
    truth (within the filter's 3-sigma for nearly all samples)."""
    scn = scenario_from_dict(paper_raw(1, {"duration": 0.6, **SENSORS}))
    setup = ControllerSetup(scn.n, scn.graph, scn.graph.a0 > 0, scn.control_period, None, {}, None, None, None)
    native_run, python_run = simulate(scn, _CompiledPD(setup)), simulate(scn, _PythonPD(setup))
    assert native_run.status == python_run.status == "completed"
    for name in ("q", "omega", "u", *NAV_SERIES):
        np.testing.assert_array_equal(native_run.series[name], python_run.series[name], err_msg=name)
    s = native_run.series
    assert s["nav_attitude_error"].shape == (len(s["t"]), scn.n, 3) and s["nav_3sigma"].shape[2] == 9
    err, three = np.abs(s["nav_attitude_error"]), s["nav_3sigma"][:, :, :3]
    assert 0.0 < err.max() < 200 * ARCSEC
    assert np.mean(err < three) > 0.95
    # During the outage the filter's attitude 3-sigma grows; the next sample brings it down again.
    t = s["t"]
    sig = s["nav_3sigma"][:, 0, 0]
    assert sig[np.searchsorted(t, 0.49)] > 1.5 * sig[np.searchsorted(t, 0.29)]
    assert sig[-1] < sig[np.searchsorted(t, 0.49)]


def test_noise_free_sensors_leave_no_estimation_error():
    """A noise-free gyro (no random walks, bias or scale-factor error) and star tracker on spacecraft that
    MuJoCo turns at up to 0.2 rad/s under the controller's torques: the estimate misses the truth by less than
    1e-9 rad (the gyro's reading is its mean rate over the control period, not the rate at its end), and the
    controller's neighbourhood error equals the referee's to round-off."""
    exact = {"spacecraft.sensors": {"star_tracker": {"noise_arcsec": 0.0, "latency": 0.02},
                                    "gyro": {"angle_random_walk": 0.0, "rate_random_walk": 0.0, "initial_bias": 0.0,
                                             "scale_factor_ppm": 0.0}},
             "navigation.estimator": "mekf", "controller.backend": "fast", "controller.performance.rho_inf": 0.2}
    run = simulate(scenario_from_dict(paper_raw(1, {"duration": 2.0, **exact})))
    s = run.series
    assert run.status == "completed"
    assert np.abs(s["omega"]).max() > 0.2 and np.abs(np.diff(s["omega"], axis=0)).max() > 0.01
    assert np.abs(s["nav_attitude_error"]).max() < 1e-9
    np.testing.assert_allclose(s["reported_e"], s["e"], rtol=0, atol=1e-9)


def test_the_learning_environment_observes_the_estimate_and_is_judged_on_the_truth():
    """Its agents observe what the navigation gives the controller (the MEKF's attitude, off the truth by
    the estimation error), while the referee judges the true state."""
    scn = scenario_from_dict(paper_raw(1, {"duration": 0.05, **SENSORS}))
    engine = Engine(scn)
    obs = engine.reset([scn.seed]).copy()
    truth = quat_to_mrp(engine.plant.quat, scn.x_init)
    assert 0.0 < np.abs(obs[:, 0:3] - truth).max() < 100 * ARCSEC  # x is the estimate, not the truth
    engine.step(np.zeros((scn.n, 3)))
    x = quat_to_mrp(engine.plant.quat, scn.x_init)
    x_dot = np.einsum("nij,nj->ni", Z(x), engine.plant.omega)
    e, _ = neighbourhood_error(scn.graph, x, x_dot, x[scn.graph.src], x_dot[scn.graph.src],
                               np.ones(len(scn.graph.src)), *scn.leader.evaluate(engine.t)[:2])
    np.testing.assert_allclose(engine.referee.xi(), e / engine.episodes[0].envelope.rho(engine.t), rtol=1e-9)


def test_without_sensors_the_series_have_no_navigation():
    """The default (no spacecraft.sensors, navigation.estimator none) logs no navigation series."""
    run = simulate(scenario_from_dict(paper_raw(1, {"duration": 0.02, "controller.type": "ppc",
                                                      "controller.backend": "fast"})))
    assert run.status == "completed" and not set(NAV_SERIES) & set(run.series)

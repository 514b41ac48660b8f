"""Truth tests of the sensors and the attitude estimator, standalone (no MuJoCo): the gyro's Allan deviation
against its specified angle and rate random walks, the star tracker's noise statistics and timing, the
MEKF's consistency (NEES within its chi-square bounds over 20 seeds), its steady state against
Farrenkopf's closed form (and that against SciPy's Riccati solver), bias convergence and latency."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import linalg, stats
from scipy.spatial.transform import Rotation

from ppc_mj.errors import ScenarioError
from ppc_mj.loop.navigation import NX, R_SAMPLE, Navigator
from ppc_mj.maths.navigation import envelope_noise_floor, farrenkopf, steady_attitude_sigma
from ppc_mj.scenario.build import load_scenario
from ppc_mj.scenario.sensors import (
    ARCSEC,
    DEG_PER_HOUR,
    GyroSpec,
    NavigationSpec,
    Outage,
    SensorTables,
    StarTrackerSpec,
    build_navigation,
)

RATE = np.array([0.01, -0.005, 0.02])  # [rad/s], a constant body rate


def truth(n: int, steps: int, dt: float, rate: np.ndarray = RATE, seed: int = 3) -> np.ndarray:
    """Attitudes (steps, n, 4) wxyz of spacecraft turning at a constant body rate from random attitudes."""
    q0 = Rotation.random(n, random_state=seed)
    out = np.empty((steps, n, 4))
    for k in range(steps):
        xyzw = (q0 * Rotation.from_rotvec(np.tile(rate * k * dt, (n, 1)))).as_quat()
        out[k] = xyzw[:, [3, 0, 1, 2]]
    return out


def run_filter(nav: NavigationSpec, quat: np.ndarray, seed: int, chunk: int = 500,
               rate: np.ndarray = RATE) -> dict[str, np.ndarray]:
    """The navigation block over the truth ``quat`` (steps, n, 4): its log rows and full covariances."""
    steps, n = quat.shape[:2]
    tables = SensorTables(nav, n, seed, block=10)
    block = Navigator(tables, np.zeros((n, 3)))
    omega = np.ascontiguousarray(np.tile(rate, (n, 1)))
    rows, covs = np.empty((steps, n, 12)), np.empty((steps, n, 6, 6))
    t = np.arange(steps) * nav.control_period
    for a in range(0, steps, chunk):
        tables.chunk(t[a:a + chunk])
        for j in range(min(chunk, steps - a)):
            k = a + j
            block.read(k, j, np.ascontiguousarray(quat[k]), omega)
            rows[k] = block.row
            covs[k] = block.ring[k % len(block.ring), :, 7:NX].reshape(n, 6, 6)
    return {"rows": rows, "P": covs}


def navigation(noise: float | tuple = 6.0, rate_hz: float = 5.0, latency: float = 0.0, dt: float = 0.01,
               **gyro: float) -> NavigationSpec:
    """A navigation spec with the given star tracker and gyro (defaults otherwise)."""
    return build_navigation(StarTrackerSpec(noise, rate_hz, latency), GyroSpec(**gyro), "mekf", dt, False)


def overlapping_adev(rate: np.ndarray, dt: float, taus: np.ndarray) -> np.ndarray:
    """Overlapping Allan deviation of rate samples (L, ...) at the averaging times ``taus`` (IEEE 952)."""
    theta = np.concatenate([np.zeros((1,) + rate.shape[1:]), np.cumsum(rate, axis=0) * dt])
    out = []
    for tau in taus:
        m = int(round(tau / dt))
        d = theta[2 * m:] - 2.0 * theta[m:-m] + theta[:-2 * m]
        out.append(np.sqrt(np.mean(d**2) / (2.0 * tau**2)))
    return np.array(out)


def test_gyro_allan_deviation_matches_the_angle_and_rate_random_walks():
    """Slope -1/2 with N at tau = 1 s, slope +1/2 with K at tau = 3 s (IEEE 952 readings of the lines)."""
    arw, rrw = 0.15, 100.0  # deg/sqrt(h), deg/h/sqrt(h): the lines cross at tau_c = sqrt(3) N / K ~ 56 s
    nav = navigation(dt=0.1, angle_random_walk=arw, rate_random_walk=rrw, initial_bias=0.0, scale_factor_ppm=0.0)
    tables = SensorTables(nav, 2, seed=11, block=100)
    steps, dt = 400_000, 0.1
    rate = np.empty((steps, 2, 3))
    for a in range(0, steps, 50_000):
        tables.chunk(np.arange(a, a + 50_000) * dt)
        rate[a:a + 50_000] = tables.gyro
    rate = rate.reshape(steps, 6)
    n_true, k_true = GyroSpec(angle_random_walk=arw).sigma_v, GyroSpec(rate_random_walk=rrw).sigma_u
    short = np.array([0.2, 0.3, 0.5, 1.0, 2.0])
    adev = overlapping_adev(rate, dt, short)
    slope = np.polyfit(np.log(short), np.log(adev), 1)[0]
    n_fit = adev[short == 1.0][0]
    assert slope == pytest.approx(-0.5, abs=0.02)
    assert n_fit == pytest.approx(n_true, rel=0.02)
    long = np.array([600.0, 1000.0, 1500.0, 2000.0, 3000.0])
    adev = overlapping_adev(rate, dt, long)
    slope = np.polyfit(np.log(long), np.log(adev), 1)[0]
    k_fit = math.exp(np.mean(np.log(adev) - 0.5 * np.log(long / 3.0)))  # the +1/2 line through the points at tau = 3
    assert slope == pytest.approx(0.5, abs=0.1)
    assert k_fit == pytest.approx(k_true, rel=0.12)


def test_star_tracker_noise_statistics_and_sample_times():
    """The sample is q (x) exp(v/2): v recovered with SciPy has zero mean, the specified sigma per axis, no
    correlation between axes or from one sample to the next, and is Gaussian."""
    sigma = (5.0, 8.0, 40.0)
    nav = navigation(noise=sigma, rate_hz=100.0)  # a sample every control period
    steps, n = 20_000, 2
    quat = truth(n, 1, 0.01)[0]
    tables = SensorTables(nav, n, seed=5, block=10)
    block = Navigator(tables, np.zeros((n, 3)))
    tables.chunk(np.arange(steps) * 0.01)
    q_m = np.empty((steps, n, 4))
    omega = np.zeros((n, 3))
    for k in range(steps):
        block.read(k, k, quat, omega)
        q_m[k] = block.ring[0, :, R_SAMPLE:R_SAMPLE + 4]
    # SciPy on all samples at once: the same q^-1 (x) q_m per sample as one call a step
    rel = (Rotation.from_quat(np.tile(quat[:, [1, 2, 3, 0]], (steps, 1))).inv()
           * Rotation.from_quat(q_m.reshape(-1, 4)[:, [1, 2, 3, 0]]))
    v = rel.as_rotvec() / ARCSEC
    count = len(v)
    assert np.all(np.abs(v.mean(axis=0)) < 4.0 * np.array(sigma) / math.sqrt(count))
    assert v.std(axis=0) == pytest.approx(sigma, rel=0.03)
    corr = np.corrcoef(v.T)
    assert np.all(np.abs(corr[np.triu_indices(3, 1)]) < 4.0 / math.sqrt(count))
    per_agent = v.reshape(steps, n, 3)
    lag = [np.corrcoef(per_agent[1:, i, c], per_agent[:-1, i, c])[0, 1] for i in range(n) for c in range(3)]
    assert np.all(np.abs(lag) < 4.0 / math.sqrt(steps))
    assert all(stats.kstest(v[:, c] / sigma[c], "norm").pvalue > 1e-3 for c in range(3))
    # Timing: every sample period from t = 0, none inside an outage window.
    star = StarTrackerSpec(6.0, 4.0, 0.0, (Outage(1.0, 2.0),))
    tables = SensorTables(build_navigation(star, GyroSpec(), "mekf", 0.05, False), 1, seed=0)
    t = np.arange(80) * 0.05
    tables.chunk(t)
    taken = t[tables.star[:, 0, 3] > 0]
    assert taken.tolist() == pytest.approx([0.0, 0.25, 0.5, 0.75, 2.0, 2.25, 2.5, 2.75, 3.0, 3.25, 3.5, 3.75])
    # An outage on some spacecraft only: the others keep sampling through it.
    star = StarTrackerSpec(6.0, 4.0, 0.0, (Outage(1.0, 2.0, (2,)), Outage(3.0, 3.5)))
    tables = SensorTables(build_navigation(star, GyroSpec(), "mekf", 0.05, False, 3), 3, seed=0)
    tables.chunk(t)
    every = [0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.5, 3.75]
    assert t[tables.star[:, 0, 3] > 0].tolist() == t[tables.star[:, 2, 3] > 0].tolist() == pytest.approx(every)
    assert t[tables.star[:, 1, 3] > 0].tolist() == pytest.approx([v for v in every if not 1.0 <= v < 2.0])


def test_tables_do_not_depend_on_chunk_length():
    """Drawn block by block: the same instants give the same tables however the chunks cut them."""
    nav = navigation()
    whole, cut = SensorTables(nav, 3, seed=9, block=10), SensorTables(nav, 3, seed=9, block=10)
    t = np.arange(200) * 0.01
    whole.chunk(t)
    parts = []
    for a, b in ((0, 30), (30, 40), (40, 200)):
        cut.chunk(t[a:b])
        parts.append((cut.gyro.copy(), cut.bias.copy(), cut.star.copy()))
    for k, table in enumerate((whole.gyro, whole.bias, whole.star)):
        np.testing.assert_array_equal(np.concatenate([p[k] for p in parts]), table)


def test_filter_is_consistent_nees_within_chi_square_bounds():
    """The 6-state NEES averaged over 30 seeds x 2 spacecraft lies within its two-sided 95% chi-square
    bounds at (at least) 90% of the instants (95% expected); the scale factor, which the filter does not
    model, is off."""
    nav = navigation(noise=(6.0, 6.0, 40.0), scale_factor_ppm=0.0, initial_bias=20.0, rate_random_walk=20.0)
    steps, n, seeds = 3000, 2, 30
    quat = truth(n, steps, 0.01)
    nees = np.zeros(steps)
    for seed in range(seeds):
        out = run_filter(nav, quat, seed)
        e = out["rows"][:, :, :6]
        nees += np.einsum("kni,kni->k", e, np.linalg.solve(out["P"], e[..., None])[..., 0])
    runs = seeds * n
    mean = nees / runs
    lo, hi = stats.chi2.ppf([0.025, 0.975], 6 * runs) / runs
    inside = np.mean((mean > lo) & (mean < hi))
    assert inside >= 0.90, f"NEES inside its bounds at {inside:.1%} of instants"
    assert np.mean(mean) == pytest.approx(6.0, rel=0.1)


def test_farrenkopf_closed_form_against_the_riccati_solution():
    """The closed form is the steady state of the discrete Riccati equation of the single-axis filter."""
    sn, sv, su, dt = 6 * ARCSEC, 1e-5, 1e-7, 0.2
    for sv, su in ((1e-5, 1e-7), (1e-4, 1e-5), (1e-6, 1e-9)):
        A = np.array([[1.0, -dt], [0.0, 1.0]])
        Q = np.array([[sv**2 * dt + su**2 * dt**3 / 3, -su**2 * dt**2 / 2], [-su**2 * dt**2 / 2, su**2 * dt]])
        pre = linalg.solve_discrete_are(A.T, np.array([[1.0], [0.0]]), Q, np.array([[sn**2]]))
        f = farrenkopf(sn, sv, su, dt)
        post = pre - pre[:, :1] @ pre[:1, :] / (pre[0, 0] + sn**2)
        assert f["attitude_pre"] == pytest.approx(pre[0, 0], rel=1e-9)
        assert f["bias_pre"] == pytest.approx(pre[1, 1], rel=1e-6)
        assert f["attitude_post"] == pytest.approx(post[0, 0], rel=1e-9)
        assert f["bias_post"] == pytest.approx(post[1, 1], rel=1e-6)
        assert f["cross_post"] == pytest.approx(post[0, 1], rel=1e-6)


def test_steady_state_attitude_covariance_matches_farrenkopf():
    """On a constant-rate spacecraft: the filter's attitude variance just before and just after an update,
    and the simulated error's, against Farrenkopf's closed form at the star tracker's sample period."""
    arw, rrw, sn = 1.0, 200.0, 6.0
    nav = navigation(noise=sn, angle_random_walk=arw, rate_random_walk=rrw, scale_factor_ppm=0.0,
                     initial_bias=1.0)
    steps, n = 6000, 8
    out = run_filter(nav, truth(n, steps, 0.01), seed=2)
    g = nav.gyro
    f = farrenkopf(sn * ARCSEC, g.sigma_v, g.sigma_u, 0.2)
    settled = np.arange(steps) >= 2000
    post = settled & (np.arange(steps) % 20 == 0)
    pre = settled & (np.arange(steps) % 20 == 19)
    P11 = np.einsum("knii->kn", out["P"][:, :, :3, :3]) / 3.0
    pre_var = steady_attitude_sigma(np.array([sn * ARCSEC]), g.sigma_v, g.sigma_u, 0.2, 0.19)[0] ** 2
    assert P11[post].mean() == pytest.approx(f["attitude_post"], rel=0.01)
    assert P11[pre].mean() == pytest.approx(pre_var, rel=0.01)
    err = out["rows"][post][:, :, :3]
    count = err.size / 3  # correlated over time: a loose bound for the sample variance
    assert np.mean(err**2) == pytest.approx(f["attitude_post"], rel=max(0.1, 6.0 / math.sqrt(count)))


def test_bias_estimate_converges():
    """From a 20 deg/h initial bias, in 60 s the bias error falls inside the filter's 3-sigma and on average
    below a tenth of where it started, and its 3-sigma shrinks."""
    nav = navigation(initial_bias=20.0, scale_factor_ppm=0.0)
    steps, n = 6000, 6
    rows = run_filter(nav, truth(n, steps, 0.01), seed=4)["rows"]
    start, end = np.abs(rows[0, :, 3:6]), np.abs(rows[-1, :, 3:6])
    assert np.all(end < rows[-1, :, 9:12])
    assert end.mean() < 0.1 * start.mean()
    assert np.all(rows[-1, :, 9:12] < 0.2 * rows[0, :, 9:12])
    assert rows[0, 0, 9] == pytest.approx(3 * 20.0 * DEG_PER_HOUR)


def test_latency_applies_samples_at_their_time_of_validity():
    """With samples arriving d periods late, the estimate equals the latency-free filter's wherever that one
    has seen no sample younger than d periods (to round-off)."""
    d, m = 7, 20
    late, prompt = navigation(latency=d * 0.01), navigation(latency=0.0)
    assert (late.latency_periods, late.sample_periods) == (d, m)
    quat = truth(2, 400, 0.01)
    a, b = run_filter(late, quat, seed=1)["rows"], run_filter(prompt, quat, seed=1)["rows"]
    k = np.arange(400)
    same = (k % m >= d)
    np.testing.assert_allclose(a[same], b[same], rtol=1e-9, atol=1e-13)
    assert not np.allclose(a[~same & (k > m)], b[~same & (k > m)], rtol=1e-6, atol=0.0)


def test_noise_floor_maps_the_attitude_error_to_the_envelope():
    """3 sigma of the neighbourhood error's estimation part: one neighbour of weight one is sqrt(2) sigma_x."""
    sigma = steady_attitude_sigma(np.array([6.0, 40.0]) * ARCSEC, 1e-5, 1e-7, 0.2, 0.25)
    f = farrenkopf(40.0 * ARCSEC, 1e-5, 1e-7, 0.2)
    assert sigma[1] ** 2 > f["attitude_pre"] > sigma[0] ** 2  # 0.25 s stale > one sample period
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    assert envelope_noise_floor(0.01, a, np.array([0.0, 0.0])) == pytest.approx(3 * 0.25 * 0.01 * math.sqrt(2))
    assert envelope_noise_floor(0.01, np.zeros((1, 1)), np.array([2.0])) == pytest.approx(3 * 0.25 * 0.01 * 2.0)


@pytest.mark.parametrize(("overrides", "key"), [
    (["navigation.estimator=mekf"], "navigation.estimator"),
    (["spacecraft.sensors={}"], "spacecraft.sensors"),
    (["spacecraft.sensors={}", "navigation.estimator=mekf", "faults.sensor_noise.attitude=0.001"],
     "faults.sensor_noise"),
    (["spacecraft.sensors={star_tracker: {rate_hz: 3}}", "navigation.estimator=mekf"],
     "spacecraft.sensors.star_tracker.rate_hz"),
    (["spacecraft.sensors={star_tracker: {outages: [{start: 2, end: 1}]}}", "navigation.estimator=mekf"],
     "spacecraft.sensors.star_tracker.outages.0.end"),
    (["spacecraft.sensors={star_tracker: {outages: [{start: 1, end: 2, agents: [7]}]}}", "navigation.estimator=mekf"],
     "spacecraft.sensors.star_tracker.outages.0.agents"),
    (["spacecraft.sensors={star_tracker: {outages: [{start: 1, end: 2, agents: []}]}}", "navigation.estimator=mekf"],
     "spacecraft.sensors.star_tracker.outages.0.agents"),
])
def test_scenario_keys_are_checked(overrides, key):
    with pytest.raises(ScenarioError, match=f"^{key}"):
        load_scenario("scenarios/scenario1_1khz.yaml", overrides)

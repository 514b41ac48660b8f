"""Truth tests of the sensors and the attitude estimator, standalone (no MuJoCo): the gyro's Allan deviation
against its specified angle and rate random walks, its reading as the mean rate over a sample (a noise-free
gyro and star tracker leave no error), the star tracker's noise statistics and timing, the 9-state MEKF
against an independent NumPy/SciPy filter, its consistency at the shipped settings (full-covariance NEES and
per-state normalised errors over 30 seeds, an outage included), its steady state against Farrenkopf's closed
form (and that against SciPy's Riccati solver), bias and scale-factor convergence, latency, and the noise
floor: the MRP map of the attitude error against finite differences, the in-run floor against an
independent covariance recursion, and what `validate` prints of it."""

from __future__ import annotations

import contextlib
import io
import math

import numba
import numpy as np
import pytest
from scipy import linalg, stats
from scipy.spatial.transform import Rotation

from ppc_mj.cli import main
from ppc_mj.errors import ScenarioError
from ppc_mj.loop.navigation import NAV_SERIES, NW, RW, Navigator, navigate_into
from ppc_mj.maths.attitude import Z, mrp_to_quat, quat_multiply, quat_to_mrp, small_rotation
from ppc_mj.maths.navigation import (
    NX,
    R_SAMPLE,
    SCRATCH,
    estimation_floor,
    farrenkopf,
    mapped_variance,
    steady_attitude_variance,
)
from ppc_mj.scenario.analysis import noise_floor
from ppc_mj.scenario.build import initial_envelope, load_scenario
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
LOWGRADE = "scenarios/navigation/scenario1_1khz_lowgrade.yaml"
# Columns of a navigation row: the errors of the nine states, their 3-sigma, the NEES.
ERR, SIG, NEES = slice(0, 9), slice(9, 18), 18


def truth(n: int, steps: int, dt: float, rate: np.ndarray = RATE, seed: int = 3) -> np.ndarray:
    """Attitudes (steps, n, 4) wxyz of spacecraft turning at a constant body rate from random attitudes."""
    q0 = Rotation.random(n, random_state=seed)
    out = np.empty((steps, n, 4))
    for k in range(steps):
        xyzw = (q0 * Rotation.from_rotvec(np.tile(rate * k * dt, (n, 1)))).as_quat()
        out[k] = xyzw[:, [3, 0, 1, 2]]
    return out


def wobble(n: int, steps: int, dt: float, seed: int = 3, amplitude: float = 0.6) -> np.ndarray:
    """Attitudes (steps, n, 4) of spacecraft in a slewing, nodding motion: q0 (x) exp(r(t)) with a rotation
    vector r(t) of sinusoids and a drift, body rates up to a few tenths of a rad/s that turn about all axes."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps)[:, None, None] * dt
    nu, phase = rng.uniform(0.2, 0.8, size=(1, n, 3)), rng.uniform(0, 2 * np.pi, size=(1, n, 3))
    r = amplitude * np.sin(nu * t + phase) + 0.05 * t
    q0 = Rotation.random(n, random_state=seed)
    out = np.empty((steps, n, 4))
    for i in range(n):
        out[:, i] = (q0[i] * Rotation.from_rotvec(r[:, i])).as_quat()[:, [3, 0, 1, 2]]
    return out


def mean_rates(quat: np.ndarray, dt: float) -> np.ndarray:
    """What a perfect rate-integrating gyro reports (steps - 1, n, 3): the rotation vector of each step's
    attitude increment over dt, by SciPy."""
    xyzw = quat[..., [1, 2, 3, 0]]
    a, b = Rotation.from_quat(xyzw[:-1].reshape(-1, 4)), Rotation.from_quat(xyzw[1:].reshape(-1, 4))
    return (a.inv() * b).as_rotvec().reshape(quat.shape[0] - 1, quat.shape[1], 3) / dt


@numba.njit(cache=True)
def _drive(k0, quat, omega, gyro, bias, star, scale, init_error, params, ring, scratch, x, x_dot, omega_B, row,
           every, rows, P, rates):  # pragma: no cover - compiled
    """The navigation block over a chunk of instants, keeping every ``every``-th row and covariance."""
    for j in range(quat.shape[0]):
        k = k0 + j
        navigate_into(k, quat[j], omega, gyro[j], bias[j], star[j], scale, init_error, params, ring, scratch, x,
                      x_dot, omega_B, row)
        if k % every == 0:
            rows[k // every] = row
            P[k // every] = ring[k % ring.shape[0], :, 10:NX]
            rates[k // every] = omega_B


def run_filter(nav: NavigationSpec, quat: np.ndarray, seed: int, chunk: int = 5000, every: int = 1,
               rate: np.ndarray | None = None, block: int = 1000) -> dict[str, np.ndarray]:
    """The navigation block over the truth ``quat`` (steps, n, 4): its log rows, full covariances (9 x 9)
    and the rates it hands the controller, every ``every``-th instant; ``rate`` the body rate at t = 0
    (default: the first step's mean rate); the tables drawn ``block`` instants at a time."""
    steps, n = quat.shape[:2]
    tables = SensorTables(nav, n, seed, block=block)
    omega = np.ascontiguousarray(mean_rates(quat[:2], nav.control_period)[0] if rate is None else
                                 np.tile(rate, (n, 1)))
    kept = (steps + every - 1) // every
    rows, P, rates = np.empty((kept, n, NW)), np.empty((kept, n, 81)), np.empty((kept, n, 3))
    ring, scratch = np.zeros((nav.latency_periods + 1, n, RW)), np.zeros(SCRATCH)
    x, x_dot, omega_B, row = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, NW))
    t = np.arange(steps) * nav.control_period
    for a in range(0, steps, chunk):
        tables.chunk(t[a:a + chunk])
        _drive(a, np.ascontiguousarray(quat[a:a + chunk]), omega, tables.gyro, tables.bias, tables.star, tables.scale,
               tables.init_error, tables.params(), ring, scratch, x, x_dot, omega_B, row, every, rows, P, rates)
    return {"rows": rows, "P": P.reshape(kept, n, 9, 9), "rates": rates, "tables": tables}


def navigation(noise: float | tuple = 6.0, rate_hz: float = 5.0, latency: float = 0.0, dt: float = 0.01,
               outages: tuple = (), scale_factor: str = "estimate", **gyro: float) -> NavigationSpec:
    """A navigation spec with the given star tracker, gyro and filter (defaults otherwise)."""
    return build_navigation(StarTrackerSpec(noise, rate_hz, latency, outages), GyroSpec(**gyro), "mekf", dt, False,
                            n=None, scale_factor=scale_factor)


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


def test_gyro_reads_its_mean_rate_and_a_noise_free_filter_follows_the_motion_exactly():
    """A rate-integrating gyro reports the angle it integrated over the sample: with a scale-factor error
    only, the reading is (1 + s) times the rotation vector of the attitude increment over dt (SciPy). With
    no noise at all (gyro and star tracker), the estimate follows a slewing, nodding spacecraft to round-off,
    far below the (omega(t) - omega(t - dt)) dt / 2 a reading of the end-of-step rate would leave."""
    dt, steps = 0.001, 5000
    quat = wobble(3, steps, dt, seed=8)
    scale_only = navigation(noise=0.0, dt=dt, latency=0.02, angle_random_walk=0.0, rate_random_walk=0.0,
                            initial_bias=0.0, scale_factor_ppm=2000.0)
    out = run_filter(scale_only, quat, seed=2)
    rates = mean_rates(quat, dt)
    s = out["tables"].scale
    assert np.abs(rates).max() > 0.2 and np.abs(np.diff(rates, axis=0)).max() / dt > 0.1  # it turns, unevenly
    # omega_B = (reading - beta_hat) / (1 + s_hat) with nothing estimated yet at k = 1: (1 + s) omega
    np.testing.assert_allclose(out["rates"][1], s * rates[0], rtol=1e-12)
    exact = navigation(noise=0.0, dt=dt, latency=0.02, angle_random_walk=0.0, rate_random_walk=0.0, initial_bias=0.0,
                       scale_factor_ppm=0.0)
    out = run_filter(exact, quat, seed=2)
    np.testing.assert_allclose(out["rates"][1:], rates, rtol=0, atol=1e-12)
    assert np.abs(out["rows"][:, :, 0:3]).max() < 1e-9
    assert np.all(out["rows"][:, :, NEES] == 0.0)  # no state is uncertain: nothing to normalise


def mm(*factors: np.ndarray) -> np.ndarray:
    """A matrix product by einsum: these 9 x 9 and 18 x 18 products would go to a threaded BLAS, slow on a
    shared machine."""
    out = factors[0]
    for f in factors[1:]:
        out = np.einsum("ij,jk->ik", out, f)
    return out


def expm_series(M: np.ndarray, terms: int = 12) -> np.ndarray:
    """exp(M) by its power series, for the small ||M|| (about |omega| dt) of one step."""
    out, term = np.eye(len(M)), np.eye(len(M))
    for k in range(1, terms):
        term = mm(term, M) / k
        out = out + term
    assert np.abs(term).max() < 1e-30 * max(1.0, np.abs(out).max())
    return out


class ReferenceMEKF:
    """An independent 9-state MEKF (attitude, bias, scale factor) in NumPy and SciPy: the continuous error
    model discretised with the matrix exponential (Van Loan's method for the process noise), the attitude in
    SciPy's Rotation, the update with Joseph's form; ``consider`` keeps the scale factor out of the update (a
    Schmidt filter)."""

    def __init__(self, q0: Rotation, nav: NavigationSpec) -> None:
        g, st = nav.gyro, nav.star_tracker
        self.q, self.beta, self.s, self.dt = q0, np.zeros(3), np.zeros(3), nav.control_period
        self.var_v, self.var_u, self.R = g.sigma_v**2, g.sigma_u**2, np.diag(st.sigma**2)
        self.P = np.diag([*st.sigma**2, *[g.sigma_bias0**2] * 3, *[g.sigma_scale**2] * 3])
        self.consider = nav.scale_factor == "consider"

    def van_loan(self, omega_m: np.ndarray) -> np.ndarray:
        """The exponential of Van Loan's matrix [[-F, G Q G^T], [0, F^T]] dt at the estimated rate."""
        D = 1.0 / (1.0 + self.s)
        w = D * (omega_m - self.beta)
        F, G = np.zeros((9, 9)), np.zeros((9, 6))
        F[:3, :3] = -np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        F[:3, 3:6], F[:3, 6:9] = -np.diag(D), -np.diag(D * w)
        G[:3, :3], G[3:6, 3:6] = -np.diag(D), np.eye(3)
        GQG = mm(G, np.diag([self.var_v] * 3 + [self.var_u] * 3), G.T)
        return np.block([[-F, GQG], [np.zeros((9, 9)), F.T]]) * self.dt

    def propagate(self, omega_m: np.ndarray) -> None:
        E = expm_series(self.van_loan(omega_m))
        w = (omega_m - self.beta) / (1.0 + self.s)
        self.q = self.q * Rotation.from_rotvec(w * self.dt)
        Phi = E[9:, 9:].T
        self.P = mm(Phi, self.P, Phi.T) + mm(Phi, E[:9, 9:])

    def update(self, q_m: Rotation) -> None:
        z = (self.q.inv() * q_m).as_rotvec()
        H = np.hstack([np.eye(3), np.zeros((3, 6))])
        K = mm(self.P, H.T, np.linalg.inv(self.P[:3, :3] + self.R))
        if self.consider:
            K[6:] = 0.0
        dx = K @ z
        self.q = self.q * Rotation.from_rotvec(dx[:3])
        self.beta, self.s = self.beta + dx[3:6], self.s + dx[6:]
        A = np.eye(9) - mm(K, H)
        self.P = mm(A, self.P, A.T) + mm(K, self.R, K.T)


@pytest.mark.parametrize("mode", ["estimate", "consider"])
def test_filter_matches_an_independent_mekf(mode):
    """Fed the same gyro readings and star-tracker samples (rebuilt from the tables and SciPy's attitude
    increments), the compiled filter and ReferenceMEKF agree: errors of all nine states within 1e-3 of their
    sigma, covariances within 1e-4 (the closed-form Q of Crassidis & Junkins against Van Loan's exact one)."""
    dt, steps = 0.01, 1000
    nav = navigation(noise=(6.0, 6.0, 40.0), dt=dt, scale_factor=mode, scale_factor_ppm=2000.0, initial_bias=20.0)
    quat = wobble(1, steps, dt, seed=5)
    out = run_filter(nav, quat, seed=7)
    tab = out["tables"]
    assert tab.init_error.shape == (1, 3)
    truth_rot = Rotation.from_quat(quat[:, 0, [1, 2, 3, 0]])
    ref = ReferenceMEKF(truth_rot[0] * Rotation.from_rotvec(tab.init_error[0]), nav)
    rates = mean_rates(quat, dt)[:, 0]
    M = ref.van_loan(rates[0])
    np.testing.assert_allclose(expm_series(M), linalg.expm(M), rtol=0, atol=1e-15)  # the series is SciPy's expm
    tab2 = SensorTables(nav, 1, 7, block=1000)  # the same draws again, from a fresh stream
    tab2.chunk(np.arange(steps) * dt)
    for k in range(steps):
        if k > 0:
            ref.propagate(tab2.scale[0] * rates[k - 1] + tab2.gyro[k, 0])
        if tab2.star[k, 0, 3] > 0:
            ref.update(truth_rot[k] * Rotation.from_rotvec(tab2.star[k, 0, :3]))
        row, P = out["rows"][k, 0], out["P"][k, 0]
        err = np.concatenate([(truth_rot[k].inv() * ref.q).as_rotvec(), ref.beta - tab2.bias[k, 0],
                              ref.s - (tab2.scale[0] - 1.0)])
        sigma = np.sqrt(np.diag(ref.P))
        np.testing.assert_allclose(row[ERR], err, rtol=0, atol=1e-3 * sigma.min(), err_msg=f"instant {k}")
        gap = np.abs(P - ref.P) / np.sqrt(np.outer(np.diag(ref.P), np.diag(ref.P)))
        assert gap.max() < 1e-4, f"instant {k}: covariances differ by {gap.max():.2g} of their scale"
    if mode == "consider":
        assert np.all(out["rows"][:, 0, 6:9] == -(tab2.scale[0] - 1.0))  # never estimated
        np.testing.assert_allclose(out["P"][-1, 0, 6:, 6:], np.eye(3) * nav.gyro.sigma_scale**2, rtol=1e-12)
    else:
        assert np.all(out["P"][-1, 0, [6, 7, 8], [6, 7, 8]] < 0.5 * nav.gyro.sigma_scale**2)  # it learns


def consistency(rows: np.ndarray, P: np.ndarray, sel: np.ndarray) -> tuple[float, float, np.ndarray]:
    """Over the runs (axis 1 of rows (T, R, NW)) at the instants ``sel``: the mean of the run-averaged NEES,
    the share of instants at which it lies inside its two-sided 95 % chi-square bounds (9 R degrees of
    freedom, over R), and each state's mean normalised error squared. The logged NEES is checked first
    against one computed here from the full covariance P (T, R, 9, 9)."""
    err = rows[sel][..., ERR]
    mine = np.einsum("kri,kri->kr", err, np.linalg.solve(P[sel], err[..., None])[..., 0])
    np.testing.assert_allclose(rows[sel][..., NEES], mine, rtol=1e-8)
    runs = rows.shape[1]
    mean = mine.mean(axis=1)
    lo, hi = stats.chi2.ppf([0.025, 0.975], 9 * runs) / runs
    z2 = (err / (rows[sel][..., SIG] / 3.0)) ** 2
    return float(mean.mean()), float(np.mean((mean > lo) & (mean < hi))), z2.mean(axis=(0, 1))


def test_filter_is_consistent_at_the_shipped_settings():
    """The shipped sensors (6/6/40 arcsec at 5 Hz, 50 ms late; the STIM300-class gyro with its 500 ppm scale
    factor) at 1 kHz on slewing spacecraft, 30 seeds x 4 spacecraft, two of them with the star tracker out
    from 6 to 10 s: the full-covariance NEES (9 states) averages within 10 % of 9 and lies inside its 95 %
    bounds at >= 90 % of the instants, over the run and over the outage; each state's mean (e / sigma)^2 is
    near 1 (the filter that ignored the scale factor had 6.1 for a bias axis)."""
    dt, steps, seeds, every = 0.001, 16_000, 30, 20
    nav = navigation(noise=(6.0, 6.0, 40.0), dt=dt, latency=0.05, outages=(Outage(6.0, 10.0, (3, 4)),))
    assert nav.gyro.scale_factor_ppm == 500.0 and nav.gyro == GyroSpec()
    quat = wobble(4, steps, dt, seed=1)
    rows, P = [], []
    for seed in range(seeds):
        out = run_filter(nav, quat, seed, every=every)
        rows.append(out["rows"])
        P.append(out["P"])
    rows, P = np.concatenate(rows, axis=1), np.concatenate(P, axis=1)  # (T, seeds x 4, ...), agent = run % 4
    t = np.arange(rows.shape[0]) * every * dt
    nominal, outage = np.arange(rows.shape[1]) % 4 < 2, np.arange(rows.shape[1]) % 4 >= 2
    everywhere, blind = np.ones_like(t, dtype=bool), (t >= 6.0) & (t < 10.0)
    for runs, when, what in ((nominal, everywhere, "nominal"), (outage, everywhere, "outage, whole run"),
                             (outage, blind, "outage, 6-10 s")):
        mean, inside, z2 = consistency(rows[:, runs], P[:, runs], when)
        assert mean == pytest.approx(9.0, rel=0.1), what
        assert inside >= 0.9, f"{what}: NEES inside its bounds at {inside:.1%} of instants"
        assert np.all((z2 > 0.6) & (z2 < 1.5)), f"{what}: mean (e/sigma)^2 per state {np.round(z2, 2)}"
    sig = rows[:, outage, 9]
    assert sig[np.searchsorted(t, 9.9)].min() > 3 * sig[np.searchsorted(t, 5.9)].max()  # blind, it knows it


def test_considered_scale_factor_is_consistent_too():
    """With the scale factor considered rather than estimated, the covariance still covers it: NEES within 10 %
    of 9 at the shipped settings (20 seeds x 2 spacecraft)."""
    dt, steps, every = 0.001, 8000, 20
    nav = navigation(noise=(6.0, 6.0, 40.0), dt=dt, latency=0.05, scale_factor="consider")
    quat = wobble(2, steps, dt, seed=4)
    outs = [run_filter(nav, quat, seed, every=every) for seed in range(20)]
    rows, P = np.concatenate([o["rows"] for o in outs], axis=1), np.concatenate([o["P"] for o in outs], axis=1)
    mean, inside, z2 = consistency(rows, P, np.ones(rows.shape[0], dtype=bool))
    assert mean == pytest.approx(9.0, rel=0.1)
    assert inside >= 0.9
    assert np.all((z2 > 0.6) & (z2 < 1.5))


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
    out = run_filter(nav, truth(n, steps, 0.01), seed=2, rate=RATE)
    g = nav.gyro
    f = farrenkopf(sn * ARCSEC, g.sigma_v, g.sigma_u, 0.2)
    settled = np.arange(steps) >= 2000
    post = settled & (np.arange(steps) % 20 == 0)
    pre = settled & (np.arange(steps) % 20 == 19)
    P11 = np.einsum("knii->kn", out["P"][:, :, :3, :3]) / 3.0
    pre_var = steady_attitude_variance(np.array([sn * ARCSEC]), g.sigma_v, g.sigma_u, 0.2, 0.19)[0]
    assert P11[post].mean() == pytest.approx(f["attitude_post"], rel=0.01)
    assert P11[pre].mean() == pytest.approx(pre_var, rel=0.01)
    ages = np.arange(20) * 0.01
    assert P11[settled].mean() == pytest.approx(
        steady_attitude_variance(np.array([sn * ARCSEC]), g.sigma_v, g.sigma_u, 0.2, ages)[0], rel=0.01)
    err = out["rows"][post][:, :, :3]
    count = err.size / 3  # correlated over time: a loose bound for the sample variance
    assert np.mean(err**2) == pytest.approx(f["attitude_post"], rel=max(0.1, 6.0 / math.sqrt(count)))


def test_bias_and_scale_factor_estimates_converge():
    """From a 20 deg/h initial bias, in 60 s the bias error falls on average below a tenth of where it
    started and its 3-sigma shrinks; on a slewing spacecraft the 2000 ppm scale factor is learnt too (its
    3-sigma below half the prior), both errors within their sigma (mean (e/sigma)^2 near 1 over the 18 axes,
    none beyond 4 sigma), while on one turning about z only the x and y scale factors stay as uncertain as
    they started (within 0.1 %)."""
    nav = navigation(initial_bias=20.0, scale_factor_ppm=2000.0)
    steps, n = 6000, 6
    rows = run_filter(nav, wobble(n, steps, 0.01, seed=4), seed=4)["rows"]
    start, end = np.abs(rows[0, :, 3:6]), np.abs(rows[-1, :, 3:6])
    assert end.mean() < 0.1 * start.mean()
    assert np.all(rows[-1, :, 12:15] < 0.2 * rows[0, :, 12:15])
    assert rows[0, 0, 12] == pytest.approx(3 * 20.0 * DEG_PER_HOUR)
    for errors, three in ((rows[-1, :, 3:6], rows[-1, :, 12:15]), (rows[-1, :, 6:9], rows[-1, :, 15:18])):
        z = errors / (three / 3.0)
        assert np.all(np.abs(z) < 4.0) and 0.3 < np.mean(z**2) < 2.0, np.round(z, 2)
    assert np.all(rows[-1, :, 15:18] < 0.5 * 3 * 2000e-6)
    spin = run_filter(nav, truth(2, 2000, 0.01, rate=np.array([0.0, 0.0, 0.3])), seed=4, rate=[0.0, 0.0, 0.3])
    three = spin["rows"][-1, :, 15:18]
    assert np.all(three[:, :2] == pytest.approx(3 * 2000e-6, rel=1e-3)) and np.all(three[:, 2] < 0.5 * 3 * 2000e-6)


def test_latency_applies_samples_at_their_time_of_validity():
    """With samples arriving d periods late, the estimate equals the latency-free filter's wherever that one
    has seen no sample younger than d periods (to round-off)."""
    d, m = 7, 20
    late, prompt = navigation(latency=d * 0.01), navigation(latency=0.0)
    assert (late.latency_periods, late.sample_periods) == (d, m)
    quat = wobble(2, 400, 0.01)
    a, b = run_filter(late, quat, seed=1)["rows"], run_filter(prompt, quat, seed=1)["rows"]
    k = np.arange(400)
    same = (k % m >= d)
    np.testing.assert_allclose(a[same], b[same], rtol=1e-9, atol=1e-13)
    assert not np.allclose(a[~same & (k > m)], b[~same & (k > m)], rtol=1e-6, atol=0.0)


def test_the_attitude_error_maps_to_the_mrp_through_Z():
    """dx = Z(x) dalpha against finite differences of the MRP of the perturbed attitude (body-frame
    perturbation, quaternion product): the map's size is (1 + |x|^2) / 4 (a quarter at the identity, a half
    on the paper's leader), mapped_variance is diag(J P J^T), and one neighbour of weight one doubles the
    variance of the neighbourhood error's estimation part."""
    rng = np.random.default_rng(3)
    h = 1e-7
    for x in (np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([0.3, -0.5, 0.8]), rng.normal(size=3) * 0.4):
        q = mrp_to_quat(x)
        J = np.stack([(quat_to_mrp(quat_multiply(q, small_rotation(h * e)), x)
                       - quat_to_mrp(quat_multiply(q, small_rotation(-h * e)), x)) / (2 * h) for e in np.eye(3)], 1)
        np.testing.assert_allclose(J, Z(x), atol=1e-8)
        assert np.linalg.svd(J, compute_uv=False) == pytest.approx([(1 + x @ x) / 4] * 3, rel=1e-6)
        A = rng.normal(size=(3, 3))
        P = A @ A.T
        np.testing.assert_allclose(mapped_variance(x, P), np.diag(J @ P @ J.T), rtol=1e-6)
    var = np.array([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]])
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    np.testing.assert_allclose(estimation_floor(var, a, np.array([0.0, 1.0]))[0], 3 * np.sqrt(2 * var[0]))
    np.testing.assert_allclose(estimation_floor(var, np.zeros((1, 1)), np.array([2.0]))[0], 3 * 2 * np.sqrt(var[0]))


def independent_attitude_variance(nav: NavigationSpec, steps: int, blind: tuple[float, float] | None = None
                                  ) -> np.ndarray:
    """Per body axis, the attitude variance (steps, 3) a filter at rest holds: at zero rate the 9-state filter
    splits into three 2-state ones (attitude, bias; the scale factor unseen), here in NumPy, with the samples'
    latency handled by re-running from the covariance after the last sample whose time of validity is d
    instants old, and no samples taken in the window ``blind`` [s)."""
    g, st, dt, m, d = nav.gyro, nav.star_tracker, nav.control_period, nav.sample_periods, nav.latency_periods
    Phi = np.array([[1.0, -dt], [0.0, 1.0]])
    Q = np.array([[g.sigma_v**2 * dt + g.sigma_u**2 * dt**3 / 3, -g.sigma_u**2 * dt**2 / 2],
                  [-g.sigma_u**2 * dt**2 / 2, g.sigma_u**2 * dt]])
    taken = (np.arange(steps) % m == 0) & ~((blind is not None) & (np.arange(steps) * dt >= (blind or (0, 0))[0])
                                            & (np.arange(steps) * dt < (blind or (0, 0))[1]))
    out = np.empty((steps, 3))
    for c, sn in enumerate(st.sigma):
        P, prompt = np.diag([sn**2, g.sigma_bias0**2]), []
        for k in range(steps):  # the latency-free filter, after any update at k
            P = P if k == 0 else Phi @ P @ Phi.T + Q
            if taken[k]:
                P = P - np.outer(P[:, 0], P[0]) / (P[0, 0] + sn**2)
            prompt.append(P)
        P = np.diag([sn**2, g.sigma_bias0**2])
        for k in range(steps):
            if k > 0:
                P = Phi @ P @ Phi.T + Q
            if k >= d and taken[k - d]:  # the sample of k - d arrives: that filter's, d steps on
                P = prompt[k - d]
                for _ in range(d):
                    P = Phi @ P @ Phi.T + Q
            out[k, c] = P[0, 0]
    return out


def test_noise_floor_in_run_against_an_independent_covariance_recursion():
    """On the low-grade scenario (a leader at rest, 1 Hz samples 0.2 s late, a 20 deg/h initial bias), given
    formation offsets and a star-tracker outage on agent 2, the in-run floor that ``noise_floor`` gets from
    the filter's own steps along the trajectory equals the one from independent_attitude_variance mapped
    through each agent's Z(x0 - c_i) and the graph; the steady state equals SciPy's discrete Riccati solution
    at the sample period, averaged over the ages an estimate has; and the floor binds: rho(t) falls under it,
    where the run's envelope is first below it."""
    c = np.array([[0.2, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.2], [-0.2, 0.0, 0.0], [0.0, -0.2, 0.0],
                  [0.1, 0.1, -0.1]])
    held = ["duration=12", "graph.offsets=null", "controller.performance.rho0=auto", "controller.performance.decay=1",
            f"graph.formation={ {i + 1: list(v) for i, v in enumerate(c.tolist())} }"]
    scn = load_scenario(LOWGRADE, [*held, "spacecraft.sensors.star_tracker.outages=[{start: 3, end: 7, agents: [2]}]"])
    nav, graph = scn.navigation, scn.graph
    nf = noise_floor(scn)
    steps, m = 12_001, nav.sample_periods
    seen, blind = independent_attitude_variance(nav, steps), independent_attitude_variance(nav, steps, (3.0, 7.0))
    x = scn.leader.evaluate(0.0)[0] - c  # where each agent is held
    var = np.stack([seen if i != 1 else blind for i in range(scn.n)], axis=1)  # (steps, N, 3) body axes
    var_x = np.einsum("irb,kib->kir", Z(x) ** 2, var)  # diag(Z diag(var) Z^T)
    windows = np.stack([var_x[a:a + m].mean(axis=0) for a in range(0, steps, m)])  # (W, N, 3)
    A, d = graph.adjacency, graph.adjacency.sum(axis=1) + graph.a0
    expected = 3.0 * np.sqrt(d[:, None] ** 2 * windows + np.einsum("ij,wjc->wic", A**2, windows))
    np.testing.assert_allclose(nf.in_run, expected.max(axis=(1, 2)), rtol=1e-9)
    late = nf.t >= 6.0
    np.testing.assert_allclose(nf.late_by_agent, np.sqrt(np.mean(expected[late] ** 2, axis=0)), rtol=1e-9)
    seeing = noise_floor(load_scenario(LOWGRADE, held))
    assert nf.late_by_agent[1].max() > 1.1 * seeing.late_by_agent[1].max()  # agent 2's outage, in its floor
    np.testing.assert_allclose(nf.late_by_agent[3:], seeing.late_by_agent[3:])  # not in those without 2 as neighbour
    g, st, T = nav.gyro, nav.star_tracker, m * nav.control_period
    ages = (nav.latency_periods + np.arange(m)) * nav.control_period
    steady = []
    for sn in st.sigma:
        Phi = np.array([[1.0, -T], [0.0, 1.0]])
        Q = np.array([[g.sigma_v**2 * T + g.sigma_u**2 * T**3 / 3, -g.sigma_u**2 * T**2 / 2],
                      [-g.sigma_u**2 * T**2 / 2, g.sigma_u**2 * T]])
        pre = linalg.solve_discrete_are(Phi.T, np.array([[1.0], [0.0]]), Q, np.array([[sn**2]]))
        post = pre - np.outer(pre[:, 0], pre[0]) / (pre[0, 0] + sn**2)
        steady.append(np.mean([post[0, 0] - 2 * a * post[0, 1] + a * a * post[1, 1] + g.sigma_v**2 * a
                               + g.sigma_u**2 * a**3 / 3 for a in ages]))
    ss = (Z(x) ** 2) @ np.array(steady)  # (N, 3)
    assert nf.steady == pytest.approx((3.0 * np.sqrt(d[:, None] ** 2 * ss + A**2 @ ss)).max(), rel=1e-6)
    assert nf.in_run[-1] > 1.3 * nf.steady  # the bias is still being learnt at 12 s
    t, i, axis, rho, floor = nf.below
    env = initial_envelope(scn)
    assert rho == pytest.approx(env.rho(t)[i - 1, "xyz".index(axis)]) and rho < floor
    assert not nf.holds and np.all(env.rho(nf.t[nf.t < t]) >= nf.in_run[nf.t < t, None, None] - 1e-15)


def test_validate_prints_the_noise_floor_and_warns_below_it():
    """`validate` prints the in-run floor beside the steady state, and warns when rho(t) falls under it."""
    def validate(*overrides: str) -> str:
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            assert main(["validate", LOWGRADE, "--duration", "12", *[a for o in overrides for a in ("--set", o)]]) == 0
        return buf.getvalue()

    warned = validate()
    assert "warning: the envelope falls below the in-run noise floor at t = " in warned and "steady state" in warned
    held = validate("controller.performance.rho_inf=0.01")
    assert "warning: the envelope" not in held and "the envelope stays above it (rho_inf = 0.01)" in held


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
    (["navigation.scale_factor=consider"], "navigation.scale_factor"),
    (["spacecraft.sensors={}", "navigation.estimator=mekf", "navigation.scale_factor=ignore"],
     "navigation.scale_factor"),
])
def test_scenario_keys_are_checked(overrides, key):
    with pytest.raises(ScenarioError, match=f"^{key}"):
        load_scenario("scenarios/scenario1_1khz.yaml", overrides)


def test_navigation_series_are_named_once():
    """The log row's width is the sum of its series' (what the recording, the files and the figures read)."""
    assert sum(NAV_SERIES.values()) == NW == NEES + 1

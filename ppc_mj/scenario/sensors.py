"""The spacecraft's attitude sensors as flown (``spacecraft.sensors``: a star tracker and a rate gyro) and
the estimator between them and the controller (``navigation.estimator``), with the random tables the
loop's navigation block reads per chunk of control instants.

Everything random is drawn on a stream of its own from the run's seed, block by block (a block is a log
period of control instants in a run), so the draws do not depend on how many log periods a chunk holds
and both loop paths read the same tables. The gyro is sampled at the control rate; the star tracker every
``1 / rate_hz`` seconds, a whole number of control periods, its samples arriving ``latency`` seconds late.

Default figures. Gyro: the Sensonor STIM300 MEMS IMU's datasheet (angle random walk 0.15 deg/sqrt(h),
bias instability 0.5 deg/h, gyro scale-factor accuracy 500 ppm, bias over static temperature 5 deg/h);
it gives no rate random walk, so the default is representative: the random walk whose Allan deviation
K sqrt(tau / 3) reaches the 0.5 deg/h bias instability at tau = 1 h. Star tracker: representative of the
CubeSat class (a few arcsec across the boresight, tens about it, 5 Hz, tens of ms of latency), no one
datasheet read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ScenarioError
from ..maths.attitude import Array
from ..maths.navigation import NP, P_CONSIDER, P_DT, P_VAR_B0, P_VAR_N, P_VAR_S0, P_VAR_U, P_VAR_V, SCALE_FACTOR_MODES

ESTIMATORS = ("none", "mekf")
ARCSEC = math.pi / (180.0 * 3600.0)  # [rad]
DEG_PER_SQRT_HOUR = math.pi / 180.0 / 60.0  # 1 deg/sqrt(h) in rad/sqrt(s)
DEG_PER_HOUR = math.pi / 180.0 / 3600.0  # 1 deg/h in rad/s
DEG_PER_HOUR_SQRT_HOUR = DEG_PER_HOUR / 60.0  # 1 deg/h/sqrt(h) in rad/s^1.5
MAX_LATENCY_PERIODS = 10_000  # the filter keeps every control period's state for the latency
STAR_AXES = ("x", "y", "z")


@dataclass(frozen=True)
class Outage:
    """A window [start, end) [s] in which the star tracker delivers no sample (sun or Earth in view), on
    the spacecraft ``agents`` (1-based; default: all of them)."""

    start: float = field(metadata={"min": 0.0, "doc": "[s]"})
    end: float = field(metadata={"min": 0.0, "doc": "[s], after start"})
    agents: tuple[int, ...] = field(default=(), metadata={
        "min": 1, "doc": "The spacecraft (1-based) whose star tracker is out (default: all)"})


@dataclass(frozen=True)
class StarTrackerSpec:
    """A star tracker on each spacecraft, aligned with the body axes (boresight +z): 1-sigma noise per
    body axis [arcsec], samples per second [Hz], latency from a sample's time of validity to its arrival
    [s] and outage windows."""

    noise_arcsec: float | tuple[float, ...] = field(default=(6.0, 6.0, 40.0), metadata={
        "min": 0.0, "doc": "1-sigma noise about body x, y, z [arcsec] (one number: all three); z is the boresight"})
    rate_hz: float = field(default=5.0, metadata={"positive": True, "doc": "Samples per second [Hz]"})
    latency: float = field(default=0.05, metadata={"min": 0.0, "doc": "From time of validity to arrival [s]"})
    outages: tuple[Outage, ...] = field(default=(), metadata={"doc": "Windows [start, end) without samples"})

    @property
    def sigma(self) -> Array:
        """1-sigma noise per body axis [rad]."""
        return np.broadcast_to(np.asarray(self.noise_arcsec, dtype=float), (3,)) * ARCSEC


@dataclass(frozen=True)
class GyroSpec:
    """A three-axis rate gyro on each spacecraft, sampled at the control rate: angle random walk
    [deg/sqrt(h)], rate (bias) random walk [deg/h/sqrt(h)], 1-sigma initial bias [deg/h] and 1-sigma
    scale-factor error [ppm], drawn per spacecraft and axis."""

    angle_random_walk: float = field(default=0.15, metadata={"min": 0.0, "doc": "N [deg/sqrt(h)]"})
    rate_random_walk: float = field(default=0.9, metadata={"min": 0.0, "doc": "K [deg/h/sqrt(h)]"})
    initial_bias: float = field(default=5.0, metadata={"min": 0.0, "doc": "1-sigma bias at t = 0 [deg/h]"})
    scale_factor_ppm: float = field(default=500.0, metadata={"min": 0.0, "doc": "1-sigma scale-factor error [ppm]"})

    @property
    def sigma_v(self) -> float:
        """Angle random walk [rad/s^1/2]."""
        return self.angle_random_walk * DEG_PER_SQRT_HOUR

    @property
    def sigma_u(self) -> float:
        """Rate random walk [rad/s^3/2]."""
        return self.rate_random_walk * DEG_PER_HOUR_SQRT_HOUR

    @property
    def sigma_bias0(self) -> float:
        """1-sigma initial bias [rad/s]."""
        return self.initial_bias * DEG_PER_HOUR

    @property
    def sigma_scale(self) -> float:
        """1-sigma scale-factor error [-]."""
        return self.scale_factor_ppm * 1e-6


@dataclass(frozen=True)
class NavigationSpec:
    """The sensors and the estimator of a scenario, with their timing in control periods: the star
    tracker samples every ``sample_periods`` and its samples arrive ``latency_periods`` late; the filter
    estimates the gyro's scale factor or considers it (``scale_factor``, SCALE_FACTOR_MODES)."""

    star_tracker: StarTrackerSpec
    gyro: GyroSpec
    estimator: str
    control_period: float
    sample_periods: int
    latency_periods: int
    scale_factor: str = SCALE_FACTOR_MODES[0]


def _whole_periods(value: float, dt: float, key: str, what: str, minimum: int) -> int:
    periods = value / dt
    if abs(periods - round(periods)) > 1e-6 * max(periods, 1.0) or round(periods) < minimum:
        raise ScenarioError(f"{key}: {what} is not a whole number of control periods ({dt:g} s); use e.g. "
                            f"{max(round(periods), minimum) * dt:g} s")
    return int(round(periods))


def build_navigation(star: StarTrackerSpec | None, gyro: GyroSpec | None, estimator: str, dt: float,
                     sensor_noise: bool, n: int | None = None,
                     scale_factor: str = SCALE_FACTOR_MODES[0]) -> NavigationSpec | None:
    """The navigation of a scenario from its validated ``spacecraft.sensors`` (None: absent) and
    ``navigation.estimator`` (and ``navigation.scale_factor``), checked against the control period dt (and
    the outages' agents against the spacecraft count n, if given); None without sensors."""
    if scale_factor != SCALE_FACTOR_MODES[0] and estimator != "mekf":
        raise ScenarioError(f"navigation.scale_factor: '{scale_factor}' is an option of navigation.estimator: mekf "
                            f"(it is '{estimator}'); remove it or set the estimator")
    if star is None:
        if estimator != "none":
            raise ScenarioError(f"navigation.estimator: '{estimator}' needs spacecraft.sensors (a star tracker and a "
                                "gyro to estimate from); add 'spacecraft: {sensors: {}}' for the default hardware")
        return None
    if estimator == "none":
        raise ScenarioError("spacecraft.sensors: the controller reads the sensors through an estimator; set "
                            "navigation.estimator: mekf (or remove spacecraft.sensors to read the true state)")
    if sensor_noise:
        raise ScenarioError("faults.sensor_noise: white noise on an ideal sensor; with spacecraft.sensors the "
                            "star tracker and gyro models replace it: remove one of them")
    key = "spacecraft.sensors.star_tracker"
    m = _whole_periods(1.0 / star.rate_hz, dt, f"{key}.rate_hz", f"a sample period of {1.0 / star.rate_hz:g} s", 1)
    d = _whole_periods(star.latency, dt, f"{key}.latency", f"{star.latency:g} s", 0)
    if d > MAX_LATENCY_PERIODS:
        raise ScenarioError(f"{key}.latency: {star.latency:g} s is more than {MAX_LATENCY_PERIODS} control periods")
    for k, w in enumerate(star.outages):
        if w.end <= w.start:
            raise ScenarioError(f"{key}.outages.{k}.end: must be after start ({w.start:g} s)")
        if n is not None and any(a > n for a in w.agents):
            raise ScenarioError(f"{key}.outages.{k}.agents: {list(w.agents)} names a spacecraft beyond the {n}")
    return NavigationSpec(star, gyro, estimator, dt, m, d, scale_factor)


class SensorTables:
    """The sensors' random draws for each chunk of control instants: the gyro's additive error (C, N, 3)
    (its mean bias over the period before the instant plus white noise: the discrete gyro model with
    which Crassidis & Junkins, Sec. 7.2, simulate a rate-integrating gyro), the true bias (C, N, 3), and
    the star tracker's noise rotation vector with a sample flag (C, N, 4); and, per spacecraft, the scale
    factors (N, 3) and the first estimate's attitude error (N, 3)."""

    def __init__(self, nav: NavigationSpec, n: int, seed: int, block: int | None = None) -> None:
        self.nav, self.n, self.block = nav, n, block
        self.rng = np.random.default_rng([seed, 0x57A7])
        g, st = nav.gyro, nav.star_tracker
        self.scale = 1.0 + g.sigma_scale * self.rng.normal(size=(n, 3))
        self.beta = g.sigma_bias0 * self.rng.normal(size=(n, 3))  # the bias at the last instant drawn
        self.init_error = st.sigma * self.rng.normal(size=(n, 3))
        self.gyro, self.bias, self.star = np.zeros((0, n, 3)), np.zeros((0, n, 3)), np.zeros((0, n, 4))

    def chunk(self, t: Array) -> None:
        """Fill the tables at the control instants ``t`` (consecutive, from the one after the last chunk's)."""
        nav, n, c = self.nav, self.n, len(t)
        dt, g = nav.control_period, nav.gyro
        self.gyro, self.bias, self.star = np.empty((c, n, 3)), np.empty((c, n, 3)), np.zeros((c, n, 4))
        step = self.block or c
        white = math.sqrt(g.sigma_v**2 / dt + g.sigma_u**2 * dt / 12.0)
        walk = g.sigma_u * math.sqrt(dt)
        k = np.rint(np.asarray(t) / dt).astype(np.int64)
        for a in range(0, c, step):
            b = min(a + step, c)
            size = (b - a, n, 3)
            nu, nv, ns = self.rng.normal(size=size), self.rng.normal(size=size), self.rng.normal(size=size)
            nu[k[a:b] == 0] = 0.0  # beta_0 is the initial bias
            beta = self.beta + np.cumsum(walk * nu, axis=0)
            before = np.concatenate([self.beta[None], beta[:-1]])
            self.bias[a:b] = beta
            self.gyro[a:b] = 0.5 * (beta + before) + white * nv
            self.star[a:b, :, :3] = nav.star_tracker.sigma * ns
            self.beta = beta[-1]
        self.star[:, :, 3] = sample_taken(nav, np.asarray(t), k, n)

    def params(self) -> Array:
        """The static values the filter reads (``navigation_params``)."""
        return navigation_params(self.nav)


def navigation_params(nav: NavigationSpec) -> Array:
    """The static values a filter of ``nav`` reads, in ``maths.navigation``'s P_* order."""
    g = nav.gyro
    out = np.zeros(NP)
    out[P_VAR_V], out[P_VAR_U], out[P_DT] = g.sigma_v**2, g.sigma_u**2, nav.control_period
    out[P_VAR_N:P_VAR_N + 3] = nav.star_tracker.sigma**2
    out[P_VAR_B0], out[P_VAR_S0] = g.sigma_bias0**2, g.sigma_scale**2
    out[P_CONSIDER] = float(nav.scale_factor == "consider")
    return out


def sample_taken(nav: NavigationSpec, t: Array, k: Array, n: int) -> Array:
    """(C, n): 1.0 at the control instants (times t, numbers k) at which each of the n spacecraft's star
    trackers takes a sample: every ``sample_periods`` from t = 0, outside the outage windows on it."""
    taken = np.repeat(((k % nav.sample_periods) == 0)[:, None], n, axis=1)
    for w in nav.star_tracker.outages:
        out = (t >= w.start) & (t < w.end)
        on = np.zeros(n, dtype=bool)
        on[[a - 1 for a in w.agents] if w.agents else slice(None)] = True
        taken[np.ix_(out, on)] = False
    return taken.astype(float)

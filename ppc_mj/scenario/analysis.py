"""What can be said of a scenario before it runs: the sampled loop's feasibility (PPC's log barrier) and
the envelope's noise floor that its sensors and estimator leave."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..agents import kappa as sampled_kappa
from ..maths.attitude import Array, mrp_to_quat
from ..maths.feasibility import Feasibility, assess, kappa
from ..maths.formation import target_attitude
from ..maths.navigation import (
    FW,
    NOISE_FLOOR_SIGMAS,
    SCRATCH,
    attitude_covariance_along,
    estimation_floor,
    mapped_variance,
    steady_attitude_variance,
)
from .build import Scenario, initial_envelope
from .sensors import navigation_params, sample_taken

KAPPA_SAMPLES = 64  # configurations, uniform in (-pi, pi) per joint, over which a chain's kappa is the largest


def feasibility(scn: Scenario) -> Feasibility:
    """Predict from the scenario alone whether its control rate keeps the sampled loop stable (a chain's kappa
    sampled over KAPPA_SAMPLES configurations drawn with a fixed seed, so that the verdict is the scenario's)."""
    kp = float(scn.controller.gains.get("kp", 1.0))
    if scn.is_chain:
        configurations = np.random.default_rng(0).uniform(-np.pi, np.pi, size=(KAPPA_SAMPLES, scn.p))
        kap = sampled_kappa(scn.kind.model(scn.theta), scn.theta, scn.controller.theta_hat0, configurations)
    else:
        kap = kappa(scn.theta, scn.controller.theta_hat0)
    return assess(scn.graph, initial_envelope(scn), kp, kap, scn.control_period, scn.duration)


CHUNK = 20_000  # control instants per pass of the covariance along the trajectory (bounded memory)
AXES = "xyz"


@dataclass(frozen=True)
class NoiseFloor:
    """The smallest envelope the estimation error allows: ``NOISE_FLOOR_SIGMAS`` standard deviations of the
    neighbourhood error's estimation part, worst agent and component, the filter's attitude covariance mapped
    to the MRP through Z(x) along the leader's trajectory (less the formation offsets). ``t`` (W,): the end of
    each star-tracker sample period, ``in_run`` (W,): the floor over each period (the RMS of the covariance
    the filter will hold, from its initial uncertainty, as it propagates and updates along the motion),
    ``late_by_agent`` (N, 3): the in-run floor's RMS over the run's second half per agent and component,
    ``steady``: the floor at the filter's steady state (Farrenkopf's, bias and scale factor known; at its
    largest along the trajectory), ``below``: the first (t, agent, axis, rho, floor) at which some rho_ij(t)
    is under the in-run floor of its agent and component (None: never)."""

    t: Array
    in_run: Array
    late_by_agent: Array
    steady: float
    rho_inf: float
    below: tuple[float, int, str, float, float] | None

    @property
    def late(self) -> float:
        """The in-run floor's RMS over the run's second half, worst agent and component."""
        return float(self.late_by_agent.max())

    @property
    def holds(self) -> bool:
        """Whether the envelope stays above the in-run floor throughout."""
        return self.below is None

    def message(self) -> str:
        """One line for validate and the run's pre-flight (a warning below the floor)."""
        top = int(np.argmax(self.in_run))
        text = (f"noise floor: {NOISE_FLOOR_SIGMAS:g} sigma of the neighbourhood error's estimation part (the "
                f"filter's covariance through Z(x) along the leader, worst agent and axis) is "
                f"{self.in_run[top]:.3g} at its largest (t = {self.t[top]:.3g} s), {self.late:.3g} over the run's "
                f"second half, {self.in_run[-1]:.3g} at its end; steady state {self.steady:.3g}")
        if self.holds:
            return f"{text}; the envelope stays above it (rho_inf = {self.rho_inf:g})"
        t, i, axis, rho, floor = self.below
        return (f"warning: the envelope falls below the in-run noise floor at t = {t:.3g} s (agent {i}, axis "
                f"{axis}: rho = {rho:.3g} < {floor:.3g}; controller.performance.rho_inf = {self.rho_inf:g}); {text}; "
                "the referee, judging the truth, will likely see the envelope left")


def noise_floor(scn: Scenario) -> NoiseFloor | None:
    """The noise floor of a scenario with navigation (None without), its filter's covariance run along the
    leader's motion with the scenario's sample times and outages (``attitude_covariance_along``), once per
    group of agents with the same formation offset and the same outages (their covariances are the same)."""
    nav = scn.navigation
    if nav is None:
        return None
    n, m, dt = scn.n, nav.sample_periods, nav.control_period
    steps = int(round(scn.duration / dt)) + 1  # control instants 0 .. duration
    offsets = scn.graph.formation_offsets()
    blind = [[not w.agents or i + 1 in w.agents for w in nav.star_tracker.outages] for i in range(n)]
    _, first, group = np.unique(np.hstack([offsets, np.array(blind, dtype=float).reshape(n, -1)]), axis=0,
                                return_index=True, return_inverse=True)
    params, g, st = navigation_params(nav), nav.gyro, nav.star_tracker
    ages = (nav.latency_periods + np.arange(m)) * dt
    steady = np.diag(steady_attitude_variance(st.sigma, g.sigma_v, g.sigma_u, m * dt, ages))
    ring, scratch = np.zeros((nav.latency_periods + 1, len(first), FW)), np.zeros(SCRATCH)
    var, floor_ss, last = [], 0.0, None
    chunk = m * max(1, CHUNK // m)  # whole sample periods: each chunk averages its own
    for k0 in range(0, steps, chunk):
        k = np.arange(k0, min(k0 + chunk, steps))
        x = target_attitude(scn.leader.evaluate(k * dt)[0], offsets[first])  # (C, groups, 3)
        quat = mrp_to_quat(x)
        P = np.empty((len(k), len(first), 3, 3))
        attitude_covariance_along(k0, np.concatenate([quat[:1] if last is None else last, quat]),
                                  sample_taken(nav, k * dt, k, n)[:, first], params, ring, scratch, P)
        last = quat[-1:]
        starts = np.arange(0, len(k), m)
        var.append(np.add.reduceat(mapped_variance(x, P), starts) / np.diff([*starts, len(k)])[:, None, None])
        floor_ss = max(floor_ss, float(estimation_floor(mapped_variance(x, steady)[:, group], scn.graph.adjacency,
                                                        scn.graph.a0).max()))
    floor = estimation_floor(np.concatenate(var)[:, group], scn.graph.adjacency, scn.graph.a0)  # (W, N, 3)
    t_end = (np.minimum(np.arange(len(floor)) * m + m, steps) - 1) * dt  # each sample period's last instant
    rho = initial_envelope(scn).rho(t_end)
    below = None
    if np.any(under := rho < floor):
        w, i, c = np.argwhere(under)[0]
        below = (float(t_end[w]), int(i) + 1, AXES[c], float(rho[w, i, c]), float(floor[w, i, c]))
    late = t_end >= 0.5 * scn.duration
    return NoiseFloor(t_end, floor.max(axis=(1, 2)), np.sqrt(np.mean(floor[late] ** 2, axis=0)), floor_ss,
                      scn.controller.performance.rho_inf, below)

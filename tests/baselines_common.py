"""Fixed inputs and independent NumPy evaluations shared by the baseline controllers' tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ppc_mj.api import load_scenario
from ppc_mj.controllers.base import NOMINAL_THETA, ControllerSetup, Inbox, LeaderView, Measurement
from ppc_mj.loop.network import Network
from ppc_mj.maths.envelope import Envelope
from ppc_mj.maths.graph import Graph
from ppc_mj.maths.model import AttitudeModel, closed_form_coriolis, closed_form_mass_matrix, inertia_from_theta

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


BASELINES = SCENARIOS / "baselines"


N = 6


DT = 1e-3


def _mv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...j->...i", A, x)


def independent_regressor(q: np.ndarray, qd: np.ndarray, v: np.ndarray, vd: np.ndarray) -> np.ndarray:
    """Y(q, qd, v, vd) (N, 3, 6) column by column from the closed forms of the corrected eq. (20), which are
    linear in J: column k is M_k vd + C_k(q, qd) v with J_k = inertia_from_theta(unit vector k). The
    controllers' C is the Christoffel C, the polarisation of the quadratic form C(q, x) x (the same for
    every valid C): C(q, qd) v = (Q(qd + v) - Q(qd - v)) / 4, Q(x) = closed_form_coriolis(q, x) x."""
    cols = []
    for k in range(6):
        Jk = inertia_from_theta(np.eye(6)[k])

        def Q(x: np.ndarray, Jk: np.ndarray = Jk) -> np.ndarray:
            return _mv(closed_form_coriolis(q, x, Jk), x)

        cols.append(_mv(closed_form_mass_matrix(q, Jk), vd) + 0.25 * (Q(qd + v) - Q(qd - v)))
    return np.stack(cols, axis=-1)


def independent_errors(x: np.ndarray, xd: np.ndarray, x0: np.ndarray, x0d: np.ndarray,
                       neighbours: dict[int, list[int]]) -> tuple[np.ndarray, np.ndarray]:
    """e_i = sum_{j in N_i-bar} (x_i - x_j) (eq. 3, x_0 = the leader) and its rate, agent by agent."""
    xs, xds = np.vstack([x0, x]), np.vstack([x0d, xd])
    e = np.array([sum(xs[i] - xs[j] for j in neighbours[i]) for i in range(1, N + 1)])
    ed = np.array([sum(xds[i] - xds[j] for j in neighbours[i]) for i in range(1, N + 1)])
    return e, ed


def _envelope() -> Envelope:
    return Envelope(np.full((N, 3), 2.0), 0.2, 0.16)


def _build(cls: type, graph: Graph, gains, th0: np.ndarray, **options):
    """A baseline controller of ``cls`` built from its setup (leader access as the class decides)."""
    sees = np.ones(N, dtype=bool) if cls.leader_access(options) == "all" else graph.a0 > 0
    setup = ControllerSetup(N, graph, sees, DT, gains, options,
                            AttitudeModel(NOMINAL_THETA), th0, _envelope())
    return cls(setup)


def _views(ctrl, x, xd, x0, x0d, x0dd) -> tuple[Measurement, LeaderView]:
    """The measurement and the leader rows of the agents with leader access (others NaN, as the loop gives)."""
    sees = np.asarray(ctrl.setup.leader_access, dtype=bool)
    rows = [np.zeros((N, 3)) + np.where(sees[:, None], v, np.nan) for v in (x0, x0d, x0dd)]
    return Measurement(x, xd, np.full_like(x, np.nan)), LeaderView(*rows, sees)


def _period(ctrl, net: Network, t: float, meas: Measurement, leader: LeaderView):
    """One control period by hand: every exchange round of the controller through the network, then the
    command; returns (command, what round 1 broadcast or None)."""
    inbox, sent = Inbox(net.ones), None
    for r in range(ctrl.rounds):
        out = ctrl.broadcast(r, t, meas, inbox, leader)
        sent = out if r == 1 else sent
        inbox = net.exchange(r, out, None, inbox)
    return ctrl.command(t, meas, inbox, leader), sent


def _short(path: Path, seconds: float):
    return load_scenario(path, [f"duration={seconds!r}"])

"""Exponential performance envelopes rho_ij(t) of Section 3."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ScenarioError, coordinate_label
from .attitude import Array

DEFAULT_RHO0_FACTOR = 2.0  # rho_ij(0) = max(factor |e_ij(0)|, floor) unless given explicitly
DEFAULT_RHO0_FLOOR = 1.0


def envelope_rho(span: ArrayLike, rho_inf: float, f: ArrayLike) -> Array:
    """rho(t) = span exp(-l t) + rho_inf (Section 3) from span = rho(0) - rho_inf and f = exp(-l t), which
    a caller evaluating many envelopes at one t computes once; NumPy and compiled alike."""
    return span * f + rho_inf


@dataclass(frozen=True)
class Envelope:
    """rho_ij(t) = (rho0_ij - rho_inf) exp(-l t) + rho_inf, per agent i and axis j."""

    rho0: Array  # (N, P), or (P,) for one agent's rows
    rho_inf: float
    decay: float  # l [1/s]

    def _decay(self, t: ArrayLike) -> Array:
        """exp(-l t) shaped to broadcast against rho0: t.shape + (1,) * rho0.ndim."""
        f = np.exp(-self.decay * np.asarray(t, dtype=float))
        return f.reshape(f.shape + (1,) * np.ndim(self.rho0))

    def rho(self, t: ArrayLike) -> Array:
        """rho(t), shape t.shape + rho0.shape."""
        return envelope_rho(self.rho0 - self.rho_inf, self.rho_inf, self._decay(t))

    def rho_dot(self, t: ArrayLike) -> Array:
        """d rho / dt, shape t.shape + rho0.shape."""
        return -self.decay * (self.rho0 - self.rho_inf) * self._decay(t)


def initial_rho(
    e0: ArrayLike,
    rho_inf: float,
    rho0: float | ArrayLike | None = None,
    factor: float = DEFAULT_RHO0_FACTOR,
    floor: float = DEFAULT_RHO0_FLOOR,
    where: str = "controller.performance.rho0",
    coordinates: Sequence[str] | None = None,
) -> Array:
    """rho_ij(0): the explicit value(s) if given (checked against |e_ij(0)|), else the default rule
    max(factor |e_ij(0)|, floor, rho_inf). A generous rho(0) keeps s(0) = -v_d(0) and the initial
    torque small; a tight one gives torque spikes (see the README). ``coordinates`` name x's coordinates in
    messages (the agent kind's; by default a spacecraft's axes x, y, z)."""
    e0 = np.abs(np.asarray(e0, dtype=float))
    if rho0 is None:
        return np.maximum(np.maximum(factor * e0, floor), rho_inf)
    r = np.broadcast_to(np.asarray(rho0, dtype=float), e0.shape).copy()
    bad = np.argwhere(r <= e0)
    if len(bad):
        i, j = bad[0]
        raise ScenarioError(
            f"{where}: rho0 = {r[i, j]:.6g} does not exceed |e| = {e0[i, j]:.6g} of agent {i + 1} "
            f"{coordinate_label(j, coordinates)} at t = 0; raise rho0 or use 'auto'"
        )
    return r

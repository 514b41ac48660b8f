"""The controller's compute time per control period, as a flight computer's budget states it: mean, p99 and
max, in constant memory. A budget is a float64 region: the periods, the total and the largest time, the first
period's time, then a histogram of bins 1 % wide (so p99 is exact to 1 %), all in ticks of the path's own
clock. The first period, where a controller warms up (imports, compiles, fills caches), is kept apart: the
figures are those of the periods after it, and it is not held to a deadline. The Python
period counts nanoseconds of ``time.perf_counter`` around its controller's calls (measured in the
controller's own process for an isolated one); the compiled period counts cycles of the processor's
time-stamp counter around its kernels, and the runner converts them with the counter's rate measured
over the run. ``record_into`` and ``figures`` are the one definition both use."""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from ..errors import ControllerFailed
from ..maths.attitude import Array
from ..maths.kernels import JIT

STEP = math.log1p(0.01)  # bins 1 % wide
BINS = 3000  # from 1 tick to e^(3000 STEP) ~ 9e12 ticks (hours in nanoseconds or cycles)
HEAD = 4  # periods after the first, their total and largest ticks, the first period's ticks
SIZE = HEAD + BINS
NS = 1e-9  # [s] a tick of the Python period's budget


@numba.njit(**JIT)
def record_into(budget: Array, ticks: float, first: bool) -> None:
    """One period of ``ticks`` into ``budget`` (HEAD then BINS); the ``first`` apart."""
    if first:
        budget[3] = ticks
        return
    budget[0] += 1.0
    budget[1] += ticks
    budget[2] = max(budget[2], ticks)
    budget[HEAD + min(BINS - 1, int(math.log(max(ticks, 1.0)) / STEP))] += 1.0


def figures(budget: Array, tick: float, started: bool) -> dict[str, Any]:
    """{periods (after the first), mean_s, p99_s (the nearest-rank 99th percentile, to its bin's upper edge),
    max_s, first_s} of a budget whose ticks are ``tick`` seconds (``started``: the first period ran); a time
    is None without a period to give it."""
    periods = int(budget[0])
    out = {"periods": periods, "mean_s": None, "p99_s": None, "max_s": None,
           "first_s": float(budget[3]) * tick if started else None}
    if periods:
        b = int(np.searchsorted(np.cumsum(budget[HEAD:]), math.ceil(0.99 * periods)))
        top = float(budget[2]) * tick
        out.update(mean_s=float(budget[1]) / periods * tick, p99_s=min(math.exp((b + 1) * STEP) * tick, top),
                   max_s=top)
    return out


class ComputeTime:
    """The Python period's budget: ``spent`` [s] accumulates a period's calls, ``close`` records it, and a
    period after the first over ``deadline`` [s] ends the run."""

    def __init__(self, deadline: float | None, name: str) -> None:
        self.deadline, self.name = deadline, name
        self.spent = 0.0  # [s] of the period under way
        self.budget = np.zeros(SIZE)
        self.started = False

    def close(self, t: float, counted: bool = True) -> None:
        """The period at ``t`` is over: its time into the budget (unless not ``counted``: an instant of the
        locality probe, whose copies run within the period; the first is kept all the same); a
        ControllerFailed if over the deadline."""
        spent, self.spent = self.spent, 0.0
        first, self.started = not self.started, True
        if counted or first:
            record_into(self.budget, spent / NS, first)
        if self.deadline is not None and spent > self.deadline and not first:
            raise ControllerFailed(f"controller.type '{self.name}': the control period at t = {t:.6f} s took "
                                   f"{spent * 1e3:.3f} ms, over controller.deadline ({self.deadline * 1e3:.3f} ms)")

    def figures(self) -> dict[str, Any]:
        return figures(self.budget, NS, self.started)

"""The log block and the control-effort figures: one compiled implementation that both loop paths call
at every control instant (effort) and every log instant (the row).

The log is a fixed buffer of rows that the runner drains after a chunk when it is (nearly) full: each
drained block goes to the run's store (memory, or a file that ``outputs.files`` streams to disk), so a
run's memory does not grow with its duration.

The rows are P wide (the width of x) and Q wide (the parameters): a spacecraft's row holds its attitude
quaternion and body rate (the series ``q``, its MRP, and ``omega``), a chain's its joint positions and velocities
(``q`` and ``q_dot``); ``u`` is the actuator command either way (a spacecraft's body torque u_B, a chain's joint
torques)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numba
import numpy as np

from ..controllers.base import DIAGNOSTICS, standard_diagnostics
from ..errors import ControllerError
from ..maths.attitude import Array, mrp_series
from ..maths.kernels import JIT
from ..scenario.build import Scenario
from .navigation import NAV_SERIES
from .referee import TRUTH, truth_widths

DW = sum(DIAGNOSTICS.values())  # the standard diagnostics' width; a controller's declared ones follow them
# Running figures of the commanded torque at the control rate, in order (the envelope's are the referee's).
EFFORT = ("max_abs_u_B", "max_norm_u_B", "control_effort", "torque_total_variation")
A_MAX_U, A_MAX_NORM, A_EFFORT, A_TV = range(4)
# Logged when the plant has them; angular_momentum (N, 3): each whole spacecraft's, world frame, about its CoM.
HARDWARE_SERIES = ("wheel_speed", "wheel_torque", "panel_deflection", "angular_momentum")
ROW_SERIES = ("t", "x0", "quat", "omega", "truth", "diag", "u")  # the arrays write_row_into fills, in order
# What a controller reports of the referee's own quantities is logged beside them under these names.
REPORTED = {name: f"reported_{name}" for name in TRUTH}
# Series every run has, which a controller's declared diagnostics may not be named.
RESERVED = {"t", "q", "omega", "q_dot", "u", "q_leader", "theta", "theta_names", "coordinate_names", "formation",
            *TRUTH, *REPORTED.values(), *HARDWARE_SERIES, *NAV_SERIES}


def diagnostic_layout(declared: Mapping[str, int | str], who: str = "controller", p: int = 3,
                      q: int | None = None) -> dict[str, int]:
    """The diagnostics a controller's log row holds, with their widths per agent: the standard ones
    (DIAGNOSTICS, P and Q wide: ``standard_diagnostics``), then those the controller declares (its class attribute
    ``diagnostics``: a width, or "P" for the width of x, "Q" for the number of parameters)."""
    out = dict(DIAGNOSTICS) if q is None else standard_diagnostics(p, q)
    widths = {"P": p, "Q": DIAGNOSTICS["theta_hat"] if q is None else q}
    if not isinstance(declared, Mapping):
        raise ControllerError(f"{who}: diagnostics must be a mapping of name -> width per agent, e.g. "
                              f"{{'my_signal': 3}}, not {type(declared).__name__}")
    for name, width in declared.items():
        if not (isinstance(name, str) and name.isidentifier()):
            raise ControllerError(f"{who}: diagnostic name {name!r} is not a Python identifier")
        if name in out or name in RESERVED:
            raise ControllerError(f"{who}: diagnostic '{name}' is a name the log already has (standard "
                                  f"diagnostics {list(DIAGNOSTICS)}, series {sorted(RESERVED)}); rename it")
        width = widths.get(width, width) if isinstance(width, str) else width
        if isinstance(width, bool) or not isinstance(width, int | np.integer) or not 1 <= width <= 1024:
            raise ControllerError(f"{who}: diagnostic '{name}' has width {width!r}; give a whole number of "
                                  "values per agent from 1 to 1024, or 'P' (the width of x) or 'Q' (the parameters)")
        out[name] = int(width)
    return out


def scenario_layout(scn: Scenario, cls: type, who: str = "controller") -> dict[str, int]:
    """The diagnostics row of a scenario's runs with a controller of class ``cls`` (``diagnostic_layout`` in the
    agents' widths: P and Q)."""
    return diagnostic_layout(cls.diagnostics, who, scn.p, len(scn.theta))


def reported_xi(layout: Mapping[str, int]) -> slice:
    """The columns of a diagnostics row (``layout``) that hold the reported xi."""
    start = sum(w for name, w in list(layout.items())[:list(layout).index("xi")])
    return slice(start, start + layout["xi"])


REPORTED_XI = reported_xi(DIAGNOSTICS)  # in a spacecraft's diag row


def series_name(diagnostic: str) -> str:
    """The series a diagnostic is logged as: a reported e, rho or xi as reported_*, any other as itself."""
    return REPORTED.get(diagnostic, diagnostic)


@numba.njit(**JIT)
def accumulate_into(acc: Array, u_B: Array, u_prev: Array, dt: float, first: bool) -> None:
    """Update the running figures (EFFORT order) with this period's commanded torque (N, P); a spacecraft's width
    P = 3 is written out (the sums in the order the figures were always formed)."""
    if u_B.shape[1] != 3:
        _accumulate_wide(acc, u_B, u_prev, dt, first)
        return
    big, top, effort, tv = 0.0, acc[A_MAX_NORM], acc[A_EFFORT], acc[A_TV]
    for i in range(u_B.shape[0]):
        u0, u1, u2 = u_B[i, 0], u_B[i, 1], u_B[i, 2]
        big = max(big, abs(u0), abs(u1), abs(u2))
        norm2 = u0 * u0 + u1 * u1 + u2 * u2
        top = max(top, math.sqrt(norm2))
        effort += norm2 * dt
        if not first:
            d0, d1, d2 = u0 - u_prev[i, 0], u1 - u_prev[i, 1], u2 - u_prev[i, 2]
            tv += math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        u_prev[i, 0], u_prev[i, 1], u_prev[i, 2] = u0, u1, u2
    acc[A_MAX_U], acc[A_MAX_NORM], acc[A_EFFORT], acc[A_TV] = max(acc[A_MAX_U], big), top, effort, tv


@numba.njit(**JIT)
def _accumulate_wide(acc: Array, u: Array, u_prev: Array, dt: float, first: bool) -> None:
    """``accumulate_into`` for commands of any width P (a chain's joint torques)."""
    big, top, effort, tv = 0.0, acc[A_MAX_NORM], acc[A_EFFORT], acc[A_TV]
    for i in range(u.shape[0]):
        norm2, step2 = 0.0, 0.0
        for c in range(u.shape[1]):
            big = max(big, abs(u[i, c]))
            norm2 += u[i, c] * u[i, c]
            d = u[i, c] - u_prev[i, c]
            step2 += d * d
            u_prev[i, c] = u[i, c]
        top = max(top, math.sqrt(norm2))
        effort += norm2 * dt
        if not first:
            tv += math.sqrt(step2)
    acc[A_MAX_U], acc[A_MAX_NORM], acc[A_EFFORT], acc[A_TV] = max(acc[A_MAX_U], big), top, effort, tv


@numba.njit(**JIT)
def write_row_into(row: int, t: float, x0: Array, quat: Array, omega: Array, truth: Array, diag: Array, u_B: Array,
                   log_t: Array, log_x0: Array, log_quat: Array, log_omega: Array, log_truth: Array, log_diag: Array,
                   log_u: Array) -> None:
    """Log row ``row``: time, the leader, the true plant attitude and rates (a chain's: its joint positions and
    velocities), the referee's e, rho, xi, the controller's diagnostics, the command."""
    log_t[row] = t
    log_x0[row] = x0
    log_quat[row] = quat
    log_omega[row] = omega
    log_truth[row] = truth
    log_diag[row] = diag
    log_u[row] = u_B


@numba.njit(**JIT)
def write_hardware_row_into(row: int, wheel_speed: Array, wheel_torque: Array, deflection: Array, momentum: Array,
                            log_ws: Array, log_wt: Array, log_pd: Array, log_h: Array) -> None:
    """Log row ``row`` of the hardware: wheel speeds and motor torques (N, W), panel deflections (N, P), the
    spacecraft's angular momenta (N, 3, or N, 0 without them)."""
    n, w = log_ws.shape[1], log_ws.shape[2]
    for i in range(n):
        for k in range(w):
            log_ws[row, i, k] = wheel_speed[i, k]
            log_wt[row, i, k] = wheel_torque[i, k]
        for k in range(log_pd.shape[2]):
            log_pd[row, i, k] = deflection[i, k]
        for k in range(log_h.shape[2]):
            log_h[row, i, k] = momentum[i, k]


@dataclass
class Log:
    """A buffer of series rows at the log rate, written from row 0 after every drain; ``start`` counts the
    rows drained before, ``ref`` is the last drained MRP row (the next block's branch reference). A chain's rows
    (``chain``) hold its joint positions where a spacecraft's hold its quaternion, its joint velocities where a
    spacecraft's hold its body rate."""

    t: Array
    x0: Array  # (rows, P)
    quat: Array  # (rows, N, 4) wxyz; a chain's joint positions (rows, N, P)
    omega: Array  # (rows, N, 3); a chain's joint velocities (rows, N, P)
    truth: Array  # (rows, N, 3 P): the referee's e, rho, xi
    diag: Array  # (rows, N, width of ``diagnostics``): what the controller reported
    u: Array  # (rows, N, P): the command
    wheel_speed: Array  # (rows, N, W): zero-width without wheels
    wheel_torque: Array  # (rows, N, W)
    panel_deflection: Array  # (rows, N, P): zero-width without panels
    angular_momentum: Array  # (rows, N, 3): zero-width without the plant's momentum sensors
    diagnostics: Mapping[str, int] = field(default_factory=lambda: dict(DIAGNOSTICS))  # name -> width, diag order
    navigation: Array = field(default_factory=lambda: np.zeros((0, 0, 0)))  # (rows, N, NW): NAV_SERIES, or zero-width
    chain: bool = False  # the rows are a chain's (joint positions and velocities)
    rows: int = 0
    start: int = 0
    ref: Array | None = None

    @classmethod
    def allocate(cls, rows: int, n: int, wheels: int = 0, panels: int = 0,
                 diagnostics: Mapping[str, int] = DIAGNOSTICS, momentum: int = 0, navigation: bool = False,
                 p: int = 3, chain: bool = False) -> Log:
        """Room for ``rows`` samples of ``n`` agents (with ``wheels`` and ``panels`` each, the controller's
        ``diagnostics`` layout, ``momentum`` = 3 components of angular momentum, or 0, and, with
        ``navigation``, the estimator's series; of width ``p``, a ``chain``'s or a spacecraft's), NaN until
        written."""
        full = lambda *shape: np.full(shape, np.nan)  # noqa: E731
        dw = sum(diagnostics.values())
        return cls(full(rows), full(rows, p), full(rows, n, p if chain else 4), full(rows, n, p),
                   full(rows, n, 3 * p), full(rows, n, dw), full(rows, n, p), full(rows, n, wheels),
                   full(rows, n, wheels), full(rows, n, panels), full(rows, n, momentum), dict(diagnostics),
                   full(rows, n, sum(NAV_SERIES.values()) if navigation else 0), chain)

    @staticmethod
    def row_bytes(n: int, wheels: int = 0, panels: int = 0, dw: int = DW, momentum: int = 0,
                  navigation: bool = False, p: int = 3, chain: bool = False) -> int:
        """Bytes of one row of ``n`` agents (with ``wheels`` and ``panels`` each, ``dw`` diagnostics,
        ``momentum`` components and, with ``navigation``, the estimator's series; of width ``p``)."""
        nav = sum(NAV_SERIES.values()) if navigation else 0
        state = 2 * p if chain else 4 + 3
        return 8 * (1 + p + n * (state + 3 * p + dw + p + 2 * wheels + panels + momentum + nav))

    def arrays(self) -> tuple[Array, ...]:
        """The arrays write_row_into fills, in its order."""
        return tuple(getattr(self, name) for name in ROW_SERIES)

    def hardware_arrays(self) -> tuple[Array, ...]:
        """The arrays write_hardware_row_into fills, in its order (zero-width without the hardware)."""
        return tuple(getattr(self, name) for name in HARDWARE_SERIES)

    @property
    def has_hardware(self) -> bool:
        """Whether rows carry wheel, panel or momentum series."""
        return any(getattr(self, name).shape[2] > 0 for name in HARDWARE_SERIES)

    def trimmed(self, x_init: Array) -> dict[str, Array]:
        """The filled rows by series name, with the true attitude as a continuous MRP series."""
        r = self.rows
        if self.chain:
            q, out = self.quat[:r], {"q_dot": self.omega[:r], "u": self.u[:r]}
        else:
            q, out = mrp_series(self.quat[:r], x_init), {"omega": self.omega[:r], "u": self.u[:r]}
        c = 0
        for name, width in truth_widths(self.x0.shape[1]).items():
            out[name] = self.truth[:r, :, c:c + width]
            c += width
        c = 0
        for name, width in self.diagnostics.items():
            out[series_name(name)] = self.diag[:r, :, c:c + width]
            c += width
        out.update(q=q, t=self.t[:r], q_leader=self.x0[:r])
        for name in HARDWARE_SERIES:
            series = getattr(self, name)
            if series.shape[2] > 0:
                out[name] = series[:r]
        if self.navigation.shape[2] > 0:
            c = 0
            for name, width in NAV_SERIES.items():
                out[name] = self.navigation[:r, :, c:c + width]
                c += width
        return out

    @property
    def capacity(self) -> int:
        """Rows the buffer holds."""
        return len(self.t)

    def drain(self, x_init: Array) -> dict[str, Array]:
        """The buffered rows as a block of series (copies), their MRP continuous with the blocks drained
        before (the first from ``x_init``); the buffer is then empty."""
        block = {k: np.array(v) for k, v in self.trimmed(x_init if self.ref is None else self.ref).items()}
        if self.rows:
            self.ref = block["q"][-1]
        self.start += self.rows
        self.rows = 0
        return block


class SeriesStore(Protocol):
    """Where the drained blocks of a run go, in order; ``finish`` adds the run's constants and returns its
    whole series (arrays, or a mapping that reads them on access)."""

    def append(self, block: dict[str, Array]) -> None: ...

    def finish(self, constants: dict[str, Array]) -> Mapping[str, Array]: ...


@dataclass
class MemoryStore:
    """The blocks kept in memory and joined at the end: the series of a run without an output folder."""

    blocks: list[dict[str, Array]] = field(default_factory=list)

    def append(self, block: dict[str, Array]) -> None:
        """Keep one drained block."""
        self.blocks.append(block)

    def finish(self, constants: dict[str, Array]) -> dict[str, Array]:
        """The blocks joined, then the constants (there is always at least the final, maybe empty, block)."""
        out = {k: np.concatenate([b[k] for b in self.blocks]) for k in self.blocks[0]}
        self.blocks = [out]
        return {**out, **constants}

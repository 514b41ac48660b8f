"""The memory layout the compiled loop shares between Python and native code, declared once by name: the
loop buffer ``L`` (a float64 array whose head, viewed as int64, holds sizes, flags, the clock and the
offsets of its regions), the address table a native callback reads, the codes a period returns, and the
control instant by time that the native and the Python callback both use.

The loop buffer is a ``maths.kernels.Layout``: its scalar fields and its regions (name, size from the
run's dimensions) in one list, from which an ``IntEnum`` of header indices is derived. Native code reads
``h[Loop.x]`` or ``grid(L, Loop.x, n, 3)`` (numba takes an IntEnum member as a constant), Python code
``LOOP.view(L, "x", (n, 3))``; adding a region is one line of the declaration.
"""

from __future__ import annotations

from enum import IntEnum
from typing import NamedTuple

import numba
import numpy as np

from ..maths.attitude import Array
from ..maths.kernels import JIT, Layout
from .log import EFFORT, HARDWARE_SERIES, ROW_SERIES
from .navigation import NP, NW, RW, SCRATCH
from .timing import SIZE as BUDGET


class Dims(NamedTuple):
    """The sizes a run's loop buffer is laid out for: agents, edges, broadcast width, link delay in control
    periods, wheels per spacecraft, the allocation table's size, the diagnostics and referee row widths, and
    the depth of the navigation's ring (latency + 1; 0 without navigation)."""

    n: int
    ne: int
    bw: int
    delay: int
    wheels: int
    alloc: int
    dw: int
    tw: int
    nav_depth: int = 0


NE = len(EFFORT)  # then the control period
# The clock: dt_c, h, the time of the last callback, the next control instant k, the halt time.
C_PERIOD, C_STEP, C_PREV, C_NEXT, C_HALT_T = range(5)
CLOCK = 5

# The loop buffer. Header: agents, edges, broadcast width, link delay, faults on, periods run, the chunk's
# first instant and length, control periods per log row, log rows written, the halt code; the hardware's
# wheels per spacecraft, panels and gravity gradient on; the width of a diagnostics row; the components of
# the momentum sensors per agent (3, or 0 without them); navigation on (``loop.navigation``) and the depth
# of its ring. The navigation's regions are empty without it.
LOOP = Layout("Loop", ("n", "ne", "bw", "delay", "impaired", "count", "chunk0", "chunk_len", "per_log", "rows",
                       "halt", "wheels", "panels", "gravity", "dw", "momentum", "navigation", "nav_depth"), {
    "x": lambda d: 3 * d.n,  # the sensors' MRP (N, 3), each agent's branch reference
    "x_dot": lambda d: 3 * d.n,
    "omega_B": lambda d: 3 * d.n,
    "send": lambda d: d.n * d.bw,  # this period's broadcasts (N, BW)
    "history": lambda d: (d.delay + 1) * d.n * d.bw,  # the network's broadcasts in flight (D + 1, N, BW)
    "inbox": lambda d: d.ne * d.bw,  # the delivered rows, one per edge (E, BW)
    "age": lambda d: d.ne,  # control periods since each edge's row was delivered (inf: never)
    "ones": lambda d: max(d.n, d.ne),  # weights and live flags without faults
    "leader_x": lambda d: 3 * d.n,  # the leader's rows per agent (NaN without access)
    "leader_x_dot": lambda d: 3 * d.n,
    "sees": lambda d: d.n,  # 1.0 for agents granted the leader
    "u_B": lambda d: 3 * d.n,
    "u_prev": lambda d: 3 * d.n,
    "diag": lambda d: d.n * d.dw,  # the controller's diagnostics row (N, DW)
    "effort": lambda d: NE + 1,  # the EFFORT figures, then the control period
    "clock": lambda d: CLOCK,
    "src": lambda d: d.ne,  # (int64) the source agent of each edge
    "alloc": lambda d: d.alloc,  # the wheel allocation table (W, 7), physics.hardware.allocation_table
    "wheel_limits": lambda d: 3,  # max torque, max speed, 1.0 for the clip allocation
    "body": lambda d: 3 * d.n,  # scratch body torques before allocation
    "saturated_torque": lambda d: d.n * d.wheels,  # the last allocation's masks (N, W)
    "saturated_speed": lambda d: d.n * d.wheels,
    "altitude": lambda d: 1,  # of the gravity gradient's orbit [km]
    "J": lambda d: 9 * d.n,  # the inertias the gravity gradient acts on (N, 3, 3)
    "bus": lambda d: d.n,  # (int64) body ids of the buses
    "tau_B": lambda d: 3 * d.n,  # scratch gravity-gradient torques, body and world frame
    "tau_W": lambda d: 3 * d.n,
    # control periods with some wheel at its torque limit / held at its speed limit / the torque off its command
    "saturated_periods": lambda d: 3,
    "lost": lambda d: d.n,  # scratch: the allocation's flags of a delivered torque off its command
    "truth": lambda d: d.n * d.tw,  # the referee's row for the log (N, TW)
    "nav_params": lambda d: NP if d.nav_depth else 0,  # the navigation's static values (SensorTables.params)
    "nav_ring": lambda d: d.nav_depth * d.n * RW,  # the filters' states and readings (nav_depth, N, RW)
    "nav_scratch": lambda d: SCRATCH if d.nav_depth else 0,
    "nav_scale": lambda d: 3 * d.n if d.nav_depth else 0,  # the gyros' scale factors (N, 3)
    "nav_init_error": lambda d: 3 * d.n if d.nav_depth else 0,  # the first estimates' errors (N, 3)
    "nav_row": lambda d: d.n * NW if d.nav_depth else 0,  # the navigation's log row (N, NW)
    "budget": lambda d: BUDGET,  # the kernels' time per period, in counter cycles (``loop.timing``)
}, tables=("leader", "att_noise", "rate_noise", "edge_weight", "alive",  # per chunk instant: 9, 3N, 3N, E, N
           "gyro", "bias", "star"))  # and with navigation: 3N, 3N, 4N
Loop = LOOP.index

# BREACH as the laws return it; WARNED: MuJoCo warned (the runner's warning handler halts the callback).
OK, BREACH, NONFINITE, UNSCHEDULED, RAISED, LOG_FULL, WARNED = 0, 1, 2, 3, 4, 5, 6

# Addresses (and sizes) of one run's buffers, read by the native callback at every call: ctrl_width is the
# ctrl width per agent (3 bus motors or W wheel motors), xfrc/n_body mjData.xfrc_applied (nbody, 6), the
# log's series (LOG_SLOTS, in the order of ``Log.arrays() + Log.hardware_arrays()``), the referee's buffer,
# sensor mjData.sensordata, the navigation's series (rows, N, NW; zero-width without navigation).
LOG_SLOTS = tuple(f"log_{name}" for name in ROW_SERIES + HARDWARE_SERIES)
Slot = IntEnum("Slot", [(key, i) for i, key in enumerate((
    "L", "L_len", "F", "F_len", "qpos", "qpos_width", "qvel", "qvel_width", "ctrl", "ctrl_width", "time", "rows",
    "xfrc", "n_body", "R", "R_len", "sensor", *LOG_SLOTS, "log_navigation"))])
NS = len(Slot)


@numba.njit(**JIT)
def control_due(time: float, prev_time: float, t_next: float, h: float) -> bool:
    """Whether a control callback at ``time`` is the step start at (or after) the next control instant.
    MuJoCo also calls back on RK4's trial stages, and the last of them falls on the step's end, straight
    after its midpoint stages; a step start follows a call at its own time (RK4's last stage, or an extra
    ``mj_forward``) or one step earlier (Euler). Times are compared to a quarter step."""
    tol = 0.25 * h
    if time < t_next - tol:
        return False
    return not (time - h + tol < prev_time < time - tol)


def clock(dt_c: float, h: float) -> Array:
    """A clock region before the first callback: control period, physics step, no call yet, instant 0."""
    return np.array([dt_c, h, -np.inf, 0.0, np.nan])


@numba.njit(**JIT)
def next_instant(clock: Array, time: float) -> int:
    """The control instant k that a callback at ``time`` runs, the schedule then past it; -1 for an RK4
    trial stage, a repeated call or a held sample. ``clock`` is the clock region (C_* order); both the
    native and the Python callback keep their schedule in one."""
    prev = clock[C_PREV]
    clock[C_PREV] = time
    k = int(clock[C_NEXT])
    if not control_due(time, prev, k * clock[C_PERIOD], clock[C_STEP]):
        return -1
    clock[C_NEXT] = k + 1
    return k

"""The memory layout the compiled loop shares between Python and native code: the loop buffer ``L``
(a float64 array whose head, viewed as int64, holds sizes, flags, the clock and the offsets of its
regions), the address table a native callback reads, the codes a period returns, and the control
instant by time that the native and the Python callback both use."""

from __future__ import annotations

import numba
import numpy as np

from ..maths.attitude import Array
from ..maths.kernels import JIT
from .log import EFFORT

# Integer header of L: sizes, flags, the clock, and offsets of its regions. The hardware's (wheels per
# spacecraft W, panels P, gravity gradient on): the allocation matrix (W, 3), the wheel limits (max torque,
# max speed), scratch body torques (N, 3) and saturation masks (N, W), the orbit altitude, the inertias
# (N, 3, 3) and body ids (N, integers) of the gravity gradient, its scratch torques (N, 3) x 2, and the
# counts of control periods with some wheel clipped / zeroed; H_DW is the width of a diagnostics row,
# O_TRUTH the referee's row (N, TW) for the log.
(H_N, H_E, H_BW, H_D, H_IMPAIRED, H_COUNT, H_CHUNK0, H_CHUNKLEN, H_PERLOG, H_ROWS, H_HALT, O_X, O_XD,
 O_W, O_SEND, O_HIST, O_INBOX, O_ONES, O_LX0, O_LX0D, O_SEES, O_U, O_UPREV, O_DIAG, O_ACC, O_CLOCK, O_SRC, T_LEAD,
 T_ATT, T_RATE, T_WEIGHT, T_ALIVE, H_WHEELS, H_PANELS, H_GRAVITY, O_ALLOC, O_WLIM, O_BODY, O_SATT, O_SATS, O_ALT,
 O_J, O_BUS, O_TAUB, O_TAUW, O_SATN, H_DW, O_TRUTH) = range(48)
HEADER = 48
NE = len(EFFORT)  # then the control period
# The clock: dt_c, h, the time of the last callback, the next control instant k, the halt time.
C_PERIOD, C_STEP, C_PREV, C_NEXT, C_HALT_T = range(5)
CLOCK = 5
# BREACH as the laws return it; WARNED: MuJoCo warned (the runner's warning handler halts the callback).
OK, BREACH, NONFINITE, UNSCHEDULED, RAISED, LOG_FULL, WARNED = 0, 1, 2, 3, 4, 5, 6

# Addresses (and sizes) of one run's buffers, read by the native callback at every call: S_CW is the ctrl
# width per agent (3 bus motors or W wheel motors), S_XFRC/S_NBODY mjData.xfrc_applied (nbody, 6), S_R/S_RLEN
# the referee's buffer.
(S_L, S_LLEN, S_F, S_FLEN, S_QPOS, S_QW, S_QVEL, S_VW, S_CTRL, S_TIME, S_ROWS, S_LOG_T, S_LOG_X0, S_LOG_QUAT,
 S_LOG_OMEGA, S_LOG_TRUTH, S_LOG_DIAG, S_LOG_U, S_CW, S_XFRC, S_NBODY, S_LOG_WS, S_LOG_WT, S_LOG_PD, S_R,
 S_RLEN) = range(26)
NS = 26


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

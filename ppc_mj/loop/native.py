"""The compiled control period, run by the native MuJoCo control callback with no Python per call.

The loop's blocks (sensors, network, actuators, effort, log row) are the compiled functions the Python
path calls; this module only sequences them around a controller's two kernels, ``broadcast(F, x, x_dot,
out)`` and ``law(F, x, x_dot, inbox, weight, x0, x0_dot, t, u_B, diag) -> code``, which it names as
globals so that numba can cache all of it. Those of the fast PPC backend are imported below; for a
controller with other kernels, ``loop.compiled`` writes a copy of this file with the KERNELS line
replaced (numba caches by source file). Everything is imported absolutely for that copy.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import types

from ppc_mj.controllers import ppc_fast
from ppc_mj.loop.actuators import actuate_into, actuate_wheels_into, disturb_into
from ppc_mj.loop.layout import (
    C_HALT_T,
    C_PERIOD,
    CLOCK,
    H_BW,
    H_CHUNK0,
    H_CHUNKLEN,
    H_COUNT,
    H_D,
    H_DW,
    H_E,
    H_GRAVITY,
    H_HALT,
    H_IMPAIRED,
    H_N,
    H_PANELS,
    H_PERLOG,
    H_ROWS,
    H_WHEELS,
    LOG_FULL,
    NE,
    NONFINITE,
    NS,
    O_ACC,
    O_ALLOC,
    O_ALT,
    O_BODY,
    O_BUS,
    O_CLOCK,
    O_DIAG,
    O_HIST,
    O_INBOX,
    O_J,
    O_LX0,
    O_LX0D,
    O_ONES,
    O_SATN,
    O_SATS,
    O_SATT,
    O_SEES,
    O_SEND,
    O_SRC,
    O_TAUB,
    O_TAUW,
    O_TRUTH,
    O_U,
    O_UPREV,
    O_W,
    O_WLIM,
    O_X,
    O_XD,
    OK,
    RAISED,
    S_CTRL,
    S_CW,
    S_F,
    S_FLEN,
    S_L,
    S_LLEN,
    S_LOG_DIAG,
    S_LOG_OMEGA,
    S_LOG_PD,
    S_LOG_QUAT,
    S_LOG_T,
    S_LOG_TRUTH,
    S_LOG_U,
    S_LOG_WS,
    S_LOG_WT,
    S_LOG_X0,
    S_NBODY,
    S_QPOS,
    S_QVEL,
    S_QW,
    S_R,
    S_RLEN,
    S_ROWS,
    S_TIME,
    S_VW,
    S_XFRC,
    T_ALIVE,
    T_ATT,
    T_LEAD,
    T_RATE,
    T_WEIGHT,
    UNSCHEDULED,
    next_instant,
)
from ppc_mj.loop.log import REPORTED_XI, accumulate_into, write_hardware_row_into, write_row_into
from ppc_mj.loop.network import deliver_into
from ppc_mj.loop.referee import TW, compare_reported, judge, truth_row_into
from ppc_mj.loop.sensors import sense_into
from ppc_mj.maths.attitude import Array
from ppc_mj.maths.kernels import JIT, pointer, region
from ppc_mj.physics.hardware import MU_EARTH, R_EARTH

broadcast, law = ppc_fast.compiled_broadcast, ppc_fast.compiled_law  # KERNELS
XI0 = REPORTED_XI.start  # the reported xi's first column in a diagnostics row


@numba.njit(**JIT)
def period(F: Array, L: Array, R: Array, quat: Array, omega: Array, speed: Array, ctrl: Array, xfrc: Array, j: int,
           t: float) -> int:
    """One control period at chunk instant j: the referee, the disturbance, sensors, broadcast and network,
    the law, actuators (through the wheel allocation with wheels), effort."""
    h = L.view(np.int64)
    n, ne, bw = h[H_N], h[H_E], h[H_BW]
    impaired = h[H_IMPAIRED] != 0
    lead = h[T_LEAD] + 9 * j
    if h[H_GRAVITY] != 0:
        disturb_into(quat, L[h[O_J]:h[O_J] + 9 * n].reshape((n, 3, 3)), t, L[h[O_ALT]], MU_EARTH, R_EARTH,
                     h[h[O_BUS]:h[O_BUS] + n], region(L, h[O_TAUB], n, 3), region(L, h[O_TAUW], n, 3), xfrc)
    x, x_dot, omega_B = region(L, h[O_X], n, 3), region(L, h[O_XD], n, 3), region(L, h[O_W], n, 3)
    if impaired:
        sense_into(quat, omega, region(L, h[T_ATT] + 3 * n * j, n, 3), region(L, h[T_RATE] + 3 * n * j, n, 3), True, x,
                   x_dot, omega_B)
    else:
        sense_into(quat, omega, x, x, False, x, x_dot, omega_B)
    judge(R, quat, omega, x, x_dot, L[lead:lead + 9], t)  # the referee sees the instant before the controller acts
    send, inbox = region(L, h[O_SEND], n, bw), region(L, h[O_INBOX], ne, bw)
    broadcast(F, x, x_dot, send)
    c = h[H_COUNT]
    h[H_COUNT] = c + 1
    history = L[h[O_HIST]:h[O_HIST] + (h[H_D] + 1) * n * bw].reshape((h[H_D] + 1, n, bw))
    deliver_into(history, c, send, h[h[O_SRC]:h[O_SRC] + ne], inbox)
    weight = L[h[T_WEIGHT] + ne * j:h[T_WEIGHT] + ne * (j + 1)] if impaired else L[h[O_ONES]:h[O_ONES] + ne]
    # The leader's rows, for the agents the scenario grants it only (NaN for the others).
    x0, x0_dot, sees = region(L, h[O_LX0], n, 3), region(L, h[O_LX0D], n, 3), L[h[O_SEES]:h[O_SEES] + n]
    for i in range(n):
        for k in range(3):
            x0[i, k] = L[lead + k] if sees[i] > 0.0 else np.nan
            x0_dot[i, k] = L[lead + 3 + k] if sees[i] > 0.0 else np.nan
    u_B, diag = region(L, h[O_U], n, 3), region(L, h[O_DIAG], n, h[H_DW])
    code = law(F, x, x_dot, inbox, weight, x0, x0_dot, t, u_B, diag)
    if code != OK:
        return code
    compare_reported(R, diag[:, XI0:XI0 + 3])
    alive = L[h[T_ALIVE] + n * j:h[T_ALIVE] + n * (j + 1)] if impaired else L[h[O_ONES]:h[O_ONES] + n]
    w = h[H_WHEELS]
    if w > 0:
        ok = actuate_wheels_into(u_B, alive, impaired, speed, region(L, h[O_ALLOC], w, 3), L[h[O_WLIM]],
                                 L[h[O_WLIM] + 1], region(L, h[O_BODY], n, 3), ctrl, region(L, h[O_SATT], n, w),
                                 region(L, h[O_SATS], n, w), L[h[O_SATN]:h[O_SATN] + 2])
    else:
        ok = actuate_into(u_B, alive, impaired, ctrl)
    if not ok:
        return NONFINITE
    a = h[O_ACC]
    accumulate_into(L[a:a + NE], u_B, region(L, h[O_UPREV], n, 3), L[a + NE], c == 0)
    return OK


@numba.njit(**JIT)
def on_call(F: Array, L: Array, R: Array, quat: Array, omega: Array, speed: Array, deflection: Array, ctrl: Array,
            xfrc: Array, k: int, log_t: Array, log_x0: Array, log_quat: Array, log_omega: Array, log_truth: Array,
            log_diag: Array, log_u: Array, log_ws: Array, log_wt: Array, log_pd: Array) -> None:
    """Control instant k: the period, and the log row at log instants. A period that fails halts the loop
    with zero torque."""
    h = L.view(np.int64)
    clock = h[O_CLOCK]
    t = k * L[clock + C_PERIOD]
    j = k - h[H_CHUNK0]
    code = UNSCHEDULED
    if 0 <= j < h[H_CHUNKLEN]:
        code = period(F, L, R, quat, omega, speed, ctrl, xfrc, j, t)
    if code == OK and k % h[H_PERLOG] == 0:
        if h[H_ROWS] < log_t.shape[0]:  # the runner drains the buffer before; never write past it
            n = h[H_N]
            truth = region(L, h[O_TRUTH], n, TW)
            truth_row_into(R, truth)
            write_row_into(h[H_ROWS], t, L[h[T_LEAD] + 9 * j:h[T_LEAD] + 9 * j + 3], quat, omega, truth,
                           region(L, h[O_DIAG], n, h[H_DW]), region(L, h[O_U], n, 3), log_t, log_x0, log_quat,
                           log_omega, log_truth, log_diag, log_u)
            if h[H_WHEELS] + h[H_PANELS] > 0:
                write_hardware_row_into(h[H_ROWS], speed, ctrl, deflection, log_ws, log_wt, log_pd)
            h[H_ROWS] += 1
        else:
            code = LOG_FULL
    if code != OK:
        h[H_HALT] = code
        L[clock + C_HALT_T] = t
        ctrl[:] = 0.0


@numba.cfunc(types.void(types.int64), **JIT)  # a C entry point: the per-process callback calls it by address
def body(slots: int) -> None:
    """One native control callback: at a control instant, this run's buffers from the address table at
    ``slots`` and ``on_call``; otherwise nothing, so the torque stays held (RK4's trial stages return
    before any view is built)."""
    s = numba.carray(pointer(slots), NS, np.int64)
    L = numba.carray(pointer(s[S_L]), s[S_LLEN], np.float64)
    h = L.view(np.int64)
    if h[H_HALT] != OK:
        return
    time = numba.carray(pointer(s[S_TIME]), 1, np.float64)[0]
    k = next_instant(L[h[O_CLOCK]:h[O_CLOCK] + CLOCK], time)
    if k < 0:
        return
    rows = s[S_ROWS]
    n, w, p, dw = h[H_N], h[H_WHEELS], h[H_PANELS], h[H_DW]
    F = numba.carray(pointer(s[S_F]), s[S_FLEN], np.float64)
    R = numba.carray(pointer(s[S_R]), s[S_RLEN], np.float64)
    qpos = numba.carray(pointer(s[S_QPOS]), (n, s[S_QW]), np.float64)
    qvel = numba.carray(pointer(s[S_QVEL]), (n, s[S_VW]), np.float64)
    ctrl = numba.carray(pointer(s[S_CTRL]), (n, s[S_CW]), np.float64)
    xfrc = numba.carray(pointer(s[S_XFRC]), (s[S_NBODY], 6), np.float64)
    try:
        on_call(F, L, R, qpos[:, 3:7], qvel[:, 3:6], qvel[:, 6:6 + w], qpos[:, 7 + w:7 + w + p], ctrl, xfrc, k,
                numba.carray(pointer(s[S_LOG_T]), rows, np.float64),
                numba.carray(pointer(s[S_LOG_X0]), (rows, 3), np.float64),
                numba.carray(pointer(s[S_LOG_QUAT]), (rows, n, 4), np.float64),
                numba.carray(pointer(s[S_LOG_OMEGA]), (rows, n, 3), np.float64),
                numba.carray(pointer(s[S_LOG_TRUTH]), (rows, n, TW), np.float64),
                numba.carray(pointer(s[S_LOG_DIAG]), (rows, n, dw), np.float64),
                numba.carray(pointer(s[S_LOG_U]), (rows, n, 3), np.float64),
                numba.carray(pointer(s[S_LOG_WS]), (rows, n, w), np.float64),
                numba.carray(pointer(s[S_LOG_WT]), (rows, n, w), np.float64),
                numba.carray(pointer(s[S_LOG_PD]), (rows, n, p), np.float64))
    except Exception:
        if h[H_HALT] == OK:
            h[H_HALT] = RAISED
            L[h[O_CLOCK] + C_HALT_T] = time
        ctrl[:] = 0.0

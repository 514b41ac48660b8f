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
    LOG_FULL,
    NE,
    NONFINITE,
    NS,
    OK,
    RAISED,
    UNSCHEDULED,
    Loop,
    Slot,
    next_instant,
)
from ppc_mj.loop.log import REPORTED_XI, accumulate_into, write_hardware_row_into, write_row_into
from ppc_mj.loop.navigation import NP, NW, RW, SCRATCH, navigate_into
from ppc_mj.loop.network import deliver_into
from ppc_mj.loop.referee import TW, compare_reported, judge, truth_row_into
from ppc_mj.loop.sensors import sense_into
from ppc_mj.loop.timing import SIZE as BUDGET
from ppc_mj.loop.timing import record_into
from ppc_mj.maths.attitude import Array
from ppc_mj.maths.kernels import JIT, cycles, flat, grid, pointer
from ppc_mj.physics.hardware import MU_EARTH, R_EARTH

broadcast, law = ppc_fast.compiled_broadcast, ppc_fast.compiled_law  # KERNELS
XI0 = REPORTED_XI.start  # the reported xi's first column in a diagnostics row


@numba.njit(**JIT)
def sense(L: Array, R: Array, quat: Array, omega: Array, xfrc: Array, j: int, t: float) -> None:
    """The blocks of a control period before the broadcast, at chunk instant j: the disturbance, the
    sensors (or the navigation) and the referee's judgement of the instant before the controller acts."""
    h = L.view(np.int64)
    n = h[Loop.n]
    lead = flat(L, Loop.leader, 9, j)
    if h[Loop.gravity] != 0:
        disturb_into(quat, flat(L, Loop.J, 9 * n).reshape((n, 3, 3)), t, L[h[Loop.altitude]], MU_EARTH, R_EARTH,
                     h[h[Loop.bus]:h[Loop.bus] + n], grid(L, Loop.tau_B, n, 3), grid(L, Loop.tau_W, n, 3), xfrc)
    x, x_dot, omega_B = grid(L, Loop.x, n, 3), grid(L, Loop.x_dot, n, 3), grid(L, Loop.omega_B, n, 3)
    if h[Loop.navigation] != 0:
        d1 = h[Loop.nav_depth]
        navigate_into(h[Loop.chunk0] + j, quat, omega, grid(L, Loop.gyro, n, 3, j), grid(L, Loop.bias, n, 3, j),
                      grid(L, Loop.star, n, 4, j), grid(L, Loop.nav_scale, n, 3), grid(L, Loop.nav_init_error, n, 3),
                      flat(L, Loop.nav_params, NP), flat(L, Loop.nav_ring, d1 * n * RW).reshape((d1, n, RW)),
                      flat(L, Loop.nav_scratch, SCRATCH), x, x_dot, omega_B, grid(L, Loop.nav_row, n, NW))
    elif h[Loop.impaired] != 0:
        sense_into(quat, omega, grid(L, Loop.att_noise, n, 3, j), grid(L, Loop.rate_noise, n, 3, j), True, x, x_dot,
                   omega_B)
    else:
        sense_into(quat, omega, x, x, False, x, x_dot, omega_B)
    judge(R, quat, omega, x, x_dot, lead, t)  # the referee sees the instant before the controller acts


@numba.njit(**JIT)
def exchange(L: Array, j: int) -> None:
    """The network block at chunk instant j: this period's broadcasts (the ``send`` region) through the
    links into the inbox, and the leader's rows for the agents the scenario grants it (NaN for the others)."""
    h = L.view(np.int64)
    n, ne, bw = h[Loop.n], h[Loop.ne], h[Loop.bw]
    c = h[Loop.count]
    h[Loop.count] = c + 1
    D = h[Loop.delay]
    deliver_into(flat(L, Loop.history, (D + 1) * n * bw).reshape((D + 1, n, bw)), c, grid(L, Loop.send, n, bw),
                 h[h[Loop.src]:h[Loop.src] + ne], weights(L, j), grid(L, Loop.inbox, ne, bw), flat(L, Loop.age, ne))
    lead = flat(L, Loop.leader, 9, j)
    x0, x0_dot, sees = grid(L, Loop.leader_x, n, 3), grid(L, Loop.leader_x_dot, n, 3), flat(L, Loop.sees, n)
    for i in range(n):
        for k in range(3):
            x0[i, k] = lead[k] if sees[i] > 0.0 else np.nan
            x0_dot[i, k] = lead[3 + k] if sees[i] > 0.0 else np.nan


@numba.njit(**JIT)
def weights(L: Array, j: int) -> Array:
    """The links' weights a_ij at chunk instant j (0 while a link is down), one per edge."""
    h = L.view(np.int64)
    return flat(L, Loop.edge_weight, h[Loop.ne], j) if h[Loop.impaired] != 0 else flat(L, Loop.ones, h[Loop.ne])


@numba.njit(**JIT)
def act(L: Array, R: Array, speed: Array, ctrl: Array, j: int) -> int:
    """The blocks of a control period after the law, at chunk instant j: the reported xi beside the
    referee's, the actuators on the commanded ``u_B`` (through the wheel allocation with wheels) and the
    effort figures. NONFINITE, leaving the actuators as they were, for a torque that is not finite."""
    h = L.view(np.int64)
    n, impaired = h[Loop.n], h[Loop.impaired] != 0
    u_B, diag = grid(L, Loop.u_B, n, 3), grid(L, Loop.diag, n, h[Loop.dw])
    compare_reported(R, diag[:, XI0:XI0 + 3])
    alive = flat(L, Loop.alive, n, j) if impaired else flat(L, Loop.ones, n)
    w = h[Loop.wheels]
    if w > 0:
        ok = actuate_wheels_into(u_B, alive, impaired, speed, grid(L, Loop.alloc, w, 7), flat(L, Loop.wheel_limits, 3),
                                 grid(L, Loop.body, n, 3), ctrl, grid(L, Loop.saturated_torque, n, w),
                                 grid(L, Loop.saturated_speed, n, w), flat(L, Loop.lost, n),
                                 flat(L, Loop.saturated_periods, 3))
    else:
        ok = actuate_into(u_B, alive, impaired, ctrl)
    if not ok:
        return NONFINITE
    effort = flat(L, Loop.effort, NE + 1)
    accumulate_into(effort[:NE], u_B, grid(L, Loop.u_prev, n, 3), effort[NE], h[Loop.count] == 1)
    return OK


@numba.njit(**JIT)
def period(F: Array, L: Array, R: Array, quat: Array, omega: Array, speed: Array, ctrl: Array, xfrc: Array, j: int,
           t: float) -> int:
    """One control period at chunk instant j: ``sense``, the broadcast, ``exchange``, the law and ``act``; the
    two kernels' time, in counter cycles, into the budget."""
    sense(L, R, quat, omega, xfrc, j, t)
    h = L.view(np.int64)
    n, ne, bw = h[Loop.n], h[Loop.ne], h[Loop.bw]
    x, x_dot = grid(L, Loop.x, n, 3), grid(L, Loop.x_dot, n, 3)
    start = cycles()
    broadcast(F, x, x_dot, grid(L, Loop.send, n, bw))
    spent = cycles() - start
    exchange(L, j)
    u_B, diag = grid(L, Loop.u_B, n, 3), grid(L, Loop.diag, n, h[Loop.dw])
    start = cycles()
    code = law(F, x, x_dot, grid(L, Loop.inbox, ne, bw), weights(L, j), grid(L, Loop.leader_x, n, 3),
               grid(L, Loop.leader_x_dot, n, 3), t, u_B, diag)
    record_into(flat(L, Loop.budget, BUDGET), spent + cycles() - start, h[Loop.count] == 1)  # exchange counted it
    if code != OK:
        return code
    return act(L, R, speed, ctrl, j)


@numba.njit(**JIT)
def log_row(s: Array, L: Array, R: Array, quat: Array, omega: Array, speed: Array, deflection: Array, ctrl: Array,
            j: int, t: float) -> None:
    """The log row of chunk instant j into the log's series at the addresses of table ``s`` (views built
    here, at log instants only)."""
    h = L.view(np.int64)
    rows, n, w, p, dw, row = s[Slot.rows], h[Loop.n], h[Loop.wheels], h[Loop.panels], h[Loop.dw], h[Loop.rows]
    m = h[Loop.momentum]
    truth = grid(L, Loop.truth, n, TW)
    truth_row_into(R, truth)
    write_row_into(row, t, flat(L, Loop.leader, 9, j)[:3], quat, omega, truth, grid(L, Loop.diag, n, dw),
                   grid(L, Loop.u_B, n, 3), numba.carray(pointer(s[Slot.log_t]), rows, np.float64),
                   numba.carray(pointer(s[Slot.log_x0]), (rows, 3), np.float64),
                   numba.carray(pointer(s[Slot.log_quat]), (rows, n, 4), np.float64),
                   numba.carray(pointer(s[Slot.log_omega]), (rows, n, 3), np.float64),
                   numba.carray(pointer(s[Slot.log_truth]), (rows, n, TW), np.float64),
                   numba.carray(pointer(s[Slot.log_diag]), (rows, n, dw), np.float64),
                   numba.carray(pointer(s[Slot.log_u]), (rows, n, 3), np.float64))
    if w + p + m > 0:
        write_hardware_row_into(row, speed, ctrl, deflection, numba.carray(pointer(s[Slot.sensor]), (n, m), np.float64),
                                numba.carray(pointer(s[Slot.log_wheel_speed]), (rows, n, w), np.float64),
                                numba.carray(pointer(s[Slot.log_wheel_torque]), (rows, n, w), np.float64),
                                numba.carray(pointer(s[Slot.log_panel_deflection]), (rows, n, p), np.float64),
                                numba.carray(pointer(s[Slot.log_angular_momentum]), (rows, n, m), np.float64))
    if h[Loop.navigation] != 0:
        numba.carray(pointer(s[Slot.log_navigation]), (rows, n, NW), np.float64)[row] = grid(L, Loop.nav_row, n, NW)


@numba.njit(**JIT)
def on_call(F: Array, L: Array, R: Array, quat: Array, omega: Array, speed: Array, deflection: Array, ctrl: Array,
            xfrc: Array, k: int, s: Array) -> None:
    """Control instant k: the period, and the log row at log instants (into the log's series at the
    addresses of table ``s``). A period that fails halts the loop with zero torque."""
    h = L.view(np.int64)
    clock = h[Loop.clock]
    t = k * L[clock + C_PERIOD]
    j = k - h[Loop.chunk0]
    code = UNSCHEDULED
    if 0 <= j < h[Loop.chunk_len]:
        code = period(F, L, R, quat, omega, speed, ctrl, xfrc, j, t)
    if code == OK and k % h[Loop.per_log] == 0:
        if h[Loop.rows] < s[Slot.rows]:  # the runner drains the buffer before; never write past it
            log_row(s, L, R, quat, omega, speed, deflection, ctrl, j, t)
            h[Loop.rows] += 1
        else:
            code = LOG_FULL
    if code != OK:
        h[Loop.halt] = code
        L[clock + C_HALT_T] = t
        ctrl[:] = 0.0


@numba.cfunc(types.void(types.int64), **JIT)  # a C entry point: the per-process callback calls it by address
def body(slots: int) -> None:
    """One native control callback: at a control instant, this run's buffers from the address table at
    ``slots`` and ``on_call``; otherwise nothing, so the torque stays held (RK4's trial stages return
    before any view is built)."""
    s = numba.carray(pointer(slots), NS, np.int64)
    L = numba.carray(pointer(s[Slot.L]), s[Slot.L_len], np.float64)
    h = L.view(np.int64)
    if h[Loop.halt] != OK:
        return
    time = numba.carray(pointer(s[Slot.time]), 1, np.float64)[0]
    k = next_instant(L[h[Loop.clock]:h[Loop.clock] + CLOCK], time)
    if k < 0:
        return
    n, w, p = h[Loop.n], h[Loop.wheels], h[Loop.panels]
    F = numba.carray(pointer(s[Slot.F]), s[Slot.F_len], np.float64)
    R = numba.carray(pointer(s[Slot.R]), s[Slot.R_len], np.float64)
    qpos = numba.carray(pointer(s[Slot.qpos]), (n, s[Slot.qpos_width]), np.float64)
    qvel = numba.carray(pointer(s[Slot.qvel]), (n, s[Slot.qvel_width]), np.float64)
    ctrl = numba.carray(pointer(s[Slot.ctrl]), (n, s[Slot.ctrl_width]), np.float64)
    xfrc = numba.carray(pointer(s[Slot.xfrc]), (s[Slot.n_body], 6), np.float64)
    try:
        on_call(F, L, R, qpos[:, 3:7], qvel[:, 3:6], qvel[:, 6:6 + w], qpos[:, 7 + w:7 + w + p], ctrl, xfrc, k, s)
    except Exception:
        if h[Loop.halt] == OK:
            h[Loop.halt] = RAISED
            L[h[Loop.clock] + C_HALT_T] = time
        ctrl[:] = 0.0

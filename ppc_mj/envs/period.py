"""The environment's decision step in native code: B copies of a formation, each with its own clock, through
the compiled loop's blocks and MuJoCo's ``mj_step``, with no Python between the action in and the
observation out.

Each copy b has the loop buffer ``L`` of a compiled period (``loop.compiled.CompiledPeriod``: its sensors or
navigation, network, actuators and tables) and a referee buffer ``R`` of its own, reached through the
address table of the engine's buffer ``E``. A control period of copy b is the run's period with the law
replaced by the action: ``native.sense`` and the default broadcast (x, x_dot) and ``native.exchange`` give
the observation (``observation.rows_into``); the action, clipped to the bound, is ``u_B`` for
``native.act``; then MuJoCo steps the whole model one control period (every copy at once: one body tree per
spacecraft, no contacts, so copies do not interact) and the referee judges the copy's true state at its
next instant, which the reward and the termination read.

A copy reads its chunk of tables (faults, sensors, leader) at its own instants; one that reaches the end of
its chunk stops the step (``NEED_TABLES``), Python loads its next chunk, and the step resumes where it
stopped.
"""

from __future__ import annotations

import ctypes
import math
from pathlib import Path
from typing import Any

import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from ..errors import PPCError
from ..loop.layout import NS, OK, Loop, Slot
from ..loop.native import act, exchange, log_row, sense, weights
from ..loop.referee import Ref
from ..maths.attitude import Array
from ..maths.kernels import JIT, Layout, flat, grid, pointer
from .observation import rows_into

# A copy's state: running, or how its episode ended.
RUNNING, LEFT, DIVERGED, TRUNCATED = 0, 1, 2, 3
# advance's return: done, some copy needs its next chunk of tables, an action that is not finite (the
# entry's index in the header's ``bad``).
NEED_TABLES, BAD_ACTION = 1, 2
# The weights and scalars of the step (the ``scalars`` region), in order.
W_XI, W_U, W_EXIT, W_DT, W_DURATION, W_BOUND, W_RHO_INF, W_DECAY = range(8)

ENV = Layout("Env", ("copies", "n", "ne", "size", "slots", "spc", "decision", "instants", "per_log", "logging",
                     "terminate", "mj_step", "model", "data", "warnings", "n_warnings", "warning_count", "warned",
                     "period", "resume", "bad", "ended_now", "qpos", "qpos_width", "qvel", "qvel_width", "ctrl",
                     "ctrl_width", "xfrc", "n_body"), {
    "scalars": lambda d: 8,  # W_* order
    "k": lambda d: d.copies,  # (int64) each copy's control instant
    "state": lambda d: d.copies,  # (int64) RUNNING, LEFT, DIVERGED or TRUNCATED
    "ended": lambda d: d.copies,  # (int64) how the copy's episode ended in this step (RUNNING: it did not)
    "pending": lambda d: d.copies,  # (int64) 1: stepped, its next instant not sensed yet
    "Ls": lambda d: 2 * d.copies,  # (int64) address and length of each copy's loop buffer
    "Rs": lambda d: 2 * d.copies,  # (int64) of each copy's referee buffer
    "u": lambda d: 3 * d.copies * d.n,  # the action (B N, 3)
    "reward": lambda d: d.copies * d.n,
    "obs": lambda d: d.copies * d.n * d.size,
    "max_xi": lambda d: d.copies,  # this step's last max |xi| per copy
    "edge": lambda d: d.n * d.slots,  # (int64) observation.Layout of one copy
    "mask": lambda d: d.n * d.slots,
    "offsets": lambda d: 3 * d.n * d.slots,
    "a0": lambda d: d.n,
    "offsets0": lambda d: 3 * d.n,
    "span": lambda d: 3 * d.copies * d.n,  # each copy's rho0 - rho_inf (B N, 3)
    "slots_table": lambda d: NS,  # (int64) the log's addresses (native.log_row), with logging
})
Env = ENV.index


def _library() -> ctypes.CDLL:
    """MuJoCo's shared library as the Python bindings load it (the same process-wide globals)."""
    folder = Path(mujoco.__file__).parent
    found = sorted([*folder.glob("libmujoco.so*"), *folder.glob("libmujoco*.dylib"), *folder.glob("mujoco.dll")])
    if not found:
        raise PPCError(f"ppc_mj.envs: MuJoCo's shared library is not in {folder}; the environment steps it natively")
    return ctypes.CDLL(str(found[0]))


MJ_STEP = ctypes.cast(_library().mj_step, ctypes.c_void_p).value  # void mj_step(const mjModel*, mjData*)


@intrinsic
def _call_step(typingctx: Any, fn: Any, m: Any, d: Any) -> Any:
    """fn(m, d) for the address of a C function ``void f(const void*, void*)`` (MuJoCo's mj_step)."""
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        voidp = cgutils.voidptr_t
        fnty = ir.FunctionType(ir.VoidType(), [voidp, voidp])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], voidp), builder.inttoptr(args[2], voidp)])
        return context.get_dummy_value()
    return types.void(fn, m, d), codegen


@numba.njit(**JIT)
def _buffers(E: Array, b: int) -> tuple:
    """Copy b's loop and referee buffers, from the address table."""
    h = E.view(np.int64)
    ol, orf = h[Env.Ls] + 2 * b, h[Env.Rs] + 2 * b
    L = numba.carray(pointer(h[ol]), h[ol + 1], np.float64)
    R = numba.carray(pointer(h[orf]), h[orf + 1], np.float64)
    return L, R


@numba.njit(**JIT)
def _plant(E: Array) -> tuple:
    """mjData's qpos, qvel, ctrl (a row per spacecraft) and xfrc_applied, from their addresses."""
    h = E.view(np.int64)
    m = h[Env.copies] * h[Env.n]
    return (numba.carray(pointer(h[Env.qpos]), (m, h[Env.qpos_width]), np.float64),
            numba.carray(pointer(h[Env.qvel]), (m, h[Env.qvel_width]), np.float64),
            numba.carray(pointer(h[Env.ctrl]), (m, h[Env.ctrl_width]), np.float64),
            numba.carray(pointer(h[Env.xfrc]), (h[Env.n_body], 6), np.float64))


@numba.njit(**JIT)
def _sense(E: Array, b: int, qpos: Array, qvel: Array, xfrc: Array) -> bool:
    """Copy b's blocks before its action at its instant k: sensors (or navigation), referee, the default
    broadcast (x, x_dot) and the network. False, doing nothing, when its chunk of tables ends before k."""
    h = E.view(np.int64)
    n = h[Env.n]
    L, R = _buffers(E, b)
    hl = L.view(np.int64)
    k = h[h[Env.k] + b]
    j = k - hl[Loop.chunk0]
    if j >= hl[Loop.chunk_len]:
        return False
    lo = b * n
    sense(L, R, qpos[lo:lo + n, 3:7], qvel[lo:lo + n, 3:6], xfrc, j, k * E[h[Env.scalars] + W_DT])
    x, x_dot, send = grid(L, Loop.x, n, 3), grid(L, Loop.x_dot, n, 3), grid(L, Loop.send, n, hl[Loop.bw])
    for i in range(n):
        for c in range(3):
            send[i, c], send[i, 3 + c] = x[i, c], x_dot[i, c]
    exchange(L, j)
    return True


@numba.njit(**JIT)
def observe(E: Array, b: int) -> None:
    """Copy b's observation rows at its last sensed instant into the ``obs`` region."""
    h = E.view(np.int64)
    n, ne, d, size = h[Env.n], h[Env.ne], h[Env.slots], h[Env.size]
    L, _ = _buffers(E, b)
    hl = L.view(np.int64)
    k = h[h[Env.k] + b]
    j = k - hl[Loop.chunk0]
    s = flat(E, Env.scalars, 8)
    inbox = grid(L, Loop.inbox, ne, hl[Loop.bw])
    edge = h[h[Env.edge]:h[Env.edge] + n * d].reshape((n, d))
    rows_into(k * s[W_DT], grid(L, Loop.x, n, 3), grid(L, Loop.x_dot, n, 3), grid(L, Loop.omega_B, n, 3),
              inbox[:, 0:3], inbox[:, 3:6], weights(L, j), flat(L, Loop.leader, 9, j), flat(L, Loop.sees, n), edge,
              grid(E, Env.mask, n, d), flat(E, Env.offsets, 3 * n * d).reshape((n, d, 3)), flat(E, Env.a0, n),
              grid(E, Env.offsets0, n, 3), grid(E, Env.span, n, 3, b), s[W_RHO_INF], s[W_DECAY],
              grid(E, Env.obs, n, size, b))


@numba.njit(**JIT)
def start(E: Array, b: int) -> int:
    """Copy b at the first instant of its episode: its blocks before the action and its observation rows;
    NEED_TABLES when its first chunk is not loaded."""
    qpos, qvel, _, xfrc = _plant(E)
    if not _sense(E, b, qpos, qvel, xfrc):
        return NEED_TABLES
    observe(E, b)
    return OK


@numba.njit(**JIT)
def _warnings(E: Array) -> int:
    """MuJoCo's warning count so far (mjData.warning[].number summed)."""
    h = E.view(np.int64)
    w = numba.carray(pointer(h[Env.warnings]), (h[Env.n_warnings], 2), np.int32)
    total = 0
    for i in range(w.shape[0]):
        total += w[i, 0]
    return total


@numba.njit(**JIT)
def charge(reward: Array, xi: Array, u: Array, xi_weight: float, torque_weight: float, dt: float) -> tuple:
    """One control period of the reward (``engine.Reward``): reward_i -= (xi_weight |xi_i|^2 + torque_weight
    |u_i|^2) dt; returns (every |xi| < 1, max |xi|)."""
    inside, top = True, 0.0
    for i in range(xi.shape[0]):
        x2, u2 = 0.0, 0.0
        for c in range(xi.shape[1]):
            x2 += xi[i, c] * xi[i, c]
            u2 += u[i, c] * u[i, c]
            a = abs(xi[i, c])
            inside = inside and a < 1.0
            top = max(top, a)
        reward[i] -= (xi_weight * x2 + torque_weight * u2) * dt
    return inside, top


@numba.njit(**JIT)
def ending(reward: Array, finite: bool, inside: bool, terminate: bool, k: int, instants: int, exit_cost: float,
           duration: float, dt: float) -> int:
    """How a copy's episode stands after its control instant k: diverged, left the envelope (when it terminates
    on that), at its last instant, or running; an early end is charged exit_cost per second left."""
    state = RUNNING
    if not finite:
        state = DIVERGED
    elif not inside and terminate:
        state = LEFT
    elif k >= instants:
        state = TRUNCATED
    if state in (LEFT, DIVERGED):
        left = max(0.0, duration - k * dt)
        for i in range(reward.shape[0]):
            reward[i] -= exit_cost * left
    return state


@numba.njit(**JIT)
def _judge(E: Array, b: int, qpos: Array, qvel: Array) -> None:
    """After copy b's period: its reward, and whether its episode ends (diverged, left the envelope or at
    its last instant), charged the exit cost per second left when it terminates."""
    h = E.view(np.int64)
    n = h[Env.n]
    L, R = _buffers(E, b)
    s = flat(E, Env.scalars, 8)
    reward = flat(E, Env.reward, n, b)
    inside, top = charge(reward, grid(R, Ref.xi, n, 3), grid(L, Loop.u_B, n, 3), s[W_XI], s[W_U], s[W_DT])
    finite = h[Env.warned] == 0
    for row in range(b * n, b * n + n):
        for c in range(qpos.shape[1]):
            finite = finite and abs(qpos[row, c]) < math.inf
        for c in range(qvel.shape[1]):
            finite = finite and abs(qvel[row, c]) < math.inf
    E[h[Env.max_xi] + b] = top
    state = ending(reward, finite, inside, h[Env.terminate] != 0, h[h[Env.k] + b], h[Env.instants], s[W_EXIT],
                   s[W_DURATION], s[W_DT])
    h[h[Env.state] + b] = state
    if state != RUNNING:
        h[h[Env.ended] + b] = state
        h[Env.ended_now] += 1


@numba.njit(**JIT)
def advance(E: Array) -> int:
    """One decision step of every running copy (``decision`` control periods, the action held), or the
    rest of one that stopped for tables; then every copy's observation rows. Returns OK, NEED_TABLES or
    BAD_ACTION (before anything moved)."""
    h = E.view(np.int64)
    copies, n, spc, per_log = h[Env.copies], h[Env.n], h[Env.spc], h[Env.per_log]
    qpos, qvel, ctrl, xfrc = _plant(E)
    s = flat(E, Env.scalars, 8)
    bound, dt = s[W_BOUND], s[W_DT]
    k, state = h[h[Env.k]:h[Env.k] + copies], h[h[Env.state]:h[Env.state] + copies]
    pending = h[h[Env.pending]:h[Env.pending] + copies]
    u = grid(E, Env.u, copies * n, 3)
    if h[Env.period] == 0 and h[Env.resume] == 0:
        for r in range(copies * n):
            for c in range(3):
                if not abs(u[r, c]) < math.inf and state[r // n] == RUNNING:
                    h[Env.bad] = 3 * r + c
                    return BAD_ACTION
        flat(E, Env.reward, copies * n)[:] = 0.0
        h[h[Env.ended]:h[Env.ended] + copies] = RUNNING
        h[Env.ended_now] = 0
    for p in range(h[Env.period], h[Env.decision]):
        if h[Env.resume] == 0:
            running = False
            for b in range(copies):
                lo = b * n
                if state[b] != RUNNING:
                    ctrl[lo:lo + n] = 0.0  # an ended copy holds zero torque until it is reset
                    continue
                running = True
                L, R = _buffers(E, b)
                hl = L.view(np.int64)
                u_B = grid(L, Loop.u_B, n, 3)
                for i in range(n):
                    for c in range(3):
                        u_B[i, c] = min(max(u[lo + i, c], -bound), bound)
                j = k[b] - hl[Loop.chunk0]
                w, panels = hl[Loop.wheels], hl[Loop.panels]
                speed = qvel[lo:lo + n, 6:6 + w]
                act(L, R, speed, ctrl[lo:lo + n], j)
                if h[Env.logging] != 0 and k[b] % per_log == 0:
                    slots = h[h[Env.slots_table]:h[Env.slots_table] + NS]
                    if hl[Loop.rows] < slots[Slot.rows]:  # the engine's log holds a whole step's rows
                        log_row(slots, L, R, qpos[lo:lo + n, 3:7], qvel[lo:lo + n, 3:6], speed,
                                qpos[lo:lo + n, 7 + w:7 + w + panels], ctrl[lo:lo + n], j, k[b] * dt)
                        hl[Loop.rows] += 1
            if not running:
                break
            for _ in range(spc):
                _call_step(h[Env.mj_step], h[Env.model], h[Env.data])
            now = _warnings(E)
            if now != h[Env.warning_count]:  # MuJoCo warned (it may have reset the whole model): every running
                h[Env.warning_count], h[Env.warned] = now, 1  # copy diverged
            for b in range(copies):
                if state[b] == RUNNING:
                    k[b] += 1
                    pending[b] = 1
        h[Env.resume] = 0
        for b in range(copies):
            if pending[b] != 0:
                if not _sense(E, b, qpos, qvel, xfrc):
                    h[Env.period], h[Env.resume] = p, 1
                    return NEED_TABLES
                pending[b] = 0
                _judge(E, b, qpos, qvel)
    h[Env.period] = 0
    for b in range(copies):
        observe(E, b)
    return OK


__all__ = ["BAD_ACTION", "DIVERGED", "ENV", "LEFT", "MJ_STEP", "NEED_TABLES", "RUNNING", "TRUNCATED", "Env",
           "advance", "start"]

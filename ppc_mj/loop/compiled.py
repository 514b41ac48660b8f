"""The compiled path of the loop: the state of one run in the buffers the native control callback reads,
and the callback itself, installed as MuJoCo's ``mjcb_control``.

MuJoCo calls the callback (a numba ``cfunc``) at every ``mj_forward``. It reads the clock from mjData,
decides the control instant by time (``layout.control_due``, shared with the Python path), runs the
period of ``loop.native`` at control instants, holds the torque in between, writes the log row and
records a halt, all in native code. It reaches the run's buffers through ``SLOTS``, a table of addresses
written before stepping, so one compiled callback serves every run of a process.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import importlib.util
import os
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import numba
import numpy as np
from numba import types

from ..maths.attitude import Array
from ..maths.kernels import cycle_count
from ..physics.plant import Plant, control_callback
from ..scenario.faults import Impairments
from ..scenario.sensors import SensorTables
from . import layout as lay
from . import native
from .actuators import HardwareBlocks
from .layout import LOG_SLOTS, LOOP, Loop, Slot, clock
from .log import EFFORT, Log
from .navigation import NP
from .referee import TW, Referee
from .timing import SIZE as BUDGET
from .timing import figures

SLOTS = np.zeros(lay.NS, dtype=np.int64)  # this process's address table (one run at a time: mjcb_control is global)
_KERNELS_LINE = next(line for line in Path(native.__file__).read_text().splitlines() if line.endswith("# KERNELS"))
_MODULES: dict[tuple[str, ...], ModuleType] = {}
_CALLBACKS: dict[tuple[str, ...], tuple[Any, Any]] = {}


def _cache_dir() -> Path:
    """Where copies of ``loop.native`` for other kernels live: in numba's cache folder, which ``ppc_mj``
    keys by its own sources (see ``ppc_mj/__init__.py``)."""
    base = os.environ.get("NUMBA_CACHE_DIR") or Path(tempfile.gettempdir()) / f"ppc_mj-{os.getuid()}"
    folder = Path(base) / "native"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def _fingerprint(modules: tuple[str, ...]) -> str:
    """A hash of the kernels' files: a copy records what it was compiled from and is rewritten (so
    recompiled) when they change, since numba does not notice edits to the functions a cached one calls."""
    digest = hashlib.sha256()
    for m in modules:
        if f := getattr(sys.modules[m], "__file__", None):
            digest.update(Path(f).read_bytes())
    return digest.hexdigest()[:16]


def _period_module(names: tuple[str, ...]) -> ModuleType:
    """``loop.native`` for the fast PPC kernels; for others, a copy of it naming them (compiled once and
    then loaded from numba's cache like any other module's functions)."""
    if names == tuple(x for k in (native.broadcast, native.law) for x in (k.py_func.__module__, k.py_func.__name__)):
        return native
    if names not in _MODULES:
        b_mod, b_name, l_mod, l_name = names
        line = (f"broadcast = getattr(sys.modules[{b_mod!r}], {b_name!r}); "
                f"law = getattr(sys.modules[{l_mod!r}], {l_name!r})  # fingerprint {_fingerprint((b_mod, l_mod))}")
        source = Path(native.__file__).read_text().replace(_KERNELS_LINE, f"import sys\n\n{line}")
        path = _cache_dir() / f"period_{hashlib.sha256(repr(names).encode()).hexdigest()[:16]}.py"
        if not path.exists() or path.read_text() != source:  # rewriting an unchanged file would void the cache
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(source)
            os.replace(tmp, path)
        name = f"ppc_mj_native_{path.stem}"
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # numba's cache finds a function's module by name
        spec.loader.exec_module(module)
        _MODULES[names] = module
    return _MODULES[names]


def native_callback(broadcast: Any, law: Any) -> Any:
    """The native MuJoCo control callback around a controller's compiled kernels: a one-line cfunc, compiled
    per process around this process's table address, calling the (cached) period module's ``body``."""
    names = tuple(x for k in (broadcast, law) for x in (k.py_func.__module__, k.py_func.__name__))
    if names not in _CALLBACKS:
        # The period is a cached C function; calling it through its address keeps this per-process cfunc a
        # one-line trampoline that compiles in a moment (linking the period into it would recompile it).
        body = ctypes.CFUNCTYPE(None, ctypes.c_int64)(_period_module(names).body.address)
        slots = SLOTS.ctypes.data

        @numba.cfunc(types.void(types.voidptr, types.voidptr), cache=False)
        def callback(_m: Any, _d: Any) -> None:
            body(slots)

        _CALLBACKS[names] = callback, body  # keep the ctypes entry alive with the callback
    return _CALLBACKS[names][0]




class CompiledPeriod:
    """The loop state of the compiled path for one run on ``plant``, and the native callback that runs it."""

    def __init__(self, controller: Any, plant: Plant, graph: Any, x_init: Array, sees: Array, dt: float,
                 imp: Impairments, log: Log, control_per_log: int, referee: Referee,
                 hw: HardwareBlocks | None = None, tables: SensorTables | None = None) -> None:
        """``tables``: the sensors' tables of a scenario with navigation (None: the sensor block). A
        ``controller`` without ``kernels`` gets no native callback: the learning environment steps the
        period's blocks (``native.sense``, ``exchange``, ``act``) itself."""
        self.controller, self.plant, self.imp, self.log, self.referee = controller, plant, imp, log, referee
        self.tables = tables
        hw = HardwareBlocks.of(plant, np.eye(3), None) if hw is None else hw
        self.callback = native_callback(*controller.kernels()) if hasattr(controller, "kernels") else None
        self.F = controller.F
        n, ne = plant.n, len(graph.src)
        dims = lay.Dims(n, ne, controller.broadcast_width, imp.delay_controls, hw.wheels, hw.table.size,
                        log.diag.shape[2], TW, 0 if tables is None else tables.nav.latency_periods + 1)
        L = self.L = LOOP.allocate(dims)
        self.fixed = len(L)
        h = L.view(np.int64)
        for key, value in (("n", n), ("ne", ne), ("bw", dims.bw), ("delay", dims.delay), ("impaired", int(imp.active)),
                           ("per_log", control_per_log), ("dw", dims.dw), ("wheels", hw.wheels),
                           ("panels", plant.n_panels), ("gravity", int(hw.gravity)),
                           ("momentum", log.angular_momentum.shape[2]), ("navigation", int(tables is not None)),
                           ("nav_depth", dims.nav_depth)):
            h[Loop[key]] = value
        LOOP.view(L, "x", (n, 3))[:] = x_init  # the sensors' first branch reference
        LOOP.view(L, "ones", max(n, ne))[:] = 1.0
        LOOP.view(L, "age", ne)[:] = np.inf  # no row delivered yet
        LOOP.view(L, "sees", n)[:] = sees
        LOOP.view(L, "effort", lay.NE + 1)[lay.NE] = dt
        LOOP.view(L, "clock", lay.CLOCK)[:] = clock(dt, plant.model.opt.timestep)
        LOOP.view(h, "src", ne)[:] = graph.src
        LOOP.view(L, "alloc", hw.table.size)[:] = hw.table.ravel()
        LOOP.view(L, "wheel_limits", 3)[:] = hw.limits
        LOOP.view(L, "altitude", 1)[:] = hw.altitude_km
        LOOP.view(L, "J", (n, 3, 3))[:] = hw.J
        LOOP.view(h, "bus", n)[:] = hw.bus_ids
        if tables is not None:
            LOOP.view(L, "nav_params", NP)[:] = tables.params()
            LOOP.view(L, "nav_scale", (n, 3))[:] = tables.scale
            LOOP.view(L, "nav_init_error", (n, 3))[:] = tables.init_error

    def load_chunk(self, k0: int, leader: Array) -> None:
        """Copy the chunk's leader (C, 9) and impairment tables, for control instants k0..k0+C-1, behind the
        fixed regions."""
        imp = self.imp
        parts = [("leader", leader)]
        if imp.active:
            parts += [("att_noise", imp.att_noise), ("rate_noise", imp.rate_noise), ("edge_weight", imp.edge_weight),
                      ("alive", imp.alive)]
        if self.tables is not None:
            t = self.tables
            parts += [("gyro", t.gyro), ("bias", t.bias), ("star", t.star)]
        need = self.fixed + sum(table.size for _, table in parts)
        if len(self.L) < need:  # a chunk longer than any before: grow, keeping the loop state
            self.L = np.concatenate([self.L, np.zeros(need - len(self.L))])
            SLOTS[Slot.L], SLOTS[Slot.L_len] = self.L.ctypes.data, len(self.L)
        L, h, o = self.L, self.L.view(np.int64), self.fixed
        h[Loop.chunk0], h[Loop.chunk_len] = k0, len(leader)
        for key, table in parts:
            h[Loop[key]] = o
            L[o:o + table.size] = table.ravel()
            o += table.size

    def log_addresses(self) -> dict[str, int]:
        """The ``Slot`` entries ``native.log_row`` reads: the log's series and the plant's sensor data."""
        d, log = self.plant.data, self.log
        hardware = log.hardware_arrays()
        for name, array in (("sensordata", d.sensordata), ("log_navigation", log.navigation),
                            *zip(LOG_SLOTS, log.arrays() + hardware, strict=True)):
            if not (array.flags.c_contiguous and array.dtype == np.float64):
                raise TypeError(f"{name}: the native period needs contiguous float64 arrays")
        return {"rows": len(log.t), "sensor": d.sensordata.ctypes.data,
                **{key: a.ctypes.data for key, a in zip(LOG_SLOTS, log.arrays() + hardware, strict=True)},
                "log_navigation": log.navigation.ctypes.data}

    @contextlib.contextmanager
    def installed(self) -> Iterator[None]:
        """The native callback installed, reaching this run's buffers; the table is cleared after."""
        d = self.plant.data
        for name, array in (("qpos", d.qpos), ("qvel", d.qvel), ("ctrl", d.ctrl), ("xfrc_applied", d.xfrc_applied),
                            ("referee", self.referee.R)):
            if not (array.flags.c_contiguous and array.dtype == np.float64):
                raise TypeError(f"{name}: the native callback needs contiguous float64 arrays")
        n = self.plant.n
        addresses = {"L": self.L.ctypes.data, "L_len": len(self.L), "F": self.F.ctypes.data, "F_len": len(self.F),
                     "qpos": d.qpos.ctypes.data, "qpos_width": len(d.qpos) // n, "qvel": d.qvel.ctypes.data,
                     "qvel_width": len(d.qvel) // n, "ctrl": d.ctrl.ctypes.data, "ctrl_width": len(d.ctrl) // n,
                     "time": self.plant.time_address(), "xfrc": d.xfrc_applied.ctypes.data,
                     "n_body": len(d.xfrc_applied), "R": self.referee.R.ctypes.data, "R_len": len(self.referee.R),
                     **self.log_addresses()}
        SLOTS[[Slot[key] for key in addresses]] = list(addresses.values())
        self.counter = (cycle_count(), time.perf_counter())  # the counter's rate: cycles per second of the run
        try:
            with control_callback(self.callback.ctypes):
                yield
        finally:
            SLOTS[:] = 0
            self.counter = (*self.counter, cycle_count(), time.perf_counter())

    def sync(self) -> tuple[int, float]:
        """After a chunk: the log's row count, and (code, time) of a halt (OK, nan while running)."""
        h = self.L.view(np.int64)
        self.log.rows = int(h[Loop.rows])
        return int(h[Loop.halt]), float(LOOP.view(self.L, "clock", lay.CLOCK)[lay.C_HALT_T])

    def halt(self, code: int, t: float) -> None:
        """Stop the callback from the next call on, recording ``code`` at time t (unless it halted before)."""
        h = self.L.view(np.int64)
        if h[Loop.halt] == lay.OK:
            h[Loop.halt] = code
            LOOP.view(self.L, "clock", lay.CLOCK)[lay.C_HALT_T] = t

    def drained(self) -> None:
        """The log buffer was drained: the callback writes its next row at row 0 again."""
        self.L.view(np.int64)[Loop.rows] = self.log.rows

    def saturated_periods(self) -> Array:
        """Control periods with some wheel at its torque limit, with some wheel held at its speed limit, and with
        some delivered torque off its command (``actuators.actuate_wheels_into``)."""
        return LOOP.view(self.L, "saturated_periods", 3).copy()

    def effort(self) -> dict[str, float]:
        """The running figures of the commanded torque (EFFORT names)."""
        return dict(zip(EFFORT, (float(v) for v in LOOP.view(self.L, "effort", lay.NE)), strict=True))

    def sees(self) -> Array:
        """(N,) bool: the agents granted the leader."""
        return LOOP.view(self.L, "sees", self.plant.n) > 0.0

    def nonfinite_senders(self) -> list[tuple[int, str]]:
        """The agents whose last broadcast row was not finite, each with what it sent."""
        send = LOOP.view(self.L, "send", (self.plant.n, int(self.L.view(np.int64)[Loop.bw])))
        return [(int(i), f"broadcast holds {send[i][~np.isfinite(send[i])][0]}")
                for i in np.flatnonzero(~np.isfinite(send).all(axis=1))]

    def compute_time(self) -> dict[str, Any]:
        """The kernels' time per period (``timing.figures``), its cycles converted at the counter's rate over
        the run (installed to uninstalled)."""
        c0, t0, c1, t1 = self.counter
        rate = (c1 - c0) / (t1 - t0) if t1 > t0 and c1 > c0 else float("nan")
        return figures(LOOP.view(self.L, "budget", BUDGET), 1.0 / rate, self.L.view(np.int64)[Loop.count] > 0)

    def commanded(self) -> Array:
        """The last commanded body torques u_B (N, 3) (a copy)."""
        return LOOP.view(self.L, "u_B", (self.plant.n, 3)).copy()

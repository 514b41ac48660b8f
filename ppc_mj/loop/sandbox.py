"""The contestant's own process. A user's controller runs in a worker process; MuJoCo, the referee, the
network and the records stay in the testbed's. ``Isolated`` is the worker seen from the loop: a
``Controller`` whose ``broadcast`` and ``command`` send their arguments to the worker and return what the
controller there returned, so the loop's Python period runs it like any other controller.

Each call is one round trip in lockstep: the testbed writes the arguments' arrays into memory both
processes map (an anonymous shared mapping with NumPy views over it) and one byte into a pipe; the worker,
blocked reading that pipe, rebuilds the arguments (its own copies), calls its controller, writes what it
returned into the mapping and one byte back. Nothing spins: each side sleeps in ``read`` until the other
writes, and the results are the in-process path's, bit for bit. The first call of each kind also sends
the arrays' layout (names, shapes, dtypes); a call whose arrays do not fit the mapping is pickled over the
pipe instead. A default ``broadcast`` (each agent's own x and x_dot) is the package's code and runs in the
testbed, so such a controller costs one round trip per period.

The worker is forked from the testbed: it starts in milliseconds with the controller's class (or the
instance given to ``simulate``) already in memory, whatever module defined it, and nothing is pickled.
It dies with the testbed (PR_SET_PDEATHSIG, and the pipe's end of file), ignores the terminal's signals
(Ctrl-C and SIGTERM are the testbed's to act on), never finalises what it inherited (``gc.freeze``), and
leaves with ``os._exit``. When it exits, crashes or overruns its deadline, the testbed still holds
everything, and the run ends as an error saying how: "the controller's process exited with code 0",
"was killed by SIGSEGV (in mine.py:41)", "took 3.2 ms, over controller.deadline".
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import faulthandler
import gc
import json
import math
import mmap
import os
import pickle
import re
import select
import signal
import struct
import sys
import tempfile
import time
import types
import warnings
import weakref
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from ..controllers import instantiate
from ..controllers.agent import AgentController
from ..controllers.base import (
    DIAGNOSTICS,
    Command,
    Controller,
    ControllerSetup,
    Declared,
    Inbox,
    LeaderView,
    Measurement,
    command_field,
)
from ..errors import ControllerFailed, PPCError
from ..maths.graph import Graph
from . import interrupts
from .network import Network
from .probe import LocalityProbe, command_torque, guarded, user_frame

# --- the pipe: one byte a message, a payload for the few that carry one -----------------------------------
READY, QUIT, PLAN, BROADCAST, COMMAND, RESET, OK = b"y", b"q", b"P", b"b", b"c", b"r", b"k"
PICKLED, OUT_PLAN, ARRAYS, FAILED, ITEM, DONE = b"X", b"O", b"A", b"E", b"I", b"D"
SNAPSHOT, PROBE = b"s", b"p"  # the locality probe: copy the controller before a period; probe the copy after it
TRUSTED = frozenset((PLAN, PICKLED))  # the testbed's: pickled (the worker may unpickle what the testbed sends)
PLAIN = frozenset((READY, OUT_PLAN, FAILED, ITEM))  # the worker's: JSON, ARRAYS raw (the testbed never unpickles)
LENGTH = struct.Struct("<Q")
MAX_REPLY = 1 << 30  # [bytes] a reply's payload, at most
NUMBERS = frozenset("biuf")  # the dtype kinds a reply's arrays may have


class Garbled(ControllerFailed):
    """The worker sent what the protocol does not allow (its controller wrote into the testbed's pipe)."""


def _send(fd: int, tag: bytes, payload: Any = None) -> None:
    data = tag
    if tag in TRUSTED:
        data = _framed(tag, pickle.dumps(payload, pickle.HIGHEST_PROTOCOL))
    elif tag in PLAIN:
        data = _framed(tag, json.dumps(payload).encode())
    elif tag == ARRAYS:
        head = json.dumps([(k, a.dtype.str, a.shape) for k, a in payload.items()]).encode()
        data = _framed(tag, LENGTH.pack(len(head)) + head + b"".join(a.tobytes() for a in payload.values()))
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _framed(tag: bytes, body: bytes) -> bytes:
    return tag + LENGTH.pack(len(body)) + body


def _read(fd: int, size: int) -> bytes:
    parts, left = [], size
    while left:
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            raise EOFError
        parts.append(chunk)
        left -= len(chunk)
    return b"".join(parts)


def _recv(fd: int, trusted: bool = False) -> tuple[bytes, Any]:
    """The next message; from the worker (not ``trusted``) only plain data, else a Garbled."""
    tag = os.read(fd, 1)
    if not tag:
        raise EOFError
    if tag not in TRUSTED and tag not in PLAIN and tag != ARRAYS:
        return tag, None
    if tag in TRUSTED and not trusted:
        raise Garbled(f"its process sent a message of the testbed's own ({tag!r})")
    (size,) = LENGTH.unpack(_read(fd, LENGTH.size))
    if size > MAX_REPLY and not trusted:
        raise Garbled(f"its process sent a message of {size} bytes")
    body = _read(fd, size)
    try:
        if tag in TRUSTED:
            return tag, pickle.loads(body)
        return tag, json.loads(body) if tag in PLAIN else _arrays(body)
    except (ValueError, TypeError) as exc:
        raise Garbled(f"its process sent a message the testbed cannot read ({exc})") from None


def _arrays(body: bytes) -> dict[str, np.ndarray]:
    """The named arrays of an ARRAYS message (numbers only), copied out of it."""
    (size,) = LENGTH.unpack(body[:LENGTH.size])
    offset, out = LENGTH.size + size, {}
    for name, dtype, shape in json.loads(body[LENGTH.size:offset]):
        dt = np.dtype(dtype)
        if dt.kind not in NUMBERS:
            raise ValueError(f"an array of dtype {dtype}")
        count = math.prod(shape)
        out[name] = np.frombuffer(body, dt, count, offset).reshape(shape).copy()
        offset += dt.itemsize * count
    if offset != len(body):
        raise ValueError("arrays that do not fill it")
    return out


# --- the worker process -----------------------------------------------------------------------------------
_LIVE: set[int] = set()  # this process's ends of its workers' pipes: a worker forked later closes them
PR_SET_PDEATHSIG = 1
EXIT_INTERNAL = 70  # the worker's own code failed (not the controller's)


@dataclasses.dataclass
class Worker:
    """A forked worker: its pid, this side's ends of the request and reply pipes, the file its fault
    handler writes to, and when it started."""

    pid: int
    request: int
    reply: int
    faults: Any
    started: float
    status: int | None = None  # os.waitpid's, once reaped

    def ended(self, cls: type, timeout: float = 2.0) -> str:
        """How the process ended: "exited with code 0", "was killed by SIGSEGV" and, from its fault handler's
        report, the line of ``cls``'s author it was at, waiting up to ``timeout`` [s] for it (then killing
        it: it closed its pipe but went on)."""
        status = self.reap(timeout)
        if not os.WIFSIGNALED(status):
            return f"exited with code {os.WEXITSTATUS(status)}"
        sig = os.WTERMSIG(status)
        how = f"was killed by {signal.Signals(sig).name if sig in set(signal.Signals) else f'signal {sig}'}"
        try:
            self.faults.seek(0)
            report = self.faults.read().decode(errors="replace")
        except (OSError, ValueError):
            report = ""
        frames = [(f, int(line)) for f, line in re.findall(r'File "([^"]+)", line (\d+)', report)][::-1]
        return f"{how} ({user_frame(frames, cls)})" if frames else how

    def reap(self, timeout: float) -> int:
        """The process's wait status, killing it after ``timeout`` [s] if it has not ended."""
        if self.status is None:
            end = time.monotonic() + timeout
            while True:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
                if pid:
                    break
                if time.monotonic() > end:
                    os.kill(self.pid, signal.SIGKILL)
                    _, status = os.waitpid(self.pid, 0)
                    break
                time.sleep(0.002)
            self.status = status
            for fd in (self.request, self.reply):
                _LIVE.discard(fd)
                os.close(fd)
        return self.status

    def stop(self) -> None:
        """Ask the worker to leave, and make sure it has (killed after a second)."""
        if self.status is None:
            with contextlib.suppress(OSError):
                _send(self.request, QUIT)
            self.reap(1.0)
        self.faults.close()


def fork(serve: Callable[[int, int], int]) -> Worker:
    """A worker process running ``serve(request_fd, reply_fd)`` (its exit code), forked from this one."""
    req_r, req_w = os.pipe()
    rep_r, rep_w = os.pipe()
    faults = tempfile.TemporaryFile()  # noqa: SIM115 (the worker's record, closed by Worker.stop)
    for stream in (sys.stdout, sys.stderr):  # what is buffered would be written twice, by each process
        with contextlib.suppress(Exception):
            stream.flush()
    parent = os.getpid()
    started = time.perf_counter()
    try:
        with warnings.catch_warnings():  # a fork beside the testbed's threads: the worker only runs Python
            warnings.simplefilter("ignore", DeprecationWarning)
            pid = os.fork()
    except OSError as exc:  # no process to be had (a limit on processes or memory)
        for fd in (req_r, req_w, rep_r, rep_w):
            os.close(fd)
        faults.close()
        raise ControllerFailed(f"cannot start a process for the controller ({exc}); controller.isolation: none "
                               "runs it in the testbed's") from None
    if pid == 0:  # the worker: never returns from here
        code = EXIT_INTERNAL
        try:
            _become_worker(parent, faults, (req_w, rep_r))
            code = serve(req_r, rep_w)
        finally:
            for stream in (sys.stdout, sys.stderr):
                with contextlib.suppress(Exception):
                    stream.flush()
            os._exit(code)
    os.close(req_r)
    os.close(rep_w)
    _LIVE.update((req_w, rep_r))
    return Worker(pid, req_w, rep_r, faults, started)


def _become_worker(parent: int, faults: Any, theirs: tuple[int, int]) -> None:
    """A fresh worker's set-up: die with the testbed, leave its signals to it, keep none of its pipes, never
    finalise what was inherited, and report a fatal signal's traceback into ``faults``."""
    gc.freeze()  # objects inherited from the testbed (its files among them) are never collected here
    with contextlib.suppress(Exception):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # the testbed died before the line above
        os._exit(1)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    for fd in (*theirs, *_LIVE):
        with contextlib.suppress(OSError):
            os.close(fd)
    _LIVE.clear()
    interrupts.forget()
    faulthandler.enable(file=faults, all_threads=False)


# --- arrays across the boundary ---------------------------------------------------------------------------
HEAD = 4  # float64 slots before the two regions: t, the round, the controller's time for the call, the instant
T, ROUND, SPENT, INSTANT = 0, 1, 2, 3
ALIGN = 64
Plan = tuple[tuple[str, tuple[int, ...], bool], ...]  # per array: dtype, shape, writeable
_FIELDS: dict[type, tuple[str, ...] | None] = {}
# The mappings of arrays rebuilt as they were (a read-only one too), by a name that crosses in a layout.
MAPPINGS: dict[type, str] = {dict: "dict", types.MappingProxyType: "read-only"}
REBUILT: dict[str, Callable[[dict], Mapping]] = {"dict": dict, "read-only": types.MappingProxyType}
NOTHING = "none"  # a field that is None


def _fields(cls: type) -> tuple[str, ...] | None:
    """A dataclass's field names (None for another class)."""
    if cls not in _FIELDS:
        _FIELDS[cls] = tuple(f.name for f in dataclasses.fields(cls)) if dataclasses.is_dataclass(cls) else None
    return _FIELDS[cls]


def flatten(objs: tuple[Any, ...]) -> tuple[tuple[Any, ...], list[np.ndarray]] | None:
    """The arrays of the dataclasses ``objs`` (their array fields and the arrays of their mapping fields) and
    the description that rebuilds them: per object its class and, per field, None (an array), NOTHING (the
    field is None: an inbox's ages before the first round) or the mapping's type and keys. None if an object
    or a field is something else (the call is then pickled)."""
    spec, arrays = [], []
    for obj in objs:
        names = _fields(type(obj))
        if names is None:
            return None
        kinds, values = [], getattr(obj, "__dict__", None)
        for name in names:
            value = values[name] if values is not None else getattr(obj, name)
            if type(value) is np.ndarray:
                kinds.append(None)
                arrays.append(value)
            elif value is None:
                kinds.append(NOTHING)
            elif type(value) in MAPPINGS:
                items = list(value.values())
                if not all(type(v) is np.ndarray for v in items):
                    return None
                kinds.append((MAPPINGS[type(value)], tuple(value)))
                arrays += items
            else:
                return None
        spec.append((type(obj), tuple(kinds)))
    return tuple(spec), arrays


def builder(spec: tuple[Any, ...]) -> Callable[[list[np.ndarray]], list[Any]]:
    """What rebuilds the dataclasses ``flatten`` described from (copies of) their arrays."""
    steps, i = [], 0
    for cls, kinds in spec:
        parts = []
        for kind in kinds:
            if kind == NOTHING:
                parts.append((None, None, None))
            elif kind is None:
                parts.append((i, None, None))
                i += 1
            else:
                parts.append((slice(i, i + len(kind[1])), REBUILT[kind[0]], kind[1]))
                i += len(kind[1])
        positional = all(f.init and not f.kw_only for f in dataclasses.fields(cls))
        steps.append((cls, parts, None if positional else _fields(cls)))

    def build(arrays: list[np.ndarray]) -> list[Any]:
        out = []
        for cls, parts, names in steps:
            args = [None if j is None else arrays[j] if keys is None else kind(dict(zip(keys, arrays[j], strict=True)))
                    for j, kind, keys in parts]
            out.append(cls(*args) if names is None else cls(**dict(zip(names, args, strict=True))))
        return out

    return build


class Region:
    """One direction's part of the shared mapping, with views laid out by a plan."""

    def __init__(self, buf: memoryview) -> None:
        self.buf = buf

    def views(self, plan: Plan) -> list[np.ndarray] | None:
        """Views for ``plan``'s arrays (None if they do not fit)."""
        out, offset = [], 0
        for dtype, shape, _ in plan:
            dt = np.dtype(dtype)
            size = dt.itemsize * math.prod(shape)
            if offset + size > len(self.buf):
                return None
            out.append(np.frombuffer(self.buf, dt, math.prod(shape), offset).reshape(shape))
            offset += -(-size // ALIGN) * ALIGN
        return out


class Channel:
    """One side's ends of the mapping: the region it writes, with the layout it sent per call key (``tag``
    sends a new one: the arrays' dtypes, shapes and whether they are writeable), and the region it reads,
    with the layouts it received."""

    def __init__(self, write: Region, read: Region, tag: bytes) -> None:
        self.write, self.read, self.tag = write, read, tag
        self.sent: dict[Any, tuple[Any, list[np.ndarray]]] = {}
        self.received: dict[Any, tuple[Any, list[np.ndarray], list[int]]] = {}

    def put(self, fd: int, key: Any, spec: Any, arrays: list[np.ndarray]) -> bool:
        """Write ``arrays`` for call ``key`` (sending their layout first when it changed); False if they do
        not fit (the caller pickles them)."""
        known = self.sent.get(key)
        if known is not None and known[0] == spec and len(known[1]) == len(arrays):
            for view, a in zip(known[1], arrays, strict=True):
                if a.shape != view.shape or (a.dtype is not view.dtype and a.dtype != view.dtype):
                    break
                view[...] = a
            else:
                return True
        plan = tuple((a.dtype.str, a.shape, bool(a.flags.writeable)) for a in arrays)
        views = self.write.views(plan)
        if views is None:
            return False
        _send(fd, self.tag, (key, spec, plan) if self.tag in TRUSTED else (key[0].decode(), key[1], spec, plan))
        self.sent[key] = (spec, views)
        for view, a in zip(views, arrays, strict=True):
            view[...] = a
        return True

    def learn(self, payload: Any) -> None:
        """A layout the other side sent (the worker's, as plain data: checked before use)."""
        if self.tag in TRUSTED:  # the testbed's side: the worker's reply layout
            try:
                tag, round, names, plan = payload
                key, spec = (tag.encode(), int(round)), tuple(str(k) for k in names)
                plan = tuple((str(d), tuple(int(n) for n in shape), bool(w)) for d, shape, w in plan)
                if len(plan) != len(spec) or any(np.dtype(d).kind not in NUMBERS for d, _, _ in plan):
                    raise ValueError("a layout that is not one of numbers")
            except (ValueError, TypeError, AttributeError) as exc:
                raise Garbled(f"its process sent a layout the testbed cannot use ({exc})") from None
        else:
            key, spec, plan = payload
            spec = builder(spec)
        views = self.read.views(plan)
        if views is None:
            raise Garbled("its process sent a layout larger than the shared memory")
        self.received[key] = (spec, views, [i for i, (_, _, w) in enumerate(plan) if not w])

    def take(self, key: Any) -> tuple[Any, list[np.ndarray]]:
        """The description (on the worker's side, what rebuilds the arguments) and copies of the arrays of
        call ``key`` in the region read (read-only where the sender's were)."""
        spec, views, fixed = self.received[key]
        out = [v.copy() for v in views]
        for i in fixed:
            out[i].flags.writeable = False
        return spec, out


def mapping(n: int, edges: int) -> tuple[mmap.mmap, np.ndarray, Region, Region]:
    """A shared anonymous mapping (inherited by a forked worker) of the header and two regions, sized for
    the arguments of N agents and E edges many times over (pages are only used where written)."""
    size = max(1 << 20, 64 * 8 * (32 * n + 16 * edges))
    mem = mmap.mmap(-1, 8 * HEAD + 2 * size)
    head = np.frombuffer(mem, np.float64, HEAD, 0)
    view = memoryview(mem)
    return mem, head, Region(view[8 * HEAD:8 * HEAD + size]), Region(view[8 * HEAD + size:])


# --- the controller in its process ------------------------------------------------------------------------
GRACE = 0.1  # [s] past the deadline before a call with no reply is taken for a hang


class Isolated(Controller):
    """A controller of class ``cls`` (built from ``setup`` by ``controllers.instantiate``, so one instance per
    agent for a per-agent class, or ``instance`` reset) for the agents of ``graph``, running in a worker
    process, behind the ``Controller`` interface; the loop reads its declarations from ``cls``. ``name`` is
    the controller as the user wrote it; ``deadline`` [s] bounds the wait for a reply; ``probe``, the locality
    probe of a vectorised controller, runs in the worker too (``self.probe`` is the testbed's side of it).
    ``close()`` ends the worker. ``kind`` and ``p``: the agents' kind and width (the command's field and shape:
    a spacecraft's u_B (N, 3), a chain's tau (N, P))."""

    def __init__(self, cls: type[Declared], setup: ControllerSetup, graph: Graph, name: str,
                 instance: Controller | None = None, deadline: float | None = None,
                 probe: LocalityProbe | None = None, kind: str = "spacecraft", p: int = 3) -> None:
        super().__init__(setup)
        self.cls, self.name, self.deadline, self.kind = cls, name, deadline, kind
        self.rounds, self.backend, self.diagnostics = cls.rounds, cls.backend, cls.diagnostics
        self.default_broadcast = cls.broadcast in (Controller.broadcast, AgentController.broadcast)
        self.spent = 0.0  # [s] the controller's own time in its last call
        self.mem, self.head, to_worker, to_testbed = mapping(graph.n, len(graph.src))
        self.channel = Channel(to_worker, to_testbed, PLAN)
        served = Served(cls, setup, graph, instance, name, self.head, Channel(to_testbed, to_worker, OUT_PLAN), probe,
                        kind, p)
        self.worker = fork(served.serve)
        self._finalizer = weakref.finalize(self, self.worker.stop)
        self._poll = select.poll()
        self._poll.register(self.worker.reply, select.POLLIN)
        try:
            ready = self._wait(None, None, "the constructor" if instance is None else "reset()")
            held = ready.get("decision_period") if isinstance(ready, dict) else None
            if held is not None:  # a learned policy's hold (``envs.PolicyController``), read where it was built
                if not (isinstance(held, float) and math.isfinite(held) and held > 0):
                    raise Garbled(f"controller.type '{name}': its process sent a decision period of {held!r}")
                self.decision_period = held
        except BaseException:
            self.close()
            raise
        self.start_s = time.perf_counter() - self.worker.started
        self.probe = None if probe is None else InWorker(self, probe)

    def close(self) -> None:
        """End the worker (asked to leave, killed after a second); again: nothing."""
        self._finalizer()

    def broadcast(self, round: int, t: float, meas: Measurement, inbox: Inbox,
                  leader: LeaderView) -> Mapping[str, np.ndarray]:
        if self.default_broadcast:  # the package's own code: each agent's x and x_dot
            self.spent = 0.0
            return super().broadcast(round, t, meas, inbox, leader)
        return self._call(BROADCAST, round, t, (meas, inbox, leader), f"broadcast round {round}")

    def command(self, t: float, meas: Measurement, inbox: Inbox, leader: LeaderView) -> Command:
        out = self._call(COMMAND, -1, t, (meas, inbox, leader), "command")
        u = out.pop("u_B")  # the kind's command field (a spacecraft's u_B, a chain's tau)
        return Command(**{command_field(self.kind): u}, diagnostics=out)

    def reset(self) -> None:
        self._call(RESET, -2, 0.0, (), "reset()")

    def snapshot(self, k: int) -> None:
        """Have the worker copy its controller before the period of control instant ``k`` (no reply: a copy
        that fails is reported with the probe)."""
        self.head[INSTANT] = k
        with contextlib.suppress(OSError):  # the worker is gone: the period's call says how
            os.write(self.worker.request, SNAPSHOT)

    def probed(self, t: float) -> Any:
        """The worker's locality probe of the copy it took, on the period at ``t`` it has just run: its
        record (times probed, why not), or a ControllerFailed naming the agent pair. Not held to the deadline:
        the probe's copies run many periods."""
        self.head[T] = t
        with contextlib.suppress(OSError):
            os.write(self.worker.request, PROBE)
        return self._wait(None, t, "the locality probe", bounded=False)

    def _call(self, tag: bytes, round: int, t: float, args: tuple[Any, ...], phase: str) -> dict[str, np.ndarray]:
        """One round trip: the arguments out, the controller's reply (a mapping of its arrays) back."""
        self.head[T], self.head[ROUND] = t, round
        flat = flatten(args)
        try:
            if flat is None or not self.channel.put(self.worker.request, (tag, round), *flat):
                _send(self.worker.request, PICKLED, (tag, round, args))
            else:
                os.write(self.worker.request, tag)
        except OSError:  # the worker is gone (a broken pipe): its reply says how
            pass
        return self._wait((tag, round), t, phase)

    def _wait(self, key: Any, t: float | None, phase: str, bounded: bool = True) -> Any:
        """The worker's reply; a ControllerFailed if it failed, ended or (``bounded``) overran the deadline."""
        when = "" if t is None else f" at t = {t:.6f} s"
        if bounded and self.deadline is not None and t is not None and not self._poll.poll(
                math.ceil((self.deadline + GRACE) * 1e3)):
            self.worker.reap(0.0)
            raise ControllerFailed(f"controller.type '{self.name}': the control period{when} took more than "
                                   f"controller.deadline ({self.deadline * 1e3:.3f} ms): no reply from {phase} after "
                                   f"{(self.deadline + GRACE) * 1e3:.0f} ms, so its process was stopped")
        try:
            tag, payload = _recv(self.worker.reply)
            if tag == OUT_PLAN:
                self.channel.learn(payload)
                tag, payload = _recv(self.worker.reply)
        except EOFError:
            how = self.worker.ended(self.cls)
            raise ControllerFailed(f"controller.type '{self.name}': the controller's process {how}{when}, in "
                                   f"{phase}") from None
        except Garbled as exc:
            self.worker.reap(0.0)
            raise Garbled(f"controller.type '{self.name}': {exc}{when}, in {phase}; its process was stopped") from None
        self.spent = float(self.head[SPENT])
        if tag == FAILED:
            raise ControllerFailed(str(payload))
        if tag in (ARRAYS, READY, ITEM):
            return payload
        if tag != OK:
            self.worker.reap(0.0)
            raise Garbled(f"controller.type '{self.name}': its process sent {tag!r}{when}, in {phase}; it was stopped")
        names, arrays = self.channel.take(key)
        return dict(zip(names, arrays, strict=True))


class InWorker:
    """The testbed's side of the locality probe of an isolated controller: the loop calls it as it calls a
    ``LocalityProbe`` (``snapshot`` before a period, ``check`` after it, ``record``); the copies are taken and
    probed in the controller's process, and what comes back is only the verdict (a leak ends the run as an
    error naming the agent pair) and the instants probed, checked as plain data into the testbed's own record."""

    def __init__(self, isolated: Isolated, probe: LocalityProbe) -> None:
        self.isolated, self.own = isolated, probe

    def snapshot(self, controller: Controller, k: int) -> int | None:
        """At a probe instant, the worker copies its controller (the token returned says so), else None."""
        if k not in self.own.instants:
            return None
        self.isolated.snapshot(k)
        return k

    def check(self, snap: int, meas: Measurement, leader: LeaderView, t: float) -> None:
        """The worker probes the copy on the period it has just run (its own arguments of it)."""
        found = self.isolated.probed(t)
        try:
            times, skipped = found
            self.own.times = [float(v) for v in times]
            self.own.not_probed = [str(v) for v in skipped]
        except (TypeError, ValueError):
            raise Garbled(f"controller.type '{self.isolated.name}': its process sent a locality probe's record "
                          f"the testbed cannot read ({found!r:.80})") from None

    def record(self) -> dict[str, Any]:
        """How locality was assured, for metrics.json (``LocalityProbe.record``)."""
        return self.own.record()


class Served:
    """The worker's side: the controller, and a loop answering the testbed's calls until it quits."""

    def __init__(self, cls: type[Declared], setup: ControllerSetup, graph: Graph, instance: Controller | None,
                 name: str, head: np.ndarray, channel: Channel, probe: LocalityProbe | None = None,
                 kind: str = "spacecraft", p: int = 3) -> None:
        self.cls, self.setup, self.instance, self.name, self.n = cls, setup, instance, name, graph.n
        self.kind, self.p = kind, p
        self.head, self.channel, self.probe = head, channel, probe
        self.network = Network(graph, name=name)  # its checks of a broadcast's form, as in the loop

    def serve(self, request: int, reply: int) -> int:
        cls, name = self.cls, self.name
        try:
            if self.instance is None:
                ctrl = guarded("the constructor", cls, instantiate, cls, self.setup, name=name)
            else:
                ctrl = self.instance
                guarded("reset()", cls, ctrl.reset, name=name)
            held = guarded("decision_period", cls, getattr, ctrl, "decision_period", None, name=name)
            ready = {"decision_period": None if held is None else float(held)}
        except Exception as exc:
            _send(reply, FAILED, failure(exc))
            return 0
        _send(reply, READY, ready)
        layout = set(cls.diagnostics) | set(DIAGNOSTICS)
        snap, last = None, ()  # the probe's copy before this period; this period's command arguments
        while True:
            try:
                tag, payload = _recv(request, trusted=True)
            except EOFError:  # the testbed is gone
                return 0
            if tag == QUIT:
                return 0
            if tag == PLAN:
                self.channel.learn(payload)
                continue
            if tag == SNAPSHOT:
                snap = self.probe.snapshot(ctrl, int(self.head[INSTANT]))
                continue
            if tag == PICKLED:
                tag, round, args = payload
            elif tag != PROBE:
                round = int(self.head[ROUND])
                build, arrays = self.channel.take((tag, round))
                args = build(arrays)
            t = float(self.head[T])
            try:
                start = time.perf_counter()
                if tag == BROADCAST:
                    sent = guarded(f"broadcast round {round}", cls, ctrl.broadcast, round, t, *args, name=name, t=t)
                    self.head[SPENT] = time.perf_counter() - start
                    out = self.network.rows(round, sent)
                elif tag == COMMAND:
                    last = args
                    cmd = guarded("command", cls, ctrl.command, t, *args, name=name, t=t)
                    self.head[SPENT] = time.perf_counter() - start
                    out = {"u_B": command_torque(cmd, self.n, name, self.kind, self.p),
                           **diagnostics(cmd, layout)}
                elif tag == PROBE:
                    if snap is not None:
                        meas, _, leader = last
                        self.probe.check(snap, meas, leader, t)
                    snap = None
                    _send(reply, ITEM, (self.probe.times, self.probe.not_probed))
                    continue
                else:
                    guarded("reset()", cls, ctrl.reset, name=name)
                    self.head[SPENT] = time.perf_counter() - start
                    out = {}
            except Exception as exc:
                _send(reply, FAILED, failure(exc))
                continue
            arrays = list(out.values())
            if not self.channel.put(reply, (tag, round), tuple(out), arrays):
                _send(reply, ARRAYS, out)
            else:
                os.write(reply, OK)


def diagnostics(cmd: Command, declared: set[str]) -> dict[str, np.ndarray]:
    """A command's diagnostics as the loop reads them: the declared ones as float arrays of their own shape
    (the loop checks it), an undeclared one by name only (the loop refuses it, naming it)."""
    out = {}
    for key, value in cmd.diagnostics.items():
        if key not in declared:
            out[key] = np.zeros(0)
        elif value is not None:
            out[key] = np.asarray(value, dtype=float)
    return out


def failure(exc: BaseException) -> str:
    """The message of a failed call, as the loop states it: a ControllerError's own, else the exception."""
    return str(exc) if isinstance(exc, PPCError) else f"{type(exc).__name__}: {exc}"


# --- a whole study of user code in its own process --------------------------------------------------------
def reported(work: Callable[[Callable[[Any], None]], None], cls: type) -> tuple[list[Any], str | None]:
    """``work(report)`` in a worker process, which passes each result to ``report`` as it has it (plain data:
    JSON crosses back). Returns the results and, if the process ended before ``work`` returned, how
    ("exited with code 0", "was killed by SIGSEGV (mine.py:41)", ``cls`` choosing the frame). An error
    ``work`` raises is raised here as a PPCError (bad input) or a RuntimeError with its message."""

    def serve(request: int, reply: int) -> int:
        try:
            work(lambda item: _send(reply, ITEM, item))
        except Exception as exc:
            _send(reply, FAILED, (isinstance(exc, PPCError), failure(exc)))
            return 0
        _send(reply, DONE)
        return 0

    worker, items = fork(serve), []
    try:
        while True:
            try:
                tag, payload = _recv(worker.reply)
            except EOFError:
                return items, worker.ended(cls)
            if tag == ITEM:
                items.append(payload)
            elif tag == FAILED:
                bad_input, message = payload
                raise (PPCError if bad_input else RuntimeError)(message)
            else:
                return items, None
    finally:
        worker.stop()

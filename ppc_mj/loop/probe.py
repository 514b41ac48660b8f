"""One control period of a controller on a given state, without the physics: the loop's own sensor and
network blocks (noiseless, lossless, no delay) and the leader view, with NaN in the rows of agents without
leader access. ``ppc-mj check-controller`` (``studies.contract``) probes controllers with it.

Whatever the controller raises comes back as a ``ControllerRaised`` naming the phase (constructor,
broadcast round r, command, reset) and the line of the controller's own code it came from: an exception,
``sys.exit`` (SystemExit), a KeyboardInterrupt it raised itself, and, from a controller that is not built
into the package, the testbed's own errors (EnvelopeBreach, Diverged, ScenarioError): a user's code gives
no verdict. A command or broadcast of the wrong form is a ``ControllerError`` saying what was expected.
"""

from __future__ import annotations

import inspect
import sysconfig
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from ..controllers import builtin
from ..controllers.base import Command, Controller, ControllerSetup, Inbox, LeaderView, Measurement
from ..errors import ControllerError, ControllerFailed, PPCError
from ..maths.attitude import Array
from ..scenario.build import Scenario
from .interrupts import is_real
from .network import Network
from .sensors import Sensors

T = TypeVar("T")
PACKAGE = Path(__file__).resolve().parents[1]
# Frames in these folders are the libraries a controller calls, not its own code.
LIBRARIES = tuple(Path(p).resolve() for p in {sysconfig.get_paths()[k] for k in ("stdlib", "purelib", "platlib")})


class ControllerRaised(ControllerFailed):
    """The controller's own code raised during ``phase`` (at time ``t``); ``where`` is its file and line;
    ``name`` is the controller as the user wrote it."""

    def __init__(self, phase: str, exc: BaseException, where: str, name: str | None = None,
                 t: float | None = None) -> None:
        self.phase, self.exc, self.where = phase, exc, where
        head = "" if name is None else f"controller.type '{name}': "
        when = "" if t is None else f" at t = {t:.6f} s"
        what = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        super().__init__(f"{head}{phase}{when} raised {what} ({where})")


@dataclass(frozen=True)
class Period:
    """What one probed period gave: the measurement, each round's broadcasts and the command."""

    meas: Measurement
    broadcasts: list[dict[str, Array]]  # per exchange round: name -> (N, k)
    command: Command
    u_B: Array  # (N, 3) floats


def user_line(exc: BaseException, cls: type) -> str:
    """``file:line`` of the frame that raised, as the controller's author knows it (``user_frame``)."""
    return user_frame([(f.filename, f.lineno) for f in traceback.extract_tb(exc.__traceback__)], cls)


def user_frame(frames: list[tuple[str, int | None]], cls: type) -> str:
    """``file:line`` of the frame a controller's author knows, of ``frames`` (file, line; innermost last): the
    last in the class's own file, else the last outside this package and the installed libraries, else the
    last."""
    if not frames:
        return "no traceback"
    try:
        own = Path(inspect.getsourcefile(cls) or "").resolve()
    except TypeError:
        own = None

    def path(f: tuple[str, int | None]) -> Path:
        return Path(f[0]).resolve()

    mine = [f for f in frames if path(f) == own]
    outside = [f for f in frames if not path(f).is_relative_to(PACKAGE)
               and not any(path(f).is_relative_to(lib) for lib in LIBRARIES)]
    frame = (mine or outside or frames)[-1]
    return f"{frame[0]}:{frame[1]}"


def guarded(phase: str, cls: type, call: Callable[..., T], *args: Any, name: str | None = None,
            t: float | None = None) -> T:
    """``call(*args)``; what it raises becomes a ControllerRaised naming ``phase`` (and the controller
    ``name``, the time ``t``) and the line: an exception, SystemExit, or a KeyboardInterrupt that no signal
    to the testbed caused. A real interrupt passes, and so do the package's own errors from a built-in
    controller (a law's envelope breach) and a ControllerFailed (already the controller's, described)."""
    try:
        return call(*args)
    except ControllerFailed:
        raise
    except PPCError as exc:
        if builtin(cls):
            raise
        raise ControllerRaised(phase, exc, user_line(exc, cls), name, t) from exc
    except (Exception, SystemExit, KeyboardInterrupt) as exc:
        if isinstance(exc, KeyboardInterrupt) and is_real(exc):
            raise
        raise ControllerRaised(phase, exc, user_line(exc, cls), name, t) from exc


def build(cls: type[Controller], setup: ControllerSetup) -> Controller:
    """``cls(setup)``, with an exception from the constructor named as such."""
    return guarded("the constructor", cls, cls, setup)


def command_torque(cmd: Any, n: int, name: str) -> Array:
    """The command's body torque as (N, 3) floats; anything else is a ControllerError naming ``name``
    (the controller.type)."""
    if not isinstance(cmd, Command):
        raise ControllerError(f"controller.type '{name}': command() returned {type(cmd).__name__}, not a "
                              "ppc_mj.Command")
    u_B = np.asarray(cmd.u_B, dtype=float)
    if u_B.shape != (n, 3):
        raise ControllerError(f"controller.type '{name}': Command.u_B has shape {list(u_B.shape)}, expected "
                              f"[{n}, 3] (one body torque per agent)")
    return np.ascontiguousarray(u_B)


def leader_view(sees: Array, row: Array) -> LeaderView:
    """The leader's x0, x0_dot, x0_ddot (``row``, nine numbers) in the rows of agents that see it (``sees``,
    (N,) bool), NaN in the others."""
    mask = sees[:, None]
    return LeaderView(np.where(mask, row[0:3], np.nan), np.where(mask, row[3:6], np.nan),
                      np.where(mask, row[6:9], np.nan), sees)


def probe_period(controller: Controller, scn: Scenario, quat: Array, omega: Array, t: float = 0.0) -> Period:
    """One control period of ``controller`` at time ``t`` on attitudes ``quat`` (N, 4, wxyz) and body rates
    ``omega`` (N, 3): sensors (MRP branch nearest scn.x_init), every exchange round through the network,
    then the command. The controller's state advances as in the loop; the physics is not stepped."""
    cls, n = type(controller), scn.n
    meas = Sensors(scn.x_init).read(np.ascontiguousarray(quat, dtype=float), np.ascontiguousarray(omega, dtype=float))
    leader = leader_view(np.asarray(controller.setup.leader_access, dtype=bool),
                         np.concatenate(scn.leader.evaluate(t)))
    network = Network(scn.graph, name=scn.controller.type)
    inbox = Inbox(network.ones)
    broadcasts = []
    for r in range(controller.rounds):
        sent = guarded(f"broadcast round {r}", cls, controller.broadcast, r, t, meas, inbox, leader)
        broadcasts.append(network.rows(r, sent))
        inbox = network.exchange(r, broadcasts[-1], None, inbox)
    cmd = guarded("command", cls, controller.command, t, meas, inbox, leader)
    return Period(meas, broadcasts, cmd, command_torque(cmd, n, scn.controller.type))

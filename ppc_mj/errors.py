"""Typed errors. Each message names where the problem is and what to change."""

from __future__ import annotations

from collections.abc import Sequence


class PPCError(Exception):
    """Base class of every error this package raises on purpose."""


class ScenarioError(PPCError, ValueError):
    """A scenario file or override is invalid; the message starts with the key path."""


class ModelError(PPCError, ValueError):
    """A physical model parameter is impossible (e.g. an inertia that is not a rigid body's)."""


class GraphError(ScenarioError):
    """A communication graph breaks Assumption A or refers to agents that do not exist."""


class ResourceError(PPCError):
    """A run would not fit in memory or on disk, or its output folder is in use; says what to change."""


def coordinate_label(j: int, names: Sequence[str] | None = None) -> str:
    """How a message names coordinate j of x: ``names[j]`` (an agent kind's, e.g. "joint elbow"), else a
    spacecraft's MRP axis "axis x", "axis y", "axis z", else "coordinate j+1"."""
    if names is not None:
        return names[j]
    return f"axis {'xyz'[j]}" if j < 3 else f"coordinate {j + 1}"


class EnvelopeBreach(PPCError):
    """|xi_ij| >= 1: the error left its envelope and the log barrier of eq. (7a) is undefined."""

    def __init__(self, t: float, agent: int, axis: int, xi: float, coordinates: Sequence[str] | None = None) -> None:
        self.t, self.agent, self.axis, self.xi = t, agent, axis, xi
        super().__init__(f"envelope breached at t = {t:.6f} s: agent {agent + 1} {coordinate_label(axis, coordinates)} "
                         f"has |xi| = {abs(xi):.4f} >= 1")


class Diverged(PPCError):
    """The simulated state became non-finite or MuJoCo flagged it unstable."""


class ControllerError(PPCError):
    """A controller could not be found or built, or returned a command of the wrong form."""


class ControllerFailed(ControllerError):
    """The controller failed, as its message says (where, when, how): its own code raised, or its process
    ended or overran its deadline. A run it ends has status error."""


class ControllerLoadError(ControllerError, ScenarioError):
    """controller.type names no loadable controller: bad input, found when the scenario is loaded."""


class InfrastructureError(PPCError):
    """A study's backend failed (a worker or node died, the cluster went away): the runs it could not
    finish are left unrecorded, and rerunning the study's command runs them (exit EXIT_INCOMPLETE)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP (``kill``, ``timeout``, a scheduler, a closed terminal) received by the command line:
    a run ends as on Ctrl-C (status interrupted, what it simulated saved), and the command exits 128+signal."""

    def __init__(self, signum: int, name: str) -> None:
        self.signum = signum
        super().__init__(f"interrupted by {name}")


def interrupt_message(exc: BaseException) -> str:
    """What ended an interrupted run: the signal, or the user's Ctrl-C."""
    return str(exc) if isinstance(exc, Terminated) else "interrupted by the user (Ctrl-C)"


# Exit codes of the command line (and of the studies that end like a run).
EXIT_OK, EXIT_BAD_INPUT, EXIT_EARLY, EXIT_INTERRUPTED = 0, 2, 3, 130
EXIT_CHECK_FAILED = 1  # a check of ``ppc-mj check-controller`` failed
EXIT_LEFT_ENVELOPE = 1  # ``run``, ``compare``, ``sweep --require-envelope``: a run that ran left the envelope
EXIT_INCOMPLETE = 75  # a study's backend failed; rerun to resume (sysexits' EX_TEMPFAIL: try again)

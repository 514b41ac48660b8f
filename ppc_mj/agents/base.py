"""The agent as a block: what differs between kinds of Lagrangian agent, declared once per kind.

Every agent obeys eq. (1), M(x) x_ddot + C(x, x_dot) x_dot + D(x_dot) + G(x) = tau with x in R^P, and its
dynamics are linear in parameters theta in R^Q through the regressor of eq. (2),
Y(a, b, c, d) theta = M(a) d + C(a, b) c + D(b) + G(a). A kind (``AgentKind``) declares

* ``mjcf`` and ``root``: the MJCF file of one agent and the body the physics replicates N times;
* ``P``: the width of x, and ``state``: how x and x_dot are read from one agent's rows of MuJoCo's qpos, qvel;
* ``actuator_commands``: how a generalised torque tau (the right-hand side of eq. 1) becomes that agent's
  actuator controls (its rows of mjData.ctrl);
* ``model``: the Pinocchio model built from the same MJCF (``LagrangianModel``: M, C, G, D and Y in the
  parameters ``theta_names``).

The law, the estimator, the referee and the formation maths are written in P and never ask which kind they
serve. Nothing here imports MuJoCo: the physics (``ppc_mj.physics``) builds and steps the plant from a kind's
declaration, and a controller sees only the model.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike

from ..maths.attitude import Array
from ..registry import Registry

# The MJCF models the kinds ship: models/ beside the package in a checkout, inside it when installed as a wheel.
MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
if not MODELS_DIR.exists():
    MODELS_DIR = Path(__file__).resolve().parents[1] / "models"


class LagrangianModel(ABC):
    """The controller's model of eqs. (1)-(2) for one kind of agent, batched over agents (rows).

    ``theta`` (Q,) holds the parameters the matrices are evaluated with; the regressor does not depend on it.
    A controller's copy is built with nominal parameters, never the true ones."""

    P: int  # width of x
    theta_names: tuple[str, ...]  # the parameters, in the regressor's column order
    theta: Array  # (Q,)

    @property
    def Q(self) -> int:
        """Number of parameters: the regressor's columns."""
        return len(self.theta_names)

    @abstractmethod
    def mass_matrix(self, x: ArrayLike) -> Array:
        """M(x) of eq. (1), shape (N, P, P)."""

    @abstractmethod
    def coriolis_matrix(self, x: ArrayLike, x_dot: ArrayLike) -> Array:
        """C(x, x_dot) of eq. (1), shape (N, P, P): a factorisation with M_dot - 2C skew (Property 2), the one
        the regressor uses."""

    @abstractmethod
    def gravity(self, x: ArrayLike) -> Array:
        """G(x) of eq. (1), shape (N, P)."""

    @abstractmethod
    def friction(self, x_dot: ArrayLike) -> Array:
        """D(x_dot) of eq. (1), the viscous friction, shape (N, P)."""

    @abstractmethod
    def regressor(self, a: ArrayLike, b: ArrayLike, c: ArrayLike, d: ArrayLike) -> Array:
        """Eq. (2): Y(a, b, c, d) with Y theta = M(a) d + C(a, b) c + D(b) + G(a), shape (N, P, Q)."""


def mass_matrix_of(model: LagrangianModel, x: ArrayLike, theta: ArrayLike) -> Array:
    """M(x) with parameters ``theta`` (N, P, P), from the regressor alone: with b = c = 0, column j of M is
    (Y(x, 0, 0, e_j) - Y(x, 0, 0, 0)) theta (eq. 2, M linear in theta)."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    theta = np.asarray(theta, dtype=float)
    zero = np.zeros_like(x)
    base = model.regressor(x, zero, zero, zero) @ theta
    cols = [model.regressor(x, zero, zero, np.broadcast_to(e, x.shape)) @ theta - base for e in np.eye(x.shape[1])]
    return np.stack(cols, axis=-1)


def kappa(model: LagrangianModel, theta: ArrayLike, theta_hat: ArrayLike, x: ArrayLike) -> float:
    """max over the configurations x (K, P) and the estimates theta_hat ((Q,) or (N, Q)) of
    lambda_max(M(x, theta)^-1 M(x, theta_hat)): how much the estimated inertia amplifies the feedforward,
    which sets the loop's stiffness (``maths.feasibility``). The spacecraft's is configuration-free
    (``maths.feasibility.kappa``); a chain's is sampled over the configurations given."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    M = mass_matrix_of(model, x, theta)
    worst = -np.inf
    for th in np.atleast_2d(np.asarray(theta_hat, dtype=float)):
        eig = np.linalg.eigvals(np.linalg.solve(M, mass_matrix_of(model, x, th)))
        worst = max(worst, float(np.max(np.real(eig))))
    return worst


class AgentKind(ABC):
    """One kind of agent: its MJCF, its coordinates and actuators, and its Pinocchio model (module docstring)."""

    name: ClassVar[str] = ""  # the kind a scenario names
    mjcf: Path  # the MJCF file of one agent
    root: str  # the body of that file the physics replicates, with everything below it
    P: int  # width of x
    coordinate_names: tuple[str, ...]  # how messages name x's coordinates, e.g. "axis x", "joint elbow"
    theta_names: tuple[str, ...]  # the parameters of the model, in the regressor's column order
    command: ClassVar[str] = "tau"  # the field of ``controllers.base.Command`` its controllers fill: u_B or tau

    def describe(self) -> str:
        """What the agents are, for messages: "arm2.xml with 2 joints (shoulder, elbow)"."""
        return f"agents of {self.P} coordinates"

    def _identity(self) -> tuple:
        """What makes two kinds the same: their class and public attributes (not a built model they hold)."""
        return type(self), tuple(sorted((k, v) for k, v in vars(self).items() if not k.startswith("_")))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, AgentKind) and self._identity() == other._identity()

    def __hash__(self) -> int:
        return hash(self._identity())

    @abstractmethod
    def model(self, theta: ArrayLike | None = None) -> LagrangianModel:
        """The Pinocchio model with parameters ``theta`` (the kind's true ones, where it has them, by default)."""

    @abstractmethod
    def structure(self) -> LagrangianModel:
        """A controller's model: the kind's structure with nominal parameters, holding none of the true ones."""

    @abstractmethod
    def state(self, qpos: ArrayLike, qvel: ArrayLike, reference: ArrayLike | None = None) -> tuple[Array, Array]:
        """(x, x_dot), each (N, P), from each agent's rows of qpos (N, nq) and qvel (N, nv); ``reference`` (N, P)
        is the previous x, for coordinates with more than one branch."""

    @staticmethod
    @abstractmethod
    def actuator_commands(x: ArrayLike, tau: ArrayLike) -> Array:
        """Each agent's actuator controls (N, nu) that apply the generalised torque tau (N, P) at x (N, P): what
        a controller returns as its Command (its ``command`` field)."""


AGENT_KINDS: Registry[type[AgentKind]] = Registry("agent kind")

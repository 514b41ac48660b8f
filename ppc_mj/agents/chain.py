"""The chain kind of agent: a fixed-base kinematic chain of hinge and slide joints from an MJCF file.

x is the chain's joint positions (qpos, P = its number of joints), x_dot its joint velocities (qvel), and tau
its joint torques, which the MJCF's motors apply one per joint in joint order with gear 1 (ctrl = tau). The
physics replicates the file's ``root`` body N times (``ppc_mj.physics.chains``); Pinocchio builds the
controller's model from the same file (``pin.buildModelFromMJCF``, which reads the inertial elements, the
joints' ``damping`` and ``armature`` and the gravity of ``<option>``).

The model of eq. (1): M(x) from ``crba`` (the links and the armature), G(x) from
``computeGeneralizedGravity``, the viscous friction D(x_dot) = diag(damping) x_dot of the joints, and the
Christoffel-symbol C(x, x_dot). That C is the one whose regressor follows from Pinocchio's joint-torque
regressor: it is symmetric in its two velocity arguments, C(a, b) c = C(a, c) b, so C(a, b) c is the
polarisation (h(b + c) - h(b - c)) / 4 of the Coriolis term h(v) = C(a, v) v that
``computeJointTorqueRegressor`` gives, linear in theta as eq. (2) needs, and M_dot - 2C is skew (Property 2).
For a chain of one-degree-of-freedom joints Pinocchio's ``computeCoriolisMatrix`` returns this same matrix
(the tests measure it), but as a matrix for the parameters the model holds, not in regressor form, and the
estimator (7d) needs Y^T s, hence C(a, b) c column by column in theta. The spacecraft's Christoffel form
(``agents.spacecraft``, ``coriolis="christoffel"``) is built the same way.

The regressor of eq. (2), Y(a, b, c, d) theta = M(a) d + C(a, b) c + D(b) + G(a), from three Pinocchio calls
R(q, v, acc) theta = M_links acc + h(v) + G per agent:
Y = (R(a, b + c, 2d) - R(a, b - c, -2d)) / 4 + R(a, 0, 0), then diag(d) for the armature and diag(b) for the
damping. Every quantity is evaluated for many agents per Pinocchio call, on one model of that many copies of the
chain, each on the world as the single chain is: the copies share no joint, so M, G and R are block-diagonal in
them, and each agent's block is the single chain's to the bit (``ChainModel._replica``).

Parameters theta (``theta_names``): for every moving body Pinocchio's ten, [m, m c_x, m c_y, m c_z, I_xx,
I_xy, I_yy, I_xz, I_yz, I_zz] (c the centre of mass and I the rotational inertia about the origin of the body's
joint frame, both in that frame), then each joint's armature, then each joint's damping: Q = 10 bodies + 2 P.
Only some combinations of them act on the joints (the base parameters); ``identifiability`` counts
them from the regressor's rank over random arguments.

The truth and what a controller knows. The MJCF's inertial elements, dampings and armatures are the chain's
parameters as built (``ChainKind.theta_true``); a scenario may change any of them by name
(``ChainKind.parameters``, e.g. a heavier forearm ``fore.m``), and the physics simulates that truth
(``physics.chains`` writes it into the model it replicates). A controller's model (``ChainKind.structure``)
has the chain's structure (its joints, their axes and placements, gravity) and the nominal parameters
``nominal_theta`` (each body a unit mass at its joint with a unit inertia, no armature, no damping): it
holds no true parameter, and its regressor, which does not depend on them, is the one of eq. (2).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import scipy.linalg
from numpy.typing import ArrayLike

from ..errors import ModelError
from ..maths.attitude import Array
from ..registry import did_you_mean
from .base import AGENT_KINDS, MODELS_DIR, AgentKind, LagrangianModel

BODY_PARAMETERS = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")  # Pinocchio's order
UNIT_BODY = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 1.0)  # unit mass at the joint, unit inertia about it
DEFAULT_ROOT = "arm"
DEFAULT_SPACING = 1.5  # [m] between neighbouring chains' bases
MIN_MASS = 1e-9  # [kg] of a body (MuJoCo refuses lighter ones)
MIN_MOMENT = 1e-12  # [kg m^2] smallest principal moment of a body's inertia about its centre of mass
# Entries of one call's dense joint-torque regressor over k copies, (k P) x (k 10 bodies), of which only the k
# diagonal blocks are not zero: Pinocchio fills and returns all of them, so one model of every agent costs N^2;
# chunks of this size cost least per agent (benchmarks/bench_chain.py prints the sweep).
REPLICA_ENTRIES = 12_000


def _batch(*arrays: ArrayLike) -> list[Array]:
    return [np.atleast_2d(np.asarray(a, dtype=float)) for a in arrays]


class ChainModel(LagrangianModel):
    """M, C, G, D and the regressor of eqs. (1)-(2) for one fixed-base chain, from Pinocchio on its MJCF, batched
    over agents (module docstring). ``pin_model`` is one chain; the batches are evaluated on a Pinocchio model of
    ``copies`` chains side by side (``_replica``), one call per quantity for up to ``copies`` agents, each agent's
    block taken from the block-diagonal result."""

    def __init__(self, path: str | Path, theta: ArrayLike | None = None) -> None:
        self.path = Path(path)
        try:
            self.pin_model = pin.buildModelFromMJCF(str(self.path))
        except Exception as exc:  # Pinocchio's parser raises bare RuntimeErrors/ValueErrors
            raise ModelError(f"{self.path}: Pinocchio cannot build a model from it ({exc})") from exc
        m = self.pin_model
        self.joint_names = tuple(m.names[j] for j in range(1, m.njoints))
        for j, name in enumerate(self.joint_names, start=1):
            if m.joints[j].nq != 1 or m.joints[j].nv != 1:
                raise ModelError(f"{self.path}: joint '{name}' has {m.joints[j].nv} degrees of freedom; a fixed-base "
                                 "chain has hinge and slide joints only (no free or ball joint)")
        self.P = m.nv
        self.coordinate_names = tuple(f"joint {name}" for name in self.joint_names)
        if self.P == 0:
            raise ModelError(f"{self.path}: the model has no joint; a chain needs at least one hinge or slide joint")
        self.body_names = tuple(self._body_name(j) for j in range(1, m.njoints))
        self.theta_names = (tuple(f"{b}.{p}" for b in self.body_names for p in BODY_PARAMETERS)
                            + tuple(f"{j}.armature" for j in self.joint_names)
                            + tuple(f"{j}.damping" for j in self.joint_names))
        self._links = 10 * len(self.body_names)  # the regressor's columns from Pinocchio
        self.pin_data = m.createData()
        self.copies = max(1, math.isqrt(REPLICA_ENTRIES // (self.P * self._links)))
        self._replicas: dict[int, tuple[pin.Model, pin.Data]] = {}  # copies -> their model and its data
        self.theta_true = self._parameters()
        self.set_parameters(self.theta_true if theta is None else theta)

    def _body_name(self, joint: int) -> str:
        """The body a joint moves (the first body frame on it), for the parameters' names."""
        for frame in self.pin_model.frames:
            if frame.type == pin.FrameType.BODY and frame.parentJoint == joint:
                return frame.name
        return self.pin_model.names[joint]

    def _parameters(self) -> Array:
        """theta of the Pinocchio model as it stands (theta_names order)."""
        m = self.pin_model
        links = [m.inertias[j].toDynamicParameters() for j in range(1, m.njoints)]
        return np.concatenate([*links, m.armature, m.damping])

    def set_parameters(self, theta: ArrayLike) -> None:
        """Evaluate M, C, G and D with the parameters theta (theta_names order); the regressor does not depend
        on them."""
        theta = np.asarray(theta, dtype=float)
        if theta.shape != (self.Q,) or not np.all(np.isfinite(theta)):
            raise ModelError(f"{self.path}: expected {self.Q} finite parameters {self.theta_names[:3]}..., got "
                             f"shape {theta.shape}")
        m = self.pin_model
        for k in range(len(self.body_names)):
            m.inertias[k + 1] = pin.Inertia.FromDynamicParameters(theta[10 * k:10 * k + 10])
        m.armature = theta[self._links:self._links + self.P].copy()
        m.damping = theta[self._links + self.P:].copy()
        self.theta = theta.copy()
        for k, (replica, _) in self._replicas.items():
            self._copy_parameters(replica, k)

    def _copy_parameters(self, replica: pin.Model, k: int) -> None:
        """The single chain's inertias and armatures into each of the k copies of ``replica``."""
        m, bodies = self.pin_model, len(self.body_names)
        for i in range(k):
            for j in range(1, m.njoints):
                replica.inertias[bodies * i + j] = m.inertias[j]
        replica.armature = np.tile(m.armature, k)

    def _replica(self, k: int) -> tuple[pin.Model, pin.Data]:
        """A Pinocchio model of k copies of the chain, each on the world at the single chain's placement (so each
        copy's arithmetic is the single chain's), with the parameters the model holds, and its data. Copy i's
        joints are i P .. i P + P - 1 and its bodies' parameters the regressor's columns 10 i bodies onward."""
        if k not in self._replicas:
            m, bodies = self.pin_model, len(self.body_names)
            replica = pin.Model()
            replica.name, replica.gravity = f"{m.name} x{k}", m.gravity
            for i in range(k):
                for j in range(1, m.njoints):
                    parent = m.parents[j] + bodies * i if m.parents[j] else 0
                    replica.addJoint(parent, m.joints[j], m.jointPlacements[j], f"{m.names[j]}.{i}")
            self._copy_parameters(replica, k)
            self._replicas[k] = replica, replica.createData()
        return self._replicas[k]

    def _each_agent(self, f: Callable[..., Array], *args: Array) -> Array:
        """f(model, data, *args) of Pinocchio on the agents' rows of ``args`` (each (N, P)), ``copies`` agents per
        call, and each agent's block of its block-diagonal result: (N, P) of a vector, (N, P, width) of a matrix
        (P rows and width columns per copy)."""
        n, p = len(args[0]), self.P
        flat = [np.ascontiguousarray(a).reshape(-1) for a in args]  # agent i's rows are P i .. P i + P - 1
        out: Array | None = None
        for start in range(0, n, self.copies):  # a chunk of agents per call, not one
            k = min(self.copies, n - start)
            model, data = self._replica(k)
            r = f(model, data, *(a[p * start:p * (start + k)] for a in flat))
            # copy i's block of a matrix: its rows P i.., its columns width i.. (the diagonal of (k, P, k, width))
            block = r.reshape(k, p) if r.ndim == 1 else r.reshape(k, p, k, -1).diagonal(0, 0, 2).transpose(2, 0, 1)
            if out is None:
                out = np.empty((n, *block.shape[1:]))
            out[start:start + k] = block
        return out

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "_replicas"}  # rebuilt when first used

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._replicas = {}

    # --- eq. (1) ----------------------------------------------------------------------------------------
    def mass_matrix(self, x: ArrayLike) -> Array:
        """M(x) (N, P, P): the links' inertia and the armature, by the composite-rigid-body algorithm."""
        (x,) = _batch(x)
        M = self._each_agent(pin.crba, x)
        return np.triu(M) + np.swapaxes(np.triu(M, 1), -1, -2)  # crba's contract is the upper triangle

    def coriolis_matrix(self, x: ArrayLike, x_dot: ArrayLike) -> Array:
        """The Christoffel-symbol C(x, x_dot) (N, P, P): column k is the regressor's C(x, x_dot) e_k."""
        x, x_dot = _batch(x, x_dot)
        zero = np.zeros_like(x)
        cols = [self._links_regressor(x, x_dot, np.broadcast_to(e, x.shape), zero) @ self.theta[:self._links]
                for e in np.eye(self.P)]
        return np.stack(cols, axis=-1)

    def gravity(self, x: ArrayLike) -> Array:
        """G(x) (N, P): the joint torques that gravity (the MJCF's option) exerts on the links."""
        (x,) = _batch(x)
        return self._each_agent(pin.computeGeneralizedGravity, x)

    def friction(self, x_dot: ArrayLike) -> Array:
        """D(x_dot) = diag(damping) x_dot (N, P): the joints' viscous friction."""
        (x_dot,) = _batch(x_dot)
        return x_dot * self.pin_model.damping

    # --- eq. (2) ----------------------------------------------------------------------------------------
    def _links_regressor(self, a: Array, b: Array, c: Array, d: Array) -> Array:
        """The links' columns of M(a) d + C(a, b) c (N, P, 10 bodies) by polarisation of Pinocchio's
        joint-torque regressor (its gravity cancels between the two halves)."""
        reg = pin.computeJointTorqueRegressor
        return 0.25 * (self._each_agent(reg, a, b + c, 2.0 * d) - self._each_agent(reg, a, b - c, -2.0 * d))

    def regressor(self, a: ArrayLike, b: ArrayLike, c: ArrayLike, d: ArrayLike) -> Array:
        """Eq. (2): Y(a, b, c, d) (N, P, Q) with Y theta = M(a) d + C(a, b) c + D(b) + G(a)."""
        a, b, c, d = _batch(a, b, c, d)
        n, p, links = len(a), self.P, self._links
        zero = np.zeros_like(a)
        Y = np.zeros((n, p, self.Q))
        Y[:, :, :links] = self._links_regressor(a, b, c, d)
        Y[:, :, :links] += self._each_agent(pin.computeJointTorqueRegressor, a, zero, zero)  # G(a)
        joints = np.arange(p)
        Y[:, joints, links + joints] = d  # the armature's M d
        Y[:, joints, links + p + joints] = b  # D(b)
        return Y

    # --- the parameters ---------------------------------------------------------------------------------
    def perturbed(self, spread: float, rng: np.random.Generator) -> Array:
        """A physically consistent estimate of the parameters the model holds (a truth model's: the true ones):
        each body's mass, centre-of-mass coordinates and inertia about its centre of mass, and each joint's
        armature and damping, scaled by independent factors 1 + u with u uniform in (-spread, spread),
        spread < 1 (the inertia by one factor, so that it stays a rigid body's)."""
        if not 0.0 <= spread < 1.0:
            raise ModelError(f"spread: must lie in [0, 1), got {spread}")

        def factor(*shape: int) -> Array:
            return 1.0 + rng.uniform(-spread, spread, size=shape)

        out = []
        for _, mass, com, inertia in self.bodies():
            scaled = pin.Inertia(mass * float(factor()), com * factor(3), inertia * float(factor()))
            out.append(scaled.toDynamicParameters())
        tail = self.theta[self._links:]
        return np.concatenate([*out, tail * factor(len(tail))])

    def bodies(self, theta: ArrayLike | None = None) -> list[tuple[str, float, Array, Array]]:
        """Each moving body's (name, mass, centre of mass (3,), inertia about the centre of mass (3, 3)), in its
        joint's frame, from the parameters ``theta`` (default: the model's)."""
        theta = self.theta if theta is None else np.asarray(theta, dtype=float)
        out = []
        for k, name in enumerate(self.body_names):
            body = pin.Inertia.FromDynamicParameters(theta[10 * k:10 * k + 10])
            out.append((name, float(body.mass), np.array(body.lever), np.array(body.inertia)))
        return out

    def check_parameters(self, theta: ArrayLike, where: str = "parameters") -> Array:
        """``theta`` if every body is a rigid body (mass > 0; inertia about its centre of mass positive definite,
        its principal moments obeying the triangle inequality) and no armature or damping is negative, else a
        ModelError naming the body or joint under ``where`` and what to change."""
        theta = np.asarray(theta, dtype=float)
        if theta.shape != (self.Q,) or not np.all(np.isfinite(theta)):
            raise ModelError(f"{where}: expected {self.Q} finite parameters, got shape {theta.shape}")
        for name, mass, _, inertia in self.bodies(theta):
            if not mass > MIN_MASS:
                raise ModelError(f"{where}.{name}.m: {mass:g} kg; a body's mass must exceed {MIN_MASS:g} kg")
            eig = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
            if eig[0] <= MIN_MOMENT or eig[0] + eig[1] < eig[2] * (1.0 - 1e-12):
                raise ModelError(f"{where}.{name}: the inertia about the centre of mass (from {name}.m, "
                                 f"{name}.mc* and {name}.I*) has principal moments {np.round(eig, 9).tolist()}, "
                                 "which no rigid body has (they must be positive and obey I1 + I2 >= I3); change "
                                 "the inertia with the mass and centre of mass")
        for k, joint in enumerate(self.joint_names):
            for j, what in ((k, "armature"), (self.P + k, "damping")):
                if theta[self._links + j] < 0.0:
                    raise ModelError(f"{where}.{joint}.{what}: {theta[self._links + j]:g} is negative; a joint's "
                                     f"{what} is >= 0")
        return theta

    def identifiability(self, rng: np.random.Generator, samples: int = 64, tol: float = 1e-9) -> Identifiability:
        """How many parameters the regressor can tell apart: its rank over ``samples`` random arguments (joint
        positions uniform in (-pi, pi), the three vectors standard normal), with a maximal set of independent
        columns by pivoted QR and the columns that never act."""
        P = self.P
        a = rng.uniform(-np.pi, np.pi, size=(samples, P))
        b, c, d = rng.normal(size=(3, samples, P))
        W = self.regressor(a, b, c, d).reshape(samples * P, self.Q)
        scale = np.linalg.norm(W, axis=0)
        unused = scale <= tol * scale.max()
        Wn = W[:, ~unused] / scale[~unused]
        sv = np.linalg.svd(Wn, compute_uv=False)
        rank = int(np.sum(sv > tol * sv[0]))
        _, _, pivots = scipy.linalg.qr(Wn, mode="economic", pivoting=True)
        used = np.flatnonzero(~unused)
        names = self.theta_names
        return Identifiability(rank, tuple(names[k] for k in sorted(used[pivots[:rank]])),
                               tuple(names[k] for k in np.flatnonzero(unused)), sv)


def find_model(model: str | Path, search: tuple[Path, ...] = ()) -> Path:
    """The MJCF file ``model`` names: as given (absolute, or from the working directory), else under each of
    ``search``, else under the shipped ``models/`` folder (or its parent, for a path that starts with models/); a
    ModelError naming agents.model when it is in none of them."""
    path = Path(model).expanduser()
    tried = [path] if path.is_absolute() else [path, *(Path(base) / path for base in search),
                                                  MODELS_DIR / path, MODELS_DIR.parent / path]
    found = next((p for p in tried if p.is_file()), None)
    if found is None:
        shipped = ", ".join(sorted(p.name for p in MODELS_DIR.glob("arm*.xml")))
        raise ModelError(f"agents.model: {model} does not exist (looked in {', '.join(str(p.parent) for p in tried)}); "
                         f"give the path of an MJCF file, or one of the shipped arms: {shipped}")
    return found.resolve()


def portable_model(model: Path, folder: Path) -> str:
    """``agents.model`` for a scenario file written in ``folder`` that finds the MJCF file ``model`` (resolved): its
    name under the shipped models/ folder for a shipped arm, else its path relative to ``folder``, so that the file
    works in another checkout (its resolved path would tie it to this one)."""
    folder = folder.resolve()
    shipped = [str(model.relative_to(MODELS_DIR.parent))] if model.is_relative_to(MODELS_DIR) else []
    for candidate in (*shipped, os.path.relpath(model, folder)):
        if find_model(candidate, (folder,)) == model:
            return candidate
    return str(model)


@dataclass(frozen=True)
class Identifiability:
    """The regressor's rank over random arguments (``ChainModel.identifiability``): ``rank`` base parameters;
    ``independent`` names a set of columns that spans the others (the base parameters are these plus linear
    combinations of the rest folded in); ``unused`` the parameters that never act on the joints;
    ``singular_values`` of the column-normalised regressor."""

    rank: int
    independent: tuple[str, ...]
    unused: tuple[str, ...]
    singular_values: Array


@AGENT_KINDS.register("chain")
class ChainKind(AgentKind):
    """A fixed-base kinematic chain from an MJCF file (module docstring): x = qpos, x_dot = qvel, ctrl = tau."""

    name = "chain"

    def __init__(self, model: str | Path = MODELS_DIR / "arm2.xml", root: str = DEFAULT_ROOT,
                 search: tuple[Path, ...] = (), spacing: float = DEFAULT_SPACING) -> None:
        """``model``: an MJCF path, found as given, else under each folder of ``search`` (e.g. the scenario's), else
        under the shipped ``models/`` (and beside it, for a path that starts with models/); ``spacing`` [m] between
        neighbouring copies' bases in the physics."""
        path = find_model(model, search)
        self.mjcf, self.root, self.spacing = path, root, float(spacing)
        self._true = ChainModel(self.mjcf)
        self.P, self.theta_names = self._true.P, self._true.theta_names
        self.joint_names = self._true.joint_names
        self.coordinate_names = tuple(f"joint {name}" for name in self.joint_names)

    def describe(self) -> str:
        """What the agents are, for messages: "arm2.xml with 2 joints (shoulder, elbow)"."""
        return f"{self.mjcf.name} with {self.P} joint{'s' * (self.P != 1)} ({', '.join(self.joint_names)})"

    @property
    def mass(self) -> float:
        """[kg] of one chain's moving bodies, as the MJCF gives them."""
        return float(sum(body[1] for body in self._true.bodies()))

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "_true"}  # Pinocchio's model is rebuilt

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._true = ChainModel(self.mjcf)

    @property
    def theta_true(self) -> Array:
        """The MJCF's parameters (theta_names order): the truth the physics simulates."""
        return self._true.theta_true.copy()

    def model(self, theta: ArrayLike | None = None) -> ChainModel:
        """The chain's Pinocchio model with parameters ``theta`` (the MJCF's by default)."""
        return ChainModel(self.mjcf, theta)

    def nominal_theta(self) -> Array:
        """The nominal parameters of a controller's model: each body a unit mass at its joint's origin with a
        unit inertia about it, no armature, no damping (the structure's, none of the truth's)."""
        return np.concatenate([np.tile(UNIT_BODY, len(self._true.body_names)), np.zeros(2 * self.P)])

    def structure(self) -> ChainModel:
        """A controller's model: the chain's structure with ``nominal_theta`` and no true parameter kept."""
        model = ChainModel(self.mjcf, self.nominal_theta())
        model.theta_true = None
        return model

    def parameters(self, overrides: Mapping[str, float], where: str = "agents.parameters") -> Array:
        """The true parameters: the MJCF's with ``overrides`` {name: value} (``theta_names``) in their place,
        checked to be a rigid chain's (``ChainModel.check_parameters``); a ModelError names the key."""
        theta = self.theta_true
        index = {name: k for k, name in enumerate(self.theta_names)}
        for name, value in overrides.items():
            if name not in index:
                bodies = ", ".join(self._true.body_names)
                hint = did_you_mean(name, list(index))
                raise ModelError(f"{where}.{name}: not a parameter of {self.mjcf.name}{hint} "
                                 f"(its parameters are <body>.{{{','.join(BODY_PARAMETERS)}}} for the bodies {bodies} "
                                 "and <joint>.armature, <joint>.damping for the joints "
                                 f"{', '.join(self.joint_names)})")
            theta[index[name]] = value
        return self._true.check_parameters(theta, where)

    def state(self, qpos: ArrayLike, qvel: ArrayLike, reference: ArrayLike | None = None) -> tuple[Array, Array]:
        """x = qpos, x_dot = qvel (each agent's rows are its joints in order); one branch, no reference needed."""
        qpos, qvel = _batch(qpos, qvel)
        return qpos.copy(), qvel.copy()

    @staticmethod
    def actuator_commands(x: ArrayLike, tau: ArrayLike) -> Array:
        """ctrl = tau: one motor per joint in joint order, gear 1 (the physics checks the MJCF)."""
        return _batch(tau)[0].copy()


__all__ = ["BODY_PARAMETERS", "ChainKind", "ChainModel", "Identifiability", "find_model", "portable_model"]

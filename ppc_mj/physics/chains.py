"""The physics plant of chain agents: N copies of one fixed-base kinematic chain (``ppc_mj.agents.chain``) in one
MuJoCo model, side by side along the world's y axis.

The chain's MJCF is the template: its options (gravity, integrator, timestep), defaults and compiler settings
carry over, its ``root`` body is attached N times under frames ``arm1/``, ``arm2/``... (``MjSpec.attach``, as
``plant.build_spec`` does for spacecraft), and each copy brings its motors. The true parameters, where a
scenario changes them (``agents.parameters``), are written into the template: each body's mass, centre of mass
and inertia about it, each joint's damping and armature. A torque limit is the motors' control range (MuJoCo
clamps the command, as it does a spacecraft's). The plant knows nothing of controllers: it sets states, holds
joint torques on the motors and steps MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from ..agents.chain import DEFAULT_SPACING, ChainKind
from ..errors import ModelError
from ..maths.attitude import Array
from .plant import DEFAULT_INTEGRATOR, DEFAULT_TIMESTEP, INTEGRATORS


def build_chain_spec(kind: ChainKind, n: int, timestep: float = DEFAULT_TIMESTEP,
                     integrator: str = DEFAULT_INTEGRATOR, spacing: float = DEFAULT_SPACING,
                     theta: ArrayLike | None = None, torque_limit: float | None = None) -> mujoco.MjSpec:
    """MjSpec of n copies ``arm1..armN`` of the chain's root body (joints ``armK/<joint>``, motors
    ``armK/<motor>``), ``spacing`` apart along y and centred on the origin; with the parameters ``theta``
    (``kind.theta_names`` order; default: the MJCF's) and the motors' range ``torque_limit`` [N m] (None: none)."""
    if n < 1:
        raise ModelError(f"agents.count: need at least one agent, got {n}")
    if integrator not in INTEGRATORS:
        raise ModelError(f"integrator: '{integrator}' is not one of {sorted(INTEGRATORS)}")
    spec = mujoco.MjSpec.from_file(str(kind.mjcf))
    try:
        spec.delete(spec.body(kind.root))
    except Exception as exc:  # MjSpec.body returns None for an unknown name
        raise ModelError(f"{kind.mjcf}: has no body '{kind.root}' to replicate (agents.root)") from exc
    for actuator in list(spec.actuators):
        spec.delete(actuator)
    spec.option.timestep = timestep
    spec.option.integrator = INTEGRATORS[integrator]
    for k in range(1, n + 1):
        template = mujoco.MjSpec.from_file(str(kind.mjcf))
        # Match the parent's options, or attach warns of a conflict for any non-default value.
        template.option.timestep = spec.option.timestep
        template.option.integrator = spec.option.integrator
        if theta is not None:
            write_parameters(template, kind, theta)
        if torque_limit is not None:
            for motor in template.actuators:
                motor.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
                motor.ctrlrange = [-torque_limit, torque_limit]
        frame = spec.worldbody.add_frame(pos=[0.0, (k - 1 - 0.5 * (n - 1)) * spacing, 0.0])
        attached = frame.attach_body(template.body(kind.root), f"arm{k}/", "")
        attached.name = f"arm{k}"
    return spec


def write_parameters(spec: mujoco.MjSpec, kind: ChainKind, theta: ArrayLike) -> None:
    """Write the parameters ``theta`` into one chain's MjSpec: each body's mass, centre of mass and inertia about it
    (the body frame is its joint's, which ``ChainPlant.build`` checks), each joint's damping and armature."""
    model = kind.model(theta)
    for name, mass, com, inertia in model.bodies():
        body = spec.body(name)
        body.mass, body.ipos, body.iquat = mass, com, [1.0, 0.0, 0.0, 0.0]
        body.fullinertia = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
        body.explicitinertial = True
    for k, name in enumerate(kind.joint_names):
        joint = spec.joint(name)
        joint.armature = float(model.theta[-2 * kind.P + k])
        joint.damping[0] = float(model.theta[-kind.P + k])


@dataclass
class ChainPlant:
    """A compiled N-chain model with its data and (N, P) views of the joints' state and torques."""

    model: mujoco.MjModel
    data: mujoco.MjData
    n: int
    kind: ChainKind

    @classmethod
    def build(cls, kind: ChainKind, n: int, *, timestep: float = DEFAULT_TIMESTEP,
              integrator: str = DEFAULT_INTEGRATOR, spacing: float = DEFAULT_SPACING, theta: ArrayLike | None = None,
              torque_limit: float | None = None) -> ChainPlant:
        """Build and compile the plant (``build_chain_spec``), checking that its joints and motors are laid out
        as the kind declares: P one-degree-of-freedom joints per agent, one motor per joint in joint order with
        gear 1, so that agent k's rows of qpos, qvel and ctrl are its x, x_dot and tau; with ``theta``, that
        MuJoCo's mass matrix and bias forces are Pinocchio's with those parameters."""
        spec = build_chain_spec(kind, n, timestep, integrator, spacing, theta, torque_limit)
        try:
            model = spec.compile()
        except ValueError as exc:  # MuJoCo's compiler names what it refuses
            raise ModelError(f"{kind.mjcf}: MuJoCo cannot compile {n} copies of it ({exc})") from None
        plant = cls(model, mujoco.MjData(model), n, kind)
        plant._check_layout()
        if theta is not None:
            plant._check_parameters(np.asarray(theta, dtype=float))
        return plant

    def _check_parameters(self, theta: Array, tol: float = 1e-9) -> None:
        """MuJoCo's M and bias forces of agent 1 at a fixed configuration and velocity against Pinocchio's with
        ``theta``: they differ where a body's frame is not its joint's (the parameters are written in the body
        frame)."""
        P, d = self.kind.P, mujoco.MjData(self.model)
        q = np.linspace(-0.7, 0.9, P)
        v = np.linspace(0.5, -0.4, P)
        d.qpos[:P], d.qvel[:P] = q, v
        mujoco.mj_forward(self.model, d)
        full = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, d, full)
        truth = self.kind.model(theta)
        M = truth.mass_matrix(q)[0]
        bias = (truth.regressor(q, v, v, np.zeros(P)) @ theta)[0] - truth.friction(v)[0]
        scale = max(float(np.abs(M).max()), 1e-12)
        if (np.abs(full[:P, :P] - M).max() > tol * scale
                or np.abs(d.qfrc_bias[:P] - bias).max() > tol * max(scale, float(np.abs(bias).max()))):
            raise ModelError(f"{self.kind.mjcf}: agents.parameters change the inertial elements of a body whose frame "
                             "is not its joint's (a joint with pos or a rotated body frame); give that body its "
                             "inertial values in the MJCF file instead")

    def _check_layout(self) -> None:
        m, P, where = self.model, self.kind.P, self.kind.mjcf
        if m.nq != self.n * P or m.nv != self.n * P or m.njnt != self.n * P:
            raise ModelError(f"{where}: each copy has {m.nq // self.n} positions and {m.nv // self.n} velocities; a "
                             f"chain of {P} hinge or slide joints has {P} of each")
        if m.nu != self.n * P:
            raise ModelError(f"{where}: {m.nu // self.n} motors for {P} joints; give each joint one motor")
        for u in range(m.nu):
            name = m.actuator(u).name
            if (m.actuator_trntype[u] != mujoco.mjtTrn.mjTRN_JOINT or m.actuator_trnid[u, 0] != u
                    or m.actuator_dyntype[u] != mujoco.mjtDyn.mjDYN_NONE or m.actuator_gainprm[u, 0] != 1.0
                    or np.any(m.actuator_biasprm[u] != 0.0)):
                raise ModelError(f"{where}: actuator '{name}' is not a motor of joint {u % P + 1} in joint order; "
                                 "list one <motor joint=...> per joint, in the joints' order")
            if not np.array_equal(m.actuator_gear[u], [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]):
                raise ModelError(f"{where}: motor '{name}' has gear {m.actuator_gear[u, 0]:g}; the chain's torque "
                                 "is its ctrl, so give every motor gear=\"1\"")

    wheels = None  # a chain has no reaction wheels, no panels and no momentum sensors (the loop asks, as of any plant)
    n_wheels = 0
    n_panels = 0

    @property
    def angular_momentum(self) -> Array:
        """(N, 0): a chain's plant carries no momentum sensors."""
        return np.zeros((self.n, 0))

    @property
    def x(self) -> Array:
        """Joint positions (N, P), a view into mjData.qpos."""
        return self.data.qpos.reshape(self.n, self.kind.P)

    @property
    def x_dot(self) -> Array:
        """Joint velocities (N, P), a view into mjData.qvel."""
        return self.data.qvel.reshape(self.n, self.kind.P)

    @property
    def torque(self) -> Array:
        """Joint torques (N, P) held on the motors, a view into mjData.ctrl."""
        return self.data.ctrl.reshape(self.n, self.kind.P)

    def set_state(self, x: ArrayLike, x_dot: ArrayLike) -> None:
        """Set joint positions and velocities (N, P) each, then recompute derived quantities."""
        self.x[:] = x
        self.x_dot[:] = x_dot
        mujoco.mj_forward(self.model, self.data)

    def step(self, nstep: int = 1) -> None:
        """Advance the physics by ``nstep`` steps in one call."""
        mujoco.mj_step(self.model, self.data, nstep=nstep)


__all__ = ["ChainPlant", "build_chain_spec"]

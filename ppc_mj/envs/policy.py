"""A policy as a controller: any callable from observation rows to body torques (a chain's joint torques),
behind the ``Controller`` interface, so ``ppc-mj run``, ``compare``, ``sweep`` and ``check-controller`` treat a
learned policy like any other law.

    class MyPolicy(PolicyController):
        def __init__(self, setup):
            w = np.load(Path(__file__).with_name("policy.npz"))["W"]
            super().__init__(setup, policy=lambda obs: obs @ w.T)

and a scenario names it ``controller.type: path/to/my_policy.py:MyPolicy``. The policy receives every
agent's observation at once, one row per agent (``envs.observation``, the rows the environment gives), and
returns one row of torque per agent; applied row by row, it keeps each agent's command local. Its torques
are clipped to ``torque_bound`` as the environment clips its actions, and held for its decision period
(the environment's step it was trained at): ``decision_periods`` control periods if given, else the
scenario's ``controller.decision_period``, else one control period. A run records it (``decision_period``
in metrics.json, and in the scenario a run folder keeps).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np

from ..controllers.base import Command, Controller, ControllerSetup, Inbox, LeaderView, Measurement
from ..errors import ControllerError
from ..maths.attitude import Array
from ..scenario.build import decision_periods as decision_periods_of
from .observation import Layout

Policy = Callable[[Array], Any]
DEFAULT_TORQUE_BOUND = 1.0  # [N m] per body axis, where the scenario sets no actuator limit
DEFAULT_JOINT_TORQUE_BOUND = 20.0  # [N m] per joint of a chain, where the scenario sets no faults.torque_limit


class PolicyController(Controller):
    """Body torques u_B = clip(policy(obs), -torque_bound, torque_bound), obs the agents' rows (a chain's joint
    torques tau, clipped to joint_torque_bound); subclass it (passing ``policy`` to ``__init__``) to load a saved
    policy from a scenario's controller.type."""

    torque_bound: ClassVar[float] = DEFAULT_TORQUE_BOUND
    joint_torque_bound: ClassVar[float] = DEFAULT_JOINT_TORQUE_BOUND  # [N m] per joint, on chains
    decision_periods: ClassVar[int | None] = None  # control periods a torque is held (None: the scenario's)

    def __init__(self, setup: ControllerSetup, policy: Policy | None = None, torque_bound: float | None = None,
                 decision_periods: int | None = None) -> None:
        super().__init__(setup)
        if policy is None:
            raise ControllerError(f"{type(self).__name__}: no policy; pass policy=callable(obs rows) -> torques to "
                                  "PolicyController.__init__ (a subclass loads its saved policy there)")
        self.policy = policy
        self.chain = setup.kind == "chain"
        default = self.joint_torque_bound if self.chain else self.torque_bound
        self.bound = float(default if torque_bound is None else torque_bound)
        hold = self.decision_periods if decision_periods is None else decision_periods
        self.hold = int(decision_periods_of(setup.decision_period, setup.control_period) if hold is None else hold)
        if not self.bound > 0 or self.hold < 1:
            raise ControllerError(f"{type(self).__name__}: torque_bound must be positive and decision_periods at "
                                  f"least 1, got {self.bound} and {self.hold}")
        self.p = setup.model.P  # a spacecraft's 3 body axes, a chain's joints
        self.layout = Layout.of(setup.graph, gyro=0 if self.chain else 3)
        self.calls, self.u_B = 0, np.zeros((setup.n, self.p))

    @property
    def decision_period(self) -> float:
        """How long each torque is held [s] (the run records it)."""
        return self.hold * self.setup.control_period

    def reset(self) -> None:
        """Start again: the held torque and the period count go, the policy stays."""
        self.calls, self.u_B = 0, np.zeros((self.setup.n, self.p))

    def not_reproducible(self) -> str | None:
        """A policy handed to ``__init__`` from outside is not in any file a scenario can name: only a subclass
        that loads its own policy in ``__init__`` can be rebuilt from a scenario."""
        if type(self).__init__ is PolicyController.__init__:
            what = getattr(self.policy, "__name__", type(self.policy).__name__)
            return (f"{type(self).__qualname__} was given its policy ({what}) by the code that built it, "
                    "which a scenario cannot do; subclass PolicyController and load the policy in __init__")
        return None

    def observe(self, t: float, meas: Measurement, inbox: Inbox, leader: LeaderView) -> Array:
        """The agents' observation rows (N, size) this period, as the environment gives them."""
        return self.layout.build(t, meas, inbox, leader, self.setup.envelope)

    def command(self, t: float, meas: Measurement, inbox: Inbox, leader: LeaderView) -> Command:
        """The policy's torques at decision instants, held in between."""
        if self.calls % self.hold == 0:
            u = np.asarray(self.policy(self.observe(t, meas, inbox, leader)), dtype=float)
            n, p = self.setup.n, self.p
            if u.size != p * n:
                what = "joint torques" if self.chain else "body torque"
                raise ControllerError(f"{type(self).__name__}: the policy returned shape {list(u.shape)}, expected "
                                      f"[{n}, {p}] (one {what} per observation row)")
            self.u_B = np.clip(u.reshape(n, p), -self.bound, self.bound)
        self.calls += 1
        return Command(tau=self.u_B.copy()) if self.chain else Command(self.u_B.copy())

"""The distributed prescribed-performance controller of Theorem 1 (eqs. 3, 7a-7d), reference backend: the
regressor from Pinocchio every period (the model's ``regressor``: ``AttitudeModel`` for spacecraft,
``ChainModel`` for chains), the equations from ``ppc_law``, for agents of any kind (x in R^P).

``controller.coriolis`` picks the factorisation of C in Y(x, x_dot, v_d, v_d_dot) theta = M v_d_dot + C v_d for a
spacecraft: ``paper`` (default), the corrected C of eq. (20), or ``christoffel``, the Christoffel-symbol C. Both
have the true C x_dot and a skew-symmetric M_dot - 2C, so Theorem 1 holds for either; they differ in
C(x, x_dot) v_d, hence in the closed loop. A chain's model has the Christoffel C (its regressor, with gravity and
the joints' friction: Y theta = M v_d_dot + C v_d + D(x_dot) + G(x)); its command is the joint torque tau of
(7c), where a spacecraft's is the body torque u_B = Z(x)^T tau."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..agents.spacecraft import body_torque_into, coordinate_map_into
from ..errors import EnvelopeBreach, ScenarioError
from ..maths.attitude import Array, Z
from ..maths.formation import neighbourhood_error
from ..maths.model import CORIOLIS_FORMS
from .base import (
    GAIN,
    POSITIVE_GAIN,
    Command,
    Controller,
    ControllerSetup,
    Inbox,
    LeaderView,
    Measurement,
    command_for,
    register,
)
from .ppc_law import envelope_velocity_into, torque_and_estimator_into


@dataclass(frozen=True)
class PPCGains:
    """K_p, K_v, Gamma (scalar or one per parameter) and the consensus gain gamma of (7a)-(7d)."""

    # The feasibility estimate divides by K_p, so it is positive.
    kp: float = field(default=1.0, metadata={**POSITIVE_GAIN, "doc": "K_p of v_d, eq. (7a)"})
    kv: float = field(default=4.0, metadata={**GAIN, "doc": "K_v of the torque, eq. (7c)"})
    Gamma: float | tuple[float, ...] = field(default=0.06, metadata={
        **GAIN, "doc": "Adaptation gain of eq. (7d): one number, or one per inertia parameter"})
    gamma: float = field(default=1.0, metadata={**GAIN, "doc": "Consensus gain between neighbours' estimates, "
                                                         "eq. (7d) (0: independent estimators)"})




class PPCBase(Controller):
    """What both PPC backends share: gains, the Coriolis factorisation, broadcast (x, x_dot, theta_hat)."""

    name = "ppc"
    Gains = PPCGains
    options = {"coriolis": CORIOLIS_FORMS}
    option_docs = {"coriolis": "The factorisation of C(x, x_dot) in the regressor: 'paper', the paper's loop with its "
                               "corrected eq. (20), or 'christoffel', the Christoffel-symbol C"}

    def __init__(self, setup: ControllerSetup) -> None:
        super().__init__(setup)
        self.coriolis: str = self.option("coriolis")
        if setup.kind != "spacecraft" and setup.options.get("coriolis", "christoffel") != "christoffel":
            raise ScenarioError(f"controller.coriolis: '{self.coriolis}' is a spacecraft's factorisation (eq. 20); a "
                                f"{setup.kind}'s model has the Christoffel C: remove the key")
        g = setup.gains
        self.theta_hat = np.array(setup.theta_hat0, dtype=float).reshape(setup.n, -1)
        self.Gamma = np.ascontiguousarray(np.broadcast_to(np.asarray(g.Gamma, dtype=float), (self.theta_hat.shape[1],)))

    def broadcast(self, round: int, t: float, meas: Measurement, inbox: Inbox,
                  leader: LeaderView) -> Mapping[str, Array]:
        """Own MRP, its rate and the current estimate (the consensus term of 7d needs the neighbours')."""
        return {"x": meas.x, "x_dot": meas.x_dot, "theta_hat": self.theta_hat}


@register
class PPCController(PPCBase):
    """Eqs. (3), (7a)-(7d) for all agents at once with Pinocchio's regressor; theta_hat integrated by
    explicit Euler at the control period (the estimator's own time scale, 1/(Gamma |Y|^2), is many
    periods long)."""

    backend = "reference"

    def __init__(self, setup: ControllerSetup) -> None:
        super().__init__(setup)
        n, p = setup.n, setup.model.P
        self.span = setup.envelope.rho0 - setup.envelope.rho_inf
        self.rho, self.xi, self.v_d, self.v_d_dot, self.tau, self.u_B = (np.zeros((n, p)) for _ in range(6))
        # The regressor's factor Y = A^T Rb: a spacecraft's Z(x)^-1 (each period), a chain's the identity.
        self.A = np.zeros((n, p, p)) if setup.kind == "spacecraft" else np.ascontiguousarray(
            np.broadcast_to(np.eye(p), (n, p, p)))
        self.work = np.zeros(2 * p)  # the law's scratch
        self.theta_dot = np.zeros_like(self.theta_hat)

    def command(self, t: float, meas: Measurement, inbox: Inbox, leader: LeaderView) -> Command:
        """One control period: the command (a spacecraft's body torques, a chain's joint torques); advances
        theta_hat by one period. The leader's acceleration is not used by PPC."""
        s, g, graph = self.setup, self.setup.gains, self.setup.graph
        x, x_dot = meas.x, meas.x_dot
        e, e_dot = neighbourhood_error(graph, x, x_dot, inbox["x"], inbox["x_dot"], inbox.weight, leader.x0,
                                       leader.x0_dot)
        env, p = s.envelope, x.shape[1]
        worst, xi_worst, _ = envelope_velocity_into(e, e_dot, self.span, env.rho_inf, env.decay, t, g.kp, self.rho,
                                                    self.xi, self.v_d, self.v_d_dot)
        if not abs(xi_worst) < 1.0:  # NaN included
            raise EnvelopeBreach(t, worst // p, worst % p, float(xi_worst),
                                 None if s.kind == "spacecraft" else s.model.coordinate_names)
        if s.kind != "spacecraft":  # Y = Rb (A = I): the chain's regressor, gravity and friction in it
            Y = np.ascontiguousarray(s.model.regressor(x, x_dot, self.v_d, self.v_d_dot))
            torque_and_estimator_into(Y, self.A, np.ascontiguousarray(x_dot), self.v_d, self.theta_hat,
                                      np.ascontiguousarray(inbox["theta_hat"]), np.ascontiguousarray(inbox.weight),
                                      graph.ptr, g.kv, g.gamma, self.Gamma, s.control_period, self.tau,
                                      self.theta_dot, self.work)
            return command_for(s.kind, x, self.tau.copy(), self._diagnostics(e))
        # Y = Z^-T Rb: the body-frame part of Pinocchio's regressor, for the shared (7c)-(7d).
        Y = s.model.regressor(x, x_dot, self.v_d, self.v_d_dot, self.coriolis)
        Rb = np.ascontiguousarray(np.swapaxes(Z(x), -1, -2) @ Y)
        x = np.ascontiguousarray(x)
        coordinate_map_into(x, self.A)
        torque_and_estimator_into(Rb, self.A, np.ascontiguousarray(x_dot), self.v_d, self.theta_hat,
                                  np.ascontiguousarray(inbox["theta_hat"]), np.ascontiguousarray(inbox.weight),
                                  graph.ptr, g.kv, g.gamma, self.Gamma, s.control_period, self.tau, self.theta_dot,
                                  self.work)
        body_torque_into(x, self.tau, self.u_B)
        return Command(self.u_B.copy(), self._diagnostics(e))

    def _diagnostics(self, e: Array) -> dict[str, Array]:
        """This period's e, rho, xi, tau and theta_hat, as the controller reports them."""
        return {"e": e, "rho": self.rho.copy(), "xi": self.xi.copy(), "tau": self.tau.copy(),
                "theta_hat": self.theta_hat.copy()}

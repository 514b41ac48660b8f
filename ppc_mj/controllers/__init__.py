"""Distributed controllers. None of them imports MuJoCo: they see their own sensor readings and their
neighbours' broadcasts only."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..envelope import Envelope
from ..errors import ScenarioError
from ..model import AttitudeModel

# The controller's model knows the structure of the dynamics, not the true inertia: the regressor does
# not depend on theta, so any valid inertia serves for the Pinocchio body.
NOMINAL_THETA = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])


def build_controller(scn: Any, envelope: Envelope) -> Any:
    """The controller a scenario asks for, with its backend."""
    spec = scn.controller
    if spec.type == "ppc":
        from .ppc import PPCController, PPCGains

        known = {"kp", "kv", "Gamma", "gamma"}
        unknown = set(spec.gains) - known
        if unknown:
            raise ScenarioError(f"controller.gains.{sorted(unknown)[0]}: not a PPC gain (expected {sorted(known)})")
        gains = PPCGains(**{k: (tuple(v) if isinstance(v, list) else float(v)) for k, v in spec.gains.items()})
        args = (scn.graph, envelope, gains, AttitudeModel(NOMINAL_THETA), spec.theta_hat0, scn.control_period,
                scn.x_init)
        if spec.backend == "fast":
            from .fast import FastPPCController

            return FastPPCController(*args)
        return PPCController(*args)
    raise ScenarioError(f"controller.type: '{spec.type}' is not available yet")

"""Distributed controllers. None of them imports MuJoCo: they see their own sensor readings and their
neighbours' broadcasts only."""

from __future__ import annotations

import difflib
from dataclasses import fields
from typing import Any

import numpy as np

from ..envelope import Envelope
from ..errors import ScenarioError
from ..model import THETA_NAMES, AttitudeModel

# The controller's model knows the structure of the dynamics, not the true inertia: the regressor does
# not depend on theta, so any valid inertia serves for the Pinocchio body.
NOMINAL_THETA = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])


def check_controller(spec: Any) -> tuple[Any, dict[str, Any]]:
    """Validate a controller section (type, backend, gains, options) without building anything;
    returns the gains dataclass and the options. Raises ScenarioError naming the key."""
    if spec.type == "ppc":
        from .ppc import PPCGains

        options = _options(spec, {})
        return _gains(spec, PPCGains), options
    if spec.type in ("chung2009", "smc"):
        if spec.backend != "reference":
            raise ScenarioError(f"controller.backend: '{spec.backend}' exists for ppc only; set "
                                f"controller.backend: reference for {spec.type}")
        if spec.type == "chung2009":
            from .chung2009 import LEADER_KNOWLEDGE, Chung2009Gains

            options = _options(spec, {"leader_knowledge": LEADER_KNOWLEDGE})
            return _gains(spec, Chung2009Gains), options
        from .smc import SMCGains

        options = _options(spec, {})
        return _gains(spec, SMCGains), options
    raise ScenarioError(f"controller.type: '{spec.type}' is not available yet")


def build_controller(scn: Any, envelope: Envelope) -> Any:
    """The controller a scenario asks for, with its backend."""
    spec = scn.controller
    gains, options = check_controller(spec)
    args = (scn.graph, envelope, gains, AttitudeModel(NOMINAL_THETA), spec.theta_hat0, scn.control_period,
            scn.x_init)
    if spec.type == "ppc":
        if spec.backend == "fast":
            from .fast import FastPPCController

            return FastPPCController(*args)
        from .ppc import PPCController

        return PPCController(*args)
    if spec.type == "chung2009":
        from .chung2009 import Chung2009Controller

        return Chung2009Controller(*args, **options)
    from .smc import SlidingModeController

    return SlidingModeController(*args)


def _gains(spec: Any, cls: type) -> Any:
    """The gains dataclass ``cls`` from controller.gains; unknown keys and misshapen values are
    ScenarioErrors naming the key. Only Gamma may be a list (one value per parameter)."""
    known = [f.name for f in fields(cls)]
    values = {}
    for k, v in spec.gains.items():
        key = f"controller.gains.{k}"
        if k not in known:
            hint = difflib.get_close_matches(str(k), known, n=1)
            tip = f"; did you mean '{hint[0]}'?" if hint else ""
            raise ScenarioError(f"{key}: not a {spec.type} gain (its gains: {known}){tip}")
        if isinstance(v, list):
            if k != "Gamma" or len(v) != len(THETA_NAMES):
                what = f"one number or {len(THETA_NAMES)}, one per {THETA_NAMES}" if k == "Gamma" else "one number"
                raise ScenarioError(f"{key}: expected {what}, got a list of {len(v)}")
            values[k] = tuple(float(x) for x in v)
        else:
            values[k] = float(v)
    return cls(**values)


def _options(spec: Any, allowed: dict[str, tuple[str, ...]]) -> dict[str, Any]:
    """Controller-specific keys of the controller section (kept by the scenario loader in
    ``options``), checked against what this controller type accepts."""
    for k, v in spec.options.items():
        if k not in allowed:
            known = f" (its options: {sorted(allowed)})" if allowed else " (it takes none)"
            raise ScenarioError(f"controller.{k}: not a key of controller type '{spec.type}'{known}")
        if v not in allowed[k]:
            raise ScenarioError(f"controller.{k}: '{v}' is not one of {list(allowed[k])}")
    return dict(spec.options)

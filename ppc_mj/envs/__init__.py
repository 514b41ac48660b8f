"""Learning environments on the testbed's loop (``pip install ppc_mj[rl]`` for PettingZoo and Gymnasium).

``FormationAttitudeEnv`` (PettingZoo parallel) and ``JointEnv`` (Gymnasium, one agent for the formation)
from any scenario, its sensors and MEKF included, or a chain scenario's robot arms (``envs.chains``);
``VectorFormationEnv``: B copies of a scenario in one MuJoCo model (a chain's: one each) for throughput,
each with its own clock and seeds, reset alone when its episode ends;
``PolicyController``: a callable obs -> torque as a controller that ``ppc-mj run``/``compare``/``sweep``/
``check-controller`` run like any other. See docs/learning.md. Nothing else in the package imports this.
"""

from __future__ import annotations

import importlib
from typing import Any

from ..errors import PPCError

_EXPORTS = {"FormationAttitudeEnv": "env", "JointEnv": "env", "VectorFormationEnv": "vector",
            "PolicyController": "policy", "Reward": "engine", "Layout": "observation",
            "DEFAULT_TORQUE_BOUND": "policy"}
_NEEDS_RL = {"env", "vector"}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ppc_mj.envs' has no attribute {name!r}")
    try:
        return getattr(importlib.import_module(f"{__name__}.{module}"), name)
    except ModuleNotFoundError as exc:
        if module in _NEEDS_RL and exc.name in ("pettingzoo", "gymnasium"):
            raise PPCError(f"ppc_mj.envs.{name} needs {exc.name}: pip install 'ppc_mj[rl]'") from None
        raise


__all__ = sorted(_EXPORTS)

"""ppc_mj: a physics-backed testbed for distributed adaptive formation control of spacecraft with
prescribed performance. The public API (``load_scenario``, ``simulate``, ``load_run`` and the controller
interface) is imported on first use, so ``import ppc_mj.maths.attitude`` stays light."""

from __future__ import annotations

from typing import Any

_API = {"load_scenario": "api", "scenario_from_dict": "api", "simulate": "api", "load_run": "api",
        "RunResult": "api", "Controller": "controllers.base", "Command": "controllers.base",
        "ControllerSetup": "controllers.base", "Measurement": "controllers.base", "Inbox": "controllers.base",
        "LeaderView": "controllers.base"}


def __getattr__(name: str) -> Any:
    if name not in _API:
        raise AttributeError(f"module 'ppc_mj' has no attribute {name!r}")
    from importlib import import_module

    return getattr(import_module(f".{_API[name]}", __name__), name)


__all__ = sorted(_API)

"""Distributed controllers behind one interface (``base.Controller``). None of them imports MuJoCo: they
see their own sensor readings, their neighbours' broadcasts and the leader where they have access.

Built-in types register themselves in ``CONTROLLERS`` when their module is imported; every module of this
package is imported on first use, so a new built-in controller is one new file. Anything else a scenario
names is loaded by ``external``.
"""

from __future__ import annotations

import importlib
import pkgutil
from typing import Any

from ..errors import ScenarioError
from ..maths.envelope import Envelope
from ..maths.model import AttitudeModel
from ..scenario.fields import Section
from .base import CONTROLLERS, NOMINAL_THETA, Controller, ControllerSetup, default_backend
from .external import load_external
from .sections import check_section, schema_text, section_model

_SKIP = {"base", "external", "sections"}


def registered() -> dict[str, dict[str, type[Controller]]]:
    """Every built-in controller type and its backends (importing the package's modules once)."""
    if not getattr(registered, "done", False):
        for info in pkgutil.iter_modules(__path__):
            if info.name not in _SKIP:
                importlib.import_module(f"{__name__}.{info.name}")
        registered.done = True
    return dict(CONTROLLERS.items())


def controller_class(spec: Any) -> type[Controller]:
    """The class a controller section names, with its backend; ScenarioError/ControllerError name the key."""
    types = registered()
    if spec.type in types:
        backends = types[spec.type]
        backend = spec.backend or default_backend(backends)
        if backend not in backends:
            raise ScenarioError(f"controller.backend: '{backend}' is not a backend of {spec.type} (its backends: "
                                f"{list(backends)}); set controller.backend: {default_backend(backends)}")
        return backends[backend]
    # A controller from outside the package is its own (single) backend: controller.backend chooses among a
    # registered type's backends only, so a scenario's backend key does not stand in the way of a swap.
    return load_external(spec.type)


def check_controller(spec: Any) -> tuple[type[Controller], Any, dict[str, Any]]:
    """Validate a controller section without building anything: (class, gains, options)."""
    cls = controller_class(spec)
    types = registered()
    backends = tuple(types[spec.type]) if spec.type in types else ()
    return cls, *check_section(cls, spec, spec.type if backends else None, backends)


def controller_sections() -> list[type[Section]]:
    """The ``controller`` section of every registered type, as the scenario schema declares it."""
    return [section_model(backends[default_backend(backends)], name, tuple(backends))
            for name, backends in sorted(registered().items())]


def scenario_schema(sweep: bool = False) -> str:
    """The JSON Schema of scenario files (``sweep``: of sweep files) with every registered controller."""
    return schema_text(controller_sections(), sweep)


def controller_setup(scn: Any, envelope: Envelope) -> tuple[type[Controller], ControllerSetup]:
    """The class a scenario's controller section names and the setup it is built from (nothing built yet)."""
    cls, gains, options = check_controller(scn.controller)
    return cls, ControllerSetup(scn.n, scn.graph, cls.leader_access(scn.graph, options), scn.control_period,
                                gains, options, AttitudeModel(NOMINAL_THETA), scn.controller.theta_hat0, envelope)


def build_controller(scn: Any, envelope: Envelope) -> Controller:
    """The controller a scenario asks for, built from its setup."""
    cls, setup = controller_setup(scn, envelope)
    return cls(setup)


def controller_name(controller: Controller) -> str:
    """The registered name of a controller instance, else its module:class."""
    cls = type(controller)
    return cls.name or f"{cls.__module__}:{cls.__qualname__}"


def controller_type(name: str, where: str = "controller.type") -> type[Controller]:
    """The class of a controller type by name (its default backend) or file/module reference."""
    types = registered()
    if name in types:
        return types[name][default_backend(types[name])]
    try:
        return load_external(name)
    except Exception as exc:
        raise ScenarioError(f"{where}: {exc}") from None

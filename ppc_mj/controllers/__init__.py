"""Distributed controllers behind one interface (``base.Controller``, or one agent's law,
``agent.AgentController``). None of them imports MuJoCo: they see their own sensor readings, their
neighbours' broadcasts and the leader where they have access.

Built-in types register themselves in ``CONTROLLERS`` when their module is imported; every module of this
package is imported on first use, so a new built-in controller is one new file. Anything else a scenario
names is loaded by ``external``.
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
from typing import Any

import numpy as np

from ..errors import ControllerError, ScenarioError
from ..maths.attitude import Array
from ..maths.envelope import Envelope
from ..scenario.build import initial_envelope
from ..scenario.fields import Section
from ..scenario.schema import LEADER_ACCESS, MAX_ROUNDS
from .agent import AgentController, AgentGroup
from .base import (
    CONTROLLERS,
    Controller,
    ControllerSetup,
    Declared,
    default_backend,
    frozen_copy,
    read_only,
)
from .external import class_reference, load_external, not_found_again, source_digest
from .sections import check_section, schema_text, section_model

_SKIP = {"agent", "base", "external", "sections"}
PACKAGE = __name__  # a class defined in this package's modules is a built-in


def registered() -> dict[str, dict[str, type[Declared]]]:
    """Every built-in controller type and its backends (importing the package's modules once)."""
    if not getattr(registered, "done", False):
        for info in pkgutil.iter_modules(__path__):
            if info.name not in _SKIP:
                importlib.import_module(f"{__name__}.{info.name}")
        registered.done = True
    return dict(CONTROLLERS.items())


def serves(cls: type[Declared], kind: str) -> bool:
    """Whether ``cls`` declares that it serves agents of ``kind`` (``Declared.kinds``; None: any)."""
    kinds = getattr(cls, "kinds", None)
    return kinds is None or kind in kinds


def controller_class(spec: Any) -> type[Declared]:
    """The class a controller section names, with its backend (by default the type's preferred one among those
    that serve the scenario's kind of agent); ScenarioError/ControllerError name the key."""
    types = registered()
    kind = getattr(spec, "agent_kind", "spacecraft")
    if spec.type in types:
        backends = types[spec.type]
        fit = {b: c for b, c in backends.items() if serves(c, kind)}
        backend = spec.backend or (default_backend(fit) if fit else default_backend(backends))
        if backend not in backends:
            raise ScenarioError(f"controller.backend: '{backend}' is not a backend of {spec.type} (its backends: "
                                f"{list(backends)}); set controller.backend: {default_backend(fit or backends)}")
        check_kind(backends[backend], kind, f"controller.type '{spec.type}' backend '{backend}'",
                   f"set controller.backend: {default_backend(fit)}" if fit else "choose another controller.type")
        return backends[backend]
    # A controller from outside the package is its own (single) backend: controller.backend chooses among a
    # registered type's backends only, so a scenario's backend key does not stand in the way of a swap.
    cls = load_external(spec.type, list(types))
    check_kind(cls, kind, f"controller.type '{spec.type}'", "choose a controller written for them")
    return cls


def check_kind(cls: type[Declared], kind: str, who: str, fix: str) -> None:
    """A ScenarioError naming ``who`` when ``cls`` does not serve agents of ``kind``; ``fix`` says what to do."""
    if not serves(cls, kind):
        why = getattr(cls, "kinds_note", "")
        raise ScenarioError(f"controller.backend: {who} serves {', '.join(cls.kinds)} agents only{why}, and the "
                            f"scenario's are agents.kind: {kind}; {fix}")


def check_controller(spec: Any) -> tuple[type[Declared], Any, dict[str, Any]]:
    """Validate a controller section without building anything: (class, gains, options). A law that needs
    more of the leader, or more exchange rounds, than the scenario grants is refused, naming the key that
    grants it."""
    cls = controller_class(spec)
    check_rounds(cls, spec)
    types = registered()
    backends = tuple(types[spec.type]) if spec.type in types else ()
    gains, options = check_section(cls, spec, spec.type if backends else None, backends)
    needs = required_leader_access(cls, options, spec.type)
    if needs == "all" and spec.leader_access != "all":
        chosen = "".join(f", {k}: {v}" for k, v in options.items())
        raise ScenarioError(f"controller.leader_access: controller.type '{spec.type}'{chosen} assumes that every "
                            "agent knows the virtual leader, which the scenario does not grant (only the agents "
                            "with a_i0 > 0 see it); grant it with controller.leader_access: all, or choose a "
                            "variant that needs only the graph's access")
    return cls, gains, options


def required_leader_access(cls: type[Declared], options: dict[str, Any], name: str) -> str:
    """What ``cls`` declares it needs of the leader ("graph" or "all"); a declaration of another form is a
    ControllerError naming controller.type."""
    try:
        needs = cls.leader_access(options)
    except Exception as exc:
        needs = f"{type(exc).__name__}: {exc}"
    if needs not in LEADER_ACCESS:
        raise ControllerError(f"controller.type '{name}': leader_access(options) must return one of "
                              f"{list(LEADER_ACCESS)} (what the law needs; the scenario grants it with "
                              f"controller.leader_access), got {needs!r}")
    return needs


def declared_rounds(cls: type[Declared], name: str) -> int:
    """The exchange rounds per period ``cls`` declares; a declaration that is not a whole number >= 1 is a
    ControllerError naming controller.type."""
    rounds = getattr(cls, "rounds", None)
    if isinstance(rounds, bool) or not isinstance(rounds, int | np.integer) or not 1 <= rounds <= MAX_ROUNDS:
        raise ControllerError(f"controller.type '{name}': rounds must be a whole number of exchange rounds per "
                              f"control period from 1 to {MAX_ROUNDS} (a class attribute, e.g. rounds = 2), got "
                              f"{rounds!r}")
    return int(rounds)


def granted_rounds(spec: Any, cls: type[Declared]) -> int:
    """The exchange rounds per period the scenario grants: controller.exchange_rounds as written, else 1,
    or, for a registered type (whose multi-round law is part of its published definition and is tested
    within those rounds), the rounds it declares (chung2009: 2)."""
    if spec.exchange_rounds is not None:
        return int(spec.exchange_rounds)
    return declared_rounds(cls, spec.type) if is_builtin(cls) else 1


def check_rounds(cls: type[Declared], spec: Any) -> int:
    """The rounds ``cls`` declares, refused (a ScenarioError naming controller.exchange_rounds) when the
    scenario grants fewer."""
    needs, grant = declared_rounds(cls, spec.type), granted_rounds(spec, cls)
    if needs > grant:
        raise ScenarioError(f"controller.exchange_rounds: controller.type '{spec.type}' declares {needs} exchange "
                            f"rounds per control period, and the scenario grants {grant}; grant them with "
                            f"controller.exchange_rounds: {needs}, or declare rounds = {grant} in the class")
    return needs


def is_builtin(cls: type) -> bool:
    """Whether ``cls`` is one of the package's registered controllers: their locality is tested, they run in
    the testbed's process, and their errors are verdicts; anything else is a user's."""
    return cls.__module__.startswith(f"{PACKAGE}.") and _registered(cls)


def declared(controller: Any) -> type[Declared]:
    """The class whose declarations (gains, rounds, diagnostics, leader access) an object the loop talks to
    carries: the agent class of an ``AgentGroup``, else the controller's own class."""
    return controller.agent_class if isinstance(controller, AgentGroup) else type(controller)


def instantiate(cls: type[Declared], setup: ControllerSetup) -> Controller:
    """The object the loop talks to for controller class ``cls`` built from ``setup``: an ``AgentGroup`` of
    one ``cls`` per agent for a per-agent law, else ``cls(setup)``."""
    if isinstance(cls, type) and issubclass(cls, AgentController):
        return AgentGroup(cls, setup, class_reference(cls))
    return cls(setup)


def leader_sees(scn: Any) -> Array:
    """(N,) bool: the agents the scenario grants the leader (a_i0 > 0, or all)."""
    if scn.controller.leader_access == "all":
        return np.ones(scn.n, dtype=bool)
    return scn.graph.a0 > 0


def controller_sections() -> list[type[Section]]:
    """The ``controller`` section of every registered type, as the scenario schema declares it."""
    return [section_model(backends[default_backend(backends)], name, tuple(backends))
            for name, backends in sorted(registered().items())]


def scenario_schema(sweep: bool = False, falsify: bool = False) -> str:
    """The JSON Schema of scenario files (``sweep``: of sweep files, ``falsify``: of falsification files) with
    every registered controller."""
    return schema_text(controller_sections(), sweep, falsify)


def controller_setup(scn: Any, envelope: Envelope | None = None) -> ControllerSetup:
    """What a controller for scenario ``scn`` is built from: its graph, granted leader access, control
    period, the gains and options of its controller section (checked against the controller.type it
    names), the agents' structure with nominal parameters, the initial estimates and the envelope
    (default: the scenario's initial one). ``MyController(controller_setup(scn))`` is an instance for
    ``ppc_mj.simulate(scn, controller=...)``."""
    _, gains, options = check_controller(scn.controller)
    envelope = initial_envelope(scn) if envelope is None else envelope
    # The controller's own copies, read-only: nothing it is handed is what the referee or the loop reads; its model
    # is the kind's structure with nominal parameters (never the truth).
    return ControllerSetup(scn.n, frozen_copy(scn.graph), read_only(leader_sees(scn)), scn.control_period, gains,
                           dict(options), scn.kind.structure(), read_only(scn.controller.theta_hat0, float),
                           frozen_copy(envelope), scn.controller.decision_period, scn.kind.name)


def build_controller(scn: Any, envelope: Envelope | None = None) -> Controller:
    """The controller a scenario asks for, built from its setup (``instantiate``)."""
    return instantiate(controller_class(scn.controller), controller_setup(scn, envelope))


def _registered(cls: type) -> bool:
    """Whether ``cls`` is the class registered under its own name and backend."""
    name = getattr(cls, "name", "")
    return bool(name) and name in CONTROLLERS and \
        CONTROLLERS.get(name, "controller.type").get(getattr(cls, "backend", None)) is cls


def controller_reference(cls: type[Declared]) -> tuple[str, bool]:
    """How a scenario names ``cls`` (a registered type's name, 'path/file.py:Class' for a class loaded from
    a file, else 'module:Class') and whether that name finds it again (not for a class of ``__main__``,
    one defined inside a function or one of a module a new process would not find)."""
    if _registered(cls):
        return cls.name, True
    return class_reference(cls), not_found_again(cls) is None


def reproducibility(cls: type[Declared], instance: Controller | None = None) -> dict[str, Any]:
    """What a run records of its controller: ``reference`` (as a scenario names it), ``reproducible`` and,
    where not, ``reason`` (why the saved scenario would not rebuild it: a class a new process cannot import,
    an instance built from more than its setup), and ``source``: the file the class was read from, with
    the sha256 of its bytes (None for a built-in, which the package's version and commit identify)."""
    reference, _ = controller_reference(cls)
    if is_builtin(cls):
        return {"reference": reference, "reproducible": True, "reason": None, "source": None}
    reason = not_found_again(cls)
    if reason is None and instance is not None:
        reason = instance.not_reproducible()
        gains = getattr(instance.setup, "gains", None)
        if reason is None and dataclasses.fields(cls.Gains) and not isinstance(gains, cls.Gains):
            reason = (f"the instance's setup holds {type(gains).__name__}, not {cls.__qualname__}.Gains "
                      f"({cls.Gains.__name__}), so the scenario would rebuild it with other gains; build it from "
                      f"dataclasses.replace(setup, gains={cls.Gains.__name__}(...))")
    return {"reference": reference, "reproducible": reason is None, "reason": reason, "source": source_digest(cls)}


def ran_with(cls: type[Declared], setup: ControllerSetup | None) -> dict[str, Any]:
    """The controller section's keys as they ran: the resolved gains (a Gains dataclass of another type, as
    an instance's setup may hold, is left out: the class's own defaults are all a scenario can say), the
    options the class declares, the backend."""
    gains, options = getattr(setup, "gains", None), getattr(setup, "options", None) or {}
    own = isinstance(gains, cls.Gains) and dataclasses.is_dataclass(gains)
    return {"gains": dataclasses.asdict(gains) if own else {}, "backend": cls.backend,
            "options": {k: v for k, v in dict(options).items() if k in cls.options}}


def controller_type(name: str, where: str = "controller.type") -> type[Declared]:
    """The class of a controller type by name (its default backend) or file/module reference."""
    types = registered()
    if name in types:
        return types[name][default_backend(types[name])]
    try:
        return load_external(name, list(types))
    except Exception as exc:
        text = str(exc)
        raise ScenarioError(text if text.startswith(f"{where}:") else f"{where}: {text}") from None

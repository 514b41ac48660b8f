"""Each controller type's section of the scenario schema: the common keys of ``controller`` with the
type's own gains (its ``Gains`` dataclass) and options (its ``options`` declaration); and the complete
JSON Schema of scenario and sweep files, every registered controller included."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

from pydantic import Field
from pydantic.json_schema import models_json_schema

from ..maths.model import THETA_NAMES
from ..scenario import schema
from ..scenario.fields import Choice, Section, params_model, section, to_params, validate
from .base import Controller
from .external import class_reference

SCHEMA_DIR = Path(__file__).resolve().parents[1] / "schemas"  # the JSON Schemas the package ships
SCHEMA_FILES = {False: SCHEMA_DIR / "scenario.schema.json", True: SCHEMA_DIR / "sweep.schema.json"}
FALSIFY_SCHEMA_FILE = SCHEMA_DIR / "falsify.schema.json"  # of falsification files (``ppc-mj schema --falsify``)
_SECTIONS: dict[tuple[type, str | None], type[Section]] = {}


def section_model(cls: type[Controller], name: str | None, backends: tuple[str, ...] = (),
                  parameters: tuple[str, ...] = THETA_NAMES) -> type[Section]:
    """``controller`` for the type ``cls``: registered as ``name`` with ``backends``, or (``name`` None)
    named by a file or module reference; a per-parameter gain has one value per entry of ``parameters`` (the
    agents' theta_names: by default a spacecraft's)."""
    key = (cls, name, parameters)
    if key not in _SECTIONS:
        label = name or class_reference(cls)
        title = name.title().replace("_", "") if name else cls.__name__
        base = params_model(cls.Gains, per_parameter=parameters)
        gains = section(f"{title}Gains", cls.Gains.__doc__, {}, base=base,
                        unknown=f"not a {label} gain (its gains: {list(base.model_fields)}; write those, or "
                                "controller.gains: {} for its defaults)")
        fields: dict[str, tuple[Any, Any]] = {
            "gains": (gains, Field(default={}, validate_default=True)),
            **{k: (Choice(values), Field(values[0], description=cls.option_docs.get(k)))
               for k, values in cls.options.items()}}
        if name is not None:
            fields.update(type=(Literal[name], Field(description=f"'{name}' selects this controller")),
                          backend=(Choice(backends) | None, Field(None, description=(
                              "One of the type's backends (default: its preferred one)"))))
        takes = f"its options: {sorted(cls.options)}" if cls.options else "it takes none"
        doc = " ".join((cls.__doc__ or "").strip().split("\n\n")[0].split())  # its first paragraph
        _SECTIONS[key] = section(f"{title}Controller", doc, fields,
                                 base=schema.Controller, open_schema=False,
                                 unknown=f"not a key of controller type '{label}' ({takes})")
    return _SECTIONS[key]


def check_section(cls: type[Controller], spec: Any, name: str | None,
                  backends: tuple[str, ...] = ()) -> tuple[Any, dict[str, Any]]:
    """The gains dataclass and the options of the controller section ``spec`` (a ``ControllerSpec``),
    validated against ``cls``'s declaration; problems are ScenarioErrors naming ``controller.<key>``."""
    written = {"type": spec.type, "gains": dict(spec.gains), **spec.options}
    if spec.backend is not None:
        written["backend"] = spec.backend
    parameters = tuple(getattr(spec, "parameter_names", ()) or THETA_NAMES)
    doc = validate(section_model(cls, name, backends, parameters), written, "controller")
    return to_params(doc.gains), {k: getattr(doc, k) for k in spec.options}


def json_schema(sections: list[type[Section]], sweep: bool = False, falsify: bool = False) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of scenario files (``sweep``: of sweep files, ``falsify``: of
    falsification files), with ``controller`` one of ``sections``."""
    external = section("ExternalController", "A controller from a file ('path/to/file.py:Class'), a module "
                       "('package.module:Class') or an entry point; its gains and options are its own.",
                       {"type": (Any, Field(description="'path/to/file.py:Class', 'package.module:Class' or an "
                                            "entry point's name",
                                            json_schema_extra={"type": "string", "pattern": ":"}))},
                       base=schema.Controller)
    members = [*sections, external]
    studies = (schema.Sweep, schema.Falsification)
    _, top = models_json_schema([(m, "validation") for m in (schema.Scenario, *studies, *members)],
                                ref_template="#/$defs/{model}")
    defs = top["$defs"]
    defs["Controller"] = {"description": schema.Controller.__doc__,
                          "anyOf": [{"$ref": f"#/$defs/{m.__name__}"} for m in members]}
    for d in defs.values():
        _nullable_sections(d, defs)
    root = defs.pop("Falsification" if falsify else "Sweep" if sweep else "Scenario")
    for study in studies:  # a study file's schema holds the scenario's, not another study's
        defs.pop(study.__name__, None)
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **root, "$defs": defs}


def _nullable_sections(model: dict[str, Any], defs: dict[str, Any]) -> None:
    """An optional section may be written as a key with nothing under it (YAML null), which the loader
    reads as the empty mapping: the schema says so too."""
    required = set(model.get("required", ()))
    for key, prop in model.get("properties", {}).items():
        ref = prop.get("$ref", "").removeprefix("#/$defs/")
        if key not in required and defs.get(ref, {}).get("type") == "object":
            model["properties"][key] = {"anyOf": [{"$ref": prop["$ref"]}, {"type": "null"}],
                                        **{k: v for k, v in prop.items() if k != "$ref"}}


def schema_text(sections: list[type[Section]], sweep: bool = False, falsify: bool = False) -> str:
    """``json_schema`` as the shipped file holds it."""
    return json.dumps(json_schema(sections, sweep, falsify), indent=1) + "\n"

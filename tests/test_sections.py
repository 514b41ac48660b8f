"""Each controller type's section of the scenario schema (controllers/sections.py): gains and options
checked against what the type declares, with the key path and the nearest name; the JSON Schema with
every registered controller."""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass

import numpy as np
import pytest

from ppc_mj.controllers import registered, scenario_schema
from ppc_mj.controllers.base import Command, Controller
from ppc_mj.controllers.sections import SCHEMA_FILES, check_section
from ppc_mj.errors import ScenarioError
from ppc_mj.maths.model import THETA_NAMES
from ppc_mj.scenario.build import ControllerSpec


@dataclass(frozen=True)
class _Gains:
    kp: float = 1.0
    Gamma: float | tuple[float, ...] = 0.1


class _Toy(Controller):
    name = "toy-for-test-sections"
    Gains = _Gains
    options = {"mode": ("a", "b")}

    def command(self, t, meas, inbox, leader):
        return Command(np.zeros_like(meas.x))


def test_gains_are_read_as_declared():
    """Numbers become floats; a per-parameter gain takes one number per theta entry."""
    g = _gains({"kp": 2, "Gamma": [1, 2, 3, 4, 5, 6]})
    assert g == _Gains(kp=2.0, Gamma=(1.0, 2.0, 3.0, 4.0, 5.0, 6.0))
    assert _gains({}) == _Gains()


@pytest.mark.parametrize(("gains", "message"), [
    ({"kpp": 1}, "controller.gains.kpp: not a toy gain (its gains: ['kp', 'Gamma']; write those, or "
                 "controller.gains: {} for its defaults); did you mean 'kp'?"),
    ({"kp": [1, 2]}, "controller.gains.kp: expected a number, got a list [1, 2]"),
    ({"Gamma": [1, 2]}, f"controller.gains.Gamma: expected one number or {len(THETA_NAMES)}, one per"),
])
def test_unknown_or_misshapen_gains_name_the_key(gains, message):
    with pytest.raises(ScenarioError) as err:
        _gains(gains)
    assert str(err.value).startswith(message)


def test_options_are_checked_against_the_declaration():
    assert _options({"mode": "b"}) == {"mode": "b"}
    assert _options({}) == {}  # as written: the type applies its own default
    with pytest.raises(ScenarioError, match=r"^controller.mode: 'c' is not one of \['a', 'b'\]"):
        _options({"mode": "c"})
    with pytest.raises(ScenarioError, match=r"^controller.speed: not a key of controller type 'toy' \(its options"):
        _options({"speed": 1})


def _spec(gains=None, options=None, type_="toy") -> ControllerSpec:
    return ControllerSpec(type_, None, gains or {}, None, np.zeros((1, 6)), options or {})


def _gains(gains):
    return check_section(_Toy, _spec(gains), "toy")[0]


def _options(options):
    return check_section(_Toy, _spec(options=options), "toy")[1]


def test_a_file_controller_is_named_by_its_reference():
    with pytest.raises(ScenarioError, match=r"^controller.gains.kpp: not a test_sections:_Toy gain"):
        check_section(_Toy, _spec({"kpp": 1}, type_="x.py:_Toy"), None)


def test_the_exported_schema_has_every_registered_controller_and_is_the_shipped_one():
    """The shipped files are what ``ppc-mj schema [--sweep]`` prints (regenerate them with it), and printing them
    warns of nothing (pydantic 2.14 warns of a default whose value its annotation does not describe)."""
    for sweep, path in SCHEMA_FILES.items():
        stale = f"{path} is stale: ppc-mj schema{' --sweep' * sweep} > {path}"
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            text = scenario_schema(sweep)
        assert path.read_text() == text, stale
    defs = json.loads(scenario_schema())["$defs"]
    for name, backends in registered().items():
        member = next(d for d in defs.values() if d.get("properties", {}).get("type", {}).get("const") == name)
        cls = next(iter(backends.values()))
        assert set(cls.options) <= set(member["properties"])
        ref = member["properties"]["gains"]["anyOf"][0]["$ref"]  # or null: nothing under the key
        gains = defs[ref.split("/")[-1]]
        assert set(gains["properties"]) == set(cls.Gains.__dataclass_fields__)

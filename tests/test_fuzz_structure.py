"""Structure fuzzing of the reading path (bounded and derandomised; the strategies and the property are in
``fuzzing_structure.py``, ``benchmarks/fuzz_structure.py`` runs hundreds): file bytes, encodings, nesting,
aliases, sizes and --set texts end in a scenario or a ScenarioError naming the file or key, within 5 s."""

from __future__ import annotations

import pytest
from fuzzing_structure import SCENARIO, SEEDS, alias_bomb, big, cases, nested, run_case
from hypothesis import HealthCheck, given, settings


@settings(max_examples=50, derandomize=True, deadline=10_000, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(cases())
def test_no_bytes_end_in_a_traceback_or_a_hang(case):
    assert run_case(case)[0] in ("valid", "refused")


@pytest.mark.parametrize(("kind", "data"), [
    ("scenario", SEEDS["scenario"]),
    ("sweep", SEEDS["sweep"]),
    ("set", b"controller.gains.kp=2.0"),
    ("set", b"controller.backend=~"),  # null is a value (the preferred backend), not an empty file
], ids=["scenario", "sweep", "set", "set-null"])
def test_the_unmutated_inputs_are_valid(kind, data):
    """So the refusals above are due to the mutations."""
    assert run_case((kind, data))[0] == "valid"


@pytest.mark.parametrize(("kind", "data"), [
    ("set", b"="),  # an empty key path
    ("set", b"=\r\n"),  # control characters in what the message quotes
    ("set", "\x00\n\u00e8=|".encode()),  # ... and in the key path itself
    ("scenario", SEEDS["scenario"] + b'"a\\nb": 1\n'),  # a file's quoted key with a newline
    ("set", "controller.gains.kp=\udcff".encode("utf-8", "surrogatepass")),  # a command line's non-UTF-8 byte
    ("set", "graph.neighbors.\u00b3=[0]".encode()),  # a digit to str.isdigit, not to int() (was ValueError)
    ("set", b"a.b.c=!!int x"),  # a tag on a value it cannot take (was ValueError)
    ("set", b"duration=!!bool x"),  # (was KeyError)
    ("scenario", SEEDS["scenario"].replace(b"duration: 60.0", b"duration: !!timestamp 2020-13-45")),
    ("set", ("name={" + alias_bomb(10, 10).replace("\n", ", ") + "}").encode()),
    ("sweep", SEEDS["sweep"] + big(2 * 2**20, "list").encode()),  # 400,000 numbers: refused within a second
    ("scenario", SEEDS["scenario"] + f"\nextra: {nested(200, 'flow')}\n".encode()),
    ("scenario", SEEDS["scenario"].decode().encode("utf-32")),
    ("scenario", SEEDS["scenario"].decode().encode("utf-16-le")),  # no byte-order mark
    ("scenario", SEEDS["scenario"].replace(b"name:", b"name:\t\x1b")),
], ids=["empty-key", "control-chars", "control-key", "newline-key", "surrogate", "superscript-digit", "int-tag",
        "bool-tag", "timestamp-tag", "alias-bomb", "400k-numbers",
        "nested-200", "utf-32", "utf-16-no-bom", "tab-escape"])
def test_inputs_the_fuzzer_found_are_refused_naming_the_file_or_key(kind, data):
    assert run_case((kind, data), limit=2.0)[0] == "refused"


def test_the_property_fails_on_a_message_without_a_key_path(monkeypatch):
    import fuzzing_structure

    from ppc_mj.errors import ScenarioError

    def load(*_a, **_k):
        raise ScenarioError(": unknown key")

    monkeypatch.setattr(fuzzing_structure, "load_scenario", load)
    with pytest.raises(AssertionError, match="no key path"):
        run_case(("set", b"x=1"))
    assert SCENARIO.exists()

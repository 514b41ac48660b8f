"""Mutation fuzzing of scenario files, sweep files and ``--set`` overrides (Hypothesis strategies and the
property), shared by ``tests/test_fuzz.py`` (a bounded, derandomised run) and
``benchmarks/fuzz_scenarios.py`` (thousands of examples).

The property: loading either gives a valid Scenario whose feasibility estimate and first control period
run without error (and without a numerical warning), or raises ScenarioError whose message starts with a
key path; never any other exception.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tempfile
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import yaml
from hypothesis import strategies as st

from ppc_mj.api import load_scenario, scenario_from_dict, simulate
from ppc_mj.errors import ScenarioError
from ppc_mj.scenario.analysis import feasibility
from ppc_mj.scenario.build import Scenario
from ppc_mj.studies.sweep import load_sweep

ROOT = Path(__file__).resolve().parents[1]
SWEEP_DIR = ROOT / "scenarios" / "sweeps"
SCENARIOS = sorted(p for p in (ROOT / "scenarios").rglob("*.yaml") if SWEEP_DIR not in p.parents)
SWEEPS = sorted(SWEEP_DIR.glob("*.yaml"))
TOP_KEYS = {"name", "duration", "timestep", "integrator", "control_rate", "log_rate", "seed", "spacecraft",
            "leader", "graph", "controller", "faults"}
FIRST_PERIOD_STEPS = 1000  # at most this many physics steps of the first control period are simulated
RUN_STATUSES = ("completed", "breach", "diverged")  # a run that ends with a status is not a crash

KEY_TEXT = st.text("abcdefghijklmnopqrstuvwxyz_0123456789", min_size=1, max_size=8)  # no ':', no import paths


def _nested(depth: int, kind: str) -> Any:
    out: Any = 1.0
    for _ in range(depth):
        out = [out] if kind == "list" else {"a": out}
    return out


EXTREMES: list[Any] = [0, -1, 0.0, -0.0, 1, 2, 1e308, -1e308, 5e-324, 1e-300, 1e30, 10**30, -(10**30), 2**63,
                       math.nan, math.inf, -math.inf, "", "x", "1e-3", ".nan", True, False, None, [], {}, [[]],
                       [1.0] * 7, _nested(60, "list"), _nested(60, "dict")]
FACTORS = [0.0, -1.0, 1e-12, 1e-6, 0.5, 2.0, 1e3, 1e6, 1e12, 1e300, math.inf, math.nan]
leaves = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(), KEY_TEXT, st.booleans(),
                   st.none())
VALUES = st.one_of(
    st.sampled_from(EXTREMES).map(copy.deepcopy),  # a copy: mutations go into what they draw
    leaves,
    st.recursive(leaves, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(KEY_TEXT, inner, max_size=3),
                 max_leaves=8),
)


# --- where to mutate --------------------------------------------------------------------------------
def paths(node: Any, prefix: tuple = ()) -> Iterator[tuple]:
    """Every key path of a YAML tree (mappings and lists), the root included."""
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from paths(v, (*prefix, i))


def _at(root: Any, path: tuple) -> Any:
    for k in path:
        root = root[k]
    return root


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


@st.composite
def mutated(draw: st.DrawFn, raw: dict, max_mutations: int = 3) -> dict:
    """``raw`` with one to ``max_mutations`` changes: a value replaced (another type, a deep structure), a
    number scaled or replaced by an extreme one, a key removed, or an unknown key added at any level."""
    raw = copy.deepcopy(raw)
    for _ in range(draw(st.integers(1, max_mutations))):
        action = draw(st.sampled_from(["replace", "replace", "scale", "scale", "extreme", "delete", "unknown"]))
        numeric = [p for p in paths(raw) if p and _is_number(_at(raw, p))]
        where = draw(st.sampled_from(numeric if action in ("scale", "extreme") and numeric else list(paths(raw))))
        node = _at(raw, where)
        if action == "extreme" and where:
            _at(raw, where[:-1])[where[-1]] = draw(st.sampled_from([v for v in EXTREMES if _is_number(v)]))
        elif action == "unknown" and isinstance(node, dict):
            node[draw(KEY_TEXT)] = draw(VALUES)
        elif not where:
            continue  # the root is only ever given an unknown key
        elif action == "delete":
            del _at(raw, where[:-1])[where[-1]]
        elif action == "scale" and _is_number(node):
            scaled = node * draw(st.sampled_from(FACTORS))
            _at(raw, where[:-1])[where[-1]] = int(scaled) if isinstance(node, int) and math.isfinite(scaled) \
                else scaled
        else:
            _at(raw, where[:-1])[where[-1]] = draw(VALUES)
    return raw


@st.composite
def overrides(draw: st.DrawFn, raw: dict) -> list[str]:
    """One to three ``--set key.path=value`` texts: an existing or unknown path, a value in YAML or any text."""
    out = []
    for _ in range(draw(st.integers(1, 3))):
        known = [".".join(map(str, p)) for p in paths(raw) if p]
        path = draw(st.one_of(st.sampled_from(known), st.builds(lambda a, b: f"{a}.{b}", st.sampled_from(known),
                                                                   KEY_TEXT), KEY_TEXT))
        value = draw(st.one_of(VALUES.map(lambda v: yaml.safe_dump(v, default_flow_style=True).strip()
                                          .removesuffix("...").strip()),
                               st.text(max_size=10)))
        out.append(f"{path}={value}")
    return out


# --- the property -----------------------------------------------------------------------------------
def check_key_path(message: str, roots: set[str]) -> None:
    """The message starts with ``<key path>: `` where the key path starts at one of ``roots`` (a root ending
    in '/' is a folder: a file in it names the place)."""
    head, sep, _ = message.partition(": ")
    assert sep and head and "\n" not in head, f"no key path in {message!r}"
    assert any(head == r or head.startswith((f"{r}.", f"{r} ")) or (r.endswith("/") and head.startswith(r))
               for r in roots), \
        f"{head!r} is not a key path (of {sorted(roots)}): {message!r}"


def first_period(scn: Scenario) -> str:
    """Simulate the first control period (the law is evaluated at the first step; at most
    FIRST_PERIOD_STEPS steps of the held torque) and return the run's status."""
    steps = min(2 * scn.steps_per_control, FIRST_PERIOD_STEPS, scn.steps)
    short = dataclasses.replace(scn, duration=max(steps, 1) * scn.timestep)
    result = simulate(short)
    assert result.status in RUN_STATUSES, f"first control period: {result.status}: {result.message}"
    return result.status


def check(load: Callable[[], Scenario], roots: set[str]) -> str:
    """Apply the property to one input: 'refused' (a ScenarioError with a key path) or the first control
    period's status. Any other exception, or a numerical warning, propagates."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # overflow, invalid value, division by zero
        try:
            scn = load()
        except ScenarioError as exc:
            check_key_path(str(exc), roots)
            return "refused"
        feasibility(scn)
    return first_period(scn)


def roots_of(raw: Any, *extra: str) -> set[str]:
    return TOP_KEYS | {"--set", "scenario", *extra} | ({str(k) for k in raw} if isinstance(raw, dict) else set())


def read(path: Path) -> dict:
    return yaml.safe_load(path.read_text())


def check_scenario(path: Path, raw: dict) -> str:
    """The property for a mutated scenario mapping, validated as if read from ``path``'s folder."""
    return check(lambda: scenario_from_dict(raw, path.parent), roots_of(raw))


def check_overrides(path: Path, assignments: list[str]) -> str:
    """The property for ``--set`` overrides of a shipped scenario file."""
    keys = {a.split("=", 1)[0].strip().split(".")[0] for a in assignments}
    return check(lambda: load_scenario(path, assignments), roots_of(read(path), str(path), *keys))


def check_sweep(path: Path, raw: Any) -> str:
    """The property for a mutated sweep file: load it, then check its first run's scenario."""
    with tempfile.TemporaryDirectory() as tmp:
        file = Path(tmp) / path.name
        file.write_text(yaml.safe_dump(raw))
        roots = roots_of(raw, str(file), f"{tmp}/", "samples", "seed", "vary", "variants", "--vary")
        try:
            sweep = load_sweep(file)
            first = dataclasses.replace(sweep, samples=1).runs()[0].raw  # sample 0 does not depend on the count
        except ScenarioError as exc:
            check_key_path(str(exc), roots)
            return "refused"
    return check(lambda: scenario_from_dict(first), roots_of(first))


def sweep_raw(path: Path) -> dict:
    """A shipped sweep file with its scenario path made absolute (so a copy elsewhere still finds it)."""
    raw = read(path)
    raw["scenario"] = str((path.parent / raw["scenario"]).resolve())
    return raw


@st.composite
def cases(draw: st.DrawFn) -> tuple[str, Path, Any]:
    """(kind, shipped file, mutated mapping or override list), kind one of scenario/overrides/sweep."""
    kind = draw(st.sampled_from(["scenario", "scenario", "overrides", "sweep"]))
    if kind == "sweep":
        path = draw(st.sampled_from(SWEEPS))
        return kind, path, draw(mutated(sweep_raw(path)))
    path = draw(st.sampled_from(SCENARIOS))
    return kind, path, draw(overrides(read(path)) if kind == "overrides" else mutated(read(path)))


CHECKS: dict[str, Callable[[Path, Any], str]] = {"scenario": check_scenario, "overrides": check_overrides,
                                                 "sweep": check_sweep}


def run_case(case: tuple[str, Path, Any]) -> str:
    kind, path, data = case
    return CHECKS[kind](path, data)


def drive(strategy: st.SearchStrategy, run: Callable[[Any], str], examples: int,
          seed_: int) -> tuple[dict[str, int], dict[str, tuple[str, Any]], tuple[float, Any]]:
    """Run ``run`` on ``examples`` cases of ``strategy`` (seeded, generation only, every failure collected):
    how they ended (outcome -> count), the distinct failures (exception type and where it was raised ->
    message and first input) and the slowest (seconds, case). For the benchmarks."""
    import collections
    import time
    import traceback

    from hypothesis import HealthCheck, Phase, given, seed, settings

    outcomes: collections.Counter[str] = collections.Counter()
    failures: dict[str, tuple[str, Any]] = {}
    slowest: list[Any] = [0.0, None]

    @seed(seed_)
    @settings(max_examples=examples, deadline=None, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(strategy)
    def fuzz(case: Any) -> None:
        start = time.perf_counter()
        try:
            outcomes[run(case)] += 1
        except Exception as exc:  # every failure is collected; the fuzzer goes on
            frame = traceback.extract_tb(exc.__traceback__)[-1]
            key = f"{type(exc).__name__} at {Path(frame.filename).name}:{frame.lineno}"
            outcomes["FAILED"] += 1
            failures.setdefault(key, (f"{type(exc).__name__}: {str(exc)[:300]}", case))
        if time.perf_counter() - start > slowest[0]:
            slowest[:] = [time.perf_counter() - start, case]

    fuzz()
    return dict(outcomes.most_common()), failures, (slowest[0], slowest[1])

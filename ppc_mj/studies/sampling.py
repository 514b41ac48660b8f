"""What the studies share (``sweep``, ``tune``, ``falsify``): the distribution syntax of ``--vary``, the
checks of a variation against the base scenario before any run, one run of a sample in a worker (every
status counted, nothing raised), progress with an ETA, and the record that lets a study resume.

A study draws its samples, runs them on a backend (``studies.backends``) and writes what they gave; each
adds only its own loop: a sweep draws all at once, a gain search searches for least effort, a
falsification for least robustness.
"""

from __future__ import annotations

import copy
import json
import math
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..api import load_scenario, scenario_from_dict, simulate
from ..errors import GraphError, PPCError, ScenarioError
from ..maths.formation import formation_edge_offsets
from ..maths.graph import Graph, random_balanced_digraph
from ..outputs import budget
from ..outputs.files import LOCK_FILE, check_folder, read_json
from ..provenance import provenance
from ..scenario.build import Scenario
from ..scenario.fields import cut, is_float, parse_yaml, read_text, set_path, short

DISTRIBUTIONS = ("uniform", "loguniform", "normal", "choice", "int")
# What a run can end as. Only ``interrupted`` (the user's own Ctrl-C or SIGTERM to the study) leaves a sample
# unrecorded; in a study's worker no such signal reaches a run, so a run "interrupted" there was stopped by
# its controller (a KeyboardInterrupt it raised) and is an error.
STATUSES = ("completed", "breach", "diverged", "error", "interrupted")


# --- distributions and variations -----------------------------------------------------------------
def _split_args(text: str) -> list[str]:
    """Split ``a, f(b, c), [d, e]`` at the commas outside brackets."""
    parts, depth, start = [], 0, 0
    for k, ch in enumerate(text):
        depth += ch in "([{"
        depth -= ch in ")]}"
        if ch == "," and depth == 0:
            parts.append(text[start:k])
            start = k + 1
    parts.append(text[start:])
    return [p.strip() for p in parts if p.strip()]


def _call(text: str) -> tuple[str, list[str], dict[str, str]] | None:
    """``name(arg, key=arg, ...)`` -> (name, positional, keyword), or None if text is not a call."""
    m = re.fullmatch(r"\s*([A-Za-z_]\w*)\s*\((.*)\)\s*", text, re.S)
    if m is None:
        return None
    args, kwargs = [], {}
    for part in _split_args(m.group(2)):
        kw = re.fullmatch(r"([A-Za-z_]\w*)\s*=(.*)", part, re.S)
        if kw:
            kwargs[kw.group(1)] = kw.group(2).strip()
        else:
            args.append(part)
    return m.group(1), args, kwargs


def _yaml_value(text: str, where: str) -> Any:
    """One argument of a distribution, read as ``--set`` reads a value (the package's YAML reading path:
    its limits and shortened messages; 1e-3 is a number)."""
    value = parse_yaml(text, where, value=True) if text.strip() else None
    return float(value) if isinstance(value, str) and is_float(value) else value


def _finite(x: float) -> bool:
    try:
        return math.isfinite(float(x))
    except OverflowError:  # an integer beyond every float
        return False


@dataclass(frozen=True)
class Distribution:
    """One of uniform(a, b), loguniform(a, b), normal(mean, std), choice(v1, v2, ...), int(a, b)."""

    kind: str
    args: tuple[Any, ...]

    @classmethod
    def parse(cls, text: str, where: str) -> Distribution:
        """Read a distribution written as in ``--vary``; raise ScenarioError saying what to write."""
        call = _call(text)
        if call is None or call[0] not in DISTRIBUTIONS or call[2]:
            raise ScenarioError(f"{where}: {short(text)} is not a distribution; write one of uniform(a, b), "
                                "loguniform(a, b), normal(mean, std), choice(v1, v2, ...), int(a, b)")
        kind, raw = call[0], call[1]
        args = tuple(_yaml_value(a, where) for a in raw)
        if kind == "choice":
            if not args:
                raise ScenarioError(f"{where}: choice() needs at least one value")
            return cls(kind, args)
        if len(args) != 2 or not all(isinstance(a, int | float) and not isinstance(a, bool) for a in args):
            raise ScenarioError(f"{where}: {kind}() takes two numbers, got {short(text)}")
        a, b = args
        if not all(map(_finite, args)) or not math.isfinite(float(b) - float(a)):
            raise ScenarioError(f"{where}: {kind}() needs finite bounds whose difference is finite too, got "
                                f"{short(text)}; sampled values must be numbers a scenario can take")
        if kind == "int" and not all(isinstance(x, int) and abs(x) < 2**63 for x in args):
            raise ScenarioError(f"{where}: int(a, b) takes two whole numbers of magnitude below 2**63, "
                                f"got {short(text)}")
        if kind == "normal" and b < 0:
            raise ScenarioError(f"{where}: normal(mean, std) needs std >= 0, got {b}")
        if kind != "normal" and b < a:
            raise ScenarioError(f"{where}: {kind}(a, b) needs a <= b, got {short(text)}")
        if kind == "loguniform" and a <= 0:
            raise ScenarioError(f"{where}: loguniform(a, b) needs 0 < a, got {a}")
        return cls(kind, args)

    def probes(self, ends: bool = False) -> list[Any]:
        """Values every scenario key it varies must accept: each value an int() or a choice() can take,
        the middle of a continuous one (a bound itself may be out of range: uniform(0, 1) of a positive key),
        and with ``ends`` both ends of a range too (a search reaches them)."""
        a = self.args
        if self.kind == "choice":
            return [copy.deepcopy(v) for v in a]
        if self.kind == "int":
            return list(dict.fromkeys(a))
        if self.kind == "loguniform":
            middle = float(math.sqrt(a[0]) * math.sqrt(a[1]))
        else:
            middle = float(a[0]) if self.kind == "normal" else float(a[0] / 2 + a[1] / 2)
        return list(dict.fromkeys([float(a[0]), middle, float(a[1])])) if ends and self.kind != "normal" else [middle]

    def from_unit(self, u: float) -> Any:
        """The value at ``u`` in [0, 1] of the range (a search's coordinate): uniform and int linear, loguniform
        linear in log, choice the k-th of k values; normal() has no range."""
        a, u = self.args, min(max(float(u), 0.0), 1.0)
        if self.kind == "uniform":
            return float(a[0] + u * (a[1] - a[0]))
        if self.kind == "loguniform":
            return float(math.exp(math.log(a[0]) + u * (math.log(a[1]) - math.log(a[0]))))
        if self.kind == "int":
            return int(a[0] + min(math.floor(u * (a[1] - a[0] + 1)), a[1] - a[0]))
        if self.kind == "choice":
            return copy.deepcopy(a[min(math.floor(u * len(a)), len(a) - 1)])
        raise ScenarioError("normal(mean, std) has no range to search; give uniform(a, b)")

    def draw(self, rng: np.random.Generator) -> Any:
        """One value (a plain Python value, so that it writes to YAML as written)."""
        a = self.args
        if self.kind == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if self.kind == "loguniform":
            return float(math.exp(rng.uniform(math.log(a[0]), math.log(a[1]))))
        if self.kind == "normal":
            return float(rng.normal(a[0], a[1]))
        if self.kind == "int":
            return int(rng.integers(a[0], a[1], endpoint=True))
        return copy.deepcopy(a[int(rng.integers(len(a)))])


@dataclass(frozen=True)
class Variation:
    """``KEY=DISTRIBUTION`` (any scenario key path), ``seed`` (new random initial attitudes and estimates)
    or ``graph=random_digraph(n_leader=K[, extra_cycles=M])`` (K, M numbers or distributions)."""

    text: str
    key: str
    dist: Distribution | None = None
    graph_args: Mapping[str, Distribution | int] = field(default_factory=dict)

    @classmethod
    def parse(cls, text: str) -> Variation:
        """Read one ``--vary`` item."""
        where = f"--vary {cut(text)}"
        if text.strip() == "seed":
            return cls(text, "seed", Distribution("int", (0, 2**31 - 1)))
        if "=" not in text:
            raise ScenarioError(f"{where}: expected KEY=DISTRIBUTION, 'seed' or 'graph=random_digraph(n_leader=K)'")
        key, spec = (p.strip() for p in text.split("=", 1))
        if key != "graph":
            return cls(text, key, Distribution.parse(spec, where))
        call = _call(spec)
        if call is None or call[0] != "random_digraph" or call[1] or "n_leader" not in call[2]:
            raise ScenarioError(f"{where}: the graph varies as graph=random_digraph(n_leader=K[, extra_cycles=M])")
        unknown = set(call[2]) - {"n_leader", "extra_cycles"}
        if unknown:
            raise ScenarioError(f"{where}: random_digraph() has no argument '{sorted(unknown)[0]}' "
                                "(it takes n_leader and extra_cycles)")
        args: dict[str, Distribution | int] = {}
        for name, value in call[2].items():
            fixed = _yaml_value(value, where)
            if isinstance(fixed, int) and not isinstance(fixed, bool):
                args[name] = fixed
            else:
                args[name] = Distribution.parse(value, f"{where}: {name}")
        return cls(text, "graph", graph_args=args)

    def apply(self, raw: dict, rng: np.random.Generator) -> dict[str, Any]:
        """Draw this variation into the raw scenario; returns the drawn values by column name."""
        if self.key != "graph":
            value = self.dist.draw(rng)
            set_path(raw, f"{self.key}={json.dumps(value)}")  # JSON is YAML: the --set path rules apply
            return {self.key: value}
        drawn = {k: (v.draw(rng) if isinstance(v, Distribution) else v) for k, v in self.graph_args.items()}
        n = int(raw["spacecraft"]["count"])
        old = raw.get("graph") or {}
        try:
            neighbors = random_balanced_digraph(n, int(drawn["n_leader"]), rng, int(drawn.get("extra_cycles", 0)))
        except GraphError as exc:
            raise ScenarioError(f"--vary {self.text}: {exc}") from None
        raw["graph"] = ({"neighbors": neighbors, "formation": old["formation"]} if old.get("formation")
                        else {"neighbors": neighbors, "offsets": _remap_offsets(old, neighbors, n)})
        text = " ".join(f"{i}:{','.join(map(str, js))}" for i, js in neighbors.items())
        return {"graph": text, **{f"graph.{k}": v for k, v in drawn.items()}}


def _remap_offsets(old: Mapping[str, Any], neighbors: Mapping[int, list[int]], n: int) -> dict[str, list[float]]:
    """Keep the base formation on a new graph: c_ij = c_i - c_j, c_i0 = c_i from the base's c_i (eq. 5)."""
    if not old.get("offsets"):
        return {}
    offsets = {tuple(int(p) for p in str(k).split(",")): v for k, v in old["offsets"].items()}
    c = Graph.from_neighbors({int(i): js for i, js in old["neighbors"].items()}, n, offsets).formation_offsets()
    return {f"{i},{j}": v for (i, j), v in formation_edge_offsets(c, neighbors).items()}


def check_variations(base: Mapping[str, Any], vary: Sequence[Variation], ends: bool = False) -> None:
    """Refuse, naming it, a variation whose key the base scenario refuses (an unknown key, a value out of
    its range: see ``Distribution.probes``; ``ends``: both ends of a range too, which a search reaches), so
    that a study never runs its samples only to record them all as errors."""
    for v in vary:
        if v.dist is None or v.key == "seed":
            continue  # a graph is drawn from its own checked arguments
        probes = v.dist.probes(ends)
        for value in probes:
            raw = copy.deepcopy(dict(base))
            try:
                set_path(raw, f"{v.key}={json.dumps(value)}")
            except ScenarioError as exc:
                raise ScenarioError(f"--vary {cut(v.text)}: {exc}") from None
            accepted(raw, base["name"], f"--vary {cut(v.text)}" + (f": at {short(value)}" if len(probes) > 1 else ""))


def accepted(raw: dict, name: str, where: str) -> None:
    """A ScenarioError naming ``where`` unless ``raw`` (named ``name``) is a valid scenario."""
    raw["name"] = name
    try:
        scenario_from_dict(raw)  # as a worker reads each sample
    except ScenarioError as exc:
        raise ScenarioError(f"{where}: {exc}") from None


def check_memory(raws: Sequence[Mapping[str, Any]], workers: int) -> None:
    """Refuse (ResourceError) a study whose runs, ``workers`` at once, could not allocate their series: a
    run keeps them in memory (``raws`` stand for the study's runs)."""
    budget.check_held([budget.estimate(scenario_from_dict(dict(r)), "fast", False, in_memory=True) for r in raws],
                      max(1, workers), "--workers, duration, log_rate")


# --- one run, in a worker -------------------------------------------------------------------------
Judge = Callable[[Scenario, Any], dict[str, Any]]


def run_sample(raw: dict, judge: Judge | None = None) -> dict[str, Any]:
    """Validate and simulate one sample; never raises for a sample that goes wrong: the row's ``status``
    (one of STATUSES) and ``error`` say what happened, and ``judge(scn, result)`` adds the study's own
    figures of a run that simulated. Meant for a study's worker, where Ctrl-C is the driver's."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ray worker too: a KeyboardInterrupt is the controller's
    try:
        scn = scenario_from_dict(raw)
        result = simulate(scn, quiet=True)
        row = {"status": result.status, "error": result.message or None}
        if result.status == "interrupted":
            row.update(status="error", error="the controller stopped the run by raising KeyboardInterrupt "
                       f"({result.message}); in a study no Ctrl-C reaches a sample")
        row.update(judge(scn, result) if judge is not None else {})
    except Exception as exc:  # an invalid sample or a crash in its set-up: recorded, the study goes on
        row = {"status": "error", "error": f"{type(exc).__name__}: {exc}"}
    # A SystemExit or KeyboardInterrupt that a controller raises ends its run as an error inside simulate; one
    # that reaches here is the worker's own (Ray turns the SIGTERM of a stopping cluster into SystemExit), an
    # infrastructure failure that must leave the sample unrecorded for the backend to retry or a resume to run.
    row["wall_time_s"] = time.perf_counter() - wall0
    row["cpu_time_s"] = time.process_time() - cpu0  # what the run costs, whatever else shares the machine
    return row


# --- the driver -----------------------------------------------------------------------------------
class Progress:
    """Runs done / total, how many did not complete, rate and ETA on stderr, at most every ``every`` s."""

    def __init__(self, total: int, done: int, quiet: bool, every: float = 2.0, what: str = "runs") -> None:
        self.total, self.done, self.quiet, self.every, self.what = total, done, quiet, every, what
        self.failed = self.new = 0
        self.shown = -1  # runs done at the last line shown
        self.start = self.last = time.perf_counter()

    def __call__(self, row: dict[str, Any] | None = None, final: bool = False, note: str = "") -> None:
        if row is not None:
            self.done += 1
            self.new += 1
            self.failed += row["status"] != "completed"
        now = time.perf_counter()
        if self.quiet or (now - self.last < self.every if not final else self.done == self.shown):
            return
        self.last, self.shown = now, self.done
        rate = self.new / (now - self.start) if now > self.start else 0.0
        eta = f"{(self.total - self.done) / rate:6.0f} s" if rate > 0 else "     ? s"
        end = "\n" if final or not sys.stderr.isatty() else "\r"
        sys.stderr.write(f"  {self.done:5d} / {self.total} {self.what} ({self.failed} not completed), "
                         f"{rate:6.3f} {self.what}/s, ETA {eta}{note}{end}")
        sys.stderr.flush()


# --- study files ----------------------------------------------------------------------------------
def is_study_file(path: Path) -> bool:
    """Whether ``path`` holds a study's file (a mapping with ``scenario``), not a scenario."""
    try:
        data = parse_yaml(read_text(path), str(path))
    except ScenarioError:
        return False  # load_scenario reports the problem
    return isinstance(data, dict) and "scenario" in data


def study_base(path: Path, scenario: Any, fixed: Sequence[str]) -> dict:
    """The base scenario of a study file at ``path``: ``scenario`` a path relative to it or an inline mapping,
    with the ``fixed`` overrides applied, validated."""
    if isinstance(scenario, str):
        return dict(load_scenario(path.parent / scenario, fixed).raw)
    raw = copy.deepcopy(scenario)
    for assignment in fixed:
        set_path(raw, assignment)
    return dict(scenario_from_dict(raw, path.resolve().parent).raw)


# --- resuming -------------------------------------------------------------------------------------
PROVENANCE_KEYS = ("provenance", "earlier_provenance")


def open_record(out: Path, record: Path, definition: Mapping[str, Any], what: str,
                free: Sequence[str] = ()) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """The record a study writes about itself (``record`` in ``out``: its definition and what produced it)
    and the earlier one, if this resumes a study. A folder that holds something else, or another study
    (its definition differs beyond the ``free`` keys, e.g. a larger sample count), is refused."""
    check_folder(out)
    if not record.exists() and out.is_dir() and any(p.name != LOCK_FILE for p in out.iterdir()):
        raise PPCError(f"--out: {out} holds files but no {record.name}, so it is not a {what}'s folder; a {what} "
                       "writes only into a new folder or its own (to resume): choose another --out")
    mine = {**json.loads(json.dumps(dict(definition))), "provenance": provenance()}  # as it reads back
    if not record.exists():
        return mine, None
    old = read_json(record)

    def part(r: Mapping[str, Any]) -> dict[str, Any]:  # the definition's keys only: a record holds results too
        return {k: r.get(k) for k in mine if k not in (*free, *PROVENANCE_KEYS)}

    if part(old) != part(mine):
        more = "".join(f", or more --{k}" for k in free)
        raise PPCError(f"--out: {out} holds a different {what}; choose another --out (the same command{more}, "
                       "resumes it)")
    # A resumed study keeps what produced its earlier runs.
    earlier = old.get("earlier_provenance", []) + ([old["provenance"]] if "provenance" in old else [])
    if earlier:
        mine["earlier_provenance"] = earlier
    return mine, old

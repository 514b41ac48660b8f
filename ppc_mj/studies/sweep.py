"""Monte Carlo sweeps: many seeded variations of one scenario, run on a process pool or a Ray cluster.

Sample k of a sweep draws variation v from ``default_rng([sweep seed, k, v])`` only, so the sample
list depends on neither the backend nor the worker order, and adding a variation does not change the
values the others draw. When a sample has run it is written out as a full scenario
(``DIR/samples/<id>/scenario.yaml``, rerunnable with ``ppc-mj run``) and its outcome atomically to
``DIR/samples/<id>/result.json``, so an interrupted sweep restarted with the same command runs only what
is missing. ``DIR/results.parquet`` (or ``results.csv`` without pyarrow) holds one row per
run, ``DIR/summary.json`` the certification figures and ``DIR/sweep.json`` the definition and
what produced it (``provenance``; a resumed sweep keeps the earlier ones in ``earlier_provenance``).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import re
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..api import load_scenario, scenario_from_dict, simulate
from ..errors import EXIT_EARLY, EXIT_INTERRUPTED, EXIT_LEFT_ENVELOPE, EXIT_OK, GraphError, PPCError, ScenarioError
from ..maths.formation import formation_edge_offsets
from ..maths.graph import Graph, random_balanced_digraph
from ..metrics import evaluate
from ..outputs import budget
from ..outputs.files import LOCK_FILE, RUNS, atomic_write_bytes, check_folder, read_json, run_lock, write_json
from ..provenance import provenance
from ..scenario import schema
from ..scenario.fields import cut, is_float, join, parse_yaml, read_text, set_path, short, validate
from .sweep_backends import run_local, run_ray

DISTRIBUTIONS = ("uniform", "loguniform", "normal", "choice", "int")
QUANTILES = (0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)
OUTCOMES = ("max_abs_xi", "settling_time", "max_abs_u_B", "max_norm_u_B", "consensus_spread", "parameter_error",
            "estimate_convergence_time", "estimate_convergence_time_elementwise", "final_max_abs_error")
COLUMNS = ("run_id", "sample", "variant", "status", "envelope_respected", *OUTCOMES, "first_violation_time",
           "end_time", "sigma_min", "required_control_rate_hz", "wall_time_s", "cpu_time_s", "error")
BACKENDS = ("local", "ray")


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

    def probes(self) -> list[Any]:
        """Values every scenario key it varies must accept: each value an int() or a choice() can take,
        the middle of a continuous one (a bound itself may be out of range: uniform(0, 1) of a positive key)."""
        a = self.args
        if self.kind == "choice":
            return [copy.deepcopy(v) for v in a]
        if self.kind == "int":
            return list(dict.fromkeys(a))
        if self.kind == "loguniform":
            return [float(math.sqrt(a[0]) * math.sqrt(a[1]))]
        return [float(a[0]) if self.kind == "normal" else float(a[0] / 2 + a[1] / 2)]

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


# --- the sweep definition -------------------------------------------------------------------------
@dataclass(frozen=True)
class Run:
    """One simulation of a sweep: sample index, variant and the full raw scenario."""

    run_id: str
    sample: int
    variant: str
    params: dict[str, Any]
    raw: dict


@dataclass(frozen=True)
class Sweep:
    """A base scenario, how many samples, the sweep seed, the variations and the variants
    (named override lists run on every sample: a paired comparison, e.g. gamma = 0 vs 1)."""

    base: dict
    samples: int
    seed: int
    vary: tuple[Variation, ...]
    variants: Mapping[str, tuple[str, ...]] = field(default_factory=lambda: {"": ()})
    source: str = ""

    def definition(self) -> dict[str, Any]:
        """What sweep.json records; the same definition gives the same runs."""
        return {"source": self.source, "samples": self.samples, "seed": self.seed,
                "vary": [v.text for v in self.vary], "variants": {k: list(v) for k, v in self.variants.items()},
                "base_scenario": self.base}

    def runs(self) -> list[Run]:
        """Every (sample, variant) run, in id order."""
        width = max(4, len(str(self.samples - 1)))
        order = sorted(range(len(self.vary)), key=lambda v: self.vary[v].key == "graph")  # graph needs the count
        out = []
        for k in range(self.samples):
            raw = copy.deepcopy(self.base)
            params: dict[str, Any] = {}
            for v in order:
                params.update(self.vary[v].apply(raw, np.random.default_rng([self.seed, k, v])))
            for name, overrides in self.variants.items():
                run_raw = copy.deepcopy(raw)
                for assignment in overrides:
                    set_path(run_raw, assignment)
                run_id = f"{k:0{width}d}" + (f"-{name}" if name else "")
                run_raw["name"] = f"{self.base['name']}-{run_id}"
                out.append(Run(run_id, k, name, params, run_raw))
        return out


def load_sweep(path: Path, overrides: Sequence[str] = ()) -> Sweep:
    """A sweep YAML file (``scenario:`` a path relative to it or an inline mapping, ``set``, ``samples``,
    ``seed``, ``vary``, ``variants``), validated against the sweep schema."""
    data = parse_yaml(read_text(path, "sweep file"), str(path))
    if not isinstance(data, dict) or "scenario" not in data:
        raise ScenarioError(f"{path}: a sweep file is a mapping with 'scenario' (a path or a mapping), 'samples', "
                            "'seed', 'vary' and optional 'set' and 'variants'")
    doc = validate(schema.Sweep, data, source=str(path))
    fixed = [*doc.set, *overrides]
    if isinstance(doc.scenario, str):
        base = dict(load_scenario(path.parent / doc.scenario, fixed).raw)
    else:
        raw = copy.deepcopy(doc.scenario)
        for assignment in fixed:
            set_path(raw, assignment)
        base = dict(scenario_from_dict(raw, path.resolve().parent).raw)
    return make_sweep(base, doc.samples, doc.seed, doc.vary, doc.variants, str(path))


def make_sweep(base: Mapping[str, Any], samples: Any, seed: Any, vary: Sequence[str],
               variants: Mapping[str, Sequence[str]] | None = None, source: str = "",
               variants_from: str = "variants") -> Sweep:
    """Validate a sweep's parts (the base scenario must already be valid) against the sweep schema, and
    each variation and variant against the base scenario, before any sample runs; ``samples``, ``seed`` or
    ``variants`` None (or no variants): the schema's default. ``variants_from`` names where the variants
    came from in a refusal (``variants`` of a sweep file, or ``--controllers``)."""
    given = {"samples": samples, "seed": seed,
             "variants": {k: list(v) for k, v in variants.items()} if variants else None}
    doc = validate(schema.Sweep, {"scenario": "-", "vary": list(vary),
                                  **{k: v for k, v in given.items() if v is not None}})
    sweep = Sweep(copy.deepcopy(dict(base)), doc.samples, doc.seed, tuple(Variation.parse(v) for v in doc.vary),
                  {k: tuple(v) for k, v in doc.variants.items()}, source)
    check_against_base(sweep, variants_from)
    return sweep


def check_against_base(sweep: Sweep, variants_from: str = "variants") -> None:
    """Refuse, naming it, a variation whose key the base scenario refuses (an unknown key, a value out of
    its range: see ``Distribution.probes``) and a variant whose overrides do (an unknown key, a controller
    that loads nothing), so that a sweep never runs its samples only to record them all as errors."""
    def accepted(raw: dict, where: str) -> None:
        raw["name"] = sweep.base["name"]
        try:
            scenario_from_dict(raw)  # as run_sample reads each sample
        except ScenarioError as exc:
            raise ScenarioError(f"{where}: {exc}") from None

    for v in sweep.vary:
        if v.dist is None or v.key == "seed":
            continue  # a graph is drawn from its own checked arguments
        for value in v.dist.probes():
            raw = copy.deepcopy(sweep.base)
            try:
                set_path(raw, f"{v.key}={json.dumps(value)}")
            except ScenarioError as exc:
                raise ScenarioError(f"--vary {cut(v.text)}: {exc}") from None
            accepted(raw, f"--vary {cut(v.text)}" + (f": at {short(value)}" if len(v.dist.probes()) > 1 else ""))
    for name, overrides in sweep.variants.items():
        if not overrides:
            continue
        raw = copy.deepcopy(sweep.base)
        for assignment in overrides:
            set_path(raw, assignment)
        named = overrides[0].partition("=")[2] if variants_from == "--controllers" else name  # its type, as typed
        accepted(raw, f"{variants_from} {cut(named)}" if variants_from.startswith("--") else join(variants_from, name))


# --- one run, in a worker -------------------------------------------------------------------------
def run_sample(raw: dict) -> dict[str, Any]:
    """Validate and simulate one sample; never raises for a sample that goes wrong (the row says so)."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        scn = scenario_from_dict(raw)
        result = simulate(scn, quiet=True)
        m = result.metrics
        row = {k: m.get(k) for k in ("status", *OUTCOMES, "first_violation_time", "end_time", "sigma_min",
                                     "required_control_rate_hz") if k != "settling_time"}
        completed = result.status == "completed"
        row.update(envelope_respected=bool(completed and not m["envelope_violated"]),
                   settling_time=evaluate(scn, result, result.extra["feasibility"], ["settling_time"])["settling_time"],
                   error=result.message or None)
    except Exception as exc:  # an invalid sample or a crash in its set-up: recorded, the sweep goes on
        row = {"status": "error", "envelope_respected": False, "error": f"{type(exc).__name__}: {exc}"}
    row["wall_time_s"] = time.perf_counter() - wall0
    row["cpu_time_s"] = time.process_time() - cpu0  # what the run costs, whatever else shares the machine
    return row


# --- the driver -----------------------------------------------------------------------------------
class SweepProgress:
    """Samples done / total, rate and ETA on stderr, at most every ``every`` seconds."""

    def __init__(self, total: int, done: int, quiet: bool, every: float = 2.0) -> None:
        self.total, self.done, self.quiet, self.every = total, done, quiet, every
        self.failed = self.new = 0
        self.shown = -1  # runs done at the last line shown
        self.start = self.last = time.perf_counter()

    def __call__(self, row: dict[str, Any] | None = None, final: bool = False) -> None:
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
        sys.stderr.write(f"  {self.done:5d} / {self.total} runs ({self.failed} not completed), "
                         f"{rate:6.3f} runs/s, ETA {eta}{end}")
        sys.stderr.flush()


@dataclass
class SweepReport:
    """What a sweep call did: runs in total, skipped (already done), run now, and its summary."""

    out: Path
    total: int
    skipped: int
    ran: int
    wall_time_s: float
    summary: dict[str, Any]


def _write_yaml(path: Path, data: Mapping[str, Any]) -> None:
    text = yaml.safe_dump(dict(data), sort_keys=False).encode()
    atomic_write_bytes(path, lambda fh: fh.write(text))


def run_sweep(sweep: Sweep, out: Path, backend: str = "local", workers: int = 2, address: str | None = None,
              quiet: bool = False) -> SweepReport:
    """Run (or resume) a sweep into ``out``; results and summary are written however it ends."""
    if backend not in BACKENDS:
        raise ScenarioError(f"--backend: '{backend}' is not one of {list(BACKENDS)}")
    definition = json.loads(json.dumps(sweep.definition()))  # as it reads back from sweep.json
    previous = out / "sweep.json"
    record = {**definition, "provenance": provenance()}
    check_folder(out)
    if not previous.exists() and out.is_dir() and any(p.name != LOCK_FILE for p in out.iterdir()):
        raise PPCError(f"--out: {out} holds files but no sweep.json, so it is not a sweep's folder; a sweep "
                       "writes only into a new folder or its own (to resume): choose another --out")
    if previous.exists():
        old = read_json(previous)
        if _definition_part(old) != _definition_part(definition):
            raise PPCError(f"--out: {out} holds a different sweep; choose another --out (the same command, or "
                           "more --samples, resumes it)")
        # A resumed sweep keeps what produced its earlier runs.
        earlier = old.get("earlier_provenance", []) + ([old["provenance"]] if "provenance" in old else [])
        if earlier:
            record["earlier_provenance"] = earlier
    write_json(previous, record)
    runs = sweep.runs()
    samples = out / "samples"
    todo = []
    for run in runs:
        if not (samples / run.run_id / "result.json").exists():
            todo.append((run.run_id, run.raw))
    by_id = {r.run_id: r for r in runs}
    progress = SweepProgress(len(runs), len(runs) - len(todo), quiet)
    if not quiet:
        print(f"sweep: {len(runs)} runs ({sweep.samples} samples x {len(sweep.variants)} variants), "
              f"{len(runs) - len(todo)} already done, backend {backend}"
              + (f" at {address}" if address else f" with {workers} workers"), file=sys.stderr)

    def on_result(run_id: str, row: dict[str, Any]) -> None:
        if row["status"] == "interrupted":
            return  # not an outcome: it runs again when the sweep resumes
        run = by_id[run_id]
        # A sample's folder is written when it has run (a study of 10^5 samples is not 10^5 folders up front).
        _write_yaml(samples / run_id / "scenario.yaml", run.raw)
        write_json(samples / run_id / "result.json",
                   {"run_id": run_id, "sample": run.sample, "variant": run.variant, "params": run.params, **row})
        progress(row)

    wall0 = time.perf_counter()
    try:
        if todo and backend == "local":
            run_local(run_sample, todo, workers, on_result)
        elif todo:
            run_ray(run_sample, todo, workers, on_result, address)
    finally:
        progress(final=True)
        summary = write_results(out, runs)
    return SweepReport(out, len(runs), len(runs) - len(todo), progress.new, time.perf_counter() - wall0, summary)


def _definition_part(record: Mapping[str, Any]) -> dict[str, Any]:
    """What must match for a sweep to resume: sweep.json without its sample count and provenance."""
    return {k: v for k, v in record.items() if k not in ("samples", "provenance", "earlier_provenance")}


# --- results --------------------------------------------------------------------------------------
def _param_columns(rows: Sequence[dict[str, Any]]) -> dict[str, list[Any]]:
    """One column per varied quantity: numbers stay numbers, anything else becomes text."""
    keys: dict[str, None] = {}
    for r in rows:
        keys.update(dict.fromkeys(r["params"]))
    cols = {}
    for k in keys:
        values = [r["params"].get(k) for r in rows]
        numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values if v is not None)
        cols[k] = values if numeric else [None if v is None else v if isinstance(v, str) else json.dumps(v)
                                          for v in values]
    return cols


def collect(out: Path, runs: Iterable[Run]) -> list[dict[str, Any]]:
    """The finished runs' rows, in id order (unfinished ones are left out)."""
    rows = []
    for run in runs:
        path = out / "samples" / run.run_id / "result.json"
        if path.exists():
            rows.append(read_json(path))
    return rows


def write_results(out: Path, runs: Sequence[Run]) -> dict[str, Any]:
    """results.parquet (results.csv without pyarrow) and summary.json from the finished runs."""
    rows = collect(out, runs)
    table = {c: [r.get(c) for r in rows] for c in COLUMNS[:3]}
    table.update(_param_columns(rows))
    table.update({c: [r.get(c) for r in rows] for c in COLUMNS[3:]})
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        _write_csv(out / "results.csv", table)
    else:
        atomic_write_bytes(out / "results.parquet", lambda fh: pq.write_table(pa.table(table), fh), ".parquet")
    summary = summarize(rows, len(runs))
    write_json(out / "summary.json", summary)
    return summary


def _write_csv(path: Path, table: Mapping[str, list[Any]]) -> None:
    import csv
    import io

    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(table)
    writer.writerows(zip(*table.values(), strict=True))
    data = buf.getvalue().encode()
    atomic_write_bytes(path, lambda fh: fh.write(data))


def read_results(out: Path) -> dict[str, list[Any]]:
    """The results table of a sweep folder as columns (from Parquet or CSV)."""
    if (out / "results.parquet").exists():
        import pyarrow.parquet as pq

        return pq.read_table(out / "results.parquet").to_pydict()
    import csv

    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    return {name: _csv_column(name, [r[k] for r in rows[1:]]) for k, name in enumerate(rows[0])}


def _csv_column(name: str, texts: list[str]) -> list[Any]:
    """Typed values of one CSV column: text columns stay text, others become bools or numbers when all
    of their values do (empty = missing)."""
    values = [None if t == "" else t for t in texts]
    present = [v for v in values if v is not None]
    if name in ("run_id", "variant", "status", "error"):
        return values
    if present and all(v in ("True", "False") for v in present):
        return [None if v is None else v == "True" for v in values]
    try:
        return [None if v is None else float(v) for v in values]
    except ValueError:
        return values


def failure_rate_bound(failures: int, n: int, confidence: float = 0.95) -> float | None:
    """One-sided Clopper-Pearson upper bound on the failure probability after ``failures`` in ``n`` runs:
    the p at which seeing at most ``failures`` has probability 1 - confidence (bisection on the binomial CDF)."""
    if n == 0:
        return None
    if failures >= n:
        return 1.0

    def cdf(p: float) -> float:
        return sum(math.comb(n, k) * p**k * (1.0 - p) ** (n - k) for k in range(failures + 1))

    lo, hi = failures / n, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cdf(mid) > 1.0 - confidence else (lo, mid)
    return hi


def summarize(rows: Sequence[dict[str, Any]], total: int) -> dict[str, Any]:
    """Per variant: outcome counts, fraction with the envelope respected (of the runs that simulated),
    the worst case (largest max |xi|) and quantiles of every outcome."""
    out: dict[str, Any] = {"runs": total, "finished": len(rows), "variants": {}}
    for variant in dict.fromkeys(r["variant"] for r in rows):
        group = [r for r in rows if r["variant"] == variant]
        status = {s: sum(r["status"] == s for r in group) for s in dict.fromkeys(r["status"] for r in group)}
        simulated = [r for r in group if r["status"] != "error"]
        respected = sum(bool(r["envelope_respected"]) for r in simulated)
        worst = max(simulated, key=lambda r: r.get("max_abs_xi") or 0.0, default=None)
        quantiles = {}
        for k in OUTCOMES:
            values = np.array([r[k] for r in simulated if r.get(k) is not None], dtype=float)
            quantiles[k] = {"n": len(values), **({f"q{round(100 * q):02d}": float(np.quantile(values, q))
                                                   for q in QUANTILES} if len(values) else {})}
        out["variants"][variant] = {
            "runs": len(group),
            "status": status,
            "simulated": len(simulated),
            "envelope_respected": respected,
            "fraction_envelope_respected": respected / len(simulated) if simulated else None,
            "breach_rate_upper_95": failure_rate_bound(len(simulated) - respected, len(simulated)),
            "worst_case": None if worst is None else {k: worst.get(k) for k in
                                                      ("run_id", "status", "max_abs_xi", "params", "error")},
            "not_completed": [{"run_id": r["run_id"], "status": r["status"], "error": r.get("error")}
                              for r in group if r["status"] != "completed"][:50],
            "quantiles": quantiles,
        }
    return out


LABELS = {"max_abs_xi": "max |ξ| (envelope at 1)", "settling_time": "settling time into ρ∞ [s]",
          "max_abs_u_B": "max |u_B| [N·m]", "max_norm_u_B": "max ‖u_B‖ [N·m]",
          "consensus_spread": "final consensus spread ‖θ̂_i − θ̂_l‖",
          "parameter_error": "final parameter error ‖θ̂_i − θ‖/‖θ‖",
          "estimate_convergence_time": "‖θ̂_i − θ‖/‖θ‖ within 5 % after [s]",
          "estimate_convergence_time_elementwise": "every θ̂_ik within 5 % after [s]",
          "final_max_abs_error": "final max |e|"}
LOG_AXES = ("max_abs_u_B", "max_norm_u_B", "parameter_error", "consensus_spread", "final_max_abs_error")


def plot_sweep(out: str | Path) -> list[Path]:
    """DIR/figures/: the empirical distribution of every outcome (one curve per variant; a curve ending
    below 1 means the rest never got there, e.g. estimates that did not converge), and max |xi| against
    each numeric varied parameter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    table = read_results(out)
    variants = list(dict.fromkeys(table["variant"]))
    summary = read_json(out / "summary.json")
    title = "; ".join(f"{v or 'all'}: {s['envelope_respected']}/{s['simulated']} kept the envelope"
                      for v, s in summary["variants"].items())
    fig, axes = plt.subplots(3, 3, figsize=(15, 10), constrained_layout=True)
    for ax, key in zip(axes.flat, OUTCOMES, strict=True):
        column = table.get(key) or [None] * len(table["variant"])  # absent from older results
        drawn = False
        for c, variant in enumerate(variants):
            mine = [v for v, g in zip(column, table["variant"], strict=True) if g == variant]
            values = np.sort([v for v in mine if v is not None and math.isfinite(v)])
            drawn |= len(values) > 0  # a variant with none still gets its legend entry (0/n)
            ax.step(values, np.arange(1, len(values) + 1) / len(mine), where="post", color=f"C{c}",
                    label=f"{variant or 'all'} ({len(values)}/{len(mine)})")
        if key == "max_abs_xi":
            ax.axvline(1.0, color="k", ls="--", lw=1)
        if key in LOG_AXES:
            ax.set_xscale("log")
        ax.set(xlabel=LABELS[key], ylabel="fraction of runs", ylim=(0, 1.02))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
        if not drawn:
            why = "no run got there within its horizon" if key in table else "not in these results"
            ax.text(0.5, 0.5, why, transform=ax.transAxes, ha="center")
    fig.suptitle(f"{out.name}: {title}")
    paths = [out / "figures" / "sweep_distributions.png"]
    paths[0].parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(paths[0], dpi=110)
    plt.close(fig)
    names = list(table)
    varied = names[names.index("variant") + 1:names.index("status")]  # where write_results puts them
    params = [k for k in varied if k != "seed"
              and all(isinstance(v, int | float) and not isinstance(v, bool) for v in table[k] if v is not None)]
    if params:
        fig, axes = plt.subplots(1, len(params), figsize=(4.5 * len(params), 4), constrained_layout=True,
                                 squeeze=False)
        ok = np.array(table["envelope_respected"], dtype=bool)
        xi = np.array([np.nan if v is None else v for v in table["max_abs_xi"]], dtype=float)
        for ax, key in zip(axes[0], params, strict=True):
            x = np.array([np.nan if v is None else v for v in table[key]], dtype=float)
            ax.scatter(x[ok], xi[ok], s=10, label="envelope kept")
            ax.scatter(x[~ok], np.minimum(np.nan_to_num(xi[~ok], nan=1.0), 1.5), s=18, marker="x", color="C3",
                       label="not kept / failed")
            ax.axhline(1.0, color="k", ls="--", lw=1)
            ax.set(xlabel=key, ylabel="max |ξ|")
            ax.grid(alpha=0.3)
        axes[0][0].legend(fontsize=8)
        fig.suptitle(f"{out.name}: max |ξ| against the varied parameters")
        paths.append(out / "figures" / "sweep_parameters.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths


# --- command line ---------------------------------------------------------------------------------
def _is_sweep_file(path: Path) -> bool:
    try:
        data = parse_yaml(read_text(path), str(path))
    except ScenarioError:
        return False  # load_scenario reports the problem
    return isinstance(data, dict) and "scenario" in data


def sweep_from_args(args: argparse.Namespace) -> Sweep:
    """The sweep a command line names: a sweep file with command-line additions, or a scenario file."""
    if args.samples is not None:
        schema.samples_option(args.samples)
    overrides = list(args.overrides) + ([f"duration={args.duration!r}"] if args.duration is not None else [])
    if _is_sweep_file(args.spec):
        sweep = load_sweep(args.spec, overrides)
        return make_sweep(sweep.base, sweep.samples if args.samples is None else args.samples,
                          sweep.seed if args.seed is None else args.seed,
                          [v.text for v in sweep.vary] + list(args.vary),
                          _controller_variants(args.controllers, sweep.base) or sweep.variants, sweep.source,
                          "--controllers" if args.controllers else "variants")
    base = dict(load_scenario(args.spec, overrides).raw)
    return make_sweep(base, args.samples, args.seed, args.vary, _controller_variants(args.controllers, base),
                      str(args.spec), "--controllers")


def _controller_variants(controllers: Sequence[str] | None,
                         base: Mapping[str, Any]) -> dict[str, tuple[str, ...]] | None:
    """One variant per controller type; a type other than the base scenario's runs at its default gains and
    preferred backend (the base's backend may not be one of its)."""
    if not controllers:
        return None
    own = base["controller"]["type"]
    return {_variant_name(c): (f"controller.type={c}",) + (() if c == own else ("controller.gains={}",
                                                                                  "controller.backend="))
            for c in controllers}


def _variant_name(controller: str) -> str:
    """A folder-safe variant name for a controller type (a file or module reference keeps its class name)."""
    return re.sub(r"[^A-Za-z0-9_.+-]", "_", controller.rpartition(":")[2] if ":" in controller else controller)


def check_memory(sweep: Sweep, workers: int) -> None:
    """Refuse (ResourceError) a sweep whose samples, ``workers`` at once, could not allocate their series: a
    sample keeps them in memory (sample 0 of each variant stands for the others)."""
    first = dataclasses.replace(sweep, samples=1).runs()
    budget.check_held([budget.estimate(scenario_from_dict(r.raw), "fast", False, in_memory=True) for r in first],
                      max(1, min(workers, len(first) * sweep.samples)), "--workers, duration, log_rate")


def cmd_sweep(args: argparse.Namespace) -> int:
    sweep = sweep_from_args(args)
    check_memory(sweep, 1 if args.backend == "ray" and args.address else args.workers)
    out = args.out or RUNS / "sweeps" / (args.spec.stem if _is_sweep_file(args.spec) else sweep.base["name"])
    check_folder(out)  # before the lock makes the folder
    try:
        with run_lock(out):  # a second sweep into the same folder is refused while this one runs
            report = run_sweep(sweep, out, args.backend, args.workers, args.address, args.quiet)
    except KeyboardInterrupt:
        print(f"interrupted: the finished runs are in {out}/; rerun the same command to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    for variant, s in report.summary["variants"].items():
        worst = s["worst_case"] or {}
        frac = s["fraction_envelope_respected"]
        print(f"{variant or 'all'}: {s['envelope_respected']}/{s['simulated']} runs kept the envelope"
              + (f" ({100 * frac:.1f} %, breach rate < {100 * s['breach_rate_upper_95']:.2g} % at 95 %)"
                 if frac is not None else "")
              + f"; status {s['status']}; worst max |xi| {worst.get('max_abs_xi', float('nan')):.4f} "
              f"(run {worst.get('run_id')})")
    print(f"{report.ran} runs now, {report.skipped} already done, wall {report.wall_time_s:.1f} s"
          + (f" ({report.ran / report.wall_time_s:.3f} runs/s)" if report.ran and report.wall_time_s > 0 else ""))
    print(f"results in {out}/")
    errors = sum(s["status"].get("error", 0) for s in report.summary["variants"].values())
    left = sum(s["simulated"] - s["envelope_respected"] for s in report.summary["variants"].values())
    if args.require_envelope and left and not errors:
        print(f"error: --require-envelope: {left} run(s) left the envelope (the rows of the results table with "
              "envelope_respected false)", file=sys.stderr)
        return EXIT_LEFT_ENVELOPE
    return EXIT_EARLY if errors else EXIT_OK


def register(subparsers: Any) -> None:
    """Add ``ppc-mj sweep``."""
    import os

    p = subparsers.add_parser("sweep", help="Monte Carlo sweep of a scenario on a process pool or Ray")
    p.add_argument("spec", type=Path, help="a sweep YAML file (see scenarios/sweeps/) or a scenario YAML file")
    p.add_argument("--samples", type=int, help="number of samples (default: the sweep file's, or 1; at most "
                   f"{schema.MAX_SAMPLES})")
    p.add_argument("--seed", type=int, help="sweep seed (default: the sweep file's, or 0)")
    p.add_argument("--vary", action="append", default=[], metavar="KEY=DISTRIBUTION",
                   help="vary a scenario key: uniform(a,b), loguniform(a,b), normal(m,s), choice(a,b,...), "
                        "int(a,b); 'seed' (new initial attitudes and estimates); "
                        "graph=random_digraph(n_leader=K[,extra_cycles=M])")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="fixed override of the base scenario (value in YAML)")
    p.add_argument("--duration", type=float, help="override the simulated duration [s]")
    p.add_argument("--controllers", nargs="+", metavar="TYPE",
                   help="run every sample with each controller type (registered or path/to/file.py:Class; a type "
                   "other than the scenario's at its default gains)")
    p.add_argument("--backend", choices=BACKENDS, default="local", help="local process pool (default) or ray")
    p.add_argument("--address", help="Ray cluster address (default: start a local Ray for the sweep)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="worker processes / local Ray CPUs")
    p.add_argument("--out", type=Path, help="output folder (default runs/sweeps/<name>/); rerun to resume")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_sweep)

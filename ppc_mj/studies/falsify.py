"""Falsification: search the scenario space for where a controller breaks its requirement.

A guarantee for every admissible start is broken by the one case nobody sampled. ``ppc-mj falsify`` minimises
a requirement's robustness (``studies.requirements``: by default 1 - max |xi| from the referee's truth) over
a box of scenario values given as the sweep's ``--vary`` distributions (a uniform range is the box's side;
loguniform is searched in log, int and choice by index). The search runs in batches on the sweep's backends:

- ``cmaes`` (default): CMA-ES from the ``cma`` package (Hansen's pycma) in the unit cube of the box, with
  its bound transform, started at a seeded random point with step 0.3 and its default population;
- ``random``: the same budget drawn uniformly from the box (evaluation k from ``default_rng([seed, k])``),
  the baseline every report compares with.

It stops at the first violation (robustness <= 0) unless told to go on (``--continue``), or at the budget.
An evaluation whose run errored, or diverged without having left the envelope, has no robustness: it keeps
its status and reason, and the optimiser is told a value worse than any seen (so that it moves away),
never a robustness. ``--repeat R`` runs R seeds (seed, seed + 1, ...) of the method and of ``random`` and
reports, per method, the falsification rate and the median and quartiles of the simulations to falsify
(ARCH-COMP's report). Wording: a search that finds nothing has "not falsified within N simulations"; it
has not verified anything.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from ..api import load_scenario, scenario_from_dict, simulate
from ..errors import (
    EXIT_CHECK_FAILED,
    EXIT_EARLY,
    EXIT_INCOMPLETE,
    EXIT_INTERRUPTED,
    EXIT_OK,
    InfrastructureError,
    PPCError,
    ScenarioError,
)
from ..outputs.files import RUNS, check_folder, read_json, run_lock, write_json
from ..scenario import schema
from ..scenario.build import Scenario
from ..scenario.fields import parse_yaml, read_text, set_path, validate
from .backends import BACKENDS, RESUME_HINT, open_backend
from .requirements import Requirement
from .sampling import (
    Progress,
    Variation,
    check_memory,
    check_variations,
    is_study_file,
    open_record,
    run_sample,
    study_base,
)

METHODS = schema.FALSIFY_METHODS
SIGMA0 = 0.3  # CMA-ES's initial step in the unit cube (a third of the box's side)
RESULT_FILE = "falsification.json"
REPEATS_FILE = "repeats.json"
QUARTILES = (0.25, 0.5, 0.75)


# --- the search space -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Search:
    """One falsification: the base scenario, the box (variations with a range), the budget of simulations,
    the seed, the method and the requirement; ``go_on``: past the first violation, to the budget."""

    base: dict
    vary: tuple[Variation, ...]
    budget: int
    seed: int
    method: str = "cmaes"
    requirement: Requirement = field(default_factory=Requirement)
    go_on: bool = False
    source: str = ""

    def definition(self) -> dict[str, Any]:
        """What falsification.json records; the same definition gives the same search."""
        return {"source": self.source, "method": self.method, "budget": self.budget, "seed": self.seed,
                "continue_after_violation": self.go_on, "requirement": self.requirement.name,
                "vary": [v.text for v in self.vary], "base_scenario": self.base}

    @property
    def dimensions(self) -> int:
        return len(self.vary)

    def point(self, u: Sequence[float]) -> tuple[dict[str, Any], dict]:
        """The drawn values and the full raw scenario at unit coordinates ``u`` (one per variation)."""
        raw = unshared(self.base)
        values = {}
        for v, x in zip(self.vary, u, strict=True):
            values[v.key] = v.dist.from_unit(float(x))
            set_path(raw, f"{v.key}={json.dumps(values[v.key])}")  # JSON is YAML: the --set path rules apply
        return values, raw


def make_search(base: Mapping[str, Any], vary: Sequence[str], budget: Any, seed: Any, method: str = "cmaes",
                requirement: str | None = None, go_on: bool = False, source: str = "") -> Search:
    """Validate a falsification's parts against the schema and the base scenario (both ends of every range
    too: a search reaches them), the budget cap and the requirement, before any run."""
    doc = validate(schema.Falsification, {"scenario": "-", "vary": list(vary), "budget": budget, "seed": seed,
                                          "method": method, "requirement": requirement,
                                          "continue_after_violation": go_on})
    if not doc.vary:
        raise ScenarioError("--vary: a falsification needs at least one KEY=DISTRIBUTION to search over")
    variations = tuple(Variation.parse(v) for v in doc.vary)
    for v in variations:
        if v.key == "graph" or v.dist is None or v.dist.kind == "normal":
            raise ScenarioError(f"--vary {v.text}: a search needs a range: uniform(a, b), loguniform(a, b), "
                                "int(a, b) or choice(...) (normal() and random graphs are a sweep's)")
    check_variations(base, variations, ends=True)
    req = Requirement(doc.requirement)
    req.check()
    return Search(copy.deepcopy(dict(base)), variations, doc.budget, doc.seed, doc.method, req,
                  doc.continue_after_violation, source)


def unshared(o: Any) -> Any:
    """A copy of a scenario mapping in which no two places share a list or mapping (YAML aliases, a list of
    one row repeated): setting one key path then sets that place only."""
    if isinstance(o, dict):
        return {k: unshared(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [unshared(v) for v in o]
    return copy.deepcopy(o)


# --- the optimisers ---------------------------------------------------------------------------------
class RandomSearch:
    """Evaluation k at ``default_rng([seed, k]).random(d)``: uniform in the box, the same points whatever
    came before (as a sweep's samples)."""

    def __init__(self, d: int, seed: int, batch: int) -> None:
        self.d, self.seed, self.batch, self.asked = d, seed, batch, 0

    def ask(self) -> list[np.ndarray]:
        out = [np.random.default_rng([self.seed, k]).random(self.d) for k in range(self.asked, self.asked + self.batch)]
        self.asked += self.batch
        return out

    def tell(self, points: list[np.ndarray], values: list[float]) -> None:
        pass


class CMAES:
    """pycma's CMA-ES in the unit cube (its BoundTransform keeps every point inside), seeded: the same
    told values give the same points."""

    def __init__(self, d: int, seed: int) -> None:
        try:
            import cma
        except ImportError:
            raise PPCError("--method cmaes needs the cma package: pip install cma") from None
        x0 = np.random.default_rng([seed, 2**31]).random(d)
        self.es = cma.CMAEvolutionStrategy(x0, SIGMA0, {"bounds": [0.0, 1.0], "seed": seed + 1, "verbose": -9})
        self.batch = self.es.popsize

    def ask(self) -> list[np.ndarray]:
        return [np.asarray(x, dtype=float) for x in self.es.ask()]

    def tell(self, points: list[np.ndarray], values: list[float]) -> None:
        self.es.tell(points, values)


def optimiser(search: Search) -> CMAES | RandomSearch:
    """The search's optimiser; random draws batches of CMA-ES's population size, so that both count alike."""
    cmaes = CMAES(search.dimensions, search.seed) if search.method == "cmaes" else None
    batch = cmaes.batch if cmaes is not None else 4 + int(3 * math.log(search.dimensions))  # pycma's default
    return cmaes if cmaes is not None else RandomSearch(search.dimensions, search.seed, batch)


# --- one evaluation, in a worker --------------------------------------------------------------------
def judged(requirement: Requirement, scn: Scenario, result: Any) -> dict[str, Any]:
    """The requirement's robustness of a run and the referee's figures; none for a run that errored, or
    that diverged before it left the envelope (a violation of nothing: it cannot be judged)."""
    m = result.metrics
    judgeable = result.status in ("completed", "breach") or (
        result.status == "diverged" and m.get("first_violation_time") is not None)
    return {"robustness": requirement.robustness(scn, result) if judgeable else None,
            **{k: m.get(k) for k in ("max_abs_xi", "first_violation_time", "end_time")}}


def evaluate_point(requirement: Requirement, raw: dict) -> dict[str, Any]:
    """One evaluation (``sampling.run_sample`` with the requirement's robustness); never raises."""
    row = run_sample(raw, partial(judged, requirement))
    row.setdefault("robustness", None)
    return row


# --- the driver -------------------------------------------------------------------------------------
def _search_value(robustness: float | None, runs: Sequence[Mapping[str, Any]]) -> float:
    """What the optimiser is told: the robustness, or for a run without one a value worse than any seen."""
    if robustness is not None:
        return robustness
    seen = [r["robustness"] for r in runs if r.get("robustness") is not None]
    return (max(seen) if seen else 1.0) + 1.0


@dataclass
class Outcome:
    """What a falsification did: its record (falsification.json) and how it ended."""

    out: Path
    record: dict[str, Any]
    ran: int
    wall_time_s: float


def summary(search: Search, runs: list[dict[str, Any]]) -> dict[str, Any]:
    """falsified, evaluations, first violation (1-based), the best (least robustness) evaluation."""
    judged_runs = [r for r in runs if r.get("robustness") is not None]
    first = next((r["evaluation"] for r in runs if r.get("robustness") is not None and r["robustness"] <= 0), None)
    best = min(judged_runs, key=lambda r: (r["robustness"], r["evaluation"]), default=None)
    status = {s: sum(r["status"] == s for r in runs) for s in dict.fromkeys(r["status"] for r in runs)}
    return {"falsified": first is not None, "budget": search.budget, "evaluations": len(runs),
            "first_violation_evaluation": first,
            "best": None if best is None else {k: best[k] for k in ("id", "evaluation", "robustness", "values",
                                                                   "status")},
            "status": status, "not_judged": len(runs) - len(judged_runs)}


def falsify(search: Search, out: Path, backend: Any, quiet: bool = False, resume: bool = False) -> Outcome:
    """Run (or with ``resume`` continue) a falsification into ``out`` on an opened backend; falsification.json
    is rewritten after every evaluation, so an interrupted or failed search keeps what it evaluated."""
    path = out / RESULT_FILE
    if path.exists() and not resume:
        raise PPCError(f"--out: {out} already holds a falsification; pass --resume to continue it or choose "
                       "another --out")
    # A resume may raise the budget: the first evaluations are the same.
    record, old = open_record(out, path, search.definition(), "falsification", free=("budget",))
    runs: list[dict[str, Any]] = list(old.get("runs", [])) if old else []
    opt = optimiser(search)
    done = {r["evaluation"]: r for r in runs}
    progress = Progress(search.budget, len(runs), quiet, what="evaluations")
    if not quiet:
        print(f"falsify: {search.method}, budget {search.budget} simulations, {search.dimensions} dimensions, "
              f"batches of {opt.batch}; requirement {search.requirement.describe()}; {len(runs)} already done; "
              f"backend {backend.name} {backend.where()}", file=sys.stderr)

    def write(stopped: str) -> None:
        runs.sort(key=lambda r: r["evaluation"])
        record.update(method=search.method, seed=search.seed, requirement=search.requirement.name,
                      requirement_definition=search.requirement.describe(), **summary(search, runs),
                      search={"dimensions": [v.text for v in search.vary], "batch": opt.batch, "sigma0": SIGMA0},
                      stopped=stopped, runs=runs)
        write_json(path, record)

    def violated() -> bool:
        return any(r.get("robustness") is not None and r["robustness"] <= 0 for r in runs)

    wall0, ran, stopped, k = time.perf_counter(), 0, "budget", 0
    batch: dict[int, tuple[np.ndarray, dict[str, Any], dict]] = {}  # the batch running: evaluation -> point

    def on_result(task_id: str, row: dict[str, Any]) -> None:
        nonlocal ran
        j = int(task_id)
        u, values, _ = batch[j]
        done[j] = {"id": f"{j:04d}", "evaluation": j, "u": [float(x) for x in u], "values": values, **row}
        runs.append(done[j])
        ran += 1
        progress(row, note=f", least robustness {least(runs)}")
        write("running")

    try:
        while k < search.budget:
            if violated() and not search.go_on:
                stopped = "violation"
                break
            points, start = opt.ask(), k
            take = points[:search.budget - start]
            batch.clear()
            for i, u in enumerate(take):
                j = start + i + 1
                if j in done:  # resumed: the point must be the one evaluated before
                    if not np.array_equal(np.asarray(done[j]["u"], dtype=float), u):
                        raise PPCError(f"--resume: evaluation {j} in {out} was drawn at other values than this "
                                       "search draws (another version wrote it): choose another --out")
                    continue
                values, raw = search.point(u)
                raw["name"] = f"{search.base['name']}-{j:04d}"
                batch[j] = (u, values, raw)
            k = start + len(take)
            backend.run(partial(evaluate_point, search.requirement), [(str(j), b[2]) for j, b in batch.items()],
                        on_result)
            if len(take) == len(points):  # a whole population: the optimiser learns from it
                before = [r for r in runs if r["evaluation"] <= k]
                told = [_search_value(done[j]["robustness"], before) for j in range(start + 1, k + 1)]
                for j, value in zip(range(start + 1, k + 1), told, strict=True):
                    done[j]["search_value"] = value
                opt.tell(points, told)
        if violated() and not search.go_on:
            stopped = "violation"
    except KeyboardInterrupt:
        write("interrupted")
        raise
    except InfrastructureError:
        write("infrastructure")
        raise
    finally:
        progress(final=True)
    write(stopped)
    return Outcome(out, record, ran, time.perf_counter() - wall0)


def least(runs: Sequence[Mapping[str, Any]]) -> str:
    """The least robustness so far, for the progress line."""
    values = [r["robustness"] for r in runs if r.get("robustness") is not None]
    return f"{min(values):.4g}" if values else "-"


# --- the worst case and the figures -------------------------------------------------------------------
def save_worst(search: Search, out: Path, record: dict[str, Any]) -> dict[str, Any] | None:
    """Rerun the least-robust evaluation into DIR/worst/ (a run folder: scenario.yaml, series, metrics.json,
    which ``ppc-mj run`` reruns) and check that it gives the same robustness bit for bit."""
    best = record.get("best")
    if best is None:
        return None
    row = next(r for r in record["runs"] if r["evaluation"] == best["evaluation"])
    _, raw = search.point(row["u"])
    raw["name"] = f"{search.base['name']}-worst"
    scn = scenario_from_dict(raw)
    result = simulate(scn, out=out / "worst")
    again = search.requirement.robustness(scn, result)
    worst = {"evaluation": best["evaluation"], "folder": "worst", "status": result.status,
             "robustness": again, "same_bits": again is not None and
             np.float64(again).tobytes() == np.float64(best["robustness"]).tobytes()}
    record["worst"] = worst
    write_json(out / RESULT_FILE, record)
    return worst


def plot_falsification(out: Path) -> list[Path]:
    """DIR/figures/: robustness against evaluation (the least so far as a line, violations below 0) and the
    worst case's errors inside their envelopes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..outputs import figures

    record = read_json(out / RESULT_FILE)
    runs = record["runs"]
    folder = out / "figures"
    folder.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    k = np.array([r["evaluation"] for r in runs])
    rho = np.array([np.nan if r["robustness"] is None else r["robustness"] for r in runs], dtype=float)
    ax.plot(k, rho, ".", ms=4, color="C0", label="evaluation")
    ax.plot(k, np.fmin.accumulate(np.where(np.isnan(rho), np.inf, rho)), color="C1", label="least so far")
    failed = np.isnan(rho)
    if failed.any():
        ax.plot(k[failed], np.zeros(failed.sum()), "x", color="C3", label="not judged (error)")
    ax.axhline(0.0, color="k", ls="--", lw=1)
    ax.set(xlabel="evaluation", ylabel="robustness (> 0 kept, <= 0 violated)",
           title=f"{record['method']}: " + (f"falsified at evaluation {record['first_violation_evaluation']}"
                                            if record["falsified"] else
                                            f"not falsified within {record['evaluations']} simulations"))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    paths = [folder / "robustness.png"]
    fig.savefig(paths[0], dpi=110)
    plt.close(fig)
    if (out / "worst" / "metrics.json").is_file():
        series, metrics = figures.load_run(out / "worst")
        figures.errors_figure(series, metrics).savefig(folder / "worst_envelope.png", dpi=110)
        plt.close("all")
        paths.append(folder / "worst_envelope.png")
    return paths


# --- repeats: the ARCH-COMP report --------------------------------------------------------------------
def report(trials: Mapping[str, Sequence[Mapping[str, Any]]], budget: int) -> dict[str, Any]:
    """Per method: trials, falsified, the falsification rate, and the median, quartiles and mean of the
    simulations to falsify over the falsified trials."""
    out: dict[str, Any] = {"budget": budget, "methods": {}}
    for method, records in trials.items():
        sims = [r["first_violation_evaluation"] for r in records if r["falsified"]]
        out["methods"][method] = {
            "trials": len(records), "falsified": len(sims),
            "falsification_rate": len(sims) / len(records) if records else None,
            "simulations_to_falsify": {**({f"q{round(100 * q)}": float(np.quantile(sims, q)) for q in QUARTILES}
                                          if sims else {}), "mean": float(np.mean(sims)) if sims else None,
                                       "each": [r["first_violation_evaluation"] for r in records]},
            "seeds": [r["seed"] for r in records]}
    return out


def report_lines(rep: Mapping[str, Any]) -> list[str]:
    """The ARCH-COMP table as text."""
    lines = [f"{'method':8}  falsified  rate    median  quartiles        (budget {rep['budget']} simulations)"]
    for method, m in rep["methods"].items():
        s = m["simulations_to_falsify"]
        quart = f"{s['q25']:.0f} - {s['q75']:.0f}" if "q50" in s else "-"
        lines.append(f"{method:8}  {m['falsified']:3d} / {m['trials']:<3d}  {m['falsification_rate']:5.2f}  "
                     f"{s.get('q50', '-'):>6}  {quart:15}")
    return lines


# --- command line -------------------------------------------------------------------------------------
def search_from_args(args: argparse.Namespace) -> tuple[Search, int]:
    """The search a command line names (a falsification file with command-line additions, or a scenario
    file) and its repeat count."""
    overrides = list(args.overrides) + ([f"duration={args.duration!r}"] if args.duration is not None else [])
    given = {k: v for k, v in (("budget", args.budget), ("seed", args.seed), ("method", args.method),
                               ("requirement", args.requirement), ("repeat", args.repeat)) if v is not None}
    if is_study_file(args.spec):
        data = parse_yaml(read_text(args.spec, "falsification file"), str(args.spec))
        doc = validate(schema.Falsification, data, source=str(args.spec))
        base = study_base(args.spec, doc.scenario, [*doc.set, *overrides])
        settings = {"budget": doc.budget, "seed": doc.seed, "method": doc.method, "requirement": doc.requirement,
                    "repeat": doc.repeat, **given}
        vary, go_on = [*doc.vary, *args.vary], doc.continue_after_violation or args.go_on
    else:
        base = dict(load_scenario(args.spec, overrides).raw)
        settings = {"budget": 100, "seed": 0, "method": "cmaes", "requirement": None, "repeat": 1, **given}
        vary, go_on = list(args.vary), args.go_on
    repeat = validate(schema.Falsification, {"scenario": "-", "repeat": settings["repeat"]}).repeat
    search = make_search(base, vary, settings["budget"], settings["seed"], settings["method"],
                         settings["requirement"], go_on, str(args.spec))
    if repeat * search.budget * (1 if search.method == "random" else 2) > schema.MAX_SAMPLES:
        raise ScenarioError(f"--budget, --repeat: {repeat} repeats of {search.budget} simulations per method exceed "
                            f"{schema.MAX_SAMPLES} simulations; run several studies with other --seed values")
    return search, repeat


def _trial_folders(search: Search, out: Path, repeat: int) -> list[tuple[Search, Path]]:
    """Each trial of a repeated falsification: the method's and the random baseline's, one seed each."""
    methods = [search.method] + (["random"] if search.method != "random" else [])
    return [(dataclasses.replace(search, method=m, seed=search.seed + r), out / m / f"{r:03d}")
            for m in methods for r in range(repeat)]


def _one(search: Search, out: Path, backend: Any, quiet: bool, resume: bool) -> dict[str, Any]:
    """A falsification folder completed: the search (skipped if it finished before), the worst case and
    the figures."""
    previous = read_json(out / RESULT_FILE) if (out / RESULT_FILE).is_file() else None
    mine = json.loads(json.dumps(search.definition()))
    if previous is not None and previous.get("stopped") in ("budget", "violation") and resume \
            and all(previous.get(k) == v for k, v in mine.items()) and "worst" in previous:
        return previous
    outcome = falsify(search, out, backend, quiet, resume)
    save_worst(search, out, outcome.record)
    plot_falsification(out)
    return outcome.record


def cmd_falsify(args: argparse.Namespace) -> int:
    search, repeat = search_from_args(args)
    check_memory([search.base], args.workers if args.backend == "local" else 1)
    out = args.out or RUNS / "falsify" / search.base["name"]
    check_folder(out)  # before the lock makes the folder
    if not args.resume and out.is_dir() and any(out.iterdir()):
        raise PPCError(f"--out: {out} already holds results; pass --resume to continue that falsification, or "
                       "choose another --out")
    try:
        with open_backend(args.backend, args.workers, args.address) as backend, run_lock(out):
            if repeat == 1:
                record = _one(search, out, backend, args.quiet, args.resume)
                _print_one(record, out)
                return _exit_code([record])
            trials: dict[str, list[dict[str, Any]]] = {}
            for trial, folder in _trial_folders(search, out, repeat):
                if not args.quiet:
                    print(f"trial {trial.method} seed {trial.seed} -> {folder}", file=sys.stderr)
                trials.setdefault(trial.method, []).append(_one(trial, folder, backend, True, args.resume))
            rep = {**search.definition(), "repeat": repeat, **report(trials, search.budget)}
            write_json(out / REPEATS_FILE, rep)
    except KeyboardInterrupt:
        print(f"interrupted: what was evaluated is in {out}/; {RESUME_HINT} with --resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    except InfrastructureError as exc:
        print(f"error: {exc} (with --resume)", file=sys.stderr)
        return EXIT_INCOMPLETE
    for line in report_lines(rep):
        print(line)
    print(f"results in {out}/ ({REPEATS_FILE}, one folder per method and seed)")
    return EXIT_OK


def _print_one(record: Mapping[str, Any], out: Path) -> None:
    best = record.get("best") or {}
    if record["falsified"]:
        print(f"falsified: evaluation {record['first_violation_evaluation']} of {record['evaluations']} violates "
              f"the requirement ({record['requirement']})")
    else:
        print(f"not falsified within {record['evaluations']} simulations (budget {record['budget']}; "
              f"requirement {record['requirement']})")
    if best:
        worst = record.get("worst") or {}
        print(f"least robustness {best['robustness']:.6g} at evaluation {best['evaluation']}: {best['values']}")
        print(f"worst case rerun from {out / 'worst' / 'scenario.yaml'}: robustness {worst.get('robustness')}"
              f" ({'the same bits' if worst.get('same_bits') else 'DIFFERENT'})")
    if record["not_judged"]:
        print(f"{record['not_judged']} evaluation(s) could not be judged (status {record['status']}); none is a "
              "robustness")
    print(f"results in {out}/")


def _exit_code(records: Sequence[Mapping[str, Any]]) -> int:
    """1 when the requirement was falsified (a check that failed), 3 when some evaluation could not be
    judged, else 0."""
    if any(r["falsified"] for r in records):
        return EXIT_CHECK_FAILED
    return EXIT_EARLY if any(r["not_judged"] for r in records) else EXIT_OK


def register(sub: Any) -> None:
    """Add ``ppc-mj falsify``."""
    import os

    p = sub.add_parser("falsify", help="search the scenario space for a violation of the requirement (CMA-ES or "
                       "random search)")
    p.add_argument("spec", type=Path, help="a falsification YAML file or a scenario YAML file")
    p.add_argument("--vary", action="append", default=[], metavar="KEY=DISTRIBUTION",
                   help="a side of the search box: uniform(a,b), loguniform(a,b), int(a,b), choice(a,b,...) of "
                        "any scenario key path (list indices included)")
    p.add_argument("--budget", type=int, help=f"most simulations per search (default 100, at most "
                   f"{schema.MAX_SAMPLES})")
    p.add_argument("--seed", type=int, help="the search's seed (default 0)")
    p.add_argument("--method", choices=METHODS, help="cmaes (default) or random (the baseline)")
    p.add_argument("--repeat", type=int, help="independent searches per method (seeds seed..seed+R-1), with the "
                   "random baseline beside: the falsification rate and simulations to falsify")
    p.add_argument("--requirement", help="an STL formula over the run's signals, e.g. 'always(max_abs_u < 2)' "
                   "(default: the envelope, 1 - max |xi| from the referee)")
    p.add_argument("--continue", dest="go_on", action="store_true",
                   help="go on to the budget after the first violation")
    p.add_argument("--resume", action="store_true", help="continue the falsification in --out")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="fixed override of the base scenario (value in YAML)")
    p.add_argument("--duration", type=float, help="override the simulated duration [s]")
    p.add_argument("--backend", choices=BACKENDS, default="local", help="local process pool (default) or ray")
    p.add_argument("--address", help="Ray cluster address (default: start a local Ray for the study)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="worker processes / local Ray CPUs")
    p.add_argument("--out", type=Path, help="output folder (default runs/falsify/<name>/)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_falsify)

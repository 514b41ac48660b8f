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

from ..api import load_scenario
from ..errors import (
    EXIT_EARLY,
    EXIT_INCOMPLETE,
    EXIT_INTERRUPTED,
    EXIT_LEFT_ENVELOPE,
    EXIT_OK,
    InfrastructureError,
    ScenarioError,
)
from ..metrics import TAU_NAMES, chain_raw, evaluate, named_for
from ..outputs.files import RUNS, atomic_write_bytes, check_folder, read_json, run_lock, write_json
from ..scenario import schema
from ..scenario.build import Scenario
from ..scenario.fields import cut, join, parse_yaml, read_text, set_path, validate
from .backends import BACKENDS, RESUME_HINT, open_backend
from .sampling import (
    Progress,
    Variation,
    accepted,
    check_memory,
    check_variations,
    is_study_file,
    open_record,
    run_sample,
    study_base,
)

QUANTILES = (0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)
OUTCOMES = ("max_abs_xi", "settling_time", "max_abs_u_B", "max_norm_u_B", "consensus_spread", "parameter_error",
            "estimate_convergence_time", "estimate_convergence_time_elementwise", "final_max_abs_error")
COLUMNS = ("run_id", "sample", "variant", "status", "envelope_respected", *OUTCOMES, "first_violation_time",
           "end_time", "sigma_min", "required_control_rate_hz", "wall_time_s", "cpu_time_s", "error")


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
    base = study_base(path, doc.scenario, [*doc.set, *overrides])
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
    """Refuse, naming it, a variation whose key the base scenario refuses (``sampling.check_variations``) and a
    variant whose overrides do (an unknown key, a controller that loads nothing), so that a sweep never runs
    its samples only to record them all as errors."""
    check_variations(sweep.base, sweep.vary)
    for name, overrides in sweep.variants.items():
        if not overrides:
            continue
        raw = copy.deepcopy(sweep.base)
        for assignment in overrides:
            set_path(raw, assignment)
        named = overrides[0].partition("=")[2] if variants_from == "--controllers" else name  # its type, as typed
        accepted(raw, sweep.base["name"],
                 f"{variants_from} {cut(named)}" if variants_from.startswith("--") else join(variants_from, name))


# --- one run, in a worker -------------------------------------------------------------------------
def outcomes(scn: Scenario, result: Any) -> dict[str, Any]:
    """A sweep's figures of one run that simulated (see COLUMNS)."""
    m = result.metrics
    row = {k: m.get(k) for k in (*named_for(OUTCOMES, scn.is_chain), "first_violation_time", "end_time", "sigma_min",
                                 "required_control_rate_hz") if k != "settling_time"}
    row.update(envelope_respected=bool(result.status == "completed" and not m["envelope_violated"]),
               settling_time=evaluate(scn, result, result.extra["feasibility"], ["settling_time"])["settling_time"])
    return row


def sweep_sample(raw: dict) -> dict[str, Any]:
    """One sample of a sweep (``sampling.run_sample`` with the sweep's figures): never raises, and a sample
    that did not simulate has ``envelope_respected`` False."""
    row = run_sample(raw, outcomes)
    status, error, wall, cpu = (row.pop(k) for k in ("status", "error", "wall_time_s", "cpu_time_s"))
    return {"status": status, **(row or {"envelope_respected": False}), "error": error, "wall_time_s": wall,
            "cpu_time_s": cpu}


# --- the driver -----------------------------------------------------------------------------------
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


def run_sweep(sweep: Sweep, out: Path, backend: Any = "local", workers: int = 2, address: str | None = None,
              quiet: bool = False) -> SweepReport:
    """Run (or resume) a sweep into ``out`` on ``backend`` (a name of BACKENDS, or one already opened with
    ``backends.open_backend``); results and summary are written however it ends. A backend that fails
    leaves its unfinished samples unrecorded and raises InfrastructureError; rerunning resumes."""
    if isinstance(backend, str):
        with open_backend(backend, workers, address) as opened:
            return run_sweep(sweep, out, opened, workers, address, quiet)
    # More --samples resumes a sweep: its first samples are the same.
    record, _ = open_record(out, out / "sweep.json", sweep.definition(), "sweep", free=("samples",))
    write_json(out / "sweep.json", record)
    runs = sweep.runs()
    samples = out / "samples"
    todo = [(run.run_id, run.raw) for run in runs if not (samples / run.run_id / "result.json").exists()]
    by_id = {r.run_id: r for r in runs}
    progress = Progress(len(runs), len(runs) - len(todo), quiet)
    if not quiet:
        print(f"sweep: {len(runs)} runs ({sweep.samples} samples x {len(sweep.variants)} variants), "
              f"{len(runs) - len(todo)} already done, backend {backend.name} {backend.where()}", file=sys.stderr)

    def on_result(run_id: str, row: dict[str, Any]) -> None:
        run = by_id[run_id]
        # A sample's folder is written when it has run (a study of 10^5 samples is not 10^5 folders up front).
        _write_yaml(samples / run_id / "scenario.yaml", run.raw)
        write_json(samples / run_id / "result.json",
                   {"run_id": run_id, "sample": run.sample, "variant": run.variant, "params": run.params, **row})
        progress(row)

    wall0 = time.perf_counter()
    try:
        backend.run(sweep_sample, todo, on_result)
    finally:
        progress(final=True)
        summary = write_results(out, runs)
    return SweepReport(out, len(runs), len(runs) - len(todo), progress.new, time.perf_counter() - wall0, summary)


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
    columns = named_for(COLUMNS, any(chain_raw(run.raw) for run in runs))  # a chain's sweep: tau's names
    table = {c: [r.get(c) for r in rows] for c in columns[:3]}
    table.update(_param_columns(rows))
    table.update({c: [r.get(c) for r in rows] for c in columns[3:]})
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
    """Per variant: outcome counts, the fraction of its samples that kept the envelope (every recorded sample
    counts: one that errored, crashed or was stopped by its controller did not keep it), the worst case
    (largest max |xi|) and quantiles of every outcome."""
    out: dict[str, Any] = {"runs": total, "finished": len(rows), "variants": {}}
    keys = named_for(OUTCOMES, any(TAU_NAMES["max_abs_u_B"] in r for r in rows))  # a chain's sweep: tau's names
    for variant in dict.fromkeys(r["variant"] for r in rows):
        group = [r for r in rows if r["variant"] == variant]
        status = {s: sum(r["status"] == s for r in group) for s in dict.fromkeys(r["status"] for r in group)}
        simulated = [r for r in group if r["status"] != "error"]
        respected = sum(bool(r["envelope_respected"]) for r in group)
        worst = max(simulated, key=lambda r: r.get("max_abs_xi") or 0.0, default=None)
        quantiles = {}
        for k in keys:
            values = np.array([r[k] for r in simulated if r.get(k) is not None], dtype=float)
            quantiles[k] = {"n": len(values), **({f"q{round(100 * q):02d}": float(np.quantile(values, q))
                                                   for q in QUANTILES} if len(values) else {})}
        out["variants"][variant] = {
            "runs": len(group),
            "status": status,
            "simulated": len(simulated),
            "envelope_respected": respected,
            "fraction_envelope_respected": respected / len(group),
            "breach_rate_upper_95": failure_rate_bound(len(group) - respected, len(group)),
            "worst_case": None if worst is None else {k: worst.get(k) for k in
                                                      ("run_id", "status", "max_abs_xi", "params", "error")},
            "not_completed": [{"run_id": r["run_id"], "status": r["status"], "error": r.get("error")}
                              for r in group if r["status"] != "completed"][:50],
            "quantiles": quantiles,
        }
    return out


LABELS = {"max_abs_xi": "max |ξ| (envelope at 1)", "settling_time": "settling time into ρ∞ [s]",
          "max_abs_u_B": "max |u_B| [N·m]", "max_norm_u_B": "max ‖u_B‖ [N·m]",
          "max_abs_tau": "max |τ| (joint torque) [N·m]", "max_norm_tau": "max ‖τ‖ (joint torques) [N·m]",
          "consensus_spread": "final consensus spread ‖θ̂_i − θ̂_l‖",
          "parameter_error": "final parameter error ‖θ̂_i − θ‖/‖θ‖",
          "estimate_convergence_time": "‖θ̂_i − θ‖/‖θ‖ within 5 % after [s]",
          "estimate_convergence_time_elementwise": "every θ̂_ik within 5 % after [s]",
          "final_max_abs_error": "final max |e|"}
LOG_AXES = ("max_abs_u_B", "max_norm_u_B", "max_abs_tau", "max_norm_tau", "parameter_error", "consensus_spread",
            "final_max_abs_error")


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
    title = "; ".join(f"{v or 'all'}: {s['envelope_respected']}/{s['runs']} kept the envelope"
                      for v, s in summary["variants"].items())
    fig, axes = plt.subplots(3, 3, figsize=(15, 10), constrained_layout=True)
    for ax, key in zip(axes.flat, named_for(OUTCOMES, TAU_NAMES["max_abs_u_B"] in table), strict=True):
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
def sweep_from_args(args: argparse.Namespace) -> Sweep:
    """The sweep a command line names: a sweep file with command-line additions, or a scenario file."""
    if args.samples is not None:
        schema.samples_option(args.samples)
    overrides = list(args.overrides) + ([f"duration={args.duration!r}"] if args.duration is not None else [])
    if is_study_file(args.spec):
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


def check_sweep_memory(sweep: Sweep, workers: int) -> None:
    """Refuse (ResourceError) a sweep whose samples, ``workers`` at once, could not allocate their series
    (sample 0 of each variant stands for the others)."""
    first = dataclasses.replace(sweep, samples=1).runs()
    check_memory([r.raw for r in first], min(workers, len(first) * sweep.samples))


def cmd_sweep(args: argparse.Namespace) -> int:
    sweep = sweep_from_args(args)
    check_sweep_memory(sweep, 1 if args.backend == "ray" and args.address else args.workers)
    out = args.out or RUNS / "sweeps" / (args.spec.stem if is_study_file(args.spec) else sweep.base["name"])
    check_folder(out)  # before the lock makes the folder
    try:
        with open_backend(args.backend, args.workers, args.address) as backend, run_lock(out):
            # a second sweep into the same folder is refused while this one runs
            report = run_sweep(sweep, out, backend, args.workers, args.address, args.quiet)
    except KeyboardInterrupt:
        print(f"interrupted: the finished runs are in {out}/; {RESUME_HINT}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except InfrastructureError as exc:
        print(f"error: {exc}", file=sys.stderr)
        print(f"the finished runs are in {out}/", file=sys.stderr)
        return EXIT_INCOMPLETE
    for variant, s in report.summary["variants"].items():
        worst = s["worst_case"] or {}
        print(f"{variant or 'all'}: {s['envelope_respected']}/{s['runs']} runs kept the envelope "
              f"({100 * s['fraction_envelope_respected']:.1f} %, breach rate < {100 * s['breach_rate_upper_95']:.2g} "
              f"% at 95 %); status {s['status']}; worst max |xi| {worst.get('max_abs_xi', float('nan')):.4f} "
              f"(run {worst.get('run_id')})")
    print(f"{report.ran} runs now, {report.skipped} already done, wall {report.wall_time_s:.1f} s"
          + (f" ({report.ran / report.wall_time_s:.3f} runs/s)" if report.ran and report.wall_time_s > 0 else ""))
    print(f"results in {out}/")
    early = sum(n for s in report.summary["variants"].values() for k, n in s["status"].items() if k != "completed")
    if early:
        print(f"error: {early} run(s) did not complete (breach, diverged or error); none of them counts as "
              "having kept the envelope", file=sys.stderr)
        return EXIT_EARLY
    left = sum(s["runs"] - s["envelope_respected"] for s in report.summary["variants"].values())
    if args.require_envelope and left:
        print(f"error: --require-envelope: {left} run(s) left the envelope (the rows of the results table with "
              "envelope_respected false)", file=sys.stderr)
        return EXIT_LEFT_ENVELOPE
    return EXIT_OK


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

"""The paper's comparative study (Section 4.1) as two commands.

``ppc-mj compare`` runs PPC and the baselines (chung2009, smc) on the same scenarios: the same spacecraft,
initial conditions, leader, graph, initial estimates and envelope, which is the common yardstick (a
baseline leaving it is a result, not an error). A baseline's gains, options and sampling (timestep,
integrator, control rate) come from ``<scenario folder>/baselines/<scenario>_<controller>.yaml`` when that
file exists, else from its defaults and ``--set <controller>:key.path=value``.

``ppc-mj tune`` replaces the paper's "tedious trial and error procedure": a seeded random search, log-
uniform over each gain's range, for the least control effort (integral of sum_i |u_i|^2 dt) that keeps
every |e_ij| / rho_ij < 1; it writes the best gains into a baseline scenario file and the search table.
Its samples run on the studies' backends (``studies.backends``) through ``sampling.run_sample``: a sample
that errored keeps its row, with its status and reason, and counts as not kept.
"""

from __future__ import annotations

import argparse
import copy
import csv
import io
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..agents.chain import portable_model
from ..api import as_run, load_scenario, scenario_from_dict, simulate
from ..controllers import controller_type, registered
from ..errors import (
    EXIT_EARLY,
    EXIT_INCOMPLETE,
    EXIT_INTERRUPTED,
    EXIT_LEFT_ENVELOPE,
    EXIT_OK,
    ControllerError,
    InfrastructureError,
    PPCError,
    ScenarioError,
)
from ..metrics import METRICS, TAU_NAMES, TRANSIENT, chain_raw, evaluate, named_for, rms_after, torque_figure
from ..outputs.files import RUNS, atomic_write_bytes, check_file, output_dir, run_lock, save, write_json
from ..provenance import provenance
from ..scenario.build import Scenario
from ..scenario.fields import set_path
from ..scenario.schema import MAX_SAMPLES, samples_option
from .backends import BACKENDS, open_backend
from .sampling import check_memory, run_sample

SAMPLING_KEYS = ("timestep", "integrator", "control_rate")  # a controller's hardware, from its own file
TASK_KEYS = ("performance", "initial_estimate")  # the yardstick and the initial estimates stay the scenario's
COLUMNS = (  # (key, header, format) of the printed comparison table
    ("scenario", "scenario", "s"), ("controller", "controller", "s"), ("status", "status", "s"),
    ("envelope_respected", "inside", "yn"), ("first_violation_time", "1st viol [s]", ".2f"),
    ("max_abs_xi", "max|e|/rho", ".3f"), ("settling_time", "in rho_inf [s]", ".2f"),
    ("rms_error_after_transient", "RMS e", ".3g"), ("max_norm_u_B", "max|u|", ".3g"),
    ("control_effort", "int|u|^2dt", ".3g"), ("torque_total_variation", "TV(u)", ".3g"),
)
DEFINITIONS = {"envelope_respected": "the run completed and the true |e_ij(t)| < rho_ij(t) at every control instant",
               **{k: METRICS.get(k, "metric").definition for k in ("first_violation_time", "max_abs_xi",
                  "settling_time", "rms_error_after_transient", "max_norm_u_B", "max_norm_tau", "control_effort",
                  "torque_total_variation")}}


# --- building the runs --------------------------------------------------------------------------
def controller_variant(raw: Mapping[str, Any], controller: str,
                       baseline: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The scenario mapping ``raw`` run by ``controller``. The task (spacecraft, initial conditions,
    leader, graph, seed, envelope, initial estimates) stays; type, backend, gains and options come from
    ``baseline`` (another scenario's mapping, e.g. a tuned baseline file) together with its timestep,
    integrator and control rate. Without one, a baseline runs its default gains on the reference backend."""
    out = copy.deepcopy(dict(raw))
    ctrl = dict(out.get("controller") or {})
    if baseline is None and ctrl.get("type") == controller:
        return out
    if baseline is not None:
        new = {k: copy.deepcopy(v) for k, v in baseline["controller"].items() if k not in TASK_KEYS}
        if new.get("type") != controller:
            raise ScenarioError(f"{baseline.get('name')}: controller.type is '{new.get('type')}', expected "
                                f"'{controller}' (rename the file or fix its controller)")
        out.update({k: baseline[k] for k in SAMPLING_KEYS if k in baseline})
    else:
        new = {"type": controller}
    new.update({k: ctrl[k] for k in TASK_KEYS if k in ctrl})
    out["controller"] = new
    return out


def split_overrides(overrides: Sequence[str],
                    controllers: Sequence[str] = ()) -> tuple[list[str], dict[str, list[str]]]:
    """``key.path=value`` for every run, ``controller:key.path=value`` for one controller's runs (a
    registered type or one of ``controllers``)."""
    names = sorted({*registered(), *controllers}, key=len, reverse=True)  # longest first: file paths hold ':'
    common: list[str] = []
    per: dict[str, list[str]] = {c: [] for c in names}
    for item in overrides:
        head, sep, _ = item.partition("=")
        name = next((c for c in names if head.startswith(c + ":")), None)
        if not sep or ":" not in head:
            common.append(item)
        elif name is not None:
            per[name].append(item[len(name) + 1:])
        else:
            raise ScenarioError(f"--set {item}: '{head.partition(':')[0]}' is not a controller (expected one of "
                                f"{sorted(per)})")
    return common, per


def build(raw: Mapping[str, Any], overrides: Sequence[str]) -> Scenario:
    """Validate a scenario mapping after applying ``key.path=value`` overrides."""
    raw = copy.deepcopy(dict(raw))
    for item in overrides:
        set_path(raw, item)
    return scenario_from_dict(raw)


def baseline_file(scenario_path: Path, controller: str, folder: Path | None = None) -> Path:
    """Where a scenario's tuned baseline lives: <folder or scenario folder/baselines>/<stem>_<controller>.yaml."""
    folder = scenario_path.parent / "baselines" if folder is None else folder
    return folder / f"{scenario_path.stem}_{controller}.yaml"


def folder_name(controller: str) -> str:
    """A folder name for a controller type (a file reference keeps its class name)."""
    return controller.rpartition(":")[2] if ":" in controller else controller


# --- figures of one run ---------------------------------------------------------------------------
def comparison_row(scn: Scenario, result: Any, transient: float = TRANSIENT) -> dict[str, Any]:
    """The comparison columns of one run (see DEFINITIONS), from the metrics registry."""
    m = result.metrics
    figures = evaluate(scn, result, result.extra["feasibility"], ["settling_time"])
    return {
        "scenario": scn.name, "controller": scn.controller.type, "status": result.status,
        "message": result.message, "end_time": m["end_time"],
        "envelope_respected": result.status == "completed" and not m["envelope_violated"],
        "first_violation_time": m["first_violation_time"], "max_abs_xi": m["max_abs_xi"],
        "settling_time": figures["settling_time"], "rms_error_after_transient": rms_after(result.series, transient),
        **{k: m[k] for k in named_for(("max_norm_u_B", "control_effort", "torque_total_variation"), scn.is_chain)},
        "effort_sampled_at": "control rate", "rho_inf": scn.controller.performance.rho_inf,
        "control_rate_hz": 1.0 / scn.control_period, "timestep": scn.timestep, "integrator": scn.integrator,
        "gains": dict(scn.controller.gains), "options": dict(scn.controller.options),
    }


def format_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The comparison as an aligned text table (missing values as '-')."""
    def cell(v: Any, fmt: str) -> str:
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            return "-"
        if fmt == "yn":
            return "yes" if v else "no"
        return format(v, fmt)

    # a chain's row holds its torque figure under tau's name, in the same column (max|u|)
    table = [[h for _, h, _ in COLUMNS]] + [[cell(torque_figure(r, k) if k in TAU_NAMES else r.get(k), f)
                                             for k, _, f in COLUMNS] for r in rows]
    widths = [max(len(line[c]) for line in table) for c in range(len(COLUMNS))]
    lines = ["  ".join(x.rjust(w) if c > 2 else x.ljust(w) for c, (x, w) in enumerate(zip(line, widths, strict=True)))
             for line in table]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines)


# --- compare --------------------------------------------------------------------------------------
def compare(paths: Sequence[Path], controllers: Sequence[str], out: Path, overrides: Sequence[str] = (),
            baselines: Path | None = None, transient: float = TRANSIENT, quiet: bool = True) -> dict[str, Any]:
    """Run every controller on every scenario, save each run under out/<scenario>/<controller>/ and
    write out/comparison.json; returns its content."""
    common, per = split_overrides(overrides, controllers)
    for c in controllers:
        controller_type(c, "--controllers")
    named: dict[str, Path] = {}
    for path in paths:  # each scenario's runs go to out/<name>/: two of one name would share a folder
        name = load_scenario(path).raw["name"]
        if name in named:
            raise ScenarioError(f"{path}: name: '{name}' is also the name of {named[name]}; the runs of each go "
                                f"to --out/<name>/, so give the scenarios different names (--set applies to both)")
        named[name] = path
    rows = []
    for path in paths:
        raw = load_scenario(path).raw
        for controller in controllers:
            source = baseline_file(path, controller, baselines) if controller in registered() else None
            tuned = load_scenario(source).raw if source is not None and source.exists() else None
            scn = build(controller_variant(raw, controller, tuned), [*common, *per[controller]])
            if not quiet:
                print(f"{path.stem} / {controller}: {scn.duration:g} s at {scn.control_rate:g} Hz "
                      f"({scn.integrator}, {scn.timestep:g} s)", file=sys.stderr)
            try:
                result = simulate(scn, quiet=quiet)
            except ControllerError as exc:  # it could not be built (raised, exited, crashed): its row says so
                rows.append({**{key: None for key, _, _ in COLUMNS}, "scenario": scn.name,
                             "controller": scn.controller.type, "status": "error", "message": str(exc),
                             "envelope_respected": False, "scenario_file": str(path)})
                continue
            save(result, as_run(scn, result), out / scn.name / folder_name(controller))
            row = comparison_row(scn, result, transient)
            row["gains_from"] = str(source) if tuned is not None else "defaults"
            row["scenario_file"] = str(path)
            rows.append(row)
            if result.status == "interrupted":  # Ctrl-C, SIGTERM, SIGHUP: stop here, keep what ran
                return _report(out, rows, transient, interrupted=True)
    return _report(out, rows, transient)


def _report(out: Path, rows: list[dict[str, Any]], transient: float, interrupted: bool = False) -> dict[str, Any]:
    """out/comparison.json of the runs done (``interrupted``: the comparison stopped before the rest)."""
    report = {"transient": transient, "definitions": DEFINITIONS, "rows": rows, "provenance": provenance(),
              **({"interrupted": True} if interrupted else {})}
    write_json(out / "comparison.json", report)
    return report


def cmd_compare(args: argparse.Namespace) -> int:
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    out = output_dir(args.out, "compare", args.force, inputs=tuple(args.scenarios), kind="comparison")
    overrides = list(args.overrides) + ([f"duration={args.duration!r}"] if args.duration is not None else [])
    with run_lock(out):  # a second compare into the same folder is refused while this one writes
        report = compare(args.scenarios, controllers, out, overrides, args.baselines, args.transient, args.quiet)
    print(format_table(report["rows"]))
    print(f"RMS e after t >= {args.transient:g} s; TV(u) = total variation of the torque. Results in {out}/ "
          "(comparison.json and one folder per run)")
    if report.get("interrupted"):
        print(f"interrupted: the runs done are in {out}/ (comparison.json lists them)", file=sys.stderr)
        return EXIT_INTERRUPTED
    early = [f"{r['scenario']}/{r['controller']}: {r['status']}" for r in report["rows"] if r["status"] != "completed"]
    if early:
        print(f"error: {len(early)} run(s) did not complete ({'; '.join(early)}); none of them counts as inside",
              file=sys.stderr)
        return EXIT_EARLY
    left = [f"{r['scenario']}/{r['controller']} at t = {r['first_violation_time']:.6g} s" for r in report["rows"]
            if not r["envelope_respected"]]
    if args.require_envelope and left:
        print(f"error: --require-envelope: {len(left)} run(s) left the envelope ({'; '.join(left)})", file=sys.stderr)
        return EXIT_LEFT_ENVELOPE
    return EXIT_OK


# --- tune -----------------------------------------------------------------------------------------
def draw_gains(controller: str, samples: int, seed: int) -> list[dict[str, float]]:
    """Sample 0 is the controller's default gains, the others log-uniform over SEARCH_RANGES, rounded to
    three significant digits so that the written file reproduces the table exactly."""
    cls = controller_type(controller, "--controller")
    defaults = {f.name: f.default for f in fields(cls.Gains)}
    ranges = cls.search_ranges
    rng = np.random.default_rng(seed)
    out = [{k: float(defaults[k]) for k in ranges}]
    for _ in range(samples - 1):
        out.append({k: float(f"{math.exp(rng.uniform(math.log(lo), math.log(hi))):.3g}")
                    for k, (lo, hi) in ranges.items()})
    return out[:samples]


def objective(metrics: Mapping[str, Any]) -> tuple[int, float]:
    """Ranking key: inside the envelope (completed, max |xi| < 1) by control effort; then runs that left
    it by max |xi|; then runs that stopped (breach, diverged), longest first; last, runs that errored
    (nothing to rank them by)."""
    if metrics["status"] == "completed" and metrics["max_abs_xi"] < 1.0:
        return 0, float(metrics["control_effort"])
    if metrics["status"] == "completed":
        return 1, float(metrics["max_abs_xi"])
    if metrics["status"] == "error":
        return 3, 0.0
    return 2, -float(metrics["end_time"] or 0.0)


SEARCH_KEYS = ("end_time", "max_abs_xi", "first_violation_time", "control_effort", "max_norm_u_B",
               "torque_total_variation")  # a sample's figures in the search table


def _figures(scn: Scenario, result: Any) -> dict[str, Any]:
    return {k: result.metrics[k] for k in named_for(SEARCH_KEYS, scn.is_chain)}


def tune_sample(raw: dict) -> dict[str, Any]:
    """One search sample in a worker (``sampling.run_sample`` with the search's figures): never raises; a
    sample that did not simulate keeps its status and reason, its figures empty."""
    row = run_sample(raw, _figures)
    keys = named_for(SEARCH_KEYS, chain_raw(raw))
    return {"status": row["status"], **{k: row.get(k) for k in keys}, "wall_time_s": row["wall_time_s"],
            "error": row["error"]}


def tune(path: Path, controller: str, samples: int, seed: int, overrides: Sequence[str] = (),
         workers: int = 2, table: Path | None = None, quiet: bool = False, backend: Any = "local",
         address: str | None = None) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Random search of a baseline's gains on one scenario, on ``backend`` (a name of BACKENDS, or one
    opened with ``backends.open_backend``); returns the searched scenario mapping (overrides applied) and
    the table rows (sample order, 'rank' 1 = best), one per sample drawn, an errored one too. The table is
    rewritten after every sample, so an interrupted search keeps its rows; a backend that fails raises
    InfrastructureError."""
    if not controller_type(controller, "--controller").search_ranges:
        raise ScenarioError(f"--controller: '{controller}' declares no search_ranges to tune over")
    samples_option(samples)
    common, per = split_overrides(overrides, [controller])
    raw = build(controller_variant(load_scenario(path).raw, controller), [*common, *per[controller]]).raw
    check_memory([raw], min(workers, samples))
    candidates = draw_gains(controller, samples, seed)
    jobs = [(str(k), _with_gains(raw, g)) for k, g in enumerate(candidates)]
    rows: list[dict[str, Any] | None] = [None] * samples
    start = time.perf_counter()

    def record(task_id: str, metrics: dict[str, Any]) -> None:
        k = int(task_id)
        rows[k] = {"sample": k, **candidates[k], **metrics}
        have = [r for r in rows if r is not None]
        _rank(have)
        if table is not None:
            write_table(table, have)
        if not quiet:
            wall, done = time.perf_counter() - start, len(have)
            gains = " ".join(f"{n}={v:.3g}" for n, v in candidates[k].items())
            why = f" ({metrics['error']})" if metrics["error"] else ""
            print(f"  [{done:3d}/{samples}] sample {k:3d} {gains}: {metrics['status']}{why}, max|e|/rho "
                  f"{_num(metrics['max_abs_xi'], '.3f')}, effort {_num(metrics['control_effort'])}  (wall "
                  f"{wall:.0f} s, ETA {wall / done * (samples - done):.0f} s)", file=sys.stderr)

    if isinstance(backend, str):
        with open_backend(backend, max(1, min(workers, samples)), address) as opened:
            opened.run(tune_sample, jobs, record)
    else:
        backend.run(tune_sample, jobs, record)
    return raw, [r for r in rows if r is not None]


def _num(v: float | None, fmt: str = ".4g") -> str:
    return "-" if v is None else f"{v:{fmt}}"


def _with_gains(raw: Mapping[str, Any], gains: Mapping[str, float]) -> dict[str, Any]:
    out = copy.deepcopy(dict(raw))
    out["controller"]["gains"] = dict(gains)
    return out


def _rank(rows: list[dict[str, Any]]) -> None:
    for r, row in enumerate(sorted(rows, key=objective), start=1):
        row["rank"] = r


def write_table(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """The search table as CSV (atomic)."""
    buf = io.StringIO()
    names = list(rows[0])
    writer = csv.DictWriter(buf, fieldnames=names)
    writer.writeheader()
    writer.writerows(sorted(rows, key=lambda r: r["sample"]))
    atomic_write_bytes(path, lambda fh: fh.write(buf.getvalue().encode()))


def format_search(rows: Sequence[Mapping[str, Any]]) -> str:
    """The search table, best first."""
    gains = [k for k in rows[0] if k not in ("sample", "rank", "status", *SEARCH_KEYS, *named_for(SEARCH_KEYS, True),
                                             "wall_time_s", "error")]
    head = ["rank", "sample", *gains, "status", "max|e|/rho", "int|u|^2dt", "max|u|"]
    lines = ["  ".join(f"{h:>10}" for h in head)]
    for r in sorted(rows, key=lambda r: r["rank"]):
        vals = [str(r["rank"]), str(r["sample"]), *(f"{r[g]:.3g}" for g in gains), r["status"],
                _num(r["max_abs_xi"], ".3f"), _num(r["control_effort"]), _num(torque_figure(r, "max_norm_u_B"))]
        lines.append("  ".join(f"{v:>10}" for v in vals))
    return "\n".join(lines)


def tuned_scenario_text(raw: Mapping[str, Any], controller: str, best: Mapping[str, Any], header: str,
                        folder: Path = Path()) -> str:
    """A runnable baseline scenario to be written in ``folder``: ``raw`` with ``controller`` and the best gains,
    under a comment header; a chain's MJCF path as ``agents.portable_model`` writes it for that folder."""
    out = _with_gains(raw, {k: best[k] for k in controller_type(controller, "--controller").search_ranges})
    out["name"] = f"{raw['name']}_{folder_name(controller)}"
    if "model" in (out.get("agents") or {}):
        out["agents"]["model"] = portable_model(Path(out["agents"]["model"]), folder)
    comment = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    return comment + yaml.safe_dump(out, sort_keys=False, default_flow_style=None, width=110)


def cmd_tune(args: argparse.Namespace) -> int:
    out = args.out if args.out is not None else baseline_file(args.scenario, args.controller)
    table = args.table if args.table is not None else RUNS / f"tune_{out.stem}.csv"
    check_file(out, args.force, "--out")  # both refused before the search, not after it
    check_file(table, args.force, "--table")
    if out.resolve() == table.resolve():
        raise PPCError(f"--table: {table} is also the --out file; give them different paths")
    overrides = list(args.overrides) + ([f"duration={args.duration!r}"] if args.duration is not None else [])
    workers = args.workers if args.workers is not None else min(2, os.cpu_count() or 1)
    try:
        raw, rows = tune(args.scenario, args.controller, args.samples, args.seed, overrides, workers, table,
                         args.quiet, args.backend, args.address)
    except KeyboardInterrupt:
        print(f"interrupted: the samples that ran are in {table}; no tuned file was written", file=sys.stderr)
        return EXIT_INTERRUPTED
    except InfrastructureError as exc:  # tune does not resume: its table holds what finished
        print(f"error: {exc.what}; {exc.left} sample(s) were left unrecorded; the samples that ran are in "
              f"{table} and no tuned file was written: rerun with --force to search again", file=sys.stderr)
        return EXIT_INCOMPLETE
    print(format_search(rows))
    kept = sum(objective(r)[0] == 0 for r in rows)
    print(f"{kept}/{len(rows)} samples kept the envelope ({100 * kept / len(rows):.1f} %)")
    best = min(rows, key=objective)
    inside = objective(best)[0] == 0
    command = " ".join([f"ppc-mj tune {args.scenario} --controller {args.controller} --samples {args.samples}",
                        f"--seed {args.seed}", *(f"--set {o}" for o in overrides)])
    header = (f"{args.controller} gains tuned on {args.scenario} by `{command}`:\n"
              f"random search, seed {args.seed}, {len(rows)} samples log-uniform over "
              f"{dict(controller_type(args.controller, '--controller').search_ranges)}.\n"
              "Objective: least integral of sum_i |u_i|^2 dt with every |e_ij| / rho_ij < 1 (the scenario's "
              "PPC envelope).\n"
              f"Best: sample {best['sample']}, max |e|/rho = {best['max_abs_xi']:.4f}, effort = "
              f"{_num(best['control_effort'])}" + ("" if inside else " -- NO SAMPLE STAYED INSIDE THE ENVELOPE"))
    text = tuned_scenario_text(raw, args.controller, best, header, out.parent).encode()
    atomic_write_bytes(out, lambda fh: fh.write(text))
    if not inside:
        print("warning: no sample kept the envelope; the file holds the least violating one", file=sys.stderr)
    print(f"best: sample {best['sample']} -> {out}; search table in {table}")
    early = [f"sample {r['sample']}: {r['status']}" for r in rows if r["status"] != "completed"]
    if early:
        print(f"error: {len(early)} sample(s) did not complete ({'; '.join(early[:10])}"
              f"{'; ...' if len(early) > 10 else ''}); none of them counts as having kept the envelope",
              file=sys.stderr)
        return EXIT_EARLY
    return EXIT_OK


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``compare`` and ``tune`` sub-commands."""
    sets = dict(dest="overrides", action="append", default=[], metavar="[CONTROLLER:]KEY.PATH=VALUE")
    p = sub.add_parser("compare", help="run PPC and the baselines on the same scenarios and tabulate them")
    p.add_argument("scenarios", nargs="+", type=Path, metavar="SCENARIO", help="scenario YAML files")
    p.add_argument("--controllers", default="ppc,chung2009,smc",
                   help="comma-separated registered types or path/to/file.py:Class (default: ppc,chung2009,smc)")
    p.add_argument("--out", type=Path, help="output folder (default runs/compare/)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output folder")
    p.add_argument("--duration", type=float, help="override every run's duration [s]")
    p.add_argument("--set", **sets, help="override a key of every run, or of one controller's runs with a "
                   "'chung2009:' / 'smc:' / 'ppc:' prefix, e.g. --set smc:controller.gains.phi=0")
    p.add_argument("--baselines", type=Path,
                   help="folder of tuned baseline files (default <scenario folder>/baselines)")
    p.add_argument("--transient", type=float, default=TRANSIENT, help="start of the RMS window [s] (default 25)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_compare)
    p = sub.add_parser("tune", help="random search of a baseline's gains for the least effort inside the envelope")
    p.add_argument("scenario", type=Path, help="scenario YAML file (its envelope is the constraint)")
    p.add_argument("--controller", required=True, help="a controller type that declares search_ranges")
    p.add_argument("--samples", type=int, default=30,
                   help=f"search samples (default 30, at most {MAX_SAMPLES}; sample 0 = defaults)")
    p.add_argument("--seed", type=int, default=0, help="seed of the search (default 0)")
    p.add_argument("--duration", type=float, help="override the simulated duration [s]")
    p.add_argument("--set", **sets, help="override a scenario key for every sample")
    p.add_argument("--out", type=Path, help="tuned scenario file (default <scenario folder>/baselines/"
                   "<scenario>_<controller>.yaml)")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    p.add_argument("--table", type=Path, help="search table CSV (default runs/tune_<out name>.csv)")
    p.add_argument("--workers", type=int, help="parallel runs (default 2) / local Ray CPUs")
    p.add_argument("--backend", choices=BACKENDS, default="local", help="local process pool (default) or ray")
    p.add_argument("--address", help="Ray cluster address (default: start a local Ray for the search)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_tune)

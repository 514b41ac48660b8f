"""Command line: ``ppc-mj run|validate|...`` (also ``python -m ppc_mj``).

Exit codes: 0 the command did its job (a run completed, whatever its metrics), 1 a check of
``check-controller`` failed, ``falsify`` found a violation, or a run left the envelope under
``--require-envelope``, 2 bad input (also a run that would not fit in memory or on disk, or an output folder
another run is writing into), 3 a run ended early (breach, divergence, controller error), 75 a study's backend
failed (rerun to resume), 130 interrupted.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .api import load_scenario, simulate
from .controllers import controller_class, granted_rounds, leader_sees, scenario_schema
from .controllers.sections import FALSIFY_SCHEMA_FILE, SCHEMA_FILES
from .errors import EXIT_BAD_INPUT, EXIT_EARLY, EXIT_INTERRUPTED, EXIT_LEFT_ENVELOPE, EXIT_OK, PPCError, Terminated
from .loop.demand import wheel_demand
from .loop.runner import first_period
from .outputs import budget, figures, recording
from .outputs.files import clear_outputs, default_output, output_dir, run_lock, write_json
from .scenario.analysis import feasibility, noise_floor
from .scenario.faults import Impairments
from .scenario.fields import parse_yaml, read_text
from .studies import compare, contract, falsify, sweep

__all__ = ["EXIT_BAD_INPUT", "EXIT_EARLY", "EXIT_INTERRUPTED", "EXIT_LEFT_ENVELOPE", "EXIT_OK", "build_parser",
           "main"]
# Modules that add sub-commands of their own through ``register(subparsers)``.
COMMAND_MODULES = (sweep, falsify, recording, figures, compare, contract)
# The commands whose runs are judged against the envelope; --require-envelope turns that verdict into an exit code.
JUDGED_COMMANDS = ("run", "compare", "sweep")
REQUIRE_ENVELOPE_HELP = ("exit 1 when a run left the envelope (some true |e_ij| >= rho_ij at a control instant), "
                         "for CI; without it leaving the envelope is a verdict in the results and the exit code is 0")


def _scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", type=Path, help="scenario YAML file")
    p.add_argument("--duration", type=float, help="override the simulated duration [s]")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override any scenario key (value in YAML), e.g. --set controller.backend=reference")


def load(args: argparse.Namespace):
    """The scenario named on the command line, with --duration and --set applied; a note on stderr where a
    --set controller.type left the scenario's gains behind."""
    overrides = list(args.overrides)
    if args.duration is not None:
        overrides.append(f"duration={args.duration!r}")
    scn = load_scenario(args.scenario, overrides)
    if (note := gains_note(args.scenario, overrides)) is not None:
        print(note, file=sys.stderr)
    return scn


def gains_note(path: Path, overrides: Sequence[str]) -> str | None:
    """What a --set controller.type that changes the type does to the scenario file's gains, which belong to
    the type written beside them: the new type starts from its own defaults (None when nothing was left)."""
    keys = [o.partition("=")[0].strip() for o in overrides]
    if "controller.type" not in keys:
        return None
    last = len(keys) - 1 - keys[::-1].index("controller.type")
    if any(k.startswith("controller.gains") for k in keys[last:]):
        return None
    written = (parse_yaml(read_text(path), str(path)) or {}).get("controller") or {}
    new = overrides[last].partition("=")[2].strip()
    if not written.get("gains") or written.get("type") == new:
        return None
    return (f"note: --set controller.type={new} runs its own default gains: the scenario's controller.gains are "
            f"{written.get('type')}'s; give its gains after the type, e.g. --set \"controller.gains={{...}}\"")


def cmd_validate(args: argparse.Namespace) -> int:
    scn = load(args)
    cls = controller_class(scn.controller)
    u_B0 = first_period(scn)  # the controller built and one period run on the initial state: its errors are bad input
    feas = feasibility(scn)
    print(f"{args.scenario}: valid ({scn.agents_text}, {scn.steps} steps, controller {scn.controller.type}/"
          f"{cls.backend}, sigma_min(L+A0) = {scn.graph.sigma_min:.4g} "
          f"(topology-free bound {scn.graph.sigma_min_lower_bound:.3g}))")
    print(granted(scn, cls))
    if scn.controller.type == "ppc":  # the stiffness estimate is PPC's (its log barrier)
        print(("" if feas.feasible else "warning: ") + feas.message())
    if (floor := noise_floor(scn)) is not None:
        print(floor.message())
    for line in warnings(scn, u_B0):
        print(line)
    need = budget.estimate(scn, cls.backend)
    print("\n".join(need.lines()))
    for problem in budget.problems(need, scn, default_output(scn.name)):
        print(f"warning: run would refuse this: the run {problem}")
    return EXIT_OK


def granted(scn: Any, cls: Any) -> str:
    """What the scenario grants its controller: the leader's visibility and the exchange rounds per period."""
    agents = [int(i) + 1 for i in np.flatnonzero(leader_sees(scn))]
    return (f"controller knows: the leader at agents {agents} (controller.leader_access: "
            f"{scn.controller.leader_access}), {cls.rounds} exchange round(s) with its in-neighbours per period "
            f"(granted: {granted_rounds(scn.controller, cls)}, controller.exchange_rounds)")


def warnings(scn: Any, u_B0: Any = None) -> list[str]:
    """What to say before a run: link-loss windows during which Assumption A fails, and reaction wheels
    that the law's first command (``u_B0``, computed unless given) or the leader's momentum would saturate."""
    demand = wheel_demand(scn, u_B0)
    return (Impairments(scn.faults, scn.graph, scn.n, scn.control_period, scn.seed).warnings()
            + ([] if demand is None else demand.warnings()))


def summary_lines(metrics: dict) -> list[str]:
    """A short human summary of a run's metrics ('-' where a figure does not apply)."""
    m = {k: ("-" if v is None else v) for k, v in metrics.items()}

    def g(key: str, fmt: str) -> str:
        return _figure(m, key, fmt)

    return [f"status: {m['status']}" + (f" ({m['message']})" if m.get("message") else ""),
            f"  end time {m['end_time']:.3f} s of {m['duration']:g} s, {m['steps']} steps, "
            f"wall {m['wall_time_s']:.1f} s ({g('real_time_factor', '.3g')}x real time)",
            f"  max |xi| {m['max_abs_xi']:.4f}  envelope violated: {m['envelope_violated']}",
            f"  final max |e| {g('final_max_abs_error', '.3g')}  " + (f"max |tau| {m['max_abs_tau']:.3g}" if
                                                                      "max_abs_tau" in m else
                                                                      f"max |u_B| {m['max_abs_u_B']:.3g}"),
            f"  consensus spread {g('consensus_spread', '.3g')}  parameter error {g('parameter_error', '.3g')}",
            *hardware_lines(m)]


def _figure(m: dict, key: str, fmt: str) -> str:
    """Figure ``key`` of the summary's metrics, formatted ('-' where it does not apply)."""
    return m[key] if m[key] == "-" else format(m[key], fmt)


def hardware_lines(m: dict) -> list[str]:
    """The summary of the hardware figures a run has (none for the rigid body)."""
    def g(key: str) -> str:
        return _figure(m, key, ".4g")

    out = []
    if "max_wheel_speed" in m:
        out.append(f"  wheels: max speed {g('max_wheel_speed')} rad/s ({g('max_wheel_speed_rpm')} rpm), "
                   f"torque-saturated {g('torque_saturation_time')} s, speed-saturated {g('speed_saturation_time')} s "
                   f"(at the speed limit {g('time_at_speed_limit')} s), torque off its command "
                   f"{g('torque_direction_lost_time')} s")
    if "peak_total_angular_momentum" in m:
        out.append(f"  peak total angular momentum {g('peak_total_angular_momentum')} N m s"
                   + (f", peak wheel momentum {g('peak_wheel_momentum')} N m s" if "peak_wheel_momentum" in m else ""))
    if "max_panel_deflection" in m:
        out.append(f"  panels: max deflection {g('max_panel_deflection')} rad")
    return out


def cmd_run(args: argparse.Namespace) -> int:
    scn = load(args)
    out = output_dir(args.out, scn.name, args.force, inputs=(args.scenario,))
    backend = controller_class(scn.controller).backend
    u_B0 = first_period(scn)  # a controller that fails on the initial state is refused before any file is written
    budget.check(budget.estimate(scn, backend, recording=not args.no_recording), scn, out)
    with run_lock(out):
        clear_outputs(out, (recording.RECORDING_FILE, figures.FIGURES_DIR))  # --force: no stale file beside the new
        return _run(args, scn, out, backend, u_B0)


def _run(args: argparse.Namespace, scn: Any, out: Path, backend: str, u_B0: Any) -> int:
    feas = feasibility(scn)
    if not feas.feasible and scn.controller.type == "ppc":  # the stiffness estimate is PPC's (its log barrier)
        print(f"warning: {feas.message()}", file=sys.stderr)
    if (floor := noise_floor(scn)) is not None and not floor.holds:
        print(floor.message(), file=sys.stderr)
    for line in warnings(scn, u_B0):
        print(line, file=sys.stderr)
    if not args.quiet:
        print(f"running {scn.name}: {scn.agents_text}, {scn.duration:g} s, timestep {scn.timestep:g} s "
              f"({scn.integrator}), control {scn.control_rate:g} Hz, backend {backend}",
              file=sys.stderr)
    sinks: list[Any] = []
    if args.spawn or args.connect:  # fails here, before the run, if no viewer answers
        sinks.append(recording.open_live(scn, args.spawn, args.connect))
    if not args.no_recording:
        sinks.append(recording.RecordingFile(scn, out / recording.RECORDING_FILE, feas))
    # the series and the recording stream into out/ as the run goes; metrics.json completes the folder
    result = simulate(scn, quiet=args.quiet, out=out, sinks=sinks, feas=feas)
    for sink in sinks:
        try:
            sink.close(result)
        except Exception as exc:  # a recording that could not be completed (a full disk): the run says so
            sink_failed(result, out, f"{type(sink).__name__}: completing it failed ({type(exc).__name__}: {exc})")
    for line in summary_lines(result.metrics):
        print(line)
    print(f"results in {out}/")
    if result.status != "completed":
        return EXIT_INTERRUPTED if result.status == "interrupted" else EXIT_EARLY
    m = result.metrics
    if args.require_envelope and m["envelope_violated"]:
        print(f"error: --require-envelope: the run left the envelope at t = {m['first_violation_time']:.6g} s "
              f"(max |xi| {m['max_abs_xi']:.4f})", file=sys.stderr)
        return EXIT_LEFT_ENVELOPE
    return EXIT_OK


def sink_failed(result: Any, out: Path, why: str) -> None:
    """A run whose recording (or other sink) could not be completed is not a completed run: its status
    and message say so, in metrics.json too."""
    if result.status == "completed":
        result.status = "error"
    result.message = "; ".join(m for m in (result.message, why) if m)
    result.metrics.update(status=result.status, message=result.message)
    write_json(out / "metrics.json", result.metrics)


def cmd_schema(args: argparse.Namespace) -> int:
    """The JSON Schema of scenario (or sweep, or falsification) files, for editors; ``--path``: where the
    package ships it."""
    path = FALSIFY_SCHEMA_FILE if args.falsify else SCHEMA_FILES[args.sweep]
    print(path if args.path else scenario_schema(args.sweep, args.falsify), end="\n" if args.path else "")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ppc-mj", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run", help="simulate a scenario headlessly and save its results")
    _scenario_args(p)
    p.add_argument("--out", type=Path, help="output folder (default runs/<name>/)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output folder")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument("--no-recording", action="store_true", help="do not write DIR/recording.rrd")
    live = p.add_mutually_exclusive_group()
    live.add_argument("--spawn", action="store_true", help="stream to a Rerun viewer started for this run")
    live.add_argument("--connect", metavar="ADDR", help="stream to the Rerun viewer at HOST:PORT (or a "
                      "rerun+http://HOST:PORT/proxy URL)")
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("validate", help="check a scenario file without running it")
    _scenario_args(p)
    p.set_defaults(func=cmd_validate)
    p = sub.add_parser("schema", help="print the JSON Schema of scenario files (editors complete and check keys "
                       "with it: see the README)")
    study = p.add_mutually_exclusive_group()
    study.add_argument("--sweep", action="store_true", help="the schema of sweep files instead")
    study.add_argument("--falsify", action="store_true", help="the schema of falsification files instead")
    p.add_argument("--path", action="store_true", help="print where the package ships the schema file instead")
    p.set_defaults(func=cmd_schema)
    for module in COMMAND_MODULES:
        module.register(sub)
    for name in JUDGED_COMMANDS:  # one flag with one meaning on every command that runs scenarios
        sub.choices[name].add_argument("--require-envelope", action="store_true", help=REQUIRE_ENVELOPE_HELP)
    sub.choices["plot"].set_defaults(func=cmd_plot)
    return parser


def cmd_plot(args: argparse.Namespace) -> int:
    """``ppc-mj plot DIR``: a sweep folder's figures (one with sweep.json), else a run folder's."""
    if (args.dir / "sweep.json").is_file():
        for path in sweep.plot_sweep(args.dir):
            print(path)
        return EXIT_OK
    return figures.cmd_plot(args)


class _Dropping:
    """A standard stream whose reader has gone (``ppc-mj run ... | head -3``): what is written after is
    dropped, the descriptor is pointed at /dev/null (so neither the interpreter's last flush nor a
    library writing to the descriptor fails), and the command goes on writing its files."""

    def __init__(self, stream: Any) -> None:
        self._stream, self.closed_by_reader = stream, False

    def _guard(self, call: Any, *args: Any) -> Any:
        if self.closed_by_reader:
            return None
        try:
            return call(*args)
        except (BrokenPipeError, ConnectionResetError, ValueError):  # ValueError: the stream itself was closed
            self.closed_by_reader = True
            try:
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, self._stream.fileno())
                os.close(devnull)
            except (OSError, ValueError):
                pass
            return None

    def write(self, text: str) -> int:
        self._guard(self._stream.write, text)
        return len(text)

    def flush(self) -> None:
        self._guard(self._stream.flush)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


HANDLED_SIGNALS = ("SIGTERM", "SIGHUP")


def _install_signal_handlers(received: list[int]) -> dict[int, Any]:
    """SIGTERM and SIGHUP raise Terminated (a KeyboardInterrupt) in the main thread, once: a run ends as on
    Ctrl-C and saves what it simulated; a second signal while it saves is not let to cut the files short.
    ``received`` collects the signals; returns the handlers replaced."""

    def handler(signum: int, frame: Any) -> None:
        received.append(signum)
        if len(received) == 1:
            raise Terminated(signum, signal.Signals(signum).name)

    previous = {}
    for name in HANDLED_SIGNALS:
        if hasattr(signal, name):
            num = getattr(signal, name)
            previous[num] = signal.signal(num, handler)
    return previous


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ppc-mj``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    received: list[int] = []
    previous = _install_signal_handlers(received) if threading.current_thread() is threading.main_thread() else {}
    streams = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = _Dropping(sys.stdout), _Dropping(sys.stderr)
    try:
        code = args.func(args)
        return 128 + received[0] if received else code  # a run or a sweep that ended on a signal saved its files
    except PPCError as exc:
        for line in str(exc).splitlines():  # a scenario's problems, one per line
            print(f"error: {line}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Terminated as exc:
        print(str(exc), file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        sys.stdout, sys.stderr = streams
        for num, old in previous.items():
            signal.signal(num, old)


if __name__ == "__main__":
    sys.exit(main())

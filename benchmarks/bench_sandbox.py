"""Cost of the process boundary a user's controller runs behind (``ppc_mj.loop.sandbox``), per control period.

For N = 6 and 60 spacecraft (ring graphs, the leader seen by agent 1, scenario 1's data otherwise), in one
process, rounds interleaved, each figure the minimum over the rounds:

- ``call``: one control period's controller calls, on the arguments the loop builds, through the
  ``Isolated`` proxy (the worker process) against the same class called in this process, timed period by
  period: the median (what a period costs when its core is free) and the mean (with the waits of a busy
  machine: each hand-over lets the kernel run another process first), and the CPU time of both processes
  per period (``/proc/<pid>/schedstat``, whatever else the machine runs). The boundary is isolated minus
  in-process;
- ``loop``: a whole run (RK4 1 ms, control at 1 kHz, ``--periods`` control periods) through
  ``ppc_mj.simulate`` with ``controller.isolation: process`` against ``none``: the runner's own wall time of
  its stepping loop per control period, and the CPU time of both processes per period;
- ``start``: the worker's start-up, fork to its controller built (``Isolated.start_s``);
- ``floor``: a bare one-byte pipe round trip to a forked process that only echoes it, placed the same way:
  what the kernel's hand-over itself costs on this machine at this moment, beside which the boundary's
  own work (copies into and out of shared memory, rebuilding the arguments) is the rest;

for three controllers: ``trivial`` (zero torque, the default broadcast: one round trip a period), ``pd``
(examples/pd_consensus.py, a realistic Python law, default broadcast) and ``pd+broadcast`` (the same law
broadcasting its own fields: two round trips a period).

``--affinity`` places the two processes: ``same`` pins this process and the worker to one core (they run in
lockstep, so one core never has both runnable), ``split`` puts them on two different cores (each wake-up
crosses cores), ``free`` leaves both to the kernel; ``all`` measures the three in turn. The machine's load
average is printed with the figures: on a shared machine the means depend on it, the medians and CPU
times much less.

Run: python benchmarks/bench_sandbox.py [--sizes 6 60] [--rounds 5] [--periods 2000] [--affinity all]
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import os
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples"))

from bench_model import machine_line  # noqa: E402
from pd_consensus import PDConsensus  # noqa: E402

import ppc_mj  # noqa: E402
from ppc_mj import Command, Controller  # noqa: E402
from ppc_mj.loop.runner import PythonPeriod, controller_for, loop_parts  # noqa: E402
from ppc_mj.loop.sandbox import Isolated  # noqa: E402
from ppc_mj.maths.graph import ring  # noqa: E402

SCENARIO1 = ROOT / "scenarios" / "scenario1_1khz.yaml"
GOAL_US = 20.0  # the boundary's cost per period at N = 6


class Trivial(Controller):
    """Zero torque, the default broadcast."""

    def command(self, t, meas, inbox, leader):
        return Command(np.zeros_like(meas.x))


class PDBroadcasting(PDConsensus):
    """examples/pd_consensus.py's law with a broadcast of its own (a second round trip a period)."""

    def broadcast(self, round, t, meas, inbox, leader):
        return {"x": meas.x, "x_dot": meas.x_dot}


CONTROLLERS: dict[str, type[Controller]] = {"trivial": Trivial, "pd": PDConsensus, "pd+broadcast": PDBroadcasting}


def scenario(n: int, cls: type[Controller], periods: int, isolation: str) -> Any:
    """Scenario 1 at 1 kHz on a ring of n, run by ``cls`` (defined in this file) with ``isolation``."""
    raw = yaml.safe_load(SCENARIO1.read_text())
    raw.update(name=f"bench_sandbox_n{n}", duration=periods * 1e-3, log_rate=100.0)
    raw["spacecraft"]["count"] = n
    raw["graph"] = {"neighbors": ring(n), "offsets": {}}
    raw["controller"] = {"type": f"{Path(__file__).resolve()}:{cls.__name__}" if cls is not PDConsensus else
                         f"{ROOT / 'examples' / 'pd_consensus.py'}:PDConsensus",
                         "isolation": isolation, "performance": raw["controller"]["performance"]}
    return ppc_mj.scenario_from_dict(raw)


@contextlib.contextmanager
def placed(affinity: str) -> Iterator[Callable[[int], None]]:
    """This process on core 0 (``same``, ``split``) or anywhere (``free``); yields what places a worker:
    on core 0 too (``same``, inherited), on core 1 (``split``)."""
    before = os.sched_getaffinity(0)
    cores = sorted(before)
    if affinity != "free":
        os.sched_setaffinity(0, {cores[0]})

    def place(pid: int) -> None:
        if affinity == "split":
            os.sched_setaffinity(pid, {cores[1 % len(cores)]})

    try:
        yield place
    finally:
        os.sched_setaffinity(0, before)


def cpu_s(pid: int | str = "self") -> float:
    """Seconds a process's main thread has run on a CPU (/proc/<pid>/schedstat, in ns)."""
    return int(Path(f"/proc/{pid}/schedstat").read_text().split()[0]) * 1e-9


def call_case(n: int, cls: type[Controller], affinity: str, periods: int) -> dict[str, float]:
    """Per control period of the controller's calls, in this process and through the worker: median and mean
    wall time and CPU time [us]; and the worker's start-up [ms]."""
    scn = scenario(n, cls, 10, "none")
    plant, envelope, sees = loop_parts(scn)
    direct = controller_for(scn, None, envelope, "bench")  # isolation: none, so built in this process
    path = PythonPeriod(direct, scn, *period_parts(scn, plant, direct, sees))
    args = path_args(path, scn)
    with placed(affinity) as place:
        isolated = Isolated(type(direct), direct.setup, scn.graph, "bench")
        place(isolated.worker.pid)
        try:
            figures = {"start_ms": isolated.start_s * 1e3}
            for label, ctrl in (("here", direct), ("there", isolated)):
                per_period(ctrl, args, 50)  # warm
                cpu0 = cpu_s() + (cpu_s(isolated.worker.pid) if ctrl is isolated else 0.0)
                walls = per_period(ctrl, args, periods)
                cpu1 = cpu_s() + (cpu_s(isolated.worker.pid) if ctrl is isolated else 0.0)
                figures.update({f"{label}_median": float(np.median(walls)), f"{label}_mean": float(np.mean(walls)),
                                f"{label}_cpu": (cpu1 - cpu0) / periods * 1e6})
        finally:
            isolated.close()
    return figures


def period_parts(scn: Any, plant: Any, ctrl: Controller, sees: Any) -> tuple[Any, ...]:
    """PythonPeriod's arguments after the controller and scenario, for a run of ``scn``."""
    from ppc_mj.loop.log import Log, diagnostic_layout
    from ppc_mj.loop.referee import Referee
    from ppc_mj.scenario.build import initial_envelope
    from ppc_mj.scenario.faults import Impairments

    imp = Impairments(scn.faults, scn.graph, scn.n, scn.control_period, scn.seed)
    imp.chunk(np.zeros(1))
    log = Log.allocate(1, scn.n, diagnostics=diagnostic_layout(ctrl.diagnostics))
    referee = Referee(scn.graph, initial_envelope(scn), scn.x_init, False)
    return referee, sees, imp, plant, log, "bench"


def path_args(path: PythonPeriod, scn: Any) -> tuple[Any, Any, Any]:
    """One period's measurement, inbox and leader view, as the loop builds them at t = 0."""
    from ppc_mj.loop.runner import leader_table

    path.load_chunk(0, leader_table(scn, np.zeros(1)))
    return path.sense(0, 0.0)


def per_period(ctrl: Controller, args: tuple[Any, Any, Any], periods: int) -> np.ndarray:
    """Wall time [us] of each period's controller calls (broadcast in each round, command), same arguments."""
    meas, inbox, leader = args
    walls = np.empty(periods)
    clock = time.perf_counter
    for k in range(periods):
        t = k * 1e-3
        start = clock()
        for r in range(ctrl.rounds):
            ctrl.broadcast(r, t, meas, inbox, leader)
        ctrl.command(t, meas, inbox, leader)
        walls[k] = clock() - start
    return walls * 1e6


def floor_case(affinity: str, periods: int) -> dict[str, float]:
    """Median and mean wall time [us] of a bare one-byte pipe round trip to a forked echo process."""
    ask_r, ask_w = os.pipe()
    answer_r, answer_w = os.pipe()
    with placed(affinity) as place:
        pid = os.fork()
        if pid == 0:  # the echo: nothing but the hand-over
            while os.read(ask_r, 1) == b"x":
                os.write(answer_w, b"x")
            os._exit(0)
        place(pid)
        walls = np.empty(periods)
        clock = time.perf_counter
        for k in range(-50, periods):
            start = clock()
            os.write(ask_w, b"x")
            os.read(answer_r, 1)
            if k >= 0:
                walls[k] = clock() - start
        os.write(ask_w, b"q")
        os.waitpid(pid, 0)
    for fd in (ask_r, ask_w, answer_r, answer_w):
        os.close(fd)
    return {"median": float(np.median(walls)) * 1e6, "mean": float(np.mean(walls)) * 1e6}


def loop_case(n: int, cls: type[Controller], affinity: str, periods: int) -> dict[str, float]:
    """Per control period of a whole run's stepping loop, in process and isolated: wall and CPU time [us]."""
    figures = {}
    with placed(affinity) as place:
        for isolation in ("none", "process"):
            scn = scenario(n, cls, periods, isolation)
            worker_cpu: list[float] = []
            with placing(place, worker_cpu):
                cpu0 = cpu_s()
                result = ppc_mj.simulate(scn)
                cpu1 = cpu_s()
            assert result.status == "completed", result.message
            figures[f"{isolation}_wall"] = result.metrics["wall_time_s"] / periods * 1e6
            figures[f"{isolation}_cpu"] = (cpu1 - cpu0 + sum(worker_cpu)) / periods * 1e6
    return figures


@contextlib.contextmanager
def placing(place: Callable[[int], None], worker_cpu: list[float]) -> Iterator[None]:
    """Every worker ``Isolated`` starts meanwhile is placed by ``place``, and its CPU time is added to
    ``worker_cpu`` as it closes."""
    init, close = Isolated.__init__, Isolated.close

    def placed_init(self: Isolated, *args: Any, **kw: Any) -> None:
        init(self, *args, **kw)
        place(self.worker.pid)

    def closing(self: Isolated) -> None:
        if self.worker.status is None:
            worker_cpu.append(cpu_s(self.worker.pid))
        close(self)

    Isolated.__init__, Isolated.close = placed_init, closing
    try:
        yield
    finally:
        Isolated.__init__, Isolated.close = init, close


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[6, 60])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--periods", type=int, default=2000, help="control periods per timed case")
    parser.add_argument("--affinity", choices=("same", "split", "free", "all"), default="all")
    args = parser.parse_args()
    placements = ("same", "split", "free") if args.affinity == "all" else (args.affinity,)
    print(f"# {datetime.date.today()}  {machine_line()}; {args.rounds} rounds, {args.periods} periods a case, "
          "minimum over rounds")
    best: dict[tuple, dict[str, float]] = {}
    for _ in range(args.rounds):
        for affinity in placements:
            got = floor_case(affinity, args.periods)
            best[(affinity, "floor")] = {k: min(v, best.get((affinity, "floor"), {}).get(k, np.inf))
                                         for k, v in got.items()}
            for n in args.sizes:
                for name, cls in CONTROLLERS.items():
                    for kind, case in (("call", call_case), ("loop", loop_case)):
                        got = case(n, cls, affinity, args.periods)
                        key = (affinity, n, name, kind)
                        best[key] = {k: min(v, best.get(key, {}).get(k, np.inf)) for k, v in got.items()}
    print(f"load average at the end: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
    print("per control period [us]; call: the controller's calls alone, median / mean wall, CPU of both processes; "
          "loop: a whole run's loop wall / CPU; boundary = isolated - in process")
    print(f"{'affinity':8} {'N':>3} {'controller':13} | {'median here':>11} {'there':>7} {'boundary':>8} | "
          f"{'mean here':>9} {'there':>7} {'boundary':>8} | {'CPU boundary':>12} | {'loop none':>9} {'process':>8} "
          f"{'boundary':>8} {'CPU boundary':>12} | {'start':>8}")
    for affinity in placements:
        f = best[(affinity, "floor")]
        print(f"{affinity:8} floor: a bare one-byte pipe round trip, median {f['median']:.1f} us, mean "
              f"{f['mean']:.1f} us")
        for n in args.sizes:
            for name in CONTROLLERS:
                c, lp = best[(affinity, n, name, "call")], best[(affinity, n, name, "loop")]
                print(f"{affinity:8} {n:>3} {name:13} | {c['here_median']:>11.1f} {c['there_median']:>7.1f} "
                      f"{c['there_median'] - c['here_median']:>8.1f} | {c['here_mean']:>9.1f} {c['there_mean']:>7.1f} "
                      f"{c['there_mean'] - c['here_mean']:>8.1f} | {c['there_cpu'] - c['here_cpu']:>12.1f} | "
                      f"{lp['none_wall']:>9.1f} {lp['process_wall']:>8.1f} "
                      f"{lp['process_wall'] - lp['none_wall']:>8.1f} {lp['process_cpu'] - lp['none_cpu']:>12.1f} | "
                      f"{c['start_ms']:>5.1f} ms")
    print(f"goal: the boundary under {GOAL_US:g} us per period at N = 6")


if __name__ == "__main__":
    main()

"""What a run will take before it starts: physics steps, wall time, memory and disk.

``validate`` prints the estimate; ``run`` refuses (exit code 2) a run whose memory or outputs would not
fit, and says what to change. The figures are estimates:

* wall time: steps x agents x a per-agent-step cost measured with ``ppc-mj run`` on the 2-core machine of
  the README's table (fast backend: scenario1.yaml, Euler 5 us, 100 s for 1.2e7 steps of 6 agents ->
  1.4 us; scenario1_1khz.yaml, RK4 1 ms, 1.8 s for 6e4 steps -> 5 us), x10 for the other backends
  (``benchmarks/bench_loop.py``: the reference backend costs 6-20x the fast one), plus the compile.
* memory: the series are streamed to the run folder in blocks (``loop.runner.BUFFER_ROWS`` rows held,
  metrics read back in blocks), so what a run holds does not grow with its duration: twice the buffer,
  over the process's own ~0.4 GB (``benchmarks/bench_memory.py``).
* disk: timeseries.h5 (rows x the row's doubles, the controller's declared diagnostics included),
  timeseries.npz beside it for runs of up to NPZ_MAX_BYTES of series, the recording (about 450 bytes per
  agent and sample: ``benchmarks/bench_recording.py``, scenario 1 at 100 Hz for 60 s is ~16 MB; each
  declared diagnostic value is one more plotted series, at that rate's ~20 bytes a value) and the small
  files. A chain's recording is counted from what it writes (``outputs.recording.sampled_paths``: the
  entity paths of every sample, the arms' bodies from the MJCF): each path costs
  RECORDING_BYTES_PER_ENTITY_ROW a sample and RECORDING_BYTES_PER_CHUNK a drained block (a block at least
  every ``loop.runner.FLUSH_PERIOD`` of the run's wall time, so a slow run's many small blocks weigh), over
  the static scene and blueprint (fitted with ``rerun rrd stats`` on arm2_scenario1 runs of 200 to 2000
  samples at 100 Hz and 1 kHz: 1165 bytes a chunk, 22 bytes an entity's sample, 0.86 MB static).
"""

from __future__ import annotations

import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from ..controllers import controller_class
from ..controllers.base import DIAGNOSTICS
from ..errors import ResourceError
from ..loop.log import Log, scenario_layout, series_name
from ..loop.runner import BUFFER_ROWS, FLUSH_PERIOD, log_rows
from ..scenario.build import Scenario
from .files import NPZ_MAX_BYTES
from .recording import SHOWN, sampled_paths

AGENT_STEP_S = {"Euler": 1.4e-6, "implicitfast": 1.4e-6, "RK4": 5e-6}  # fast backend [s per agent and step]
OTHER_BACKEND_FACTOR = 10.0
COMPILE_S = 3.0  # imports, loading the cached compiled code and the per-process callback trampoline
RECORDING_BYTES_PER_AGENT_SAMPLE = 450
# A declared diagnostic's value per agent and sample in the recording: one more plotted series, as each of the
# ~22 values of the 450 bytes above is (poses, e, +-rho, u, theta_hat, reported xi).
RECORDING_BYTES_PER_VALUE = 20
# A chain's recording, from its entity paths (module docstring).
RECORDING_BYTES_PER_ENTITY_ROW = 22
RECORDING_BYTES_PER_CHUNK = 1165
RECORDING_STATIC_BYTES = 860_000
SMALL_FILES_BYTES = 1 << 20  # metrics.json, scenario.yaml, the lock
MEMORY_FACTOR = 2.0  # the buffer, then a block drained from it
PROCESS_BYTES = 400 * 2**20  # the interpreter, MuJoCo, Pinocchio, numba and Rerun loaded


@dataclass(frozen=True)
class Budget:
    """The estimate of one run."""

    steps: int
    rows: int  # log samples
    row_bytes: int
    wall_s: float
    memory_bytes: int
    disk_bytes: int
    recording_bytes: int  # 0 without the recording (in memory and on disk)

    def lines(self) -> list[str]:
        """What ``validate`` prints."""
        rec = f" + recording {size_text(self.recording_bytes)}" if self.recording_bytes else ""
        return [f"estimate: {self.steps:.4g} physics steps, wall time ~{duration_text(self.wall_s)}, memory "
                f"~{size_text(self.memory_bytes)} (series streamed to disk, whatever the duration), disk "
                f"~{size_text(self.disk_bytes)} ({self.rows:.4g} samples x {self.row_bytes} bytes{rec})"]


def estimate(scn: Scenario, backend: str, recording: bool = True, in_memory: bool = False) -> Budget:
    """Steps, wall time, memory and disk of running ``scn`` with ``backend`` (see the module docstring), with
    the series its controller declares; ``in_memory``: the run keeps its whole series in memory (a sweep
    sample, a tuning sample) rather than streaming them to a file."""
    steps, rows, hw = scn.steps, log_rows(scn), scn.hardware
    layout = scenario_layout(scn, controller_class(scn.controller))
    declared = sum(list(layout.values())[len(DIAGNOSTICS):])  # the controller's own series
    row_bytes = Log.row_bytes(scn.n, 0 if hw.wheels is None else len(hw.wheels.axes),
                              0 if hw.panels is None else hw.panels.count, sum(layout.values()), hw.momentum_width,
                              scn.navigation is not None, scn.p, scn.is_chain)
    per_step = AGENT_STEP_S.get(scn.integrator, max(AGENT_STEP_S.values())) * scn.n
    wall = steps * per_step * (1.0 if backend == "fast" else OTHER_BACKEND_FACTOR) + COMPILE_S
    series = rows * row_bytes
    if not recording:
        rec = 0
    elif scn.is_chain:
        rec = chain_recording_bytes(scn, rows, layout, wall - COMPILE_S)
    else:
        rec = rows * scn.n * (RECORDING_BYTES_PER_AGENT_SAMPLE + RECORDING_BYTES_PER_VALUE * declared)
    memory = int(MEMORY_FACTOR * min(rows, BUFFER_ROWS) * row_bytes) + (series if in_memory else 0) + PROCESS_BYTES
    disk = series + (series if series <= NPZ_MAX_BYTES else 0) + rec + SMALL_FILES_BYTES
    return Budget(steps, rows, row_bytes, wall, memory, disk, rec)


def chain_recording_bytes(scn: Scenario, rows: int, layout: dict[str, int], run_s: float) -> int:
    """The recording of a chain scenario's run of ``rows`` samples taking ``run_s`` of wall time, its
    controller's diagnostics ``layout``: every sampled entity path's samples and drained blocks (module
    docstring)."""
    series = {series_name(d): w for d, w in layout.items() if series_name(d) not in SHOWN}
    paths = len(sampled_paths(scn, series))
    blocks = max(math.ceil(rows / BUFFER_ROWS), math.ceil(max(run_s, 0.0) / FLUSH_PERIOD))
    return RECORDING_STATIC_BYTES + paths * (rows * RECORDING_BYTES_PER_ENTITY_ROW + blocks * RECORDING_BYTES_PER_CHUNK)


def problems(budget: Budget, scn: Scenario, out: Path) -> list[str]:
    """Why the run would not fit in the available memory or on the disk of ``out`` (empty if it fits or
    the machine does not say), each saying what to change."""
    out_of: list[str] = []
    memory = available_memory()
    if memory is not None and budget.memory_bytes > memory:
        out_of.append(f"needs ~{size_text(budget.memory_bytes)} of memory, {size_text(memory)} available (it "
                      "does not depend on the duration; fewer spacecraft, or free memory)")
    free = shutil.disk_usage(existing_parent(out)).free
    if budget.disk_bytes > free:
        out_of.append(f"needs ~{size_text(budget.disk_bytes)} of disk for its outputs, {size_text(free)} free "
                      f"under {existing_parent(out)}{_fix(budget, scn, free / budget.disk_bytes)}")
    return out_of


def check_held(budgets: list[Budget], workers: int, what: str) -> None:
    """Raise ResourceError (exit code 2) before a study whose ``workers`` runs at once, each holding its log
    buffer and series in memory (``estimate(..., in_memory=True)``), could not allocate them in the
    available memory; ``what`` names the study's options in the message."""
    memory = available_memory()
    held = max((b.memory_bytes - PROCESS_BYTES for b in budgets), default=0)
    if memory is None or workers * held <= memory:
        return
    rows = max(budgets, key=lambda b: b.memory_bytes - PROCESS_BYTES)
    raise ResourceError(f"{what}: {workers} runs at once, each holding its series in memory ({rows.rows:.4g} samples "
                        f"x {rows.row_bytes} bytes, ~{size_text(held)}), need ~{size_text(workers * held)}; "
                        f"{size_text(memory)} available: lower --workers, the duration or the log_rate")


def check(budget: Budget, scn: Scenario, out: Path) -> None:
    """Raise ResourceError (exit code 2) if the run would not fit; see ``problems``."""
    out_of = problems(budget, scn, out)
    if out_of:
        raise ResourceError(f"log_rate, duration: the run {' and '.join(out_of)}")


def _fix(budget: Budget, scn: Scenario, fraction: float) -> str:
    """What to change so that the run takes ``fraction`` of its estimate (or less)."""
    keep = 0.8 * fraction
    rec = (f"; or drop the recording with --no-recording (~{size_text(budget.recording_bytes)} less)"
           if budget.recording_bytes else "")
    return (f"; lower log_rate to at most {scn.log_rate * keep:.3g} Hz (now {scn.log_rate:g} Hz, a divisor "
            f"of the control rate) or shorten duration to at most {scn.duration * keep:.3g} s "
            f"(now {scn.duration:g} s){rec}")


def available_memory() -> int | None:
    """MemAvailable of /proc/meminfo in bytes, else the free physical pages, else None."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def existing_parent(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists (where the outputs' disk space is measured)."""
    path = Path(os.path.abspath(path))
    while not path.exists():
        path = path.parent
    return path


def size_text(n: float) -> str:
    """Bytes as 1.5 MiB, 17.5 TiB, ..."""
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if abs(n) < 1024 or unit == "EiB":
            return f"{n:.0f} bytes" if unit == "bytes" else f"{n:.3g} {unit}"
        n /= 1024
    raise AssertionError("unreachable")


def duration_text(s: float) -> str:
    """Seconds as 12 s, 3.5 min, 4.2 h, 6.1 days, 3.2e+04 years."""
    for limit, unit, size in ((120, "s", 1), (7200, "min", 60), (172800, "h", 3600), (730 * 86400, "days", 86400)):
        if s < limit:
            return f"{s / size:.3g} {unit}"
    years = s / (365.25 * 86400)
    return f"{years:.3g} years" if math.isfinite(years) else "forever"

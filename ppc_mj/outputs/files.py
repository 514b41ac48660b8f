"""A run's folder: timeseries.h5 (streamed as the run goes), timeseries.npz (runs up to NPZ_MAX_BYTES of
series), the resolved scenario.yaml and metrics.json (written last, atomically: its presence means the
rest is complete), the lock a run holds on its folder while it writes there, and ``load_run`` to read one back (also
folders from before timeseries.h5).

timeseries.h5 holds one dataset per series, rows along the first axis (resizable, chunked), written
block by block in HDF5's single-writer/multiple-reader (SWMR) mode and flushed after every block: a run
killed at any point leaves a file whose rows up to its last flush read back (``h5py.File(path, "r",
swmr=True)``), and ``h5py.File(path)["q"][:]`` reads a finished run's series in one call."""

from __future__ import annotations

import ctypes
import json
import math
import os
import re
import shutil
import tempfile
import time
import zipfile
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import yaml

from ..controllers.base import DIAGNOSTICS
from ..errors import PPCError, ResourceError
from ..loop.log import series_name
from ..loop.navigation import NAV_SERIES
from ..loop.referee import truth_widths
from ..loop.runner import BUFFER_ROWS, RunResult, run_constants
from ..maths.attitude import Array
from ..scenario.build import Scenario


def atomic_write_bytes(path: Path, write: Callable[[Any], None], suffix: str = "") -> None:
    """Write through a temporary file in the same folder and rename it into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.fchmod(fd, 0o666 & ~umask)  # mkstemp makes 0600; results are as readable as any other file
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: Path, data: dict) -> None:
    """Atomic write of strict JSON (RFC 8259, which has no NaN or Infinity): a number that is not finite (an
    effort that overflowed, a NaN figure) is written as null, as a figure that does not apply is."""
    text = json.dumps(strict(data), indent=2, sort_keys=False, allow_nan=False).encode()
    atomic_write_bytes(path, lambda fh: fh.write(text))


def strict(o: Any) -> Any:
    """``o`` with NumPy values as plain ones and every non-finite number as None, for strict JSON."""
    if isinstance(o, dict):
        return {k: strict(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [strict(v) for v in o]
    if isinstance(o, np.ndarray):
        return strict(o.tolist())
    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if o is None or isinstance(o, str | int | float):
        return o
    raise TypeError(f"{type(o).__name__} is not JSON")


SERIES_FILE = "timeseries.h5"
NPZ_FILE = "timeseries.npz"
# Series without a row axis (formation: c_i of eq. 5; coordinate_names: a chain's joints, ``run_constants``).
CONSTANTS = ("theta", "theta_names", "formation", "coordinate_names")
NPZ_MAX_BYTES = 64 * 2**20  # series up to this size are also written as timeseries.npz (60 s at 100 Hz: 8 MB)


def _row_shapes(scn: Scenario, diagnostics: Mapping[str, int]) -> dict[str, tuple[int, ...]]:
    """Each per-row series and the shape of one row, in the order of the run's series (the referee's e, rho,
    xi, then the controller's ``diagnostics`` layout; the hardware's and the navigation's last, when the scenario
    has them). A chain's rows are P wide, its joint velocities ``q_dot`` where a spacecraft has ``omega``."""
    n, hw, p = scn.n, scn.hardware, scn.p
    shapes = {"q_dot" if scn.is_chain else "omega": (n, p), "u": (n, p),
              **{k: (n, w) for k, w in truth_widths(p).items()},
              **{series_name(k): (n, w) for k, w in diagnostics.items()}, "q": (n, p), "t": (), "q_leader": (p,)}
    if hw.wheels is not None:
        shapes.update(wheel_speed=(n, len(hw.wheels.axes)), wheel_torque=(n, len(hw.wheels.axes)))
    if hw.panels is not None:
        shapes["panel_deflection"] = (n, hw.panels.count)
    if hw.momentum_width:
        shapes["angular_momentum"] = (n, hw.momentum_width)
    if scn.navigation is not None:
        shapes.update({name: (n, width) for name, width in NAV_SERIES.items()})
    return shapes


def _checksum(data: Array) -> dict[str, Any]:
    """Fletcher32 on every dataset that can have it (a chunked one: not a scalar or an empty array): changed
    bytes read back as an error, not as other data."""
    return {"fletcher32": True} if data.ndim and data.size else {}


class SeriesFile:
    """A run's series streamed to an HDF5 file: every block appended to resizable datasets and flushed
    (SWMR), so the file holds every row up to the last block whatever stops the process. The run's
    constants (theta, theta_names, formation; a chain's coordinate_names) are written when the file is opened: SWMR
    adds no dataset later."""

    def __init__(self, path: Path, scn: Scenario, chunk_rows: int = BUFFER_ROWS,
                 diagnostics: Mapping[str, int] = DIAGNOSTICS) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path, self.rows = path, 0
        if path.is_symlink():
            path.unlink()  # a link planted in the folder: the series go into the folder, not where it points
        # Built under a name of its own and moved into place once in SWMR mode: until then the writer holds
        # HDF5's exclusive lock, and a reader polling the folder would take the file for a damaged one.
        part = path.with_name(f".{path.name}.{os.getpid()}.part")
        try:
            self.file = h5py.File(part, "w", libver="latest", track_order=True)
        except OSError as exc:
            raise PPCError(f"{path}: cannot write the series there ({exc})") from None
        try:
            self.shapes = _row_shapes(scn, diagnostics)
            for name, shape in self.shapes.items():
                self.file.create_dataset(name, shape=(0, *shape), maxshape=(None, *shape),
                                         chunks=(chunk_rows, *shape), dtype="f8", fillvalue=np.nan, fletcher32=True)
            for name, data in run_constants(scn).items():
                self._constant(name, data=data.astype("S") if data.dtype.kind == "U" else data)
            self.file.swmr_mode = True
            self.file.flush()
            os.replace(part, path)
        except BaseException:
            self.file.close()
            part.unlink(missing_ok=True)
            raise

    def _constant(self, name: str, data: Array) -> None:
        self.file.create_dataset(name, data=data, **_checksum(np.asarray(data)))

    def append(self, block: dict[str, Array]) -> None:
        """Append a block of rows to every dataset, then flush them to the file."""
        r = len(block["t"])
        if r == 0:
            return
        for name in self.shapes:
            ds = self.file[name]
            ds.resize(self.rows + r, axis=0)
            ds[self.rows:] = block[name]
        self.rows += r
        self.file.flush()

    def finish(self, constants: dict[str, Array]) -> StoredSeries:
        """Close the file (its constants were written at open) and read the series back from it on access."""
        self.close()
        return StoredSeries(self.path)

    def close(self) -> None:
        """Flush and close the file (again: nothing)."""
        if self.file.id.valid:
            self.file.close()


def _read_attempts(fapl: Any, attempts: int) -> bool:
    """Set HDF5's metadata read attempts of ``fapl`` (SWMR readers retry a failed checksum 100 times, sleeping
    between tries: on a truncated or damaged file that is hours). h5py does not wrap the call; it is made
    on the HDF5 library h5py loaded. False if that library is not found."""
    try:
        with open("/proc/self/maps") as fh:
            lib = next(line.split()[-1] for line in fh if "/libhdf5" in line and "hl" not in line.rsplit("/", 1)[-1])
        return ctypes.CDLL(lib).H5Pset_metadata_read_attempts(ctypes.c_int64(fapl.id), ctypes.c_uint(attempts)) >= 0
    except (OSError, StopIteration, AttributeError):
        return False


def _damaged(path: Path, what: str) -> PPCError:
    return PPCError(f"{path}: {what}; the file is damaged (cut short by a copy or a full disk, or its bytes "
                    "changed): run the scenario again, or restore the file from a copy")


def _open(path: Path) -> h5py.File:
    """A series file for reading, or a PPCError naming it and what is wrong, within seconds whatever its
    bytes. One whose writer was killed still holds the SWMR flag and is read that way, with HDF5's
    metadata retries (meant for a live writer's half-written blocks) only while a live run holds the
    folder's lock."""
    try:
        return h5py.File(path, "r")
    except FileNotFoundError:
        raise PPCError(f"{path}: no such file; give a folder written by `ppc-mj run ... --out DIR`") from None
    except OSError as exc:
        text = str(exc)
        if "truncated file" in text:
            m = re.search(r"eof = (\d+).*stored_eof = (\d+)", text)
            size = f" ({m.group(1)} bytes of the {m.group(2)} it declares)" if m else ""
            raise _damaged(path, f"truncated{size}") from None
        if "already open for write" not in text and "consistency flag" not in text:
            raise _damaged(path, f"not a readable HDF5 file ({text})") from None
    fapl = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
    fapl.set_libver_bounds(h5py.h5f.LIBVER_LATEST, h5py.h5f.LIBVER_LATEST)
    if lock_holder(path.parent / LOCK_FILE) is None and not _read_attempts(fapl, 1):
        raise _damaged(path, "its writer stopped without closing it and this HDF5 cannot read it without "
                       "retrying for ever")
    try:
        return h5py.File(h5py.h5f.open(os.fsencode(path), h5py.h5f.ACC_RDONLY | h5py.h5f.ACC_SWMR_READ, fapl=fapl))
    except OSError as exc:
        raise _damaged(path, f"not a readable HDF5 file ({exc})") from None


@contextmanager
def _reading(path: Path, key: str | None = None) -> Iterator[h5py.File]:
    """The open series file; a failed read (a checksum, a chunk past the end) is a PPCError naming the file."""
    try:
        with _open(path) as f:
            yield f
    except OSError as exc:
        where = f"series {key!r}: " if key else ""
        raise _damaged(path, f"{where}cannot be read ({exc})") from None


def _value(ds: h5py.Dataset, sel: slice | tuple = ()) -> Array:
    out = ds[sel]
    return out.astype(str) if out.dtype.kind == "S" else out


class StoredSeries(Mapping[str, Array]):
    """A run's series in its timeseries.h5, each read (whole) on access; ``rows(key, a, b)`` reads rows a:b
    only. Rows are those every series holds (a killed run may have flushed some datasets further)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        with _reading(self.path) as f:
            self.names = list(f)
            self.length = min((len(f[k]) for k in f if f[k].ndim and k not in CONSTANTS), default=0)
            self.nbytes = sum(f[k].dtype.itemsize * f[k].size for k in f)

    def __getitem__(self, key: str) -> Array:
        if key not in self.names:
            raise KeyError(key)
        with _reading(self.path, key) as f:
            return _value(f[key], () if key in CONSTANTS else slice(0, self.length))

    def rows(self, key: str, a: int, b: int) -> Array:
        """Rows a:b of series ``key``."""
        with _reading(self.path, key) as f:
            return f[key][a:min(b, self.length)]

    def __iter__(self) -> Iterator[str]:
        return iter(self.names)

    def __len__(self) -> int:
        return len(self.names)


def _nbytes(series: Mapping[str, Array]) -> int:
    return series.nbytes if isinstance(series, StoredSeries) else sum(np.asarray(v).nbytes for v in series.values())


def write_series(path: Path, series: Mapping[str, Array]) -> None:
    """A run's series held in memory as a timeseries.h5 (names starting with '_' left out), atomically:
    written beside it, then renamed."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with h5py.File(tmp, "w", libver="latest", track_order=True) as f:
            for name, value in series.items():
                if not name.startswith("_"):
                    value = np.asarray(value)
                    data = value.astype("S") if value.dtype.kind == "U" else value
                    f.create_dataset(name, data=data, **_checksum(data))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_npz(fh: Any, series: Mapping[str, Array]) -> None:
    """np.savez's format (names starting with '_' left out), one series at a time: a streamed run's series
    are read from its file one by one, never all at once."""
    with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name in series:
            if not name.startswith("_"):
                with zf.open(f"{name}.npy", "w", force_zip64=True) as out:
                    np.lib.format.write_array(out, np.asanyarray(series[name]), allow_pickle=False)


def save(result: RunResult, scn: Scenario, out_dir: Path) -> None:
    """Complete a run folder: timeseries.npz (series up to NPZ_MAX_BYTES; a stale one is removed),
    timeseries.h5 unless the run streamed it there, the resolved scenario.yaml and, last, metrics.json."""
    out_dir.mkdir(parents=True, exist_ok=True)
    series = result.series
    streamed = isinstance(series, StoredSeries) and series.path.resolve() == (out_dir / SERIES_FILE).resolve()
    if _nbytes(series) <= NPZ_MAX_BYTES:
        atomic_write_bytes(out_dir / NPZ_FILE, lambda fh: write_npz(fh, series), ".npz")
    else:
        (out_dir / NPZ_FILE).unlink(missing_ok=True)
    if not streamed:
        write_series(out_dir / SERIES_FILE, series)
    text = yaml.safe_dump(_plain(scn.raw), sort_keys=False).encode()
    atomic_write_bytes(out_dir / "scenario.yaml", lambda fh: fh.write(text))
    write_json(out_dir / "metrics.json", result.metrics)
    result.out_dir = out_dir


LOCK_FILE = ".ppc-mj.lock"
LOCK_GRACE_S = 10.0  # a lock file without a pid this young is being written, not stale


RUNS = Path("runs")  # where results go without --out (runs/<name>, runs/sweeps/..., runs/tune_...)


def default_output(name: str) -> Path:
    """Where a run's results go without --out: runs/<name>."""
    return RUNS / name


# What marks a folder as holding a kind of output: a folder is reused (with --force) by its own kind only.
OUTPUT_KINDS = {"run": ("metrics.json", SERIES_FILE, NPZ_FILE), "comparison": ("comparison.json",),
                "sweep": ("sweep.json",)}


def output_dir(out: Path | None, name: str, force: bool, inputs: tuple[Path, ...] = (), kind: str = "run") -> Path:
    """The output folder of a ``kind`` of output (``--out`` as given, else runs/<name>), checked before any
    work (``check_folder``); one that another run is writing into, or that holds another kind's results,
    is refused, an existing non-empty one is never overwritten silently."""
    path = out if out is not None else default_output(name)
    check_folder(path, inputs)
    refuse_if_locked(path)
    if path.is_dir():
        other = next((k for k, marks in OUTPUT_KINDS.items() if k != kind and any((path / m).exists() for m in marks)),
                     None)
        if other is not None:
            raise PPCError(f"--out: {path} holds a {other}'s results; a {kind} is written only into a new folder or "
                           f"a {kind}'s, even with --force: choose another --out")
    if path.exists() and any(p.name != LOCK_FILE for p in path.iterdir()) and not force:
        raise PPCError(f"--out: {path} already holds results; pass --force to overwrite them or choose "
                       "another --out")
    return path


def _exists(path: Path) -> bool:
    try:
        return path.exists()
    except OSError:  # a name too long, a loop of links: nothing usable there
        return False


def _name_max(path: Path) -> tuple[int, int]:
    """The longest file name and path the file system under ``path`` takes."""
    base = next((p for p in path.parents if _exists(p)), Path("."))
    try:
        return os.pathconf(base, "PC_NAME_MAX"), os.pathconf(base, "PC_PATH_MAX")
    except (OSError, ValueError):
        return 255, 4096


def check_folder(path: Path, inputs: tuple[Path, ...] = (), option: str = "--out") -> None:
    """A PPCError naming ``option`` unless ``path`` can be the output folder: a folder or nothing yet (not a
    file, a device, a dangling symlink or one of the command's ``inputs``), with names the file system
    takes, under a folder this process may write into."""
    name_max, path_max = _name_max(path)
    long = next((part for part in path.parts if len(os.fsencode(part)) > name_max), None)
    if long is not None:
        raise PPCError(f"{option}: the name {long[:40]!r}... has {len(os.fsencode(long))} bytes; the file system "
                       f"takes at most {name_max}: choose a shorter --out (or scenario name)")
    if len(os.fsencode(path.absolute())) >= path_max:
        raise PPCError(f"{option}: {str(path)[:60]!r}... is longer than the {path_max} bytes a path may have")
    if path.is_symlink() and not path.exists():
        raise PPCError(f"{option}: {path} is a symlink to {os.readlink(path)}, which does not exist; remove the "
                       "link or choose another --out")
    for given in inputs:
        if path.exists() and given.exists() and os.path.samefile(path, given):
            raise PPCError(f"{option}: {path} is the input file {given}; choose a folder for the results")
    if path.exists() and not path.is_dir():
        kind = "a file" if path.is_file() else "a device or special file"
        raise PPCError(f"{option}: {path} is {kind}, not a folder; choose a folder for the results")
    parent = next((p for p in (path, *path.parents) if p.exists()), Path("."))
    if not parent.is_dir():
        raise PPCError(f"{option}: {parent} is a file, so {path} cannot be a folder; choose another --out")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise PPCError(f"{option}: {parent} is not writable by this user; choose another --out")


def check_file(path: Path, force: bool, option: str) -> None:
    """A PPCError naming ``option`` unless a result file can be written at ``path``: not an existing file
    without ``force``, not a folder, in a writable folder; checked before the work that makes it."""
    if path.is_dir():
        raise PPCError(f"{option}: {path} is a folder; give the path of a file")
    if (path.exists() or path.is_symlink()) and not force:
        raise PPCError(f"{option}: {path} exists; pass --force to overwrite it or choose another {option}")
    check_folder(path.parent, option=option)


RUN_OUTPUTS = ("metrics.json", SERIES_FILE, NPZ_FILE, "scenario.yaml")  # what a run writes in its folder


def clear_outputs(out_dir: Path, extra: tuple[str, ...] = ()) -> list[str]:
    """Remove what a previous run wrote in ``out_dir`` (RUN_OUTPUTS and ``extra``, e.g. the recording and
    the figures folder; symlinks in their place are removed, never followed), so a forced run leaves
    no stale file beside its own. Returns the names removed."""
    removed = []
    for name in (*RUN_OUTPUTS, *extra):
        path = out_dir / name
        try:
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            elif path.is_symlink() or path.exists():
                path.unlink()
            else:
                continue
        except OSError as exc:
            raise PPCError(f"--out: cannot remove the previous {path} ({exc.strerror}); remove it by hand") from None
        removed.append(name)
    return removed


def lock_holder(lock: Path) -> int | None:
    """The pid of the live process holding ``lock``, -1 if it is being written, None if free or stale."""
    try:
        text = lock.read_text().strip()
        age = time.time() - lock.stat().st_mtime
    except OSError:
        return None
    if not (text.isascii() and text.isdigit()):  # "³" is a digit to isdigit, not to int()
        return -1 if age < LOCK_GRACE_S else None
    pid = int(text)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except PermissionError:
        return pid  # alive, another user's
    return pid


def refuse_if_locked(out_dir: Path) -> None:
    """ResourceError if a live run holds ``out_dir``'s lock."""
    pid = lock_holder(out_dir / LOCK_FILE)
    if pid is not None:
        who = f"pid {pid}" if pid > 0 else "a run starting now"
        raise ResourceError(f"--out: {out_dir} is in use by another run ({who}, lock file {LOCK_FILE}); wait "
                            "for it to finish or choose another --out")


@contextmanager
def run_lock(out_dir: Path) -> Iterator[Path]:
    """Hold ``out_dir``/LOCK_FILE (created with O_CREAT | O_EXCL, holding this pid) while a run writes
    there: another run into the same folder is refused with a ResourceError, a lock left by a dead
    process is taken over, and the lock is removed however the run ends (and the folder too if this
    made it and nothing was written)."""
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    lock = out_dir / LOCK_FILE
    for _ in range(3):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            break
        except FileExistsError:
            refuse_if_locked(out_dir)
            lock.unlink(missing_ok=True)  # stale: the run that held it is gone
    else:
        raise ResourceError(f"--out: cannot take the lock {lock}; another run keeps taking it")
    with os.fdopen(fd, "w") as fh:
        fh.write(f"{os.getpid()}\n")
    try:
        yield lock
    finally:
        lock.unlink(missing_ok=True)
        if created and not any(out_dir.iterdir()):
            out_dir.rmdir()


def load_run(run_dir: str | Path) -> dict[str, Any]:
    """A saved run: its series (the arrays of timeseries.h5, or of timeseries.npz in a folder without one),
    ``metrics`` and the resolved ``scenario``; a missing or damaged file is a PPCError naming it."""
    run_dir = Path(run_dir)
    try:
        if (run_dir / SERIES_FILE).is_file():
            stored = StoredSeries(run_dir / SERIES_FILE)
            out: dict[str, Any] = {k: stored[k] for k in stored}
        else:
            out = _read_npz(run_dir / NPZ_FILE)
        out["metrics"] = read_json(run_dir / "metrics.json")
        out["scenario"] = read_mapping(run_dir / "scenario.yaml", yaml.safe_load, (yaml.YAMLError, ValueError))
    except OSError as exc:
        raise PPCError(f"{run_dir}: not a run folder ({exc.strerror}: {exc.filename})") from None
    return out


def _read_npz(path: Path) -> dict[str, Array]:
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except (ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise _damaged(path, f"not a readable npz file ({exc})") from None


def read_json(path: Path) -> dict:
    """A JSON file the package wrote (metrics.json, sweep.json, result.json, summary.json), or a PPCError
    naming it when it is damaged."""
    return read_mapping(path, json.loads, (ValueError,))


def read_mapping(path: Path, parse: Callable[[str], Any], errors: tuple[type[Exception], ...]) -> dict:
    """A JSON or YAML file of a run folder that must hold a mapping."""
    try:
        data = parse(path.read_bytes().decode())
    except errors as exc:  # UnicodeDecodeError is a ValueError
        raise _damaged(path, f"cannot be parsed ({type(exc).__name__}: {str(exc).splitlines()[0][:200]})") from None
    if not isinstance(data, dict):
        raise _damaged(path, f"expected a mapping of keys, got {type(data).__name__}")
    return data


def _plain(o: Any) -> Any:
    if isinstance(o, dict):
        return {k: _plain(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_plain(v) for v in o]
    if isinstance(o, np.generic):
        return o.item()
    return o

"""Files of any shape: run folders read back whole or refused (a truncated, bit-flipped or half-written
series file, a damaged metrics.json or scenario.yaml) within seconds, with a PPCError naming the file."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from conftest import paper_raw

from ppc_mj.errors import PPCError
from ppc_mj.outputs.files import SERIES_FILE, SeriesFile, StoredSeries, load_run, write_json
from ppc_mj.scenario.build import scenario_from_dict


@pytest.fixture(scope="module")
def scn():
    return scenario_from_dict(paper_raw(1))


def _series_file(path: Path, scn, rows: int = 300) -> dict[str, np.ndarray]:
    sf = SeriesFile(path, scn, chunk_rows=64)
    rng = np.random.default_rng(0)
    block = {k: rng.standard_normal((rows, *shape)) for k, shape in sf.shapes.items()}
    sf.append(block)
    sf.finish({})
    return block


def _run_folder(folder: Path, scn) -> dict[str, np.ndarray]:
    block = _series_file(folder / SERIES_FILE, scn)
    write_json(folder / "metrics.json", {"status": "completed"})
    (folder / "scenario.yaml").write_text("name: x\n")
    return block


def _refused(call, *words: str) -> str:
    start = time.monotonic()
    with pytest.raises(PPCError) as info:
        call()
    assert time.monotonic() - start < 5.0
    for word in words:
        assert word in str(info.value)
    return str(info.value)


def test_a_whole_run_folder_reads_back_its_rows(tmp_path: Path, scn):
    block = _run_folder(tmp_path, scn)
    run = load_run(tmp_path)
    np.testing.assert_array_equal(run["q"], block["q"])
    assert run["metrics"] == {"status": "completed"} and run["scenario"] == {"name": "x"}


def test_a_truncated_series_file_is_refused_within_seconds_naming_it(tmp_path: Path, scn):
    _run_folder(tmp_path, scn)
    path = tmp_path / SERIES_FILE
    size = path.stat().st_size
    with open(path, "r+b") as fh:
        fh.truncate(size // 2)
    message = _refused(lambda: load_run(tmp_path), str(path), "truncated", f"of the {size} it declares")
    assert "run the scenario again" in message


def test_bit_rot_in_a_series_is_an_error_not_other_data(tmp_path: Path, scn):
    _run_folder(tmp_path, scn)
    path = tmp_path / SERIES_FILE
    with h5py.File(path, "r") as f:
        assert f["q"].fletcher32 and f["theta"].fletcher32
        offset = f["q"].id.get_chunk_info(1).byte_offset
    with open(path, "r+b") as fh:
        fh.seek(offset + 17)
        byte = fh.read(1)
        fh.seek(offset + 17)
        fh.write(bytes([byte[0] ^ 0x10]))
    _refused(lambda: load_run(tmp_path), str(path), "series 'q'")
    stored = StoredSeries(path)
    assert stored["t"].shape == (300,)  # the other series still read
    _refused(lambda: stored.rows("q", 0, 100), str(path))


KILLED_WRITER = """
import os, sys
import h5py, numpy as np
f = h5py.File(sys.argv[1], "w", libver="latest")
for name in ("t", "q"):
    f.create_dataset(name, shape=(0, 3), maxshape=(None, 3), chunks=(16, 3), fletcher32=True)
f.swmr_mode = True
for name in ("t", "q"):
    f[name].resize(200, axis=0)
    f[name][:] = np.arange(600.0).reshape(200, 3)
f.flush()
os._exit(0)  # killed: the file keeps its SWMR flag
"""


def _killed_writer(path: Path) -> None:
    subprocess.run([sys.executable, "-c", textwrap.dedent(KILLED_WRITER), str(path)], check=True, timeout=60)
    with pytest.raises(OSError):  # the flag is set: plain reading refuses it
        h5py.File(path, "r")


def test_a_killed_writers_file_reads_its_rows_and_a_truncated_one_is_refused_quickly(tmp_path: Path):
    path = tmp_path / SERIES_FILE
    _killed_writer(path)
    stored = StoredSeries(path)
    np.testing.assert_array_equal(stored["q"], np.arange(600.0).reshape(200, 3))
    size = path.stat().st_size
    with open(path, "r+b") as fh:
        fh.truncate(size - 2000)
    # SWMR readers retry a failed checksum for hours; with no writer left they do not
    _refused(lambda: StoredSeries(path)["q"], str(path), "damaged")


@pytest.mark.parametrize("name, text, words", [
    ("metrics.json", '{"status": "compl', ("metrics.json", "cannot be parsed", "JSONDecodeError")),
    ("metrics.json", "[1, 2]", ("metrics.json", "expected a mapping")),
    ("metrics.json", b"\xff\xfe{}", ("metrics.json", "UnicodeDecodeError")),
    ("scenario.yaml", "name: !!python/object:os.system x\n", ("scenario.yaml", "cannot be parsed")),
    ("scenario.yaml", "a: [1, 2\n", ("scenario.yaml", "cannot be parsed")),
    ("scenario.yaml", "just text\n", ("scenario.yaml", "expected a mapping")),
])
def test_a_damaged_metrics_or_scenario_file_names_the_file(tmp_path: Path, scn, name, text, words):
    _run_folder(tmp_path, scn)
    target = tmp_path / name
    target.write_bytes(text if isinstance(text, bytes) else text.encode())
    _refused(lambda: load_run(tmp_path), str(target), *words)


def test_metrics_json_is_parsed_as_json(tmp_path: Path, scn):
    _run_folder(tmp_path, scn)
    (tmp_path / "metrics.json").write_text(json.dumps({"status": "breach", "max_abs_xi": 1.5}))
    assert load_run(tmp_path)["metrics"]["max_abs_xi"] == 1.5


# --- the bytes of the files the package reads ---------------------------------------------------------------
SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "scenario1.yaml"


def _bomb(levels: int = 9) -> str:
    text = 'a: &a ["x", "x", "x", "x", "x", "x", "x", "x", "x"]\n'
    for i in range(1, levels + 1):
        text += f"a{i}: &a{i} [{', '.join([f'*a{i - 1}' if i > 1 else '*a'] * 9)}]\n"
    return text + f"name: *a{levels}\n"


@pytest.mark.parametrize("data, words", [
    (b"name: x\nduration: " + b"[" * 1000 + b"]" * 1000 + b"\n", ("line 2", "nested more than 64 levels")),
    (b"name: caf\xe9\n", ("byte offset 9", "0xe9 is not UTF-8")),
    ("name: x\n".encode("utf-16"), ("UTF-16", "save it as UTF-8")),
    (b"\x7fELF\x02\x01\x01\x00\x00\x00", ("byte offset 7", "binary file")),
    (b"name: x\nduration: " + b"9" * 5000 + b"\n", ("line 2, column 11", "5000 digits is out of range")),
    (_bomb().encode(), ("aliases", "expand into more than")),
    (SCENARIO.read_bytes() + b"\ncontroller:\n  type: smc\n", ("key 'controller' is given twice", "at line")),
])
def test_bytes_that_are_not_a_scenario_are_refused_naming_the_file(tmp_path: Path, data, words):
    from ppc_mj.errors import ScenarioError
    from ppc_mj.scenario.build import load_scenario

    path = tmp_path / "s.yaml"
    path.write_bytes(data)
    start = time.monotonic()
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert time.monotonic() - start < 5.0
    assert str(info.value).startswith(f"{path}: ")
    for word in words:
        assert word in str(info.value)
    assert len(str(info.value)) < 400  # nothing of the file expands into the message


def test_duplicate_keys_name_both_lines(tmp_path: Path):
    from ppc_mj.scenario.fields import parse_yaml

    with pytest.raises(PPCError, match=r"f: key 'b' is given twice: at line 2, column 3 and at line 4, column 3"):
        parse_yaml("a:\n  b: 1\n  c: 2\n  b: 3\n", "f")
    assert parse_yaml("a: {b: 1}\nc: {b: 1}\n", "f") == {"a": {"b": 1}, "c": {"b": 1}}  # same key, two mappings


def test_a_fifo_a_device_a_folder_and_a_huge_file_are_refused_without_reading(tmp_path: Path):
    import os

    from ppc_mj.errors import ScenarioError
    from ppc_mj.scenario.build import load_scenario
    from ppc_mj.scenario.fields import MAX_FILE_BYTES

    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)  # opening it for reading would block until a writer came
    huge = tmp_path / "huge.yaml"
    with open(huge, "wb") as fh:
        fh.truncate(MAX_FILE_BYTES + 1)
    for path, word in ((fifo, "is a FIFO"), (Path("/dev/zero"), "is a device"), (tmp_path, "is a folder"),
                       (huge, f"at most {MAX_FILE_BYTES} bytes"), (tmp_path / "none.yaml", "No such file")):
        start = time.monotonic()
        with pytest.raises(ScenarioError, match=word):
            load_scenario(path)
        assert time.monotonic() - start < 5.0


def test_long_values_are_shortened_in_messages(tmp_path: Path):
    from ppc_mj.errors import ScenarioError
    from ppc_mj.scenario.build import scenario_from_dict

    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(paper_raw(1, {"duration": ["x" * 100_000] * 1000}))
    assert "duration" in str(info.value) and len(str(info.value)) < 1000


def test_sweep_files_take_the_same_reading_path(tmp_path: Path):
    from ppc_mj.errors import ScenarioError
    from ppc_mj.studies.sweep import load_sweep

    path = tmp_path / "sweep.yaml"
    path.write_bytes(b"scenario: s.yaml\nsamples: 2\nsamples: 3\n")
    with pytest.raises(ScenarioError, match=r"sweep.yaml: key 'samples' is given twice: at line 2.* line 3"):
        load_sweep(path)
    path.write_bytes(b"scenario: s.yaml\n" + _bomb().encode())
    with pytest.raises(ScenarioError, match="aliases"):
        load_sweep(path)


# --- signals and pipes ---------------------------------------------------------------------------------------
def _scenario_file(tmp_path: Path, duration: float) -> Path:
    import yaml

    # A slow envelope: at 1 kHz scenario 1's own (decay 0.16, rho_inf 0.01) is left near t = 15 s, which a slow
    # machine reaches before the signal; with decay 0.01 the run keeps it for hundreds of seconds.
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump(paper_raw(1, {"duration": duration, "name": "long",
                                                 "controller.performance.decay": 0.01})))
    return path


def _cli(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "ppc_mj", *args], cwd=Path(__file__).resolve().parents[1], **kw)


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    start = time.monotonic()
    while not path.exists():
        assert proc.poll() is None, "the run ended before writing"
        assert time.monotonic() - start < timeout
        time.sleep(0.1)


@pytest.mark.parametrize("signame", ["SIGTERM", "SIGHUP"])
def test_a_signal_ends_a_run_like_ctrl_c_saving_its_results(tmp_path: Path, signame):
    import signal

    out = tmp_path / "run"
    proc = _cli("run", str(_scenario_file(tmp_path, 1000.0)), "--out", str(out), "--no-recording", "--quiet",
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(out / SERIES_FILE, proc)
    time.sleep(0.5)
    proc.send_signal(getattr(signal, signame))
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + getattr(signal, signame), stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and metrics["message"] == f"interrupted by {signame}"
    assert 0 < metrics["end_time"] < 1000.0
    assert not (out / ".ppc-mj.lock").exists()
    assert len(load_run(out)["t"]) > 0
    assert f"status: interrupted (interrupted by {signame})" in stdout


def test_a_closed_pipe_does_not_stop_a_run(tmp_path: Path):
    out = tmp_path / "run"
    proc = _cli("run", str(_scenario_file(tmp_path, 0.5)), "--out", str(out), "--no-recording",
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    proc.stdout.readline()  # the first line, then the reader goes (``| head -1``)
    proc.stdout.close()
    assert proc.wait(timeout=120) == 0
    assert json.loads((out / "metrics.json").read_text())["status"] == "completed"
    assert len(load_run(out)["t"]) == 50


def test_a_worker_exits_when_its_driver_is_gone(tmp_path: Path):
    code = textwrap.dedent("""
        import multiprocessing, os, sys, time
        from ppc_mj.studies.backends import watch_driver

        def child(w):
            watch_driver(every=0.1)
            os.write(w, b"%d\\n" % os.getpid())
            time.sleep(60)

        if __name__ == "__main__":
            r, w = os.pipe()
            p = multiprocessing.get_context("fork").Process(target=child, args=(w,))
            p.start()
            sys.stdout.write(os.read(r, 64).decode())
            sys.stdout.flush()
            os._exit(0)  # the driver goes without stopping its worker
    """)
    script = tmp_path / "driver.py"
    script.write_text(code)
    import os

    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}  # this checkout's package
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60, env=env)
    pid = int(out.stdout)
    start = time.monotonic()
    while Path(f"/proc/{pid}").exists() and Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z":
        assert time.monotonic() - start < 5.0, "the worker outlived its driver"
        time.sleep(0.1)


# --- where outputs go ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("make, words", [
    (lambda d: (d / "f").write_text("x") and d / "f", ("--out:", "is a file, not a folder")),
    (lambda d: Path("/dev/null"), ("--out: /dev/null", "device or special file")),
    (lambda d: (d / "link").symlink_to(d / "gone") or d / "link", ("--out:", "does not exist", "remove the link")),
    (lambda d: d / ("a" * 300), ("--out:", "has 300 bytes", "at most")),
    (lambda d: (d / "f").write_text("x") and d / "f" / "sub", ("--out:", "is a file, so")),
])
def test_an_output_folder_that_cannot_be_one_is_refused_naming_out(tmp_path: Path, make, words):
    from ppc_mj.outputs.files import output_dir

    path = make(tmp_path)
    with pytest.raises(PPCError) as info:
        output_dir(path, "x", force=True)
    for word in words:
        assert word in str(info.value)


def test_the_scenario_file_itself_is_not_an_output_folder(tmp_path: Path):
    from ppc_mj.outputs.files import output_dir

    scenario = _scenario_file(tmp_path, 1.0)
    with pytest.raises(PPCError, match=r"--out: .* is the input file"):
        output_dir(scenario, "x", force=True, inputs=(scenario,))


def test_a_read_only_folder_is_refused(tmp_path: Path, monkeypatch):
    import os

    from ppc_mj.outputs import files

    (tmp_path / "ro").mkdir(mode=0o555)
    if os.geteuid() == 0:  # root may write anywhere; the check is os.access, asked as an ordinary user would be
        real = os.access
        monkeypatch.setattr(files.os, "access", lambda p, mode: real(p, mode) and Path(p) != tmp_path / "ro")
    with pytest.raises(PPCError, match=r"--out: .*ro is not writable"):
        files.output_dir(tmp_path / "ro" / "run", "x", force=False)
    files.output_dir(tmp_path / "rw" / "run", "x", force=False)  # a folder still to make under a writable one


def test_force_removes_stale_outputs_and_never_writes_through_a_planted_symlink(tmp_path: Path):
    from ppc_mj.cli import main

    out, outside = tmp_path / "run", tmp_path / "outside.txt"
    outside.write_text("precious")
    out.mkdir()
    (out / "figures").mkdir()
    (out / "figures" / "errors.png").write_bytes(b"old")
    (out / "metrics.json").write_text('{"status": "completed"}')
    for name in ("timeseries.h5", "recording.rrd", "scenario.yaml"):
        (out / name).symlink_to(outside)
    scenario = _scenario_file(tmp_path, 0.05)
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--no-recording"]) == 2  # not without --force
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--no-recording", "--force"]) == 0
    assert outside.read_text() == "precious"
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "scenario.yaml", "timeseries.h5",
                                                    "timeseries.npz"]  # no stale recording or figures
    assert not any(p.is_symlink() for p in out.iterdir())
    assert len(load_run(out)["t"]) == 5


def test_a_series_file_replaces_a_symlink_rather_than_writing_through_it(tmp_path: Path, scn):
    outside = tmp_path / "outside"
    outside.write_bytes(b"precious")
    (tmp_path / "run").mkdir()
    link = tmp_path / "run" / SERIES_FILE
    link.symlink_to(outside)
    _series_file(link, scn)
    assert outside.read_bytes() == b"precious" and not link.is_symlink()


def test_tune_refuses_to_overwrite_its_table_or_file_before_searching(tmp_path: Path, capsys):
    from ppc_mj.cli import main

    scenario, table, out = _scenario_file(tmp_path, 0.05), tmp_path / "table.csv", tmp_path / "tuned.yaml"
    table.write_text("keep")
    def tune(table: Path, *more: str) -> int:
        return main(["tune", str(scenario), "--controller", "chung2009", "--samples", "1000", "--workers", "1",
                     "--out", str(out), "--table", str(table), "--quiet", *more])

    start = time.monotonic()
    assert tune(table) == 2
    assert time.monotonic() - start < 5.0  # refused before the search, not after 1000 samples
    err = capsys.readouterr().err
    assert f"--table: {table} exists; pass --force" in err and table.read_text() == "keep" and not out.exists()
    assert tune(tmp_path, "--force") == 2
    assert f"--table: {tmp_path} is a folder" in capsys.readouterr().err
    out.write_text("mine")
    assert tune(tmp_path / "new.csv") == 2
    assert f"--out: {out} exists" in capsys.readouterr().err and out.read_text() == "mine"


def test_plot_of_a_sweep_folder_draws_the_sweeps_figures(tmp_path: Path, monkeypatch, capsys):
    from ppc_mj.cli import main
    from ppc_mj.studies import sweep

    (tmp_path / "sweep.json").write_text("{}")
    drawn = []
    monkeypatch.setattr(sweep, "plot_sweep", lambda out: drawn.append(Path(out)) or [Path(out) / "figures" / "a.png"])
    assert main(["plot", str(tmp_path)]) == 0
    assert drawn == [tmp_path] and "a.png" in capsys.readouterr().out
    assert main(["plot", str(tmp_path / "none")]) == 2  # not a sweep: a run folder, here missing


def test_junk_in_place_of_a_series_file_is_refused_naming_it(tmp_path: Path, scn):
    _run_folder(tmp_path, scn)
    (tmp_path / SERIES_FILE).write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(range(256)) * 8)
    _refused(lambda: load_run(tmp_path), str(tmp_path / SERIES_FILE), "not a readable HDF5 file")


def test_a_sweep_does_not_write_into_a_folder_of_other_files(tmp_path: Path, capsys):
    from ppc_mj.cli import main

    scenario = _scenario_file(tmp_path, 0.05)
    out = tmp_path / "mine"
    out.mkdir()
    (out / "summary.json").write_text("a user's file")
    assert main(["sweep", str(scenario), "--samples", "1", "--out", str(out), "--quiet"]) == 2
    assert "not a sweep's folder" in capsys.readouterr().err
    assert (out / "summary.json").read_text() == "a user's file" and sorted(p.name for p in out.iterdir()) == [
        "summary.json"]
    assert main(["sweep", str(scenario), "--samples", "1", "--out", str(out / "summary.json"), "--quiet"]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


def test_provenance_reads_git_without_taking_its_lock(monkeypatch):
    from ppc_mj import provenance as prov

    calls = []
    real = subprocess.run
    monkeypatch.setattr(prov.subprocess, "run", lambda cmd, **kw: calls.append(cmd) or real(cmd, **kw))
    prov.git_state.cache_clear()
    try:
        prov.git_state()
    finally:
        prov.git_state.cache_clear()
    assert calls and all(cmd[:2] == ["git", "--no-optional-locks"] for cmd in calls)


def test_sigterm_stops_a_comparison_keeping_the_runs_done(tmp_path: Path):
    import signal

    out = tmp_path / "cmp"
    proc = _cli("compare", str(_scenario_file(tmp_path, 1000.0)), "--controllers", "ppc,smc", "--out", str(out),
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stderr.readline()
    while "/ ppc:" not in line:  # the first run is starting
        assert line, "compare ended before its first run"
        line = proc.stderr.readline()
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    report = json.loads((out / "comparison.json").read_text())
    assert report["interrupted"] is True and [r["controller"] for r in report["rows"]] == ["ppc"]
    assert report["rows"][0]["status"] == "interrupted"
    assert not (out / "long" / "smc").exists() and not (out / ".ppc-mj.lock").exists()


def test_two_compared_scenarios_of_one_name_are_refused_before_running(tmp_path: Path, monkeypatch):
    from ppc_mj.errors import ScenarioError
    from ppc_mj.studies import compare

    a = _scenario_file(tmp_path, 0.05)
    b = tmp_path / "other.yaml"
    b.write_text(a.read_text())
    monkeypatch.setattr(compare, "simulate", lambda *a, **k: pytest.fail("ran before refusing"))
    with pytest.raises(ScenarioError, match=r"other.yaml: name: 'long' is also the name of .*long.yaml"):
        compare.compare([a, b], ["ppc"], tmp_path / "out")
    assert not (tmp_path / "out").exists()


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z"
    except OSError:
        return True


def test_sigterm_ends_a_tune_and_its_workers_at_once(tmp_path: Path):
    import signal

    proc = _cli("tune", str(_scenario_file(tmp_path, 1000.0)), "--controller", "smc", "--samples", "4",
                "--workers", "2", "--out", str(tmp_path / "tuned.yaml"), "--table", str(tmp_path / "t.csv"),
                "--quiet", stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    start = time.monotonic()
    while len(_children(proc.pid)) < 3:  # the resource tracker and two workers
        assert proc.poll() is None and time.monotonic() - start < 60
        time.sleep(0.2)
    workers = _children(proc.pid)
    time.sleep(3.0)  # the workers are inside their first sample (1000 s of simulated time)
    sent = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert time.monotonic() - sent < 15.0  # not after the samples running
    deadline = time.monotonic() + 5.0
    while not all(_gone(w) for w in workers):
        assert time.monotonic() < deadline, "a worker outlived its driver"
        time.sleep(0.1)
    assert not (tmp_path / "tuned.yaml").exists()


@pytest.mark.parametrize("key, value", [("name", "x/" * 500_000), ("graph.neighbors.1", {"a": ["b" * 10**6]}),
                                        ("spacecraft.mass", "9" * 10**6)])
def test_a_huge_value_from_python_is_shortened_in_the_message(key, value):
    from ppc_mj.errors import ScenarioError
    from ppc_mj.scenario.build import scenario_from_dict

    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(paper_raw(1, {key: value}))
    assert str(info.value).startswith(key.split(".")[0]) and len(str(info.value)) < 1000


def test_a_full_disk_while_streaming_ends_the_run_as_error_keeping_the_rows_written(tmp_path: Path, monkeypatch):
    import errno

    from ppc_mj.api import simulate
    from ppc_mj.outputs import files

    scn = scenario_from_dict(paper_raw(1, {"duration": 3.0, "log_rate": 1000.0}))
    real, calls = files.SeriesFile.append, []

    def append(self, block):
        calls.append(len(block["t"]))
        if len(calls) > 1:
            raise OSError(errno.ENOSPC, "No space left on device")  # simulated: the second block finds the disk full
        real(self, block)

    monkeypatch.setattr(files.SeriesFile, "append", append)
    result = simulate(scn, quiet=True, out=tmp_path / "run")
    assert result.status == "error" and "No space left on device" in result.metrics["message"]
    run = load_run(tmp_path / "run")
    assert run["metrics"]["status"] == "error" and len(run["t"]) == calls[0] > 0


def test_a_recording_that_cannot_be_completed_makes_the_run_an_error(tmp_path: Path, monkeypatch, capsys):
    """A full disk while the recording is completed (its end marker and metrics): the run is not reported
    as completed, and metrics.json says why."""
    import errno

    from ppc_mj.cli import main
    from ppc_mj.outputs.recording import RecordingFile

    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(paper_raw(1, {"duration": 0.05, "name": "rec"})))

    def full(self, result):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(RecordingFile, "close", full)
    assert main(["run", str(path), "--out", str(tmp_path / "r"), "--quiet"]) == 3
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert m["status"] == "error" and "RecordingFile: completing it failed (OSError: [Errno 28]" in m["message"]
    assert "status: error" in capsys.readouterr().out


def test_numba_never_caches_into_the_package_when_the_cache_folder_is_unwritable(tmp_path: Path):
    """With ~/.cache unwritable the compiled code goes to a temporary folder, with a warning saying where."""
    home = tmp_path / "home"
    home.mkdir()
    (home / ".cache").write_text("not a folder")  # mkdir under it fails, as on a read-only home
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    env["HOME"] = str(home)
    out = subprocess.run([sys.executable, "-c", "import os, ppc_mj; print(os.environ['NUMBA_CACHE_DIR'])"],
                         cwd=Path(__file__).resolve().parents[1], env=env, capture_output=True, text=True, timeout=60)
    folder = Path(out.stdout.strip())
    package = Path(__file__).resolve().parents[1] / "ppc_mj"
    assert out.returncode == 0 and folder.is_dir() and package not in folder.parents
    assert "warning: cannot write numba's cache" in out.stderr and str(folder) in out.stderr


def test_a_folder_is_reused_only_by_its_own_kind_of_output(tmp_path: Path):
    """run --force into a comparison's folder, or compare --force into a run's, is refused before any work."""
    from ppc_mj.cli import main

    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(paper_raw(1, {"duration": 0.02, "name": "kinds"})))
    (tmp_path / "cmp").mkdir()
    write_json(tmp_path / "cmp" / "comparison.json", {"rows": []})
    assert main(["run", str(path), "--out", str(tmp_path / "cmp"), "--force", "--quiet"]) == 2
    assert json.loads((tmp_path / "cmp" / "comparison.json").read_text()) == {"rows": []}
    assert main(["run", str(path), "--out", str(tmp_path / "run"), "--quiet", "--no-recording"]) == 0
    assert main(["compare", str(path), "--controllers", "ppc", "--out", str(tmp_path / "run"), "--force",
                 "--quiet"]) == 2
    assert (tmp_path / "run" / "metrics.json").is_file() and not (tmp_path / "run" / "comparison.json").exists()

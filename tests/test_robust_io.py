"""Files of any shape: run folders read back whole or refused (a truncated, bit-flipped or half-written
series file, a damaged metrics.json or scenario.yaml) within seconds, with a PPCError naming the file."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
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

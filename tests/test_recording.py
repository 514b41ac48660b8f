"""Rerun recordings of runs, read back through the SDK's RRD reader and checked by ``rerun rrd verify``:
entities and row counts, values against the run's series and closed forms, the failure marker, the
default blueprint, live streaming to a gRPC receiver, and the viewer commands' errors."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from ppc_mj.api import load_scenario
from ppc_mj.cli import EXIT_BAD_INPUT, EXIT_EARLY, EXIT_OK, main
from ppc_mj.controllers.base import DIAGNOSTICS
from ppc_mj.controllers.baseline import BaselineController
from ppc_mj.errors import PPCError
from ppc_mj.loop.log import HARDWARE_SERIES, REPORTED, series_name
from ppc_mj.loop.navigation import NAV_SERIES
from ppc_mj.maths.attitude import mrp_to_rotation
from ppc_mj.maths.model import THETA_NAMES
from ppc_mj.outputs.recording import (
    ENTITIES,
    LEADER_HEIGHT,
    RECORDING_FILE,
    SERIES,
    SERIES_TITLES,
    SHOWN,
    TARGET_HEIGHT,
    grpc_url,
    rerun_command,
)
from ppc_mj.physics.plant import ring_positions
from ppc_mj.scenario.build import initial_envelope

rr_chunk = pytest.importorskip("rerun.chunk")

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
SCENARIO = SCENARIOS / "scenario1.yaml"
FAST = ["--set", "controller.backend=reference", "--set", "timestep=0.001", "--set", "control_rate=1000",
        "--set", "integrator=RK4"]
COMPLETED = [*FAST, "--set", "controller.performance.rho_inf=0.2", "--duration", "1"]
# A 1e-6 N m actuator cannot follow an envelope that shrinks at 5 1/s: the errors leave it within 0.2 s.
BREACH = [*FAST, "--set", "controller.performance.rho_inf=0.01", "--set", "controller.performance.decay=5",
          "--set", "faults.torque_limit=1e-6", "--duration", "1"]


def run(out: Path, extra: list[str], *flags: str) -> int:
    return main(["run", str(SCENARIO), *extra, "--out", str(out), "--force", "--quiet", *flags])


def read_rrd(path: Path) -> tuple[dict[str, dict], dict[str, dict]]:
    """(temporal, static) entity -> {column: values}; temporal columns concatenated over chunks in time order,
    with the ``sim_time`` index in seconds."""
    temporal: dict[str, dict[str, list]] = {}
    static: dict[str, dict[str, list]] = {}
    for chunk in rr_chunk.RrdReader(path).stream():
        batch = chunk.to_record_batch()
        target = static if chunk.is_static else temporal
        cols = target.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            if name == "sim_time":
                cols.setdefault(name, []).extend(np.asarray(batch.column(name).cast("int64")) * 1e-9)
            elif ":" in name:
                cols.setdefault(name, []).extend(batch.column(name).to_pylist())
    for cols in temporal.values():
        if "sim_time" in cols:
            order = np.argsort(cols["sim_time"], kind="stable")
            for name in cols:
                cols[name] = [cols[name][i] for i in order]
    return temporal, static


def scalars(entity: dict) -> np.ndarray:
    return np.array([v[0] for v in entity["Scalars:scalars"]])


def verify(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([*rerun_command(), "rrd", "verify", str(path)], capture_output=True, text=True,
                          timeout=120, check=False)


def listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Run:
    def __init__(self, out: Path, code: int) -> None:
        self.out, self.code = out, code
        self.rrd = out / RECORDING_FILE
        with np.load(out / "timeseries.npz") as data:
            self.series = {k: data[k] for k in data.files}
        self.metrics = json.loads((out / "metrics.json").read_text())
        self.scn = load_scenario(out / "scenario.yaml")
        self.temporal, self.static = read_rrd(self.rrd)


@pytest.fixture(scope="module")
def completed(tmp_path_factory) -> Run:
    out = tmp_path_factory.mktemp("completed")
    return Run(out, run(out, COMPLETED))


@pytest.fixture(scope="module")
def breached(tmp_path_factory) -> Run:
    out = tmp_path_factory.mktemp("breached")
    return Run(out, run(out, BREACH))


@pytest.fixture(scope="module")
def wheeled_baseline(tmp_path_factory) -> Run:
    """chung2009 (declared diagnostics qr_dot, qr_ddot) on reaction wheels (their series), 0.2 s."""
    out = tmp_path_factory.mktemp("wheeled_baseline")
    code = main(["run", str(SCENARIOS / "hardware" / "wheels.yaml"), "--set", "controller.type=chung2009",
                 "--set", "controller.gains={}", "--set", "controller.backend=reference", "--duration", "0.2",
                 "--out", str(out), "--quiet"])
    return Run(out, code)


def _template(entity) -> re.Pattern:
    """An entity's path template as a pattern of the paths Rerun stores (leading /, + escaped)."""
    fill = {"k": "[0-9]+", "axis": "[xyz]", "sign": r"(\\\+|-)", "p": "(" + "|".join(THETA_NAMES) + ")",
            "geom": "[A-Za-z0-9_]+", "series": "(?P<series>[a-z_][a-z0-9_]*)", "m": "[0-9]+"}
    parts = re.split(r"\{(\w+)\}", entity.path)
    return re.compile("/" + "".join(re.escape(s) if i % 2 == 0 else fill[s] for i, s in enumerate(parts)))


def test_every_entity_a_run_writes_is_declared_and_every_declaration_is_written(completed, breached,
                                                                                 wheeled_baseline):
    """The recordings of PPC, of a baseline with declared diagnostics on wheels and of a breach hold only the
    paths ENTITIES declares (the table of docs/recordings.md), and together every one of them."""
    assert wheeled_baseline.code == EXIT_OK
    patterns = [(e, _template(e)) for e in ENTITIES]
    used = set()
    for r in (completed, breached, wheeled_baseline):
        for path in set(r.temporal) | set(r.static):
            matched = [e for e, pattern in patterns if pattern.fullmatch(path)]
            assert matched, f"{path} is written but not declared in recording.ENTITIES"
            used.update(matched)
            if SERIES in matched and not any(e is not SERIES for e in matched):
                name = _template(SERIES).fullmatch(path)["series"]
                assert name in SERIES_TITLES or name in BaselineController.diagnostics, path
    assert used == set(ENTITIES), [e.path for e in ENTITIES if e not in used]
    assert {"/agents/sc1/qr_dot/2", "/agents/sc1/wheel_speed/3"} <= set(wheeled_baseline.temporal)


def test_the_series_titles_name_every_series_a_run_plots_under_its_own_name():
    """Every per-agent series a run can have that has no view of its own (SHOWN) is written under SERIES, and
    has a title there; a controller's declared diagnostics come on top."""
    possible = {*REPORTED.values(), *map(series_name, DIAGNOSTICS), *HARDWARE_SERIES, *NAV_SERIES}
    assert possible - SHOWN == set(SERIES_TITLES)


def test_rerun_verifies_the_recordings_of_a_completed_and_a_failed_run(completed, breached):
    assert completed.code == EXIT_OK and breached.code == EXIT_EARLY
    for r in (completed, breached):
        res = verify(r.rrd)
        assert res.returncode == 0, res.stdout + res.stderr


@pytest.mark.parametrize("which", ["completed", "breached"])
def test_every_series_entity_has_one_row_per_logged_sample(which, request):
    r = request.getfixturevalue(which)
    t = r.series["t"]
    assert len(t) > 5
    n = r.scn.n
    expected = [f"/world/sc{k}" for k in range(1, n + 1)] + ["/world/leader"]
    for k in range(1, n + 1):
        a = f"/agents/sc{k}"
        expected += [f"{a}/error/{x}" for x in "xyz"] + [f"{a}/torque/{x}" for x in "xyz"]
        expected += [f"{a}/envelope/{x}{s}" for x in "xyz" for s in ("\\+", "-")]
        expected += [f"{a}/theta_hat/{p}" for p in THETA_NAMES]
    for path in expected:
        assert path in r.temporal, path
        np.testing.assert_allclose(r.temporal[path]["sim_time"], t, atol=1e-9, err_msg=path)
    for p in THETA_NAMES:  # the true value is a line from the first to the last sample
        np.testing.assert_allclose(r.temporal[f"/truth/theta/{p}"]["sim_time"], t[[0, -1]], atol=1e-9)
    styled = [p for p in expected if p.startswith("/agents")]
    assert all("SeriesLines:colors" in r.static[p] for p in styled)
    assert all(f"/world/sc{k}/bus" in r.static and f"/world/sc{k}/axes" in r.static for k in range(1, n + 1))


def test_envelopes_are_plus_minus_rho_of_the_run_and_of_its_closed_form(completed):
    r = completed
    t, rho = r.series["t"], r.series["rho"]
    closed = initial_envelope(r.scn).rho(t)  # (rho0 - rho_inf) exp(-l t) + rho_inf from the scenario alone
    np.testing.assert_allclose(rho, closed, rtol=1e-12)
    for i in range(r.scn.n):
        for j, x in enumerate("xyz"):
            a = f"/agents/sc{i + 1}"
            np.testing.assert_array_equal(scalars(r.temporal[f"{a}/envelope/{x}\\+"]), rho[:, i, j])
            np.testing.assert_array_equal(scalars(r.temporal[f"{a}/envelope/{x}-"]), -rho[:, i, j])
            np.testing.assert_array_equal(scalars(r.temporal[f"{a}/error/{x}"]), r.series["e"][:, i, j])
            np.testing.assert_array_equal(scalars(r.temporal[f"{a}/torque/{x}"]), r.series["u"][:, i, j])
        for m, p in enumerate(THETA_NAMES):
            np.testing.assert_array_equal(scalars(r.temporal[f"/agents/sc{i + 1}/theta_hat/{p}"]),
                                          r.series["theta_hat"][:, i, m])
    for m, p in enumerate(THETA_NAMES):
        assert np.all(scalars(r.temporal[f"/truth/theta/{p}"]) == r.series["theta"][m])


def test_spacecraft_turn_with_the_runs_attitudes_at_their_ring_places(completed):
    r = completed
    ring = ring_positions(r.scn.n)
    for i in range(r.scn.n):
        pose = r.temporal[f"/world/sc{i + 1}"]
        quat = np.array([v[0] for v in pose["Transform3D:quaternion"]])  # xyzw, float32
        R = Rotation.from_quat(quat).as_matrix()
        np.testing.assert_allclose(R, mrp_to_rotation(r.series["q"][:, i]), atol=2e-6)
        np.testing.assert_allclose(np.array([v[0] for v in pose["Transform3D:translation"]]),
                                   np.broadcast_to(ring[i], (len(quat), 3)), atol=1e-6)
    leader = r.temporal["/world/leader"]
    R0 = Rotation.from_quat([v[0] for v in leader["Transform3D:quaternion"]]).as_matrix()
    np.testing.assert_allclose(R0, mrp_to_rotation(r.series["q_leader"]), atol=2e-6)
    assert np.allclose([v[0] for v in leader["Transform3D:translation"]], [0.0, 0.0, LEADER_HEIGHT])
    rgba = r.static["/world/leader/bus"]["Boxes3D:colors"][0][0]  # packed 0xRRGGBBAA
    assert 0 < rgba & 0xFF < 255  # the ghost is translucent


def test_a_failed_run_is_marked_at_its_end_time(completed, breached):
    m = breached.metrics
    assert m["status"] == "breach" and m["end_time"] < 0.5
    events = breached.temporal["/events"]
    last = int(np.argmax(events["sim_time"]))
    assert events["TextLog:level"][last] == ["ERROR"]
    assert events["sim_time"][last] == pytest.approx(m["end_time"], abs=1e-9)
    assert "breach" in events["TextLog:text"][last][0]
    doc = breached.static["/metrics"]["TextDocument:text"][0][0]
    assert "| status | breach |" in doc and f"| end_time | {m['end_time']:.6g} |" in doc
    done = completed.temporal["/events"]
    assert done["TextLog:level"][int(np.argmax(done["sim_time"]))] == ["INFO"]


def _blueprint(path: Path) -> dict[str, dict]:
    reader = rr_chunk.RrdReader(path)
    # the default blueprint goes out before the run; a failed run's recording ends with a second one (its
    # events tab open), sent last (the latest log_time; blueprints() lists stores in no set order), which
    # is the default the viewer takes
    stores = reader.blueprints()
    assert len(stores) <= 2

    def sent(store) -> int:
        return max(int(v) for chunk in reader.stream(store=store) for v in
                   np.asarray(chunk.to_record_batch().column("log_time").cast("int64")))

    store = max(stores, key=sent)
    out: dict[str, dict] = {}
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        cols = out.setdefault(chunk.entity_path, {})
        cols.update({n: batch.column(n).to_pylist()[-1] for n in batch.schema.names if ":" in n})
    return out


def _selects(query: str, origin: str, entity: str) -> bool:
    q = query.replace("$origin", origin.rstrip("/")) or "/"
    if q.endswith("/**"):
        root = q[:-3]
        return entity == root or entity.startswith(root.rstrip("/") + "/")
    return entity == q


@pytest.mark.parametrize("which", ["completed", "breached"])
def test_default_blueprint_shows_data_in_every_view(which, request):
    r = request.getfixturevalue(which)
    bp = _blueprint(r.rrd)
    views = {p: c for p, c in bp.items() if p.startswith("/view/") and "ViewBlueprint:class_identifier" in c}
    kinds = [c["ViewBlueprint:class_identifier"][0] for c in views.values()]
    n = r.scn.n
    assert kinds.count("3D") == 1 and kinds.count("TimeSeries") == 2 * n + len(THETA_NAMES)
    entities = set(r.temporal) | set(r.static)
    for path, view in views.items():
        origin = view["ViewBlueprint:space_origin"][0]
        queries = bp[f"{path}/ViewContents"]["ViewContents:query"]
        chosen = {e for e in entities if any(_selects(q, origin, e) for q in queries)}
        kind = view["ViewBlueprint:class_identifier"][0]
        if kind == "TimeSeries":
            assert chosen and all("Scalars:scalars" in r.temporal.get(e, {}) for e in chosen
                                  if e in r.temporal), view
            assert sum(e in r.temporal and "Scalars:scalars" in r.temporal[e] for e in chosen) >= 3
        elif kind == "3D":
            assert {f"/world/sc{k}" for k in range(1, n + 1)} <= chosen and "/world/leader" in chosen
        else:
            assert chosen, view
    tabs = [c for c in bp.values() if "ContainerBlueprint:active_tab" in c]
    (active,) = [c["ContainerBlueprint:active_tab"][0] for c in tabs]
    name = bp[f"/{active}"]["ViewBlueprint:display_name"][0]
    assert name == ("Metrics" if which == "completed" else "Events")


def test_no_recording_flag_leaves_no_file(tmp_path):
    assert run(tmp_path, [*COMPLETED, "--duration", "0.2"], "--no-recording") == EXIT_OK
    assert (tmp_path / "metrics.json").is_file() and not (tmp_path / RECORDING_FILE).exists()


def test_grpc_addresses():
    assert grpc_url("9876") == ("rerun+http://127.0.0.1:9876/proxy", "127.0.0.1", 9876)
    assert grpc_url("viewer.local:9000")[1:] == ("viewer.local", 9000)
    assert grpc_url("rerun+http://10.1.2.3:9100/proxy") == ("rerun+http://10.1.2.3:9100/proxy", "10.1.2.3", 9100)
    for bad in ("viewer", "host:0", "http://host:1/x"):
        with pytest.raises(PPCError, match="--connect"):
            grpc_url(bad)


def test_connect_to_nothing_fails_before_the_run(tmp_path, capsys):
    out = tmp_path / "run"
    assert run(out, COMPLETED, "--connect", f"127.0.0.1:{free_port()}") == EXIT_BAD_INPUT
    assert "no Rerun viewer listens" in capsys.readouterr().err
    assert not out.exists()


def test_spawn_without_a_display_fails_with_a_clear_message(tmp_path, capsys, monkeypatch):
    if listening(9876):
        pytest.skip("a viewer already listens on 9876: --spawn would stream to it")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert run(tmp_path / "run", COMPLETED, "--spawn") == EXIT_BAD_INPUT
    assert "no display" in capsys.readouterr().err


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the receiver saves a stream, not a finished file
def test_live_stream_reaches_a_grpc_receiver_and_the_file_is_still_written(tmp_path):
    port = free_port()
    live = tmp_path / "received.rrd"
    receiver = subprocess.Popen([*rerun_command(), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port),
                                 "--save", str(live)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
    try:
        deadline = time.monotonic() + 30
        while not listening(port):
            assert receiver.poll() is None and time.monotonic() < deadline, "receiver did not start"
            time.sleep(0.1)
        out = tmp_path / "run"
        assert run(out, COMPLETED, "--connect", f"127.0.0.1:{port}") == EXIT_OK
    finally:
        os.killpg(receiver.pid, signal.SIGINT)
        receiver.wait(timeout=30)
    t = np.load(out / "timeseries.npz")["t"]
    assert verify(out / RECORDING_FILE).returncode == 0
    streamed, _ = read_rrd(live)  # written as it arrived: no footer, read as a stream
    for path in ("/world/sc1", "/agents/sc6/error/z", "/agents/sc3/envelope/y-", "/agents/sc2/theta_hat/Jyz"):
        np.testing.assert_allclose(streamed[path]["sim_time"], t, atol=1e-9, err_msg=path)
    assert streamed["/events"]["TextLog:level"][-1] == ["INFO"]


def test_view_says_what_is_missing(tmp_path, capsys, monkeypatch):
    assert main(["view", str(tmp_path)]) == EXIT_BAD_INPUT
    assert "no recording at" in capsys.readouterr().err
    (tmp_path / RECORDING_FILE).write_bytes(b"")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["view", str(tmp_path / RECORDING_FILE)]) == EXIT_BAD_INPUT
    assert "no display" in capsys.readouterr().err


def test_each_spacecraft_has_its_target_attitude_beside_it(tmp_path):
    """scenarios/formation.yaml for 1 s: /world/target{k} turns with x0 - c_k (c_k read from the scenario file's
    graph.formation), above spacecraft k's ring place, a translucent ghost; the run folder keeps c (N, 3)."""
    path = SCENARIOS / "formation.yaml"
    out = tmp_path / "formation"
    assert main(["run", str(path), "--duration", "1", "--out", str(out), "--quiet"]) == EXIT_OK
    r = Run(out, EXIT_OK)
    written = yaml.safe_load(path.read_text())["graph"]["formation"]
    c = np.array([written[k] for k in range(1, r.scn.n + 1)], dtype=float)
    np.testing.assert_allclose(r.series["formation"], c, atol=1e-12)
    ring = ring_positions(r.scn.n)
    for i in range(r.scn.n):
        pose = r.temporal[f"/world/target{i + 1}"]
        np.testing.assert_allclose(pose["sim_time"], r.series["t"], atol=1e-9)
        R = Rotation.from_quat(np.array([v[0] for v in pose["Transform3D:quaternion"]])).as_matrix()
        np.testing.assert_allclose(R, mrp_to_rotation(r.series["q_leader"] - c[i]), atol=2e-6)
        np.testing.assert_allclose(np.array([v[0] for v in pose["Transform3D:translation"]]),
                                   np.broadcast_to(ring[i] + [0.0, 0.0, TARGET_HEIGHT], (len(R), 3)), atol=1e-6)
        assert 0 < r.static[f"/world/target{i + 1}/bus"]["Boxes3D:colors"][0][0] & 0xFF < 255

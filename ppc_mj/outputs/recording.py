"""Rerun recordings of a run: the formation in 3D, and per agent the errors inside their envelopes
(Figs. 2, 12), the estimates against the true inertia (Figs. 14, 15) and the torques (Figs. 4, 13).

Series go out as columns (``send_columns``) at the log rate, never one ``log`` call per sample, and
names and colours are set once as static ``SeriesLines``. A default blueprint ships with the data, so
opening the file shows the 3D view beside the stacked time-series panels. ``ppc-mj view`` opens a file.
``RecordingFile`` and ``LiveStream`` are sinks of the runner: each block of rows the loop drains goes out
as it comes (to the ``rr.save`` file, flushed, or to a viewer), so a killed run leaves a recording up to
its last block and the recording holds nothing of the run in memory.

Every entity path a recording can hold is declared once, in ENTITIES (templates with the PLACEHOLDERS
{k}, {axis}, ...), with what it shows, and CHAIN_ENTITIES for a chain's scene; the Recorder and the blueprint
write those paths, and docs/recordings.md's table is generated from them (docs/gen_recording_entities.py).

A chain's recording (``ChainRecorder``) draws each arm from its MJCF's visual geoms at every body's pose, which
MuJoCo's forward kinematics gives from the logged joint positions (the copies placed as the physics places
them), beside a translucent amber arm at its target x0 - c_i; its series are per joint where a spacecraft's are
per axis, its estimates under the chain's parameter names.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import PPCError
from ..loop.navigation import NAV_SERIES
from ..maths.attitude import Array, mrp_to_quat, wxyz_to_xyzw
from ..maths.formation import target_attitude
from ..maths.model import MODEL_PATH, THETA_NAMES
from ..physics.chains import build_chain_spec
from ..physics.plant import ring_positions

APP_ID = "ppc_mj"
TIMELINE = "sim_time"
RECORDING_FILE = "recording.rrd"
AXES = "xyz"
AXIS_COLOURS = ((228, 26, 28), (77, 175, 74), (55, 126, 184))  # x, y, z: red, green, blue as in the paper
AGENT_COLOURS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
                 (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))
ENVELOPE_COLOUR = (150, 150, 150)  # SeriesLines has no dash style: thin grey stands for the dashed black
TRUTH_COLOUR = (230, 230, 230)
LEADER_RGBA = (51, 230, 77, 77)  # translucent green, as the plant's mocap ghost
LEADER_HEIGHT = 1.5  # [m] above the ring centre, where the plant puts its ghost
TARGET_RGBA = (255, 190, 40, 90)  # translucent amber: where the formation wants each spacecraft
TARGET_HEIGHT = 1.5  # [m] above its spacecraft
AXIS_LENGTH = 0.6  # [m] of the body-axis arrows
FOOTER_MAX_DURATION = 600.0  # [s] simulated: longer runs' files have no RRD footer (see RecordingFile)
LIVE_FLUSH_TIMEOUT = 5.0  # [s] to deliver the last live batch before giving up on the viewer
CONNECT_TIMEOUT = 2.0  # [s] to reach --connect's address before the run starts
DEFAULT_VIEWER_PORT = 9876


@dataclass(frozen=True)
class Entity:
    """An entity path of the recording as a template of PLACEHOLDERS, and what it shows."""

    path: str
    what: str

    def at(self, **names: Any) -> str:
        """The path with its placeholders filled (``SPACECRAFT.at(k=1)`` is ``world/sc1``)."""
        return self.path.format(**names)

    def parent(self, **names: Any) -> str:
        """The path up to its last part (``ERROR.parent(k=1)`` is ``agents/sc1/error``)."""
        return self.path.rpartition("/")[0].format(**names)


PLACEHOLDERS = {"k": "an agent's number, 1 to N", "axis": "x, y or z (a chain's: its joints' names)",
                "sign": "`+` or `-` (Rerun stores `x+` as `x\\+`)",
                "p": "an inertia parameter: " + ", ".join(THETA_NAMES) + " (a chain's: its parameters' names, e.g. "
                     "`fore.m`)",
                "geom": "a visual geom of models/spacecraft.xml (a chain's: of its MJCF)",
                "body": "a body of the chain's MJCF (`base` for the root it replicates)",
                "series": "one of the series in the rows after it", "m": "the series' component, from 0"}


def _body(path: str, what: str, geoms: str) -> tuple[Entity, Entity, Entity]:
    """A body of the 3D scene: its pose, and beneath it its geoms and body axes (static)."""
    return (Entity(path, what), Entity(f"{path}/{{geom}}", geoms),
            Entity(f"{path}/axes", "its body axes: x red, y green, z blue (static)"))


WORLD = Entity("world", "the 3D scene's frame: right-handed, z up (static)")
SPACECRAFT, SPACECRAFT_GEOM, SPACECRAFT_AXES = _body("world/sc{k}", "spacecraft k's attitude, at its place on the "
                                                     "viewing ring", "its MJCF visual geoms (static)")
LEADER, LEADER_GEOM, LEADER_AXES = _body("world/leader", "the leader's attitude: a translucent green spacecraft "
                                         "1.5 m above the ring centre", "its geoms, translucent green (static)")
TARGET, TARGET_GEOM, TARGET_AXES = _body("world/target{k}", "spacecraft k's target attitude x₀ − c_k (eq. 5): a "
                                         "translucent amber spacecraft 1.5 m above it (the leader's attitude when "
                                         "there are no offsets)", "its geoms, translucent amber (static)")
ERROR = Entity("agents/sc{k}/error/{axis}", "neighbourhood error e_i, the referee's (from the true state)")
ENVELOPE = Entity("agents/sc{k}/envelope/{axis}{sign}", "±ρ_i, the scenario's envelope")
THETA_HAT = Entity("agents/sc{k}/theta_hat/{p}", "estimates θ̂_i as the controller reports them (NaN where it "
                   "reports none)")
TORQUE = Entity("agents/sc{k}/torque/{axis}", "body torque u_i [N m] (a chain's: its joint torques)")
SERIES = Entity("agents/sc{k}/{series}/{m}", "every other per-agent series the run has, one line per component: "
                "those below when the run has them, and each diagnostic the controller declares, under its name")
TRUTH = Entity("truth/theta/{p}", "the true inertia, a line from the first sample to the last")
EVENTS = Entity("events", "text log: the feasibility prediction at t = 0, and how the run ended at its end time "
                "(INFO completed; ERROR breach, diverged or error; WARN interrupted)")
METRICS = Entity("metrics", "metrics.json as a table (static)")
PROPERTIES = Entity("__properties", "the recording's name, which is the scenario's (Rerun's own entity)")
ENTITIES = (WORLD, SPACECRAFT, SPACECRAFT_GEOM, SPACECRAFT_AXES, LEADER, LEADER_GEOM, LEADER_AXES, TARGET,
            TARGET_GEOM, TARGET_AXES, ERROR, ENVELOPE, THETA_HAT, TORQUE, SERIES, TRUTH, EVENTS, METRICS, PROPERTIES)
# A chain's scene, in place of the spacecraft's (its series are those above, per joint).
ARM = Entity("world/arm{k}/{body}", "chain k's body at its pose, from the logged joint positions by MuJoCo's forward "
                                    "kinematics (the copies side by side along y, as the physics places them)")
ARM_GEOM = Entity("world/arm{k}/{body}/{geom}", "its MJCF visual geoms (static)")
ARM_TARGET = Entity("world/arm_target{k}/{body}", "chain k's target x₀ − c_k (eq. 5): a translucent amber arm in "
                                                  "its place")
ARM_TARGET_GEOM = Entity("world/arm_target{k}/{body}/{geom}", "its geoms, translucent amber (static)")
CHAIN_ENTITIES = (ARM, ARM_GEOM, ARM_TARGET, ARM_TARGET_GEOM)
# The series written under SERIES besides a controller's declared diagnostics (every per-agent series a run can
# have that is not in SHOWN), and the title of their panels.
SERIES_TITLES = {"reported_xi": "ξ_i as the controller reports it (NaN where it reports none)",
                 "wheel_speed": "wheel speeds [rad/s]", "wheel_torque": "wheel motor torques [N m]",
                 "panel_deflection": "panel deflections [rad]",
                 "angular_momentum": "total angular momentum, world frame [N m s]",
                 "nav_attitude_error": "estimated - true attitude [rad]",
                 "nav_bias_error": "estimated - true gyro bias [rad/s]",
                 "nav_scale_error": "estimated - true gyro scale factor [-]",
                 "nav_3sigma": "filter 3-sigma (attitude, bias, scale factor)",
                 "nav_nees": "NEES, 9 states (9 on average when consistent)"}


def _rr() -> Any:
    import rerun as rr  # imported on use: ``ppc-mj validate`` and --no-recording runs never pay for it

    return rr


def rerun_command() -> list[str]:
    """The ``rerun`` CLI shipped with rerun-sdk (viewer and ``rrd`` tools), as an argv prefix."""
    return [sys.executable, "-m", "rerun_cli"]


def require_display(what: str) -> None:
    """Fail early where a native viewer window cannot open (Linux without X11 or Wayland)."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise PPCError(f"{what}: no display here (DISPLAY and WAYLAND_DISPLAY are unset), so the Rerun viewer "
                       "cannot open a window; view the recording on a machine with a display "
                       "(`ppc-mj view DIR`), stream to a viewer elsewhere with --connect HOST:PORT, or serve it "
                       "to a browser with `python -m rerun_cli --web-viewer DIR/recording.rrd`")


def grpc_url(addr: str) -> tuple[str, str, int]:
    """``--connect`` address (``PORT``, ``HOST:PORT`` or a ``rerun+http://HOST:PORT/proxy`` URL) as
    (url, host, port)."""
    if "://" in addr:
        from urllib.parse import urlsplit

        parts = urlsplit(addr)
        if not parts.scheme.startswith("rerun") or parts.path != "/proxy" or parts.hostname is None:
            raise PPCError(f"--connect: '{addr}' is not a Rerun gRPC URL; give HOST:PORT or "
                           "rerun+http://HOST:PORT/proxy")
        return addr, parts.hostname, parts.port or DEFAULT_VIEWER_PORT
    host, _, port = addr.rpartition(":")
    if not (port.isascii() and port.isdigit()) or not 0 < int(port) < 65536:
        raise PPCError(f"--connect: '{addr}' has no port; give HOST:PORT (e.g. 127.0.0.1:9876) or a port")
    host = host.strip("[]") or "127.0.0.1"
    return f"rerun+http://{host}:{port}/proxy", host, int(port)


def _reachable(host: str, port: int, timeout: float) -> OSError | None:
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        return exc
    return None


def spacecraft_geometry(rr: Any, rgba: Sequence[int] | None = None, label: str | None = None) -> list[tuple[str, Any]]:
    """The MJCF spacecraft's visual geoms as Rerun archetypes in the body frame, (name, archetype) pairs;
    ``rgba`` replaces every colour (the leader ghost), ``label`` names the bus."""
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    return body_geometry(rr, model, model.body("spacecraft").id, MODEL_PATH, rgba, label, "bus")


def body_geometry(rr: Any, model: Any, body: int, where: Any, rgba: Sequence[int] | None = None,
                  label: str | None = None, labelled: str | None = None) -> list[tuple[str, Any]]:
    """The visual geoms of ``body`` in a compiled MuJoCo ``model`` (from the MJCF ``where``) as Rerun archetypes in
    the body frame, (name, archetype) pairs; ``rgba`` replaces every colour, ``label`` names the geom ``labelled``
    (None: the first)."""
    import mujoco

    out = []
    solid = rr.components.FillMode.Solid
    for g in np.flatnonzero(model.geom_bodyid == body):
        geom = model.geom(g)
        size, centre = geom.size, [geom.pos]
        colour = [rgba] if rgba is not None else [np.round(255 * geom.rgba).astype(int)]
        quat = [wxyz_to_xyzw(geom.quat)]
        labels = [label] if label and (geom.name == labelled or (labelled is None and not out)) else None
        kind = mujoco.mjtGeom(geom.type[0])
        if kind == mujoco.mjtGeom.mjGEOM_BOX:
            arch = rr.Boxes3D(half_sizes=[size], centers=centre, quaternions=quat, colors=colour, fill_mode=solid,
                              labels=labels)
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:  # MuJoCo and Rerun cylinders both lie along local z
            arch = rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], centers=centre, quaternions=quat,
                                  colors=colour, fill_mode=solid, labels=labels)
        elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            arch = rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], centers=centre, colors=colour, fill_mode=solid,
                                   labels=labels)
        elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:  # Rerun's starts at its origin and runs along local +z
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, geom.quat)
            start = geom.pos - rot.reshape(3, 3)[:, 2] * size[1]
            arch = rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[start], quaternions=quat,
                                 colors=colour, fill_mode=solid, labels=labels)
        else:
            raise PPCError(f"{where}: geom '{geom.name}' has a type ({kind.name}) the recording cannot draw; "
                           "use box, cylinder, sphere or capsule geoms")
        out.append((geom.name or f"geom{g}", arch))
    return out


def blueprint(n: int, failed: bool = False, hardware: Sequence[str] = (), chain: Any = None) -> Any:
    """Default layout: the formation (3D) with events/metrics tabs beside stacked grids of per-agent
    errors with envelopes, per-parameter estimates against the truth, and per-agent torques (with the
    ``hardware`` series, e.g. wheel speeds, in tabs beside the torques); ``chain``: the kind of a chain's run
    (its joints and parameters name the panels)."""
    import rerun.blueprint as rrb

    cols = min(n, 3)
    agents = range(1, n + 1)
    legend = rrb.PlotLegend(visible=False)  # legends would cover small panels: the titles name the colours
    if chain is None:
        who, names, errs, us = "sc", THETA_NAMES, "e_x e_y e_z (r g b)", "u_x u_y u_z (r g b)"
        scene_name = "Formation (leader: green ghost; each spacecraft's target attitude: amber ghost above it)"
    else:
        joints = chain.joint_names
        who, names = "arm", chain.theta_names
        errs, us = " ".join(f"e_{j}" for j in joints), " ".join(f"u_{j}" for j in joints)
        scene_name = "Formation (each arm's target x0 - c_i: amber ghost arm)"
    errors = [rrb.TimeSeriesView(origin="/" + ERROR.parent(k=k).rpartition("/")[0],
                                 contents=[f"/{ERROR.parent(k=k)}/**", f"/{ENVELOPE.parent(k=k)}/**"],
                                 name=f"{who}{k}: {errs}, ±ρ (grey)", plot_legend=legend) for k in agents]
    estimates = [rrb.TimeSeriesView(origin="/", contents=[f"/{THETA_HAT.at(k=k, p=p)}" for k in agents]
                                    + [f"/{TRUTH.at(p=p)}"], name=f"{p}: θ̂ per agent, true (light grey)",
                                    plot_legend=legend) for p in names]
    torques = [rrb.TimeSeriesView(origin=f"/{TORQUE.parent(k=k)}", name=f"{who}{k}: {us} [N m]",
                                  plot_legend=legend) for k in agents]
    text = rrb.Tabs(rrb.TextLogView(origin=f"/{EVENTS.path}", name="Events"),
                    rrb.TextDocumentView(origin=f"/{METRICS.path}", name="Metrics"), active_tab=0 if failed else 1)
    scene = rrb.Spatial3DView(origin=f"/{WORLD.path}", name=scene_name)
    left = rrb.Vertical(scene, text, row_shares=[3, 1])
    right = rrb.Vertical(rrb.Grid(*errors, grid_columns=cols, name="Neighbourhood errors and envelopes"),
                         rrb.Grid(*estimates, grid_columns=3 if len(names) <= 6 else 6, name="Parameter estimates"),
                         _with_hardware(rrb.Grid(*torques, grid_columns=cols, name="Torques"), n, hardware, legend),
                         row_shares=[2, 1.5, 1.5])
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[2, 3]),
                         rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
                         rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"))


def _with_hardware(torques: Any, n: int, hardware: Sequence[str], legend: Any) -> Any:
    """The torque grid alone, or in tabs with one grid per hardware series (one plot per agent)."""
    if not hardware:
        return torques
    import rerun.blueprint as rrb

    grids = [rrb.Grid(*(rrb.TimeSeriesView(origin=f"/{SERIES.parent(k=k, series=name)}",
                                           name=f"sc{k}: {SERIES_TITLES[name]}", plot_legend=legend)
                        for k in range(1, n + 1)),
                      grid_columns=min(n, 3), name=SERIES_TITLES[name].capitalize()) for name in hardware]
    return rrb.Tabs(torques, *grids)


def chain_of(scn: Any) -> Any:
    """The chain kind of a scenario whose agents are chains (None for spacecraft)."""
    return scn.kind if getattr(scn, "is_chain", False) else None


def hardware_series(scn: Any) -> list[str]:
    """The hardware series a scenario's runs log, in HARDWARE_SERIES order, then the navigation's."""
    hw = scn.hardware
    return ([] if hw.wheels is None else ["wheel_speed", "wheel_torque"]) + \
        ([] if hw.panels is None else ["panel_deflection"]) + (["angular_momentum"] if hw.momentum_width else []) + \
        ([] if getattr(scn, "navigation", None) is None else list(NAV_SERIES))


# Series with views of their own (e and rho are the referee's, from the true state); every other per-agent
# series (the hardware's, the controller's reported xi, its declared diagnostics) is plotted per agent and
# component under its name.
SHOWN = {"q", "omega", "q_dot", "u", "e", "rho", "xi", "theta_hat", "reported_e", "reported_rho", "tau"}


def chain_bodies(model: Any) -> list[tuple[int, str, int]]:
    """The bodies with geoms of the replicated chains' MuJoCo model, each as (agent number k, its entity part
    name, body id): an agent's root is ``armK`` (part ``base``), the rest ``armK/<body>``."""
    out = []
    for b in range(1, model.nbody):
        k, _, part = model.body(b).name.partition("/")
        if np.any(model.geom_bodyid == b):
            out.append((int(k.removeprefix("arm")), part or "base", b))
    return out


def sampled_paths(scn: Any, series: dict[str, int]) -> list[str]:
    """The entity paths a recording of ``scn``'s runs writes at every logged sample (``Recorder.send_rows``
    and ``send_poses``), from the declarations the recorders write: per agent e, +-rho and the torque per
    coordinate, theta_hat per parameter, each of ``series`` (name -> width: the per-agent series not SHOWN)
    per component; the poses of the scene (a spacecraft, its target and the leader; or every body with geoms
    of an arm and of its target arm)."""
    chain = chain_of(scn)
    components = AXES if chain is None else tuple(chain.joint_names)
    thetas = THETA_NAMES if chain is None else tuple(chain.theta_names)
    paths = []
    for k in range(1, scn.n + 1):
        for ax in components:
            paths += [ERROR.at(k=k, axis=ax), ENVELOPE.at(k=k, axis=ax, sign="+"), ENVELOPE.at(k=k, axis=ax, sign="-"),
                      TORQUE.at(k=k, axis=ax)]
        paths += [THETA_HAT.at(k=k, p=p) for p in thetas]
        paths += [SERIES.at(k=k, series=name, m=m) for name, width in series.items() for m in range(width)]
    if chain is None:
        return paths + [SPACECRAFT.at(k=k) for k in range(1, scn.n + 1)] + [LEADER.path] + \
            [TARGET.at(k=k) for k in range(1, scn.n + 1)]
    bodies = chain_bodies(build_chain_spec(chain, scn.n, spacing=chain.spacing).compile())
    return paths + [entity.at(k=k, body=part) for entity in (ARM, ARM_TARGET) for k, part, _ in bodies]


class Recorder:
    """Writes one run to a Rerun stream: the static scene and styles once, then rows as columns."""

    components: tuple[str, ...] = AXES  # x's coordinates, as the series' paths name them
    theta_names: tuple[str, ...] = THETA_NAMES

    def __init__(self, rec: Any, n: int, theta: Array, formation: Array | None = None) -> None:
        self.rr, self.rec, self.n, self.theta = _rr(), rec, n, np.asarray(theta, dtype=float)
        self.formation = np.zeros((n, 3)) if formation is None else np.asarray(formation, dtype=float)  # c_i
        self.ring = ring_positions(n)
        self.t_first: float | None = None  # the first and last instants sent (the truth line's ends)
        self.t_last: float | None = None
        self.rr.set_log_time_enabled(False, recording=rec)  # sim_time is the only timeline
        self.rr.set_log_tick_enabled(False, recording=rec)

    def colour(self, j: int) -> Any:
        """The colour of x's coordinate j: the axes' red, green, blue, else the agents' palette."""
        return AXIS_COLOURS[j] if self.components == AXES else AGENT_COLOURS[j % len(AGENT_COLOURS)]

    def send_static(self, name: str) -> None:
        """Scene geometry, body axes, the series' names and colours (static, sent once)."""
        rr, log = self.rr, self.rec.log
        self.rec.send_recording_name(name)
        log(WORLD.path, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for k in range(1, self.n + 1):
            for j, ax in enumerate(self.components):
                log(ERROR.at(k=k, axis=ax), rr.SeriesLines(colors=self.colour(j), names=f"e_{ax}", widths=1.5),
                    static=True)
                for sign in "+-":
                    log(ENVELOPE.at(k=k, axis=ax, sign=sign), rr.SeriesLines(colors=ENVELOPE_COLOUR,
                                                                             names=f"{sign}ρ_{ax}", widths=1.0),
                        static=True)
                log(TORQUE.at(k=k, axis=ax), rr.SeriesLines(colors=self.colour(j), names=f"u_{ax}", widths=1.5),
                    static=True)
            colour = AGENT_COLOURS[(k - 1) % len(AGENT_COLOURS)]
            for p in self.theta_names:
                log(THETA_HAT.at(k=k, p=p), rr.SeriesLines(colors=colour, names=f"agent {k}", widths=1.5),
                    static=True)
        for p in self.theta_names:
            log(TRUTH.at(p=p), rr.SeriesLines(colors=TRUTH_COLOUR, names="true", widths=1.0), static=True)
        self.send_scene()

    def send_scene(self) -> None:
        """The 3D scene's static parts: each spacecraft's geoms and body axes, the leader's and the targets'."""
        rr, log = self.rr, self.rec.log
        axes = rr.Arrows3D(vectors=AXIS_LENGTH * np.eye(3), colors=AXIS_COLOURS)
        for k in range(1, self.n + 1):
            for part, arch in spacecraft_geometry(rr, label=f"sc{k}"):
                log(SPACECRAFT_GEOM.at(k=k, geom=part), arch, static=True)
            log(SPACECRAFT_AXES.at(k=k), axes, static=True)
        for part, arch in spacecraft_geometry(rr, rgba=LEADER_RGBA, label="leader"):
            log(LEADER_GEOM.at(geom=part), arch, static=True)
        log(LEADER_AXES.path, axes, static=True)
        for k in range(1, self.n + 1):
            for part, arch in spacecraft_geometry(rr, rgba=TARGET_RGBA, label=f"sc{k} target"):
                log(TARGET_GEOM.at(k=k, geom=part), arch, static=True)
            log(TARGET_AXES.at(k=k), axes, static=True)

    def _scalars(self, path: str, t: Array, values: Array) -> None:
        rr = self.rr
        self.rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                              columns=rr.Scalars.columns(scalars=values))

    def _pose(self, path: str, t: Array, position: Array, quat_wxyz: Array) -> None:
        rr = self.rr
        ok = np.all(np.isfinite(quat_wxyz), axis=-1)  # a diverged sample has no attitude to show
        if not ok.any():
            return
        self.rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t[ok])],
                              columns=rr.Transform3D.columns(translation=np.tile(position, (int(ok.sum()), 1)),
                                                             quaternion=wxyz_to_xyzw(quat_wxyz[ok])))

    def send_rows(self, t: Array, quat: Array, q_leader: Array, e: Array, rho: Array, u: Array,
                  theta_hat: Array, hardware: dict[str, Array] | None = None) -> None:
        """Rows (one per logged instant t) of the attitudes (N, 4 wxyz), the leader's MRP, e, rho, u (N, 3)
        and theta_hat (N, 6); ``hardware``: other per-agent series (N, K) by name (wheel speeds and torques,
        panel deflections, the reported xi, declared diagnostics), one plot per component."""
        if len(t) == 0:
            return
        for i in range(self.n):
            k = i + 1
            for j, ax in enumerate(self.components):
                self._scalars(ERROR.at(k=k, axis=ax), t, e[:, i, j])
                self._scalars(ENVELOPE.at(k=k, axis=ax, sign="+"), t, rho[:, i, j])
                self._scalars(ENVELOPE.at(k=k, axis=ax, sign="-"), t, -rho[:, i, j])
                self._scalars(TORQUE.at(k=k, axis=ax), t, u[:, i, j])
            for m, p in enumerate(self.theta_names):
                self._scalars(THETA_HAT.at(k=k, p=p), t, theta_hat[:, i, m])
            for name, values in (hardware or {}).items():
                for m in range(values.shape[2]):
                    self._scalars(SERIES.at(k=k, series=name, m=m), t, values[:, i, m])
        if self.t_first is None:  # a constant needs its first and (sent at the end) last instant only
            self._truth(t[:1])
            self.t_first = float(t[0])
        self.t_last = float(t[-1])
        self.send_poses(t, quat, q_leader)

    def send_poses(self, t: Array, quat: Array, q_leader: Array) -> None:
        """The scene's poses at the instants t: each spacecraft's attitude (N, 4 wxyz) on the ring, the leader's
        from its MRP, each target's x0 - c_i."""
        for i in range(self.n):
            self._pose(SPACECRAFT.at(k=i + 1), t, self.ring[i], quat[:, i])
        self._pose(LEADER.path, t, np.array([0.0, 0.0, LEADER_HEIGHT]), mrp_to_quat(q_leader))
        target = mrp_to_quat(target_attitude(q_leader, self.formation))
        for i in range(self.n):
            self._pose(TARGET.at(k=i + 1), t, self.ring[i] + [0.0, 0.0, TARGET_HEIGHT], target[:, i])

    def _truth(self, t: Array) -> None:
        for m, p in enumerate(self.theta_names):
            self._scalars(TRUTH.at(p=p), t, np.full(len(t), self.theta[m]))

    def state(self, q: Array) -> Array:
        """The logged x (rows, N, P) as ``send_poses`` takes it: a spacecraft's attitude quaternions (wxyz)."""
        return mrp_to_quat(q)

    def send_series(self, series: dict[str, Array]) -> None:
        """All rows of a finished run's series (runner.simulate's RunResult.series)."""
        s = series
        self.send_rows(s["t"], self.state(s["q"]), s["q_leader"], s["e"], s["rho"], s["u"], s["theta_hat"],
                       {k: s[k] for k in s if k not in SHOWN and np.ndim(s[k]) == 3})

    def send_start(self, feas: Any) -> None:
        """What is known before the first sample: the feasibility prediction, as a text log entry at t = 0."""
        rr = self.rr
        self.rec.set_time(TIMELINE, duration=0.0)
        self.rec.log(EVENTS.path, rr.TextLog(feas.message(), level=rr.TextLogLevel.INFO if feas.feasible
                                             else rr.TextLogLevel.WARN))

    def send_end(self, result: Any) -> None:
        """How the run ended, at its end time (ERROR for a breach/divergence/error, WARN if interrupted),
        and the metrics as a static document."""
        rr, m = self.rr, result.metrics
        if self.t_last is not None and self.t_last != self.t_first:
            self._truth(np.array([self.t_last]))
        level = {"completed": rr.TextLogLevel.INFO, "interrupted": rr.TextLogLevel.WARN}.get(
            result.status, rr.TextLogLevel.ERROR)
        end = float(m.get("end_time") or 0.0)
        self.rec.set_time(TIMELINE, duration=end)
        text = f"{result.status} at t = {end:.6g} s" + (f": {result.message}" if result.message else "")
        self.rec.log(EVENTS.path, rr.TextLog(text, level=level))
        self.rec.log(METRICS.path, rr.TextDocument(metrics_markdown(m), media_type=rr.MediaType.MARKDOWN),
                     static=True)


class ChainRecorder(Recorder):
    """A chain's run: each arm drawn from its MJCF's visual geoms at every body's pose, which MuJoCo's forward
    kinematics gives from the logged joint positions (N copies side by side, as the physics places them),
    beside a translucent amber arm at its target x0 - c_i; series per joint, estimates by parameter name."""

    def __init__(self, rec: Any, scn: Any) -> None:
        import mujoco

        super().__init__(rec, scn.n, scn.theta, scn.graph.formation_offsets())
        kind = scn.kind
        self.kind, self.components, self.theta_names = kind, tuple(kind.joint_names), tuple(kind.theta_names)
        self.model = build_chain_spec(kind, scn.n, spacing=kind.spacing).compile()
        self.data = mujoco.MjData(self.model)
        self.bodies = chain_bodies(self.model)  # each agent's bodies with geoms, by entity part name

    def send_scene(self) -> None:
        """Every arm's and every target arm's geoms in their bodies' frames (static)."""
        rr, log = self.rr, self.rec.log
        for k, part, b in self.bodies:
            for geom, arch in body_geometry(rr, self.model, b, self.kind.mjcf, label=f"arm{k}" if part == "base"
                                            else None, labelled=None if part == "base" else ""):
                log(ARM_GEOM.at(k=k, body=part, geom=geom.rpartition("/")[2]), arch, static=True)  # armK/<geom>
            for geom, arch in body_geometry(rr, self.model, b, self.kind.mjcf, rgba=TARGET_RGBA, labelled=""):
                log(ARM_TARGET_GEOM.at(k=k, body=part, geom=geom.rpartition("/")[2]), arch, static=True)

    def state(self, q: Array) -> Array:
        """The logged joint positions as they are."""
        return np.asarray(q, dtype=float)

    def _kinematics(self, q: Array) -> tuple[Array, Array]:
        """Every body's world position (rows, nbody, 3) and quaternion (wxyz) at the joint positions q (rows, N,
        P), by MuJoCo's forward kinematics; a sample that is not finite gives NaN (nothing to show)."""
        import mujoco

        rows = len(q)
        pos, quat = np.full((rows, self.model.nbody, 3), np.nan), np.full((rows, self.model.nbody, 4), np.nan)
        for r in range(rows):
            if np.all(np.isfinite(q[r])):
                self.data.qpos[:] = q[r].ravel()
                mujoco.mj_kinematics(self.model, self.data)
                pos[r], quat[r] = self.data.xpos, self.data.xquat
        return pos, quat

    def send_poses(self, t: Array, quat: Array, q_leader: Array) -> None:
        """Every body's pose of every arm at its logged joint positions (``quat`` here: (rows, N, P)), and of
        every target arm at x0 - c_i."""
        for entity, q in ((ARM, quat), (ARM_TARGET, q_leader[:, None, :] - self.formation)):
            pos, rot = self._kinematics(q)
            for k, part, b in self.bodies:
                ok = np.all(np.isfinite(rot[:, b]), axis=-1)
                if ok.any():
                    self.rec.send_columns(entity.at(k=k, body=part),
                                          indexes=[self.rr.TimeColumn(TIMELINE, duration=t[ok])],
                                          columns=self.rr.Transform3D.columns(translation=pos[ok, b],
                                                                              quaternion=wxyz_to_xyzw(rot[ok, b])))


def recorder_for(rec: Any, scn: Any) -> Recorder:
    """The recorder of a scenario's runs: a chain's (``ChainRecorder``) or a spacecraft's, its static scene sent."""
    recorder = ChainRecorder(rec, scn) if getattr(scn, "is_chain", False) else Recorder(
        rec, scn.n, scn.theta, scn.graph.formation_offsets())
    recorder.send_static(scn.name)
    return recorder


def metrics_markdown(metrics: dict[str, Any]) -> str:
    """metrics.json's scalar entries as a Markdown table."""
    rows = [f"| {k} | {_fmt(v)} |" for k, v in metrics.items() if not isinstance(v, dict | list)]
    title = f"# {metrics.get('scenario', 'run')}: {metrics.get('status', '?')}"
    return "\n".join([title, "", "| metric | value |", "| --- | --- |", *rows])


def _fmt(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v).replace("|", "\\|")  # | would end the cell


class RecordingFile:
    """Sink of the runner that streams the run to an ``rr.save`` file as it goes: the static scene and the
    feasibility entry first, then every drained block as columns, flushed to the file; ``close`` adds how
    the run ended and its metrics. A breached or failed run's default blueprint opens on its events.
    The RRD footer (a manifest for random access) costs about 0.4 kB of memory per chunk until the end, 115
    chunks a block for six spacecraft: runs longer than FOOTER_MAX_DURATION are written without one, read
    as a stream like a killed run's file, so their memory does not grow with the duration."""

    def __init__(self, scn: Any, path: Path, feasibility: Any) -> None:
        rr = _rr()
        path.parent.mkdir(parents=True, exist_ok=True)
        self.n, self.chain = scn.n, chain_of(scn)
        self.rec = rr.RecordingStream(APP_ID)
        self.hardware = hardware_series(scn)
        self.rec.save(path, default_blueprint=blueprint(scn.n, hardware=self.hardware, chain=self.chain),
                      write_footer=scn.duration <= FOOTER_MAX_DURATION)
        self.recorder = recorder_for(self.rec, scn)
        self.recorder.send_start(feasibility)
        self.rec.flush()

    def append(self, block: dict[str, Array]) -> None:
        """One block of rows, on disk when this returns."""
        self.recorder.send_series(block)
        self.rec.flush()

    def close(self, result: Any) -> None:
        """The end marker and metrics (and the failed-run blueprint), then the file is complete."""
        try:
            self.recorder.send_end(result)
            if result.status != "completed":
                self.rec.send_blueprint(blueprint(self.n, failed=True, hardware=self.hardware, chain=self.chain),
                                        make_active=True, make_default=True)
            self.rec.flush()
        finally:
            self.rec.disconnect()


def write_recording(result: Any, scn: Any, path: Path) -> Path:
    """Write a run held in memory (completed or not) to ``path`` with its default blueprint; the file
    appears whole (written beside it, then renamed)."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        recording = RecordingFile(scn, tmp, result.extra["feasibility"])
        recording.append(dict(result.series))
        recording.close(result)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


class LiveStream:
    """Sink of the runner that streams every drained block to a viewer (the runner drains at least every
    FLUSH_PERIOD of wall time); a viewer that goes away stops the stream, never the run."""

    def __init__(self, rec: Any, scn: Any, label: str) -> None:
        self.rec, self.label = rec, label
        self.recorder = recorder_for(rec, scn)
        self.failed: str | None = None

    def append(self, block: dict[str, Array]) -> None:
        """Send one block of rows (nothing once the viewer failed)."""
        if self.failed:
            return
        try:
            self.recorder.send_series(block)
        except Exception as exc:  # the viewer is a side show: the run and its files go on without it
            self._fail(exc)

    def _fail(self, exc: Exception) -> None:
        if not self.failed:
            self.failed = f"{type(exc).__name__}: {exc}"
            print(f"warning: live view at {self.label} stopped ({self.failed}); the run and its files go on",
                  file=sys.stderr)

    def close(self, result: Any) -> None:
        """Send the end marker, then let go of the viewer."""
        try:
            if not self.failed:
                self.recorder.send_end(result)
            self.rec.flush(timeout_sec=LIVE_FLUSH_TIMEOUT)
        except Exception as exc:  # RuntimeError when the viewer went away
            self._fail(exc)
        finally:
            self.rec.disconnect()


def open_live(scn: Any, spawn: bool, connect: str | None) -> LiveStream:
    """A live stream to a viewer: ``spawn`` starts one (port 9876, or connects to one already there),
    ``connect`` streams to HOST:PORT; fails before the run if the viewer cannot be reached."""
    rr = _rr()
    flag = "--spawn" if spawn else "--connect"
    url, host, port = grpc_url(str(DEFAULT_VIEWER_PORT) if spawn else connect or "")
    if spawn and _reachable(host, port, CONNECT_TIMEOUT) is not None:  # else a viewer is there already
        require_display(flag)
        try:
            rr.spawn(port=port, connect=False)
        except Exception as exc:  # the SDK raises whatever the OS said (no executable, ...)
            raise PPCError(f"--spawn: could not start the Rerun viewer ({exc}); is `rerun` on PATH?") from exc
    err = _reachable(host, port, CONNECT_TIMEOUT)
    if err is not None:
        raise PPCError(f"{flag}: no Rerun viewer listens at {host}:{port} ({err}); start one there first "
                       f"(`python -m rerun_cli --port {port}`, or `--serve-grpc` to relay), or drop {flag} and "
                       "open the recording afterwards with `ppc-mj view DIR`")
    rec = rr.RecordingStream(APP_ID)
    rec.connect_grpc(url, default_blueprint=blueprint(scn.n, hardware=hardware_series(scn), chain=chain_of(scn)))
    return LiveStream(rec, scn, url)


def recording_path(target: Path) -> Path:
    """DIR or FILE to the recording file, or a PPCError that says what to run first."""
    path = target / RECORDING_FILE if target.is_dir() else target
    if not path.is_file():
        raise PPCError(f"view: no recording at {path}; run `ppc-mj run SCENARIO --out {target}` (without "
                       "--no-recording) first, or give the path of an .rrd file")
    return path


def cmd_view(args: argparse.Namespace) -> int:
    """Open a run's recording in the Rerun viewer (replaces this process)."""
    path = recording_path(args.target)
    require_display("view")
    cmd = [*rerun_command(), str(path)]
    sys.stdout.flush()
    os.execv(cmd[0], cmd)


def register(subparsers: Any) -> None:
    """Add ``ppc-mj view``."""
    p = subparsers.add_parser("view", help="open a run's recording (DIR/recording.rrd or an .rrd file) in the "
                                           "Rerun viewer")
    p.add_argument("target", type=Path, metavar="DIR|FILE", help="run folder or .rrd file")
    p.set_defaults(func=cmd_view)

"""A chain's run folder from the command line: metrics.json, timeseries.h5 with the chain's coordinate and
parameter names, `ppc-mj plot`'s figures, and the Rerun recording of the arms drawn from their MJCF geometry at
each body's pose (checked against the arm's planar kinematics, a closed form)."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from ppc_mj.cli import EXIT_OK, main
from ppc_mj.outputs.figures import plot_run
from ppc_mj.outputs.recording import RECORDING_FILE

rr_chunk = pytest.importorskip("rerun.chunk")

ARM2 = Path(__file__).resolve().parents[1] / "scenarios" / "arms" / "arm2_scenario1.yaml"
UPPER = 0.5  # [m] models/arm2.xml: the elbow sits 0.5 m along the upper arm's x
SPACING = 1.5  # [m] between the arms' bases, along y, centred on the origin


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("arm2")
    assert main(["run", str(ARM2), "--duration", "0.2", "--out", str(out), "--quiet"]) == EXIT_OK
    return out


def test_the_run_folder_holds_the_chains_series_and_names(folder):
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["status"] == "completed" and metrics["max_abs_xi"] < 1.0
    with h5py.File(folder / "timeseries.h5", "r") as f:
        assert [v.decode() for v in f["coordinate_names"][()]] == ["shoulder", "elbow"]
        names = [v.decode() for v in f["theta_names"][()]]
        assert len(names) == 24 and names[:2] == ["upper.m", "upper.mcx"] and names[-1] == "elbow.damping"
        assert f["q"].shape == (20, 6, 2) and f["q_dot"].shape == (20, 6, 2) and "omega" not in f
        assert f["theta_hat"].shape == (20, 6, 24) and f["q_leader"].shape == (20, 2)


def test_plot_draws_the_joints_and_names_them(folder, tmp_path):
    paths = {p.name for p in plot_run(folder, tmp_path)}
    assert {"errors.png", "torques.png", "estimates.png", "joints.png"} <= paths and "attitudes.png" not in paths


def test_the_recording_draws_each_arm_at_its_logged_pose(folder):
    """Each arm's bodies (base, upper, fore) with their MJCF geoms, posed by forward kinematics: the forearm's
    frame is at the elbow, base + 0.5 (cos q_shoulder, 0, -sin q_shoulder) (a hinge about y lowering the arm),
    to float precision at every logged instant; the target arms and the per-joint series are there too."""
    temporal, static = {}, set()
    for chunk in rr_chunk.RrdReader(folder / RECORDING_FILE).stream():
        if chunk.is_static:
            static.add(chunk.entity_path)
            continue
        batch = chunk.to_record_batch()
        cols = temporal.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            column = batch.column(name)
            cols.setdefault(name, []).extend(np.asarray(column.cast("int64")) if name == "sim_time" else
                                             column.to_pylist())
    with h5py.File(folder / "timeseries.h5", "r") as f:
        q, t = f["q"][()], f["t"][()]
    for k in range(1, 7):
        assert {f"/world/arm{k}/base/base", f"/world/arm{k}/upper/upper", f"/world/arm{k}/fore/fore",
                f"/world/arm_target{k}/fore/fore"} <= static
        fore = temporal[f"/world/arm{k}/fore"]
        order = np.argsort(fore["sim_time"], kind="stable")
        where = np.array([fore["Transform3D:translation"][i][0] for i in order])
        y = (k - 1 - 2.5) * SPACING
        shoulder = q[:, k - 1, 0]
        expected = np.stack([UPPER * np.cos(shoulder), np.full_like(shoulder, y), -UPPER * np.sin(shoulder)], axis=1)
        assert len(where) == len(t)
        np.testing.assert_allclose(where, expected, atol=1e-6)
        for joint in ("shoulder", "elbow"):
            assert f"/agents/sc{k}/error/{joint}" in temporal and f"/agents/sc{k}/torque/{joint}" in temporal
        assert f"/agents/sc{k}/theta_hat/fore.m" in temporal

"""``--require-envelope`` on run, compare and sweep: a run that leaves the envelope (the referee's verdict on
the true state) exits 1, for a user's CI; without the flag that is a result and the exit code stays 0; a run
that ended early keeps exit 3 whatever the flag."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import yaml

from ppc_mj import cli
from ppc_mj.errors import EXIT_EARLY, EXIT_LEFT_ENVELOPE, EXIT_OK

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "scenario1_1khz.yaml"
PD = f"{ROOT / 'examples' / 'pd_consensus.py'}:PDConsensus"  # non-adaptive: it runs on whatever the envelope
SHORT = ["--duration", "0.3", "--set", "log_rate=100"]
# An envelope that closes from rho(0) ~ 1 to 0.01 at 20 1/s: PD consensus' errors (~0.5) are outside it by 0.1 s.
TIGHT = ["--set", "controller.performance.decay=20", "--set", "controller.performance.rho_inf=0.01"]


def ppc_mj(*args: str) -> tuple[int, str]:
    """``ppc-mj ARGS`` in this process: exit code and stderr."""
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        code = cli.main(list(args))
    return code, err.getvalue()


def metrics(folder: Path) -> dict:
    return json.loads((folder / "metrics.json").read_text())


def test_run_exits_1_only_when_asked_and_the_run_left_the_envelope(tmp_path):
    pd = [str(SCENARIO), "--set", f"controller.type={PD}", "--set", "controller.gains={kp: 2, kd: 4}", *SHORT,
          "--no-recording", "--quiet", "--force"]
    code, _ = ppc_mj("run", *pd, *TIGHT, "--out", str(tmp_path / "left"))
    m = metrics(tmp_path / "left")
    assert code == EXIT_OK and m["status"] == "completed" and m["envelope_violated"] and m["max_abs_xi"] > 1
    code, err = ppc_mj("run", *pd, *TIGHT, "--out", str(tmp_path / "left"), "--require-envelope")
    assert code == EXIT_LEFT_ENVELOPE == 1
    assert f"--require-envelope: the run left the envelope at t = {m['first_violation_time']:.6g} s" in err
    assert metrics(tmp_path / "left")["envelope_violated"]  # the results are written all the same
    code, err = ppc_mj("run", *pd, "--out", str(tmp_path / "kept"), "--require-envelope")
    assert code == EXIT_OK and not metrics(tmp_path / "kept")["envelope_violated"], err
    # PPC's own barrier stops it on the same envelope: the run ended early, exit 3 with or without the flag
    for flag in ([], ["--require-envelope"]):
        code, _ = ppc_mj("run", str(SCENARIO), *SHORT, *TIGHT, "--no-recording", "--quiet", "--force",
                         "--out", str(tmp_path / "ppc"), *flag)
        assert code == EXIT_EARLY and metrics(tmp_path / "ppc")["status"] == "breach"


def test_compare_exits_1_when_asked_and_a_run_left_the_envelope(tmp_path):
    args = ["compare", str(SCENARIO), "--controllers", f"{PD}", *SHORT, "--set", "controller.gains={kp: 2, kd: 4}",
            "--quiet", "--force"]
    code, _ = ppc_mj(*args, *TIGHT, "--out", str(tmp_path / "left"))
    (row,) = json.loads((tmp_path / "left" / "comparison.json").read_text())["rows"]
    assert code == EXIT_OK and row["status"] == "completed" and row["envelope_respected"] is False
    code, err = ppc_mj(*args, *TIGHT, "--out", str(tmp_path / "left"), "--require-envelope")
    assert code == EXIT_LEFT_ENVELOPE and "1 run(s) left the envelope (scenario1_1khz/" in err
    code, err = ppc_mj(*args, "--out", str(tmp_path / "kept"), "--require-envelope")
    assert code == EXIT_OK, err


def test_sweep_exits_1_when_asked_and_a_sample_left_the_envelope(tmp_path):
    """The same sweep resumed with the flag: no sample runs again, the exit code reads its results."""
    raw = yaml.safe_load(SCENARIO.read_text())
    raw["controller"] = {**raw["controller"], "type": PD, "gains": {"kp": 2, "kd": 4}, "backend": None}
    (tmp_path / "s.yaml").write_text(yaml.safe_dump({**raw, "name": "pd"}))
    args = ["sweep", str(tmp_path / "s.yaml"), "--samples", "2", "--vary", "seed", "--workers", "1", *SHORT, *TIGHT,
            "--out", str(tmp_path / "sw"), "--quiet"]
    assert ppc_mj(*args)[0] == EXIT_OK
    (summary,) = json.loads((tmp_path / "sw" / "summary.json").read_text())["variants"].values()
    assert summary["simulated"] == 2 and summary["envelope_respected"] == 0
    code, err = ppc_mj(*args, "--require-envelope")
    assert code == EXIT_LEFT_ENVELOPE and "2 run(s) left the envelope" in err

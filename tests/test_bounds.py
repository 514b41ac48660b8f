"""Bounds up front: --samples caps, sweep parts checked against the base scenario and distributions with
bounds no sample can take are refused (exit 2, naming the option) before any sample runs."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from ppc_mj.cli import main
from ppc_mj.errors import ScenarioError
from ppc_mj.scenario.schema import MAX_SAMPLES
from ppc_mj.studies.sampling import Variation

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "scenarios" / "scenario2_1khz.yaml"


def _refused(capsys, *args: str) -> str:
    start = time.monotonic()
    assert main(list(args)) == 2
    assert time.monotonic() - start < 10.0  # refused before a sample runs, not after
    return capsys.readouterr().err


@pytest.mark.parametrize("command", [["sweep", str(BASE)], ["tune", str(BASE), "--controller", "chung2009"]])
@pytest.mark.parametrize("samples", [MAX_SAMPLES + 1, 0, -3])
def test_every_samples_option_has_the_one_cap(tmp_path: Path, capsys, command, samples):
    err = _refused(capsys, *command, "--samples", str(samples), "--out", str(tmp_path / "out"), "--quiet")
    assert f"--samples: expected a whole number in [1, {MAX_SAMPLES}], got {samples}" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("option", "words"), [
    (["--vary", "nosuch.key=uniform(0, 1)"], "--vary nosuch.key=uniform(0, 1): nosuch: unknown key"),
    (["--vary", "controller.performance.rho_inf=uniform(-5, -1)"],
     "--vary controller.performance.rho_inf=uniform(-5, -1): controller.performance.rho_inf: must be positive"),
    (["--vary", "spacecraft.count=choice(3, 400000)"], "--vary spacecraft.count=choice(3, 400000): at 3: graph."),
    (["--vary", "controller.gains.kp=uniform(-1e308, 1e308)"], "needs finite bounds"),
    (["--vary", "controller.gains.kp=uniform(1, .inf)"], "needs finite bounds"),
    (["--vary", "controller.gains.kp=choice(*a)"], "--vary controller.gains.kp=choice(*a): YAML syntax error"),
    (["--controllers", "ppc", "nosuch"], "--controllers nosuch: controller.type: 'nosuch' is not a registered"),
    (["--controllers", "./nofile.py:X"], "--controllers ./nofile.py:X: controller.type: no file"),
])
def test_sweep_parts_are_checked_against_the_base_before_any_sample(tmp_path: Path, capsys, option, words):
    err = _refused(capsys, "sweep", str(BASE), "--samples", "3", "--out", str(tmp_path / "out"), "--quiet", *option)
    assert words in err
    assert not (tmp_path / "out").exists()


def test_a_sweep_files_invalid_variant_is_refused_naming_it(tmp_path: Path, capsys):
    spec = tmp_path / "s.yaml"
    spec.write_text(f"scenario: {BASE}\nsamples: 2\nvariants:\n  ok: []\n  bad: [controller.gains.kp=-1.0]\n")
    err = _refused(capsys, "sweep", str(spec), "--out", str(tmp_path / "out"), "--quiet")
    assert "variants.bad: controller.gains.kp: must be at least 0, got -1" in err


def test_a_controller_of_another_type_runs_at_its_preferred_backend():
    """scenario2_1khz.yaml runs ppc on its fast backend, which chung2009 lacks: the variant is accepted."""
    from ppc_mj.api import load_scenario
    from ppc_mj.studies.sweep import _controller_variants, make_sweep

    base = load_scenario(BASE).raw
    sweep = make_sweep(base, 1, 0, [], _controller_variants(["ppc", "chung2009"], base))
    assert sweep.variants["chung2009"][-1] == "controller.backend="
    assert sweep.variants["ppc"] == ("controller.type=ppc",)


@pytest.mark.parametrize("text", ["x=uniform(-1e308, 1e308)", "x=normal(0, .nan)", "x=loguniform(1, .inf)",
                                  "x=int(0, 1" + "0" * 399 + ")", "x=uniform(1, 2" + "0" * 5000 + ")",
                                  "x=choice(" + "[" * 100 + ")"])
def test_distributions_no_sample_can_take_are_refused_when_parsed(text):
    with pytest.raises(ScenarioError) as info:
        Variation.parse(text)
    message = str(info.value)
    assert message.startswith("--vary x=") and len(message) < 400  # the text is cut to a line


def test_a_distribution_reads_numbers_as_set_does():
    assert Variation.parse("x=uniform(1e-3, 1)").dist.args == (0.001, 1)


@pytest.mark.parametrize("command", [["sweep", str(BASE)], ["tune", str(BASE), "--controller", "chung2009"]])
def test_a_study_whose_samples_cannot_allocate_their_series_is_refused(tmp_path: Path, capsys, monkeypatch,
                                                                       command):
    """A sweep or tuning sample keeps its series in memory: 2 workers of a 60 s run at 100 Hz need about
    2 x 6,000 rows x the row's bytes; with 1 MB available that is refused before any sample runs."""
    from ppc_mj.outputs import budget

    monkeypatch.setattr(budget, "available_memory", lambda: 2**20)
    table = ["--table", str(tmp_path / "t.csv")] if command[0] == "tune" else []
    err = _refused(capsys, *command, "--samples", "4", "--workers", "2", "--out", str(tmp_path / "out"), "--quiet",
                   *table)
    assert err.startswith("error: --workers, duration, log_rate: 2 runs at once, each holding its series in memory")
    assert f"; {budget.size_text(2**20)} available: lower --workers" in err
    assert not (tmp_path / "out").exists() and not (tmp_path / "t.csv").exists()


def test_the_estimate_of_a_run_held_in_memory_counts_its_series():
    from ppc_mj.api import load_scenario
    from ppc_mj.outputs import budget

    scn = load_scenario(BASE)
    streamed, held = budget.estimate(scn, "fast"), budget.estimate(scn, "fast", in_memory=True)
    assert held.memory_bytes - streamed.memory_bytes == held.rows * held.row_bytes > 0

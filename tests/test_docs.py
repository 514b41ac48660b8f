"""The documentation is checked like code: the site builds with ``mkdocs build --strict``, the scenario
reference is what the schema generates, every example marked to run runs (on a short horizon), shown
outputs are what the commands print, and every cheap figure is what its script prints, to the precision
the page prints. The conventions are documented in docs/contributing-docs.md."""

from __future__ import annotations

import contextlib
import importlib.util
import io
import os
import re
import shlex
import subprocess
import sys
import types
import warnings
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.rglob("*.md"))
README = ROOT / "README.md"
LINKED = ("scenarios", "examples", "models")  # what the examples may name, relative to their folder

MARK = re.compile(r"^<!-- run(?P<opts>[^>]*?)-->\s*$")
NOT_RUN = re.compile(r"^<!-- not run: (?P<why>\S.*?) -->\s*$")  # a block that cannot run, and why
FENCE = re.compile(r"^```(?P<lang>[\w-]*)")
CODE = {"python", "pycon", "bash", "sh", "shell", "console", ""}  # fenced languages that run (text, yaml do not)
COMMAND = re.compile(r"^ {4}(ppc-mj|python|pip|\$) ")  # an indented block of commands, which cannot carry a marker
NUMBER = re.compile(r"[-−]?\d+(?:\.\d+)?(?:e[-+]?\d+|·10[⁻]?[⁰¹²³⁴⁵⁶⁷⁸⁹]+)?")


@dataclass
class Block:
    page: Path
    line: int  # of the opening fence, 1-based
    lang: str
    text: str
    opts: dict[str, str]

    def __str__(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def _load(path: Path) -> types.ModuleType:
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = sys.modules[path.stem] = importlib.util.module_from_spec(spec)  # its dataclasses look it up there
    spec.loader.exec_module(module)
    return module


# The figure markers, their scripts and what each measures (the check of stale figures, which the tests run).
FIGURE_CHECK = _load(DOCS / "stale_figures.py")
_opts, _script = FIGURE_CHECK.marker_options, FIGURE_CHECK.script


def runnable_blocks(page: Path) -> list[Block]:
    """The fenced blocks of ``page`` that follow a ``<!-- run ... -->`` line."""
    lines = page.read_text(encoding="utf-8").split("\n")
    blocks, i = [], 0
    while i < len(lines):
        m = MARK.match(lines[i])
        if m and i + 1 < len(lines) and (f := FENCE.match(lines[i + 1])):
            end = next(j for j in range(i + 2, len(lines)) if lines[j].startswith("```"))
            blocks.append(Block(page, i + 2, f["lang"], "\n".join(lines[i + 2:end]), _opts(m["opts"])))
            i = end
        i += 1
    return blocks


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """A folder with the repository's scenarios, examples and models, as a user's checkout has them."""
    for name in LINKED:
        (tmp_path / name).symlink_to(ROOT / name)
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def cli(argv: list[str]) -> tuple[int, str]:
    """``ppc-mj ARGS`` in this process (no interpreter start-up per example): exit code and output."""
    from ppc_mj.cli import main

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
        code = main(argv)
    return code, buf.getvalue()


def commands(block: Block) -> list[tuple[list[str], list[str]]]:
    """(argv after ppc-mj, the lines shown as its output) of each command of a console or bash block."""
    out: list[tuple[list[str], list[str]]] = []
    lines = block.text.replace("\\\n", " ").split("\n")  # a command continued with a backslash is one line
    prompt = block.lang == "console"
    for raw in lines:
        if prompt and not raw.startswith("$ "):
            if out:
                out[-1][1].append(raw)
            continue
        line = raw.removeprefix("$ ").split("  #")[0].strip()
        if not line or line.startswith("#"):
            continue
        words = shlex.split(line)
        if words[:3] == ["python", "-m", "ppc_mj"]:
            words = words[3:]
        elif words[:1] == ["ppc-mj"]:
            words = words[1:]
        else:
            raise AssertionError(f"{block}: only ppc-mj commands run in the docs' tests, got {line!r}")
        out.append((words + shlex.split(block.opts.get("args", "")), []))
    return out


def run_block(block: Block, namespace: dict) -> None:
    if block.lang == "python":
        code = compile(block.text, str(block), "exec")
        with contextlib.redirect_stdout(io.StringIO()):
            exec(code, namespace)
        return
    for argv, shown in commands(block):
        code, printed = cli(argv)
        expected = int(block.opts.get("exit", "0"))
        assert code == expected, f"{block}: ppc-mj {shlex.join(argv)} exited {code}, expected {expected}:\n{printed}"
        if "output" in block.opts:
            got = printed.replace(os.getcwd() + os.sep, "").rstrip("\n")
            assert got == "\n".join(shown).rstrip("\n"), f"{block}: ppc-mj {shlex.join(argv)} printed\n{got}"


PAGES_WITH_EXAMPLES = [p for p in [*PAGES, README] if runnable_blocks(p)]


@pytest.mark.parametrize("page", PAGES_WITH_EXAMPLES, ids=lambda p: str(p.relative_to(ROOT)))
def test_examples_run(page, workdir, monkeypatch):
    """Every block marked to run runs, in order, blocks of one page sharing one namespace (a notebook)."""
    module = types.ModuleType("__main__")  # as a user's session or script is
    monkeypatch.setitem(sys.modules, "__main__", module)
    for block in runnable_blocks(page):
        run_block(block, module.__dict__)


def code_blocks(page: Path) -> list[tuple[int, str, str]]:
    """(line of the fence, language, the line before it) of every fenced block of ``page``."""
    lines = page.read_text(encoding="utf-8").split("\n")
    out, i = [], 0
    while i < len(lines):
        if f := FENCE.match(lines[i]):
            out.append((i + 1, f["lang"], lines[i - 1] if i else ""))
            i = next(j for j in range(i + 1, len(lines)) if lines[j].startswith("```"))
        i += 1
    return out


@pytest.mark.parametrize("page", [*PAGES, README], ids=lambda p: str(p.relative_to(ROOT)))
def test_every_code_block_runs_or_says_why(page):
    """A fenced block of code (python, bash, console, unlabelled) follows a ``<!-- run ... -->`` line (it runs
    in test_examples_run), a figure marker (its script prints it) or ``<!-- not run: why -->``; text and YAML
    blocks are output, synopses and file contents. Commands are never in indented blocks, which cannot carry
    a marker."""
    where = page.relative_to(ROOT)
    for line, lang, before in code_blocks(page):
        if lang in CODE:
            assert MARK.match(before) or NOT_RUN.match(before) or FIGURE_CHECK.FIGURE.match(before), \
                f"{where}:{line}: a ```{lang} block without <!-- run --> or <!-- not run: why --> before it"
    lines = page.read_text(encoding="utf-8").split("\n")
    for k, text in enumerate(lines):
        if COMMAND.match(text) and k and not lines[k - 1].strip():
            raise AssertionError(f"{where}:{k + 1}: an indented command; fence it (```bash) and mark it")


def test_every_page_has_its_examples_marked():
    """A page of the site shows commands of ppc_mj; at least the tutorial pages run theirs."""
    for name in ("getting-started.md", "controller.md", "python-api.md"):
        assert runnable_blocks(DOCS / name), f"docs/{name} has no example marked <!-- run -->"


def _numbers(text: str) -> list[str]:
    return NUMBER.findall(text)


def _value(token: str) -> tuple[float, float]:
    """The number and half a unit of its last printed digit."""
    sup = str.maketrans("⁻⁰¹²³⁴⁵⁶⁷⁸⁹", "-0123456789")
    token = token.replace("−", "-")
    mantissa, _, exponent = token.partition("·10")
    exp = int(exponent.translate(sup)) if exponent else 0
    if "e" in mantissa:
        mantissa, _, e = mantissa.partition("e")
        exp += int(e)
    decimals = len(mantissa.partition(".")[2])
    return float(mantissa) * 10.0**exp, 0.5 * 10.0 ** (exp - decimals)


ALL_FIGURES = [f for p in [*PAGES, README] for f in FIGURE_CHECK.figures(p)]


@pytest.mark.parametrize("figure", ALL_FIGURES, ids=[str(f) for f in ALL_FIGURES])
def test_figures(figure, capsys):
    """A figure names the committed script that prints it; a cheap one is rerun here and its numbers must
    match the page's to the precision printed; an expensive one names its command, date, machine and the
    commit it was measured at, and what it measures exists."""
    module, opts, text, where = _script(figure.script), figure.opts, figure.text, str(figure)
    if not getattr(module, "CHEAP", False):  # a benchmark (benchmarks/) is never rerun here
        assert re.fullmatch(r"\d{4}-\d{2}-\d{2}", opts.get("measured", "")), f"{where}: give measured=YYYY-MM-DD"
        assert opts.get("machine"), f"{where}: give machine=... (what it was measured on)"
        assert re.fullmatch(r"[0-9a-f]{7,40}", opts.get("commit", "")), f"{where}: give commit=HASH (the code measured)"
        missing = [p for p in FIGURE_CHECK.measures(figure.script) if not (ROOT / p).exists()]
        assert not missing, f"{where}: {figure.script} measures {missing}, which do not exist"
        return
    capsys.readouterr()
    module.main()
    printed = capsys.readouterr().out.strip("\n")
    skip = set(opts.get("skip", "").split(",")) - {""}  # columns that are machine-dependent
    got_rows, page_rows = printed.split("\n"), text.split("\n")
    assert len(got_rows) == len(page_rows), f"{where}: the script prints\n{printed}"
    for got, shown in zip(got_rows, page_rows, strict=True):
        gcells, scells = got.split(" | "), shown.split(" | ")
        assert len(gcells) == len(scells), f"{where}: {shown!r} against the script's {got!r}"
        for k, (g, s) in enumerate(zip(gcells, scells, strict=True)):
            if str(k) in skip:
                continue
            gn, sn = _numbers(g), _numbers(s)
            assert re.sub(NUMBER, "#", g) == re.sub(NUMBER, "#", s) and len(gn) == len(sn), \
                f"{where}: {shown!r} against the script's {got!r}"
            for a, b in zip(gn, sn, strict=True):
                (va, _), (vb, tol) = _value(a), _value(b)
                assert abs(va - vb) <= tol * 1.0001 + 1e-300, f"{where}: {b} on the page, the script prints {a}"


def test_every_figure_script_is_on_a_page():
    """Each script of docs/figures/ is named by the page that shows what it prints (none is left over), and
    says whether the tests rerun it."""
    text = "\n".join(p.read_text(encoding="utf-8") for p in [*PAGES, README])
    for path in sorted((DOCS / "figures").glob("[!_]*.py")):
        name = f"docs/figures/{path.name}"
        assert name in text, f"{name} is not named by any page"
        assert isinstance(_script(name).CHEAP, bool), f"{name}: give CHEAP = True or False"


def test_stale_figures_are_listed():
    """``python docs/stale_figures.py`` lists the measured figures whose measured code changed since their
    commit: shown here as a warning on every test run. The comparison it rests on: a file is changed since the
    parent of the commit that last changed it, and not since that commit."""
    if not FIGURE_CHECK.known("HEAD"):
        pytest.skip("not a git checkout")
    path = "pyproject.toml"
    last = subprocess.run(["git", "log", "-1", "--format=%H", "--", path], cwd=ROOT, capture_output=True,
                          text=True, check=True).stdout.strip()
    if not FIGURE_CHECK.known(f"{last}~1"):
        pytest.skip("a shallow clone: the history of the measured files is not here")
    assert FIGURE_CHECK.changed_since(last, (path,), to="HEAD") == []
    assert FIGURE_CHECK.changed_since(f"{last}~1", (path,), to="HEAD") == [path]
    found = FIGURE_CHECK.stale()
    if found:
        warnings.warn("stale figures (python docs/stale_figures.py):\n" + "\n".join(map(str, found)), stacklevel=1)


def test_scenario_reference_is_generated():
    """docs/scenario-reference.md is what docs/gen_scenario_reference.py writes from the schema."""
    gen = _script("docs/gen_scenario_reference.py")
    assert gen.PAGE.read_text(encoding="utf-8") == gen.generate(), "run python docs/gen_scenario_reference.py"


def test_recording_entities_are_generated():
    """docs/recordings.md's entity table is what docs/gen_recording_entities.py writes from the recording's
    declared entities (tests/test_recording.py checks that a run writes exactly those)."""
    gen = _script("docs/gen_recording_entities.py")
    assert gen.PAGE.read_text(encoding="utf-8") == gen.generate(), "run python docs/gen_recording_entities.py"


def test_scenario_reference_lists_every_key():
    """Every key of every section of the exported schema has a row with a description."""
    import json

    from ppc_mj.controllers import scenario_schema

    page = (DOCS / "scenario-reference.md").read_text(encoding="utf-8")
    schema = json.loads(scenario_schema())
    for name, model in [("Scenario", schema), *schema["$defs"].items()]:
        for key in model.get("properties", {}):
            rows = [r for r in page.split("\n") if r.startswith(f"| `{key}` |")]
            assert rows, f"{name}.{key} is missing from the scenario reference"
            assert all(not r.rstrip().endswith("|  |") for r in rows), f"{name}.{key} has no description"


def test_cli_page_lists_every_exit_code():
    """docs/cli.md's table has a row for every exit code the package defines, and names --require-envelope
    on each command that takes it."""
    from ppc_mj import errors
    from ppc_mj.cli import JUDGED_COMMANDS, build_parser

    page = (DOCS / "cli.md").read_text(encoding="utf-8")
    rows = {int(code) for code in re.findall(r"^\| (\d+) \|", page, re.MULTILINE)}
    assert {v for k, v in vars(errors).items() if k.startswith("EXIT_")} <= rows
    commands = build_parser()._subparsers._group_actions[0].choices
    for name in JUDGED_COMMANDS:
        assert "--require-envelope" in commands[name].format_usage()
        synopsis = rf"^ppc-mj {name} (?:.*\n {{4,}})*.*\[--require-envelope\]"  # continued on indented lines
        assert re.search(synopsis, page, re.MULTILINE), f"docs/cli.md: ppc-mj {name}'s synopsis lacks the flag"


def test_readme_is_a_front_door():
    """README: under ~150 lines, the two commands .ci/run and the hooks rely on, links that resolve."""
    text = README.read_text(encoding="utf-8")
    assert len(text.split("\n")) <= 160
    assert 'python -m pip install -e ".[test]" && python -m pytest' in text  # what .ci/run runs
    assert "python -m ppc_mj run scenarios/scenario1.yaml" in text
    assert 'python -m pip install -e ".[test]" && python -m pytest' in (ROOT / ".ci" / "run").read_text()
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text):
        if "://" not in target:
            assert (ROOT / target).exists(), f"README links to {target}, which does not exist"


def test_site_builds_strict(tmp_path):
    """``mkdocs build --strict``: a broken link, a page missing from the nav or a docstring reference
    that does not resolve fails."""
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                          cwd=ROOT, capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (tmp_path / "site" / "reference" / "api" / "index.html").read_text().count("ppc_mj.api.simulate")

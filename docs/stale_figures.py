"""List the measured figures of the README and the docs whose measured code has changed since they were
measured, so that none stays stale unnoticed.

    python docs/stale_figures.py          # one line per stale figure; exit 1 if any is, 0 if none

A measured figure sits between ``<!-- figure: docs/figures/NAME.py measured=YYYY-MM-DD machine="..."
commit=HASH -->`` and ``<!-- /figure -->``: the commit is the code it was measured at. Its script declares
``MEASURES``, the paths (files or folders of the repository) whose change can change what it prints; the
script itself is always one of them, and a script that declares none measures the whole package, its models
and scenarios. A figure is stale when ``git diff`` finds a change in those paths between its commit and the
checkout (uncommitted changes included). Figures the tests rerun (``CHEAP = True``) are checked by every
test run instead, and are never listed; a table assembled from a benchmark's report names the benchmark
(``benchmarks/NAME.py``, never rerun by the tests). ``tests/test_docs.py`` runs this and shows the list as a
warning.
"""

from __future__ import annotations

import importlib.util
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGES = [*sorted((ROOT / "docs").rglob("*.md")), ROOT / "README.md"]
FIGURE = re.compile(r"^<!-- figure: (?P<script>\S+)(?P<opts>[^>]*?)-->\s*$")
END = "<!-- /figure -->"
DEFAULT_MEASURES = ("ppc_mj", "models", "scenarios")  # a script that declares no MEASURES
GIT_TIMEOUT = 30.0  # [s]


@dataclass(frozen=True)
class Figure:
    """A ``<!-- figure: ... -->`` block of a page."""

    page: Path
    line: int  # of the marker, 1-based
    script: str  # relative to the repository
    opts: dict[str, str]
    text: str  # the page's text between the markers

    def __str__(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def marker_options(text: str) -> dict[str, str]:
    out = {}
    for word in shlex.split(text):
        key, _, value = word.partition("=")
        out[key] = value
    return out


def figures(page: Path) -> list[Figure]:
    """The figure blocks of ``page``, in order."""
    lines = page.read_text(encoding="utf-8").split("\n")
    out = []
    for i, line in enumerate(lines):
        if m := FIGURE.match(line):
            end = next(j for j in range(i + 1, len(lines)) if lines[j].strip() == END)
            text = "\n".join(lines[i + 1:end]).strip("\n")
            out.append(Figure(page, i + 1, m["script"], marker_options(m["opts"]), text))
    return out


def script(path: str):
    """The module of a figure script (its folder on sys.path while it loads, for its helpers)."""
    spec = importlib.util.spec_from_file_location(Path(path).stem, ROOT / path)
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str((ROOT / path).parent))
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str((ROOT / path).parent))
    return module


def measures(path: str) -> tuple[str, ...]:
    """The repository paths figure script ``path`` measures, itself included."""
    return (path, *getattr(script(path), "MEASURES", DEFAULT_MEASURES))


def _git(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", "--no-optional-locks", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=GIT_TIMEOUT, check=False)


def known(commit: str) -> bool:
    """Whether this checkout's history holds ``commit`` (a shallow clone or an archive may not)."""
    return _git("cat-file", "-e", f"{commit}^{{commit}}").returncode == 0


def changed_since(commit: str, paths: tuple[str, ...], to: str | None = None) -> list[str]:
    """The files under ``paths`` that differ between ``commit`` and ``to`` (default: the checkout, with its
    uncommitted changes)."""
    done = _git("diff", "--name-only", commit, *([to] if to else []), "--", *paths)
    if done.returncode != 0:
        raise RuntimeError(f"git diff {commit}: {done.stderr.strip()}")
    return done.stdout.split()


@dataclass(frozen=True)
class Stale:
    """A measured figure and why it may no longer hold."""

    figure: Figure
    why: str

    def __str__(self) -> str:
        f = self.figure
        return (f"{f}: {f.script} (measured {f.opts.get('measured', '?')} at {f.opts.get('commit', '?')}): "
                f"{self.why}")


def stale() -> list[Stale]:
    """Every measured figure whose commit is missing or unknown here, or whose measured code changed since."""
    out = []
    for page in PAGES:
        for f in figures(page):
            if getattr(script(f.script), "CHEAP", False):  # a benchmark's report in a table is never rerun
                continue
            commit = f.opts.get("commit")
            if not commit:
                out.append(Stale(f, "its marker gives no commit=, so what it measured is unknown"))
            elif not known(commit):
                out.append(Stale(f, f"commit {commit} is not in this checkout's history"))
            elif changed := changed_since(commit, measures(f.script)):
                shown = ", ".join(changed[:5]) + (f" and {len(changed) - 5} more" if len(changed) > 5 else "")
                out.append(Stale(f, f"{len(changed)} measured file(s) changed since: {shown}"))
    return out


def main() -> int:
    if _git("rev-parse", "HEAD").returncode != 0:
        print("not a git checkout: cannot tell which figures are stale", file=sys.stderr)
        return 0
    found = stale()
    for s in found:
        print(s)
    print(f"{len(found)} stale figure(s); rerun each one's script and update its marker (measured, machine, commit)"
          if found else "no stale figure", file=sys.stderr)
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())

"""Where a result came from: package and dependency versions, the git commit, the platform.

Cheap enough to call for every saved run (git and the package metadata are read once per process), and
it never raises: a field that cannot be determined is None.
"""

from __future__ import annotations

import platform
import re
import subprocess
import sys
from functools import cache, lru_cache
from importlib import metadata
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parent
# Distribution names as the package index spells them (the import name of "pin" is pinocchio).
DEPENDENCIES: tuple[str, ...] = ("mujoco", "pin", "numpy", "numba", "rerun-sdk")
GIT_TIMEOUT = 2.0  # [s] a hung git (network file system, lock) must not stall a run


@cache  # installed versions do not change under a running process; a sweep asks per sample
def _distribution_version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def _pyproject_version() -> str | None:
    """The version in the checkout's pyproject.toml, for a source tree that was never installed."""
    try:
        text = (PACKAGE_ROOT.parent / "pyproject.toml").read_text()
    except OSError:
        return None
    match = re.search(r'^version\s*=\s*"([^"]+)"', text, re.MULTILINE)
    return match.group(1) if match else None


def _git(*args: str) -> str | None:
    try:
        # --no-optional-locks: `git status` would refresh the index under .git/index.lock, a write into the
        # checkout (and a failure of another git there) every time a run records where it came from
        done = subprocess.run(["git", "--no-optional-locks", *args], cwd=PACKAGE_ROOT, capture_output=True, text=True,
                              timeout=GIT_TIMEOUT, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout if done.returncode == 0 else None


@lru_cache(maxsize=1)
def git_state() -> tuple[str | None, bool | None]:
    """(commit, dirty) of the checkout holding this package, or (None, None) outside one."""
    commit = _git("rev-parse", "HEAD")
    if commit is None:
        return None, None
    # Untracked files do not change what ran; modified tracked files do.
    status = _git("status", "--porcelain", "--untracked-files=no")
    return commit.strip(), (None if status is None else bool(status.strip()))


def provenance() -> dict:
    """Versions of ppc_mj, Python and the dependencies, the git commit and dirty flag, the platform."""
    commit, dirty = git_state()
    return {
        "ppc_mj": _distribution_version("ppc_mj") or _pyproject_version(),
        "git_commit": commit,
        "git_dirty": dirty,
        "python": platform.python_version(),
        "python_implementation": sys.implementation.name,
        "dependencies": {name: _distribution_version(name) for name in DEPENDENCIES},
        "platform": platform.platform(),
    }

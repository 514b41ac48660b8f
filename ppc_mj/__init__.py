"""ppc_mj: a physics-backed testbed for distributed adaptive formation control of spacecraft with
prescribed performance. The public API (``load_scenario``, ``simulate``, ``load_run`` and the controller
interface) is imported on first use, so ``import ppc_mj.maths.attitude`` stays light."""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from pathlib import Path
from typing import Any


def _numba_cache_folder() -> None:
    """Point numba's cache at a folder per version of these sources, unless NUMBA_CACHE_DIR is set.
    Numba drops a cached function when its own file changes, not when a function it calls in another
    file does (the native period calls most of the package), so cached code is keyed by all of it."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    root = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        digest.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes())
    folder = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ppc_mj" / digest.hexdigest()[:16]
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # never numba's default, the package's own source tree
        fallback = Path(tempfile.gettempdir()) / f"ppc_mj-{os.getuid()}" / "numba" / digest.hexdigest()[:16]
        fallback.mkdir(parents=True, exist_ok=True)
        sys.stderr.write(f"warning: cannot write numba's cache under {folder.parent} ({exc.strerror}); compiled "
                         f"code is cached in {fallback} instead (set NUMBA_CACHE_DIR to choose)\n")
        folder = fallback
    os.environ["NUMBA_CACHE_DIR"] = str(folder)  # worker processes inherit it
    if "numba.core.config" in sys.modules:  # numba imported first: its config is already read
        sys.modules["numba.core.config"].CACHE_DIR = str(folder)


_numba_cache_folder()

_API = {"load_scenario": "api", "scenario_from_dict": "api", "simulate": "api", "load_run": "api",
        "controller_setup": "api",
        "RunResult": "api", "Controller": "controllers.base", "Command": "controllers.base",
        "ControllerSetup": "controllers.base", "Measurement": "controllers.base", "Inbox": "controllers.base",
        "LeaderView": "controllers.base", "AgentController": "controllers.agent", "AgentSetup": "controllers.agent",
        "instantiate": "controllers"}


def __getattr__(name: str) -> Any:
    if name not in _API:
        raise AttributeError(f"module 'ppc_mj' has no attribute {name!r}")
    from importlib import import_module

    return getattr(import_module(f".{_API[name]}", __name__), name)


__all__ = sorted(_API)

"""Controllers from outside the package: ``path/to/file.py:ClassName`` (relative to the scenario file,
else the working directory), ``package.module:ClassName``, or a name an installed package registers in
the entry-point group ``ppc_mj.controllers``. Every failure is a ControllerLoadError (a ControllerError
and a ScenarioError) naming controller.type."""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import json
import pkgutil
import subprocess
import sys
from collections.abc import Sequence
from functools import cache
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from ..errors import ControllerLoadError
from ..registry import did_you_mean
from .agent import AgentController
from .base import Controller

ENTRY_POINT_GROUP = "ppc_mj.controllers"
KEY = "controller.type"
USER_MODULE_PREFIX = "ppc_mj_user_"  # the module names of controllers loaded from files
_DIGESTS: dict[str, str] = {}  # module name -> sha256 of the file's bytes it was run from


def class_reference(cls: type) -> str:
    """'path/file.py:Class' for a class loaded from a file, else 'module:Class'."""
    if cls.__module__.startswith(USER_MODULE_PREFIX):
        return f"{inspect.getsourcefile(cls)}:{cls.__qualname__}"
    return f"{cls.__module__}:{cls.__qualname__}"


def load_external(type_name: str, registered: Sequence[str] = ()) -> type[Controller]:
    """The controller class a non-registered controller.type names (``registered``: the registered types'
    names, suggested for a near miss)."""
    module, sep, cls_name = type_name.rpartition(":")
    if sep:
        mod = _import(module)
        obj = getattr(mod, cls_name, None)
        if obj is None:
            bases = (Controller, AgentController)
            classes = [k for k, v in vars(mod).items()
                       if inspect.isclass(v) and issubclass(v, bases) and v not in bases]
            raise ControllerLoadError(f"{KEY}: '{module}' has no class '{cls_name}'"
                                      f"{did_you_mean(cls_name, classes or list(vars(mod)))}")
        return check_class(obj, type_name)
    points = entry_points(group=ENTRY_POINT_GROUP)
    found = [ep for ep in points if ep.name == type_name]
    if not found:
        known = [*registered, *(ep.name for ep in points)]
        raise ControllerLoadError(f"{KEY}: '{type_name}' is not a registered controller, an entry point of "
                                  f"'{ENTRY_POINT_GROUP}', or 'path/to/file.py:ClassName' / 'package.module:ClassName'"
                                  f"{did_you_mean(type_name, known)}")
    try:
        obj = found[0].load()
    except Exception as exc:
        why = f"{type(exc).__name__}: {exc}"
        raise ControllerLoadError(f"{KEY}: entry point '{type_name}' failed to load ({why})") from None
    return check_class(obj, type_name)


def _import(module: str) -> Any:
    if module.endswith(".py"):
        path = Path(module)
        if not path.is_file():
            near = [str(path.parent / p.name) for p in path.parent.glob("*.py")] if path.parent.is_dir() else []
            raise ControllerLoadError(f"{KEY}: no file '{module}' (a relative path starts at the scenario file's "
                                      f"folder, else the working directory){did_you_mean(module, near)}")
        # Keyed by the file itself: the same relative name from two working directories is two files.
        name = f"{USER_MODULE_PREFIX}{path.stem}_{hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:8]}"
        if name in sys.modules:
            return sys.modules[name]
        source = path.read_bytes()
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod  # dataclasses and pickling look classes up by module
        try:
            exec(compile(source, spec.origin, "exec"), mod.__dict__)  # the bytes hashed are the bytes run
        except (Exception, SystemExit, KeyboardInterrupt) as exc:  # a file that exits or raises as it is read
            del sys.modules[name]
            raise ControllerLoadError(f"{KEY}: importing '{module}' failed ({type(exc).__name__}: {exc})") from None
        _DIGESTS[name] = hashlib.sha256(source).hexdigest()
        return mod
    try:
        return importlib.import_module(module)
    except Exception as exc:
        why = f"{type(exc).__name__}: {exc}"
        hint = _module_hint(module, exc)
        raise ControllerLoadError(f"{KEY}: cannot import module '{module}' ({why}){hint}") from None


def _module_hint(module: str, exc: Exception) -> str:
    """'; did you mean ...' for a module name whose missing part is a near miss of one that exists."""
    missing = getattr(exc, "name", None)
    if not isinstance(exc, ModuleNotFoundError) or not missing or not module.startswith(missing):
        return ""
    parent = missing.rpartition(".")[0]
    try:
        where = importlib.import_module(parent).__path__ if parent else None
    except Exception:
        return ""
    rest = module[len(missing):]  # the submodules after the missing part, kept in the suggestion
    return did_you_mean(module, [f"{parent}.{m.name}{rest}" if parent else f"{m.name}{rest}"
                                 for m in pkgutil.iter_modules(where)])


def source_digest(cls: type) -> dict[str, str] | None:
    """The file ``cls`` was read from and the sha256 of its bytes (for a file named by controller.type, of
    the bytes it was run from; for an imported module, of its file as it is now); None without a file."""
    module = sys.modules.get(cls.__module__)
    file = getattr(module, "__file__", None)
    if file is None:
        return None
    digest = _DIGESTS.get(cls.__module__)
    if digest is None:
        try:
            digest = hashlib.sha256(Path(file).read_bytes()).hexdigest()
        except OSError:
            return None
    return {"file": str(Path(file).resolve()), "sha256": digest}


def not_found_again(cls: type) -> str | None:
    """Why the name a scenario would give ``cls`` (``class_reference``) would not find it in a new process:
    a class of ``__main__``, one defined inside a function, a module found only through a folder this
    process added to ``sys.path``. None where it would."""
    where = f"'{cls.__module__}:{cls.__qualname__}'"
    if "<locals>" in cls.__qualname__:
        return f"{where} is defined inside a function; define it at the top level of a file"
    if cls.__module__ == "__main__":
        return (f"{where} is defined in __main__ (a script or an interactive session), which a new process "
                "cannot import; put it in a file and name it controller.type: path/to/file.py:ClassName")
    module = sys.modules.get(cls.__module__)
    file = getattr(module, "__file__", None)
    if cls.__module__.startswith(USER_MODULE_PREFIX):
        return None if file and Path(file).is_file() else f"its file {file} is gone"
    top = cls.__module__.partition(".")[0]
    if fresh_place(top) != _where(getattr(sys.modules.get(top), "__file__", None),
                                  getattr(sys.modules.get(top), "__path__", None)):
        folder = Path(file).parent if file else "a folder"
        return (f"module '{cls.__module__}' was imported from {folder}, which this process added to sys.path "
                "and a new one does not have; install it, add the folder to PYTHONPATH, or name the file "
                f"(controller.type: {file}:{cls.__qualname__})")
    return None


def _where(file: str | None, path: Any) -> tuple[str, ...]:
    """Where a top-level module or package lives: its file, else (a namespace package) its folders."""
    if file is not None and file != "namespace":
        return (str(Path(file).resolve()),)
    return tuple(sorted(str(Path(p).resolve()) for p in (path or ())))


FIND = ("import importlib.util, json, sys; del sys.path[0]; s = importlib.util.find_spec(sys.argv[1]); "
        "print(json.dumps(None if s is None else [s.origin, list(s.submodule_search_locations or ())]))")


@cache
def fresh_place(top: str) -> tuple[str, ...] | None:
    """Where a new process of this interpreter and environment would find the top-level module ``top`` (as
    ``_where`` says it), None if nowhere: asked of such a process, so that what finds it there (the path, an
    editable install's finder) is what finds it for a rerun (``ppc-mj`` does not search the working
    directory)."""
    try:
        out = subprocess.run([sys.executable, "-c", FIND, top], capture_output=True, text=True, timeout=30,
                             check=True).stdout
        found = json.loads(out)
    except (OSError, subprocess.SubprocessError, ValueError):
        return None
    return None if found is None else _where(*found)


def check_class(obj: Any, type_name: str) -> type[Controller]:
    """``obj`` if it implements the interface, else a ControllerLoadError saying what is missing."""
    if not (inspect.isclass(obj) and issubclass(obj, Controller | AgentController)):
        raise ControllerLoadError(f"{KEY}: '{type_name}' is not a ppc_mj.AgentController or ppc_mj.Controller "
                                  "subclass; subclass ppc_mj.AgentController (one agent's law) and define command()")
    if inspect.isabstract(obj):
        missing = sorted(obj.__abstractmethods__)
        base = "AgentController" if issubclass(obj, AgentController) else "Controller"
        raise ControllerLoadError(f"{KEY}: '{type_name}' does not implement {missing} of ppc_mj.{base}")
    return obj

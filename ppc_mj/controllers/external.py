"""Controllers from outside the package: ``path/to/file.py:ClassName`` (relative to the scenario file,
else the working directory), ``package.module:ClassName``, or a name an installed package registers in
the entry-point group ``ppc_mj.controllers``. Every failure is a ControllerLoadError (a ControllerError
and a ScenarioError) naming controller.type."""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import sys
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from ..errors import ControllerLoadError
from .base import Controller

ENTRY_POINT_GROUP = "ppc_mj.controllers"
KEY = "controller.type"
USER_MODULE_PREFIX = "ppc_mj_user_"  # the module names of controllers loaded from files


def class_reference(cls: type) -> str:
    """'path/file.py:Class' for a class loaded from a file, else 'module:Class'."""
    if cls.__module__.startswith(USER_MODULE_PREFIX):
        return f"{inspect.getsourcefile(cls)}:{cls.__qualname__}"
    return f"{cls.__module__}:{cls.__qualname__}"


def load_external(type_name: str) -> type[Controller]:
    """The controller class a non-registered controller.type names."""
    module, sep, cls_name = type_name.rpartition(":")
    if sep:
        obj = getattr(_import(module), cls_name, None)
        if obj is None:
            raise ControllerLoadError(f"{KEY}: '{module}' has no class '{cls_name}'")
        return check_class(obj, type_name)
    found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == type_name]
    if not found:
        raise ControllerLoadError(f"{KEY}: '{type_name}' is not a registered controller, an entry point of "
                              f"'{ENTRY_POINT_GROUP}', or 'path/to/file.py:ClassName' / 'package.module:ClassName'")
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
            raise ControllerLoadError(f"{KEY}: no file '{module}' (a relative path starts at the scenario file's "
                                      "folder, else the working directory)")
        # Named by the file's absolute path: mine.py of two working directories is two modules.
        name = f"{USER_MODULE_PREFIX}{path.stem}_{hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:8]}"
        if name in sys.modules:
            return sys.modules[name]
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod  # dataclasses and pickling look classes up by module
        try:
            spec.loader.exec_module(mod)
        except Exception as exc:
            del sys.modules[name]
            raise ControllerLoadError(f"{KEY}: importing '{module}' failed ({type(exc).__name__}: {exc})") from None
        return mod
    try:
        return importlib.import_module(module)
    except Exception as exc:
        raise ControllerLoadError(f"{KEY}: cannot import module '{module}' ({type(exc).__name__}: {exc})") from None


def check_class(obj: Any, type_name: str) -> type[Controller]:
    """``obj`` if it implements the interface, else a ControllerLoadError saying what is missing."""
    if not (inspect.isclass(obj) and issubclass(obj, Controller)):
        raise ControllerLoadError(f"{KEY}: '{type_name}' is not a ppc_mj.Controller subclass; subclass "
                              "ppc_mj.Controller and define command()")
    if inspect.isabstract(obj):
        missing = sorted(obj.__abstractmethods__)
        raise ControllerLoadError(f"{KEY}: '{type_name}' does not implement {missing} of ppc_mj.Controller")
    return obj

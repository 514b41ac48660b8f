"""Controllers from outside the package, loaded directly: a file is imported once per path (so its class
keeps one identity), a failed import leaves nothing behind, and every refusal names controller.type."""

from __future__ import annotations

import sys
import textwrap
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest

from ppc_mj.controllers import external
from ppc_mj.controllers.base import Controller
from ppc_mj.controllers.external import ENTRY_POINT_GROUP, check_class, load_external
from ppc_mj.errors import ControllerError

CODE = textwrap.dedent("""
    from ppc_mj.controllers.base import Command, Controller
    LOADS = []
    LOADS.append(1)
    class Mine(Controller):
        def command(self, t, meas, inbox, leader):
            return Command(meas.x * 0.0)
    class Half(Controller):
        pass
    not_a_class = 3
""")


def _write(folder: Path, name: str, code: str = CODE) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(code)
    return path


def test_a_file_is_imported_once_per_path(tmp_path: Path):
    path = _write(tmp_path / "one", "ctl.py")
    a = load_external(f"{path}:Mine")
    b = load_external(f"{path}:Mine")
    assert a is b and issubclass(a, Controller)
    module = sys.modules[a.__module__]
    assert module.LOADS == [1]  # executed once
    assert a.__module__.startswith("ppc_mj_user_ctl_")


def test_files_of_the_same_name_in_two_folders_are_two_modules(tmp_path: Path):
    a = load_external(f"{_write(tmp_path / 'a', 'ctl.py')}:Mine")
    b = load_external(f"{_write(tmp_path / 'b', 'ctl.py')}:Mine")
    assert a is not b and a.__module__ != b.__module__


def test_a_failed_import_is_not_cached(tmp_path: Path):
    path = _write(tmp_path, "late.py", "raise RuntimeError('not yet')\n")
    before = set(sys.modules)
    with pytest.raises(ControllerError, match=r"importing '.*late\.py' failed \(RuntimeError: not yet\)"):
        load_external(f"{path}:Mine")
    assert set(sys.modules) == before
    path.write_text(CODE)  # fixed: the next attempt imports it afresh
    assert load_external(f"{path}:Mine").__name__ == "Mine"


@pytest.mark.parametrize(("ref", "message"), [
    ("{file}:Missing", "controller.type: '{file}' has no class 'Missing'"),
    ("{file}:not_a_class", "controller.type: '{file}:not_a_class' is not a ppc_mj.AgentController or "
                           "ppc_mj.Controller subclass"),
    ("{file}:Half", "controller.type: '{file}:Half' does not implement ['command'] of ppc_mj.Controller"),
    ("{folder}/absent.py:X", "controller.type: no file '{folder}/absent.py'"),
    ("no_such_package_zz.mod:X", "controller.type: cannot import module 'no_such_package_zz.mod' "
                                 "(ModuleNotFoundError"),
    ("no_such_name_zz", f"controller.type: 'no_such_name_zz' is not a registered controller, an entry point of "
                        f"'{ENTRY_POINT_GROUP}'"),
])
def test_refusals_name_controller_type(tmp_path: Path, ref, message):
    path = _write(tmp_path, "refs.py")
    fill = {"file": str(path), "folder": str(tmp_path)}
    with pytest.raises(ControllerError) as info:
        load_external(ref.format(**fill))
    assert str(info.value).startswith(message.format(**fill))


def test_a_module_reference_imports_from_sys_path(tmp_path: Path, monkeypatch):
    _write(tmp_path / "extpkg_zz", "__init__.py", "")
    _write(tmp_path / "extpkg_zz", "laws.py")
    monkeypatch.syspath_prepend(str(tmp_path))
    cls = load_external("extpkg_zz.laws:Mine")
    assert cls.__module__ == "extpkg_zz.laws" and cls.__name__ == "Mine"


def test_entry_points(tmp_path: Path, monkeypatch):
    _write(tmp_path / "eppkg_zz", "__init__.py")
    monkeypatch.syspath_prepend(str(tmp_path))
    eps = [EntryPoint("good", "eppkg_zz:Mine", ENTRY_POINT_GROUP),
           EntryPoint("broken", "eppkg_missing_zz:Mine", ENTRY_POINT_GROUP),
           EntryPoint("plain", "eppkg_zz:not_a_class", ENTRY_POINT_GROUP)]
    seen = []

    def fake(group):
        seen.append(group)
        return [ep for ep in eps if ep.group == group]

    monkeypatch.setattr(external, "entry_points", fake)
    assert load_external("good").__name__ == "Mine"
    assert seen == [ENTRY_POINT_GROUP]
    with pytest.raises(ControllerError, match=r"entry point 'broken' failed to load \(ModuleNotFoundError"):
        load_external("broken")
    with pytest.raises(ControllerError, match=r"'plain' is not a ppc_mj\.AgentController or ppc_mj\.Controller"):
        load_external("plain")


def test_check_class():
    class Good(Controller):
        def command(self, t, meas, inbox, leader):
            return None

    assert check_class(Good, "x") is Good
    for bad in (Good(None), object, "Good", None):
        with pytest.raises(ControllerError, match=r"is not a ppc_mj\.AgentController or ppc_mj\.Controller subclass"):
            check_class(bad, "x")


def test_typos_get_the_nearest_name(tmp_path: Path, monkeypatch):
    """A near miss of a class, a file, a module or a registered type is answered with the name that exists."""
    path = _write(tmp_path, "refs.py")
    _write(tmp_path / "typopkg_zz", "__init__.py", "")
    _write(tmp_path / "typopkg_zz", "laws.py")
    monkeypatch.syspath_prepend(str(tmp_path))
    cases = [(f"{path}:Mien", "has no class 'Mien'; did you mean 'Mine'?"),
             (f"{tmp_path}/ref.py:Mine", f"no file '{tmp_path}/ref.py' (a relative path starts at the scenario "
                                         f"file's folder, else the working directory); did you mean "
                                         f"'{tmp_path}/refs.py'?"),
             ("typopkg_zz.lwas:Mine", "(ModuleNotFoundError: No module named 'typopkg_zz.lwas'); did you mean "
                                      "'typopkg_zz.laws'?"),
             ("ppcc", "'ppcc' is not a registered controller")]
    for ref, message in cases:
        with pytest.raises(ControllerError) as info:
            load_external(ref, ["ppc", "smc"])
        assert message in str(info.value), str(info.value)
    with pytest.raises(ControllerError, match="did you mean 'ppc'"):
        load_external("ppcc", ["ppc", "smc"])


def test_a_relative_path_names_the_file_of_the_working_directory(tmp_path: Path, monkeypatch):
    """mine.py given relative in two working directories is two files, so two modules."""
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    _write(tmp_path / "a", "mine.py")
    _write(tmp_path / "b", "mine.py", CODE.replace("class Mine(", "class Other("))
    monkeypatch.chdir(tmp_path / "a")
    first = load_external("mine.py:Mine")
    monkeypatch.chdir(tmp_path / "b")
    assert load_external("mine.py:Other") is not first and first.__module__ != load_external("mine.py:Other").__module__

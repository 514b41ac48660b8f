"""Named registries: controllers, leaders, faults and metrics are declared once, next to their code,
and everything that lists or looks them up (scenario validation, factories, compare, tune, sweep,
metrics.json) reads the registry instead of an if-chain."""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterator
from typing import Generic, TypeVar

from .errors import ScenarioError

T = TypeVar("T")


def did_you_mean(word: str, known: list[str]) -> str:
    """'; did you mean 'x'?' for the nearest known word, or ''."""
    hint = difflib.get_close_matches(str(word), known, n=1)
    return f"; did you mean '{hint[0]}'?" if hint else ""


class Registry(Generic[T]):
    """Entries by name, in declaration order; ``kind`` names them in error messages."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: dict[str, T] = {}

    def add(self, name: str, entry: T) -> T:
        """Declare ``entry`` under ``name``; a name is declared once."""
        if name in self._entries and self._entries[name] is not entry:
            raise ValueError(f"{self.kind} '{name}' is declared twice")
        self._entries[name] = entry
        return entry

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator form of ``add``."""
        return lambda entry: self.add(name, entry)

    def get(self, name: str, where: str) -> T:
        """The entry ``name``; a ScenarioError at key path ``where`` lists the known ones otherwise."""
        if name not in self._entries:
            known = list(self._entries)
            raise ScenarioError(f"{where}: '{name}' is not a {self.kind} (known: {known}){did_you_mean(name, known)}")
        return self._entries[name]

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def items(self) -> list[tuple[str, T]]:
        """(name, entry) pairs in declaration order."""
        return list(self._entries.items())

    def names(self) -> list[str]:
        """Declared names in declaration order."""
        return list(self._entries)

"""A small registry type: the one place where a kind of thing (a solid law, a scene kind, an
instrument) is declared, so that schemas, parsers, tables and reports derive from it.

Each layer owns its registries (:data:`vlab.physics.laws.SOLIDS`, :data:`vlab.scenes.KINDS`,
...); there is no global one.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from typing import Generic, TypeVar

T = TypeVar("T")


class Registry(Mapping[str, T], Generic[T]):
    """Named entries in registration order; a name is registered once."""

    def __init__(self, what: str):
        self.what = what
        self._items: dict[str, T] = {}

    def add(self, name: str, item: T) -> T:
        if name in self._items:
            raise ValueError(f"{self.what} {name!r} is already registered")
        self._items[name] = item
        return item

    def register(self, name: str) -> Callable[[T], T]:
        """A decorator: ``@SOLIDS.register("elastic")`` over a class registers it."""
        return lambda item: self.add(name, item)

    def remove(self, name: str) -> None:
        del self._items[name]

    @contextmanager
    def temporarily(self, name: str, item: T) -> Iterator[T]:
        """Register ``item`` for the duration of a ``with`` block (tests, notebooks)."""
        self.add(name, item)
        try:
            yield item
        finally:
            self.remove(name)

    def __getitem__(self, name: str) -> T:
        try:
            return self._items[name]
        except KeyError:
            raise KeyError(f"unknown {self.what} {name!r}; one of {', '.join(self._items)}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def names(self) -> tuple[str, ...]:
        return tuple(self._items)

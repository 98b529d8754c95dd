"""One small registry for everything the package builds by name.

Tasks, robots, controllers, data drivers, collection presets, evaluation suites and vision
backbones are each a :class:`Registry`. An entry is registered where it is defined::

    CONTROLLERS = Registry("controller")

    @CONTROLLERS.register("joint-p", description="joint-space P-controller")
    def build_joint_p(gain: float = 2.0) -> Controller: ...

and built by name with :meth:`Registry.make`, which is strict: an unknown name raises a
``KeyError`` listing the known names, and a keyword the builder does not accept raises a
``TypeError`` naming it and the accepted ones.

Examples:
    >>> from tactic.registry import Registry
    >>> SHAPES = Registry("shape")
    >>> @SHAPES.register("square")
    ... def square(side: float = 1.0) -> float:
    ...     return side * side
    >>> SHAPES.make("square", side=3.0)
    9.0
    >>> SHAPES.make("circle")
    Traceback (most recent call last):
    ...
    KeyError: "unknown shape 'circle'; known shapes: ['square']"
    >>> SHAPES.make("square", sid=2.0)
    Traceback (most recent call last):
    ...
    TypeError: shape 'square' got unknown option(s) ['sid']; it accepts: ['side']
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable, Iterator
from typing import Any, Generic, TypeVar

T = TypeVar("T")


@dataclasses.dataclass(frozen=True)
class Entry(Generic[T]):
    """One registered builder, with a one-line description and free-form metadata."""

    name: str
    build: Callable[..., T]
    description: str = ""
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)

    def accepted(self) -> list[str] | None:
        """Keyword names ``build`` accepts; ``None`` when it takes ``**kwargs``."""
        try:
            sig = inspect.signature(self.build)
        except (TypeError, ValueError):  # builtins without a signature
            return None
        params = sig.parameters.values()
        if any(p.kind is p.VAR_KEYWORD for p in params):
            return None
        return [p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]


class Registry(Generic[T]):
    """Name -> builder, with strict lookup and keyword checking.

    Args:
        kind: what the entries are, singular ("task", "controller"): used in messages.
        plural: the plural for messages (default ``kind + "s"``).
    """

    def __init__(self, kind: str, plural: str | None = None) -> None:
        self.kind = kind
        self.plural = plural or f"{kind}s"
        self._entries: dict[str, Entry[T]] = {}

    def register(
        self,
        name: str,
        build: Callable[..., T] | None = None,
        *,
        description: str = "",
        replace: bool = False,
        **meta: Any,
    ):
        """Register ``build`` under ``name``; used as a decorator when ``build`` is omitted.

        A class may be registered too (its ``__init__`` is the builder). Registering a name
        twice is an error unless ``replace=True``.
        """

        def add(fn: Callable[..., T]) -> Callable[..., T]:
            if not replace and name in self._entries:
                raise ValueError(f"{self.kind} {name!r} is already registered")
            doc = description or (inspect.getdoc(fn) or "").split("\n")[0]
            self._entries[name] = Entry(name, fn, doc, dict(meta))
            return fn

        return add if build is None else add(build)

    def unregister(self, name: str) -> None:
        """Remove ``name`` (tests that register toy entries clean up with this)."""
        self.entry(name)
        del self._entries[name]

    def entry(self, name: str) -> Entry[T]:
        """The entry of ``name``; ``KeyError`` listing the known names otherwise."""
        try:
            return self._entries[name]
        except KeyError:
            raise KeyError(
                f"unknown {self.kind} {name!r}; known {self.plural}: {sorted(self._entries)}"
            ) from None

    def make(self, name: str, /, **kwargs: Any) -> T:
        """Build ``name`` with ``kwargs``; unknown names and unknown keywords are errors."""
        e = self.entry(name)
        accepted = e.accepted()
        if accepted is not None:
            bad = sorted(set(kwargs) - set(accepted))
            if bad:
                raise TypeError(
                    f"{self.kind} {name!r} got unknown option(s) {bad}; it accepts: {accepted}"
                )
        return e.build(**kwargs)

    def get(self, name: str) -> Callable[..., T]:
        """The builder of ``name`` itself (a class or function)."""
        return self.entry(name).build

    def names(self) -> list[str]:
        return sorted(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def items(self):
        return self._entries.items()

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, {sorted(self._entries)})"

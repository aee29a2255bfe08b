"""The registry of optimisers: built-ins register by decorator, third parties by entry point.

Third-party packages declare, in their pyproject.toml::

    [project.entry-points."mount_env.optimizers"]
    hill-climb = "my_package:HillClimb"

The entry points are loaded lazily, the first time the registry is asked for anything. An entry
point may name an :class:`~optimizers.base.Optimizer` subclass (registered under the entry-point
name) or a module whose import registers its classes with :func:`register`. One that fails to
load raises :class:`PluginError` naming it, every time: a plugin is never silently missing.
"""

from __future__ import annotations

import importlib.metadata
import inspect
from collections.abc import Callable
from typing import Any, NamedTuple, TypeVar

from .base import KINDS, Optimizer, Option

__all__ = [
    "ENTRY_POINT_GROUP",
    "Catalogue",
    "OptimizerInfo",
    "PluginError",
    "available",
    "get",
    "register",
]

ENTRY_POINT_GROUP = "mount_env.optimizers"

_REGISTRY: dict[str, type[Optimizer]] = {}
_LOADED_ENTRY_POINTS: set[str] = set()

T = TypeVar("T", bound=type[Optimizer])


class PluginError(RuntimeError):
    """A third-party optimiser's entry point could not be loaded or registered."""


class OptimizerInfo(NamedTuple):
    """What :func:`available` tells about one optimiser."""

    description: str
    kind: str


class Catalogue(dict[str, OptimizerInfo]):
    """name -> (description, kind), which prints as a table."""

    def table(self) -> str:
        """A Markdown table of the optimisers: name, kind, description."""
        rows = [("name", "kind", "description")]
        rows += [(name, info.kind, info.description) for name, info in self.items()]
        widths = [max(len(r[i]) for r in rows) for i in range(3)]
        lines = [
            "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) + " |"
            for r in rows
        ]
        lines.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.table()


def _check_declaration(name: str, cls: Any) -> None:
    where = f"{getattr(cls, '__module__', '?')}.{getattr(cls, '__qualname__', cls)!s}"
    if not (inspect.isclass(cls) and issubclass(cls, Optimizer)):
        raise TypeError(f"{where} registered as {name!r} is not an optimizers.Optimizer subclass")
    if inspect.isabstract(cls):
        raise TypeError(f"{where} registered as {name!r} is abstract")
    desc = cls.description
    if not isinstance(desc, str) or not desc.strip() or "\n" in desc.strip():
        raise ValueError(f"{where} ({name!r}) needs a one-line `description`")
    if cls.kind not in KINDS:
        raise ValueError(f"{where} ({name!r}) has kind {cls.kind!r}; allowed: {', '.join(KINDS)}")
    if not all(isinstance(o, Option) for o in cls.options.values()):
        raise TypeError(f"{where} ({name!r}): every entry of `options` must be an Option")


def _add(name: str, cls: type[Optimizer]) -> None:
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"an optimiser name must be a non-empty string, got {name!r}")
    if name in _REGISTRY:
        other = _REGISTRY[name]
        raise ValueError(
            f"optimiser name {name!r} is already taken by {other.__module__}.{other.__qualname__}"
        )
    _check_declaration(name, cls)
    cls.name = name
    _REGISTRY[name] = cls


def register(name: str) -> Callable[[T], T]:
    """Class decorator: register an optimiser under ``name``; a taken name is refused."""

    def decorator(cls: T) -> T:
        _add(name, cls)
        return cls

    return decorator


def _entry_points() -> list[importlib.metadata.EntryPoint]:
    return list(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP))


def _load_entry_points() -> None:
    for ep in _entry_points():
        if ep.name in _LOADED_ENTRY_POINTS:
            continue
        label = f"entry point {ep.name!r} = {ep.value!r} (group {ENTRY_POINT_GROUP!r})"
        try:
            obj = ep.load()
        except Exception as exc:
            raise PluginError(f"optimiser {label} failed to load: {exc!r}") from exc
        if inspect.isclass(obj):
            if _REGISTRY.get(ep.name) is not obj:
                declared = vars(obj).get("name", "")  # its own, not a registered parent's
                if declared and declared != ep.name:
                    raise PluginError(
                        f"optimiser {label} names a class already called {declared!r}; "
                        "the entry-point name and the class name must agree"
                    )
                try:
                    _add(ep.name, obj)
                except (TypeError, ValueError) as exc:
                    raise PluginError(f"optimiser {label} cannot be registered: {exc}") from exc
        elif ep.name not in _REGISTRY:
            raise PluginError(
                f"optimiser {label} loaded, but registered no optimiser called {ep.name!r}"
            )
        _LOADED_ENTRY_POINTS.add(ep.name)


def available() -> Catalogue:
    """Every registered optimiser: name -> (description, kind); prints as a table."""
    _load_entry_points()
    return Catalogue(
        (name, OptimizerInfo(cls.description, cls.kind)) for name, cls in sorted(_REGISTRY.items())
    )


def get(name: str) -> type[Optimizer]:
    """The optimiser class registered as ``name``; an unknown name lists the known ones."""
    _load_entry_points()
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        known = ", ".join(sorted(_REGISTRY))
        raise ValueError(f"unknown optimiser {name!r}; known optimisers: {known}") from None

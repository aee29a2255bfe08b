"""The registry of optimisers: built-ins register by decorator, third parties by entry point.

Third-party packages declare, in their pyproject.toml::

    [project.entry-points."mount_env.optimizers"]
    hill-climb = "my_package:HillClimb"

The entry points are loaded lazily, the first time the registry is asked for anything. An entry
point may name an :class:`~optimizers.base.Optimizer` subclass (registered under the entry-point
name) or a module whose import registers its classes with :func:`register`. Python's and numpy's
global random states are put back after each load: a plugin's import (nevergrad's draws from
both) must not move the user's.

A plugin that fails to load or register is *broken*, and affects only itself: :func:`available`
lists it with status ``broken: <reason>``, and naming it (:func:`get`, and so ``run`` and
``minimize``) raises :class:`PluginError` naming the plugin and the original exception, every
time. The built-ins and the other plugins work as before: a plugin is never silently missing, and
never takes the others down with it.

A plugin whose *optional dependency* is not installed is neither: its module calls
:func:`requires` at import, which raises :class:`OptionalDependencyMissing`. The registry then
leaves it out of :func:`available`, and naming it raises :class:`MissingDependencyError` saying
what to install (the in-project wrappers of nevergrad and optuna need
``pip install 'mount-env[extra-optimizers]'``). Only a missing module counts: any other import
failure, of the dependency itself included, still makes the plugin broken.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
from collections.abc import Callable, Mapping
from types import MappingProxyType, ModuleType
from typing import Any, NamedTuple, TypeVar

from .base import KINDS, Optimizer, Option, global_random_kept

__all__ = [
    "ENTRY_POINT_GROUP",
    "EXTRA_OPTIMIZERS",
    "Catalogue",
    "MissingDependencyError",
    "OptimizerInfo",
    "OptionalDependencyMissing",
    "PluginError",
    "available",
    "get",
    "register",
    "requires",
]

ENTRY_POINT_GROUP = "mount_env.optimizers"

_REGISTRY: dict[str, type[Optimizer]] = {}
_LOADED_ENTRY_POINTS: set[str] = set()
#: Entry-point name -> the error its loading raised; kept so that naming it raises it again.
_BROKEN: dict[str, PluginError] = {}
#: Entry-point name -> why it is absent: an optional dependency is not installed.
_MISSING: dict[str, OptionalDependencyMissing] = {}

#: How to install the optional dependencies of the in-project wrappers (nevergrad, optuna).
EXTRA_OPTIMIZERS = "pip install 'mount-env[extra-optimizers]'"

T = TypeVar("T", bound=type[Optimizer])


class PluginError(RuntimeError):
    """A third-party optimiser's entry point could not be loaded or registered."""


class MissingDependencyError(PluginError):
    """The optimiser named is a plugin whose optional dependency is not installed."""


class OptionalDependencyMissing(ImportError):
    """Raised by a plugin module, at import, when a package it needs is not installed.

    ``module`` is the missing module, ``install`` the command that installs it.
    """

    def __init__(self, module: str, install: str) -> None:
        super().__init__(f"the Python package {module!r} is not installed; {install}", name=module)
        self.module = module
        self.install = install


def requires(module: str, install: str = EXTRA_OPTIMIZERS) -> ModuleType:
    """Import ``module`` for a plugin; if it is not installed, raise OptionalDependencyMissing.

    Only ``module`` itself (or a parent package) being absent counts as missing; an installed
    package that fails to import raises its own error, so its plugin is reported broken.
    """
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name is None or not (module == exc.name or module.startswith(f"{exc.name}.")):
            raise
        raise OptionalDependencyMissing(module, install) from exc


_NO_OPTIONS: Mapping[str, Option] = MappingProxyType({})


class OptimizerInfo(NamedTuple):
    """What :func:`available` tells about one optimiser.

    ``options`` are the declared :class:`~optimizers.base.Option` objects (default, allowed
    values, doc); ``status`` is ``"ok"``, or ``"broken: <reason>"`` for a plugin that failed to
    load (its description, kind and options are then unknown). ``handles_constraints`` is True
    when the optimiser gets objective and constraint values apart, False when the runner gives it
    the problem's penalised value.
    """

    description: str
    kind: str
    options: Mapping[str, Option] = _NO_OPTIONS
    status: str = "ok"
    handles_constraints: bool = False

    @property
    def broken(self) -> bool:
        return self.status != "ok"


def _options_text(options: Mapping[str, Option]) -> str:
    """``name=default (allowed)`` for every option, ``; ``-separated: a table cell."""
    if not options:
        return "none"
    return "; ".join(f"{key}={spec.default!r} ({spec.allowed()})" for key, spec in options.items())


def _constraints_text(handles: bool) -> str:
    return "handled" if handles else "penalised"


def _cell(text: str) -> str:
    # one line, and no stray column separators inside a Markdown cell
    return " ".join(str(text).split()).replace("|", "\\|")


class Catalogue(dict[str, OptimizerInfo]):
    """name -> :class:`OptimizerInfo`, which prints as a table."""

    def table(self) -> str:
        """A Markdown table: name, kind, status, constraints, description, options.

        The constraints column says ``handled`` (objective and constraints apart) or
        ``penalised`` (the problem's penalised value); options show default and allowed values.
        """
        rows = [("name", "kind", "status", "constraints", "description", "options")]
        rows += [
            tuple(
                _cell(c)
                for c in (
                    name,
                    info.kind,
                    info.status,
                    "?" if info.broken else _constraints_text(info.handles_constraints),
                    info.description,
                    "" if info.broken else _options_text(info.options),
                )
            )
            for name, info in self.items()
        ]
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        lines = [
            "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) + " |"
            for r in rows
        ]
        lines.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
        return "\n".join(lines)

    def usable(self) -> Catalogue:
        """The optimisers that can run: the catalogue without its broken plugins."""
        return Catalogue((name, info) for name, info in self.items() if not info.broken)

    def broken(self) -> Catalogue:
        """The broken plugins only (name -> info whose status holds the reason)."""
        return Catalogue((name, info) for name, info in self.items() if info.broken)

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
    if not isinstance(cls.handles_constraints, bool):
        raise ValueError(
            f"{where} ({name!r}) has handles_constraints={cls.handles_constraints!r}; "
            "allowed: True or False"
        )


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


def _load_one(ep: importlib.metadata.EntryPoint) -> None:
    """Load and register one entry point; any failure becomes a :class:`PluginError`."""
    label = f"entry point {ep.name!r} = {ep.value!r} (group {ENTRY_POINT_GROUP!r})"
    try:
        with global_random_kept():  # a plugin's import (nevergrad's) may draw from them
            obj = ep.load()
    except OptionalDependencyMissing:
        raise
    except Exception as exc:
        raise PluginError(f"optimiser plugin {label} failed to load: {exc!r}") from exc
    if inspect.isclass(obj):
        if _REGISTRY.get(ep.name) is obj:
            return
        declared = vars(obj).get("name", "")  # its own, not a registered parent's
        if declared and declared != ep.name:
            raise PluginError(
                f"optimiser plugin {label} names a class already called {declared!r}; "
                "the entry-point name and the class name must agree"
            )
        try:
            _add(ep.name, obj)
        except (TypeError, ValueError) as exc:
            raise PluginError(f"optimiser plugin {label} cannot be registered: {exc}") from exc
    elif ep.name not in _REGISTRY:
        raise PluginError(
            f"optimiser plugin {label} loaded, but registered no optimiser called {ep.name!r}"
        )


def _load_entry_points() -> None:
    """Load every entry point not yet tried; a failure marks that plugin broken, no other.

    A plugin whose optional dependency is missing is set aside instead (see the module doc).
    """
    for ep in _entry_points():
        if ep.name in _LOADED_ENTRY_POINTS:
            continue
        _LOADED_ENTRY_POINTS.add(ep.name)
        try:
            _load_one(ep)
        except OptionalDependencyMissing as exc:
            _MISSING[ep.name] = exc
        except PluginError as exc:
            _BROKEN[ep.name] = exc


def _reason(error: PluginError) -> str:
    """The short reason shown in the catalogue: the original exception, else the message."""
    cause = error.__cause__
    return repr(cause) if cause is not None else str(error)


def available() -> Catalogue:
    """Every optimiser: name -> (description, kind, options, status, handles_constraints).

    It prints as a table. Broken plugins are listed too, with status ``broken: <reason>``; use
    ``available().usable()`` for the ones that can run. Plugins whose optional dependency is not
    installed are not listed (naming one says what to install).
    """
    _load_entry_points()
    infos = {
        name: OptimizerInfo(
            cls.description,
            cls.kind,
            MappingProxyType(dict(cls.options)),
            handles_constraints=cls.handles_constraints,
        )
        for name, cls in _REGISTRY.items()
    }
    for name, error in _BROKEN.items():
        # a plugin that clashed with a working name is listed beside it, not instead of it
        key = name if name not in infos else f"{name} (plugin)"
        infos[key] = OptimizerInfo("", "?", _NO_OPTIONS, f"broken: {_reason(error)}")
    return Catalogue(sorted(infos.items()))


def get(name: str) -> type[Optimizer]:
    """The optimiser class registered as ``name``; an unknown name lists the known ones.

    A broken plugin raises its :class:`PluginError` (the plugin and the original exception); a
    plugin whose optional dependency is missing raises :class:`MissingDependencyError` saying
    what to install.
    """
    _load_entry_points()
    if isinstance(name, str) and name in _BROKEN and name not in _REGISTRY:
        error = _BROKEN[name]
        raise PluginError(str(error)) from error.__cause__
    if isinstance(name, str) and name in _MISSING and name not in _REGISTRY:
        missing = _MISSING[name]
        raise MissingDependencyError(
            f"optimiser {name!r} is a plugin that needs the Python package {missing.module!r}, "
            f"which is not installed; install it with: {missing.install}"
        ) from missing
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        known = ", ".join(sorted(set(_REGISTRY) | set(_BROKEN)))
        raise ValueError(f"unknown optimiser {name!r}; known optimisers: {known}") from None


def _version(distribution: str) -> str:
    try:
        return importlib.metadata.version(distribution)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def provider(name: str) -> tuple[str, str]:
    """(distribution, version) that provides the optimiser ``name``: part of a run's identity.

    Built-ins come from ``mount-env``; an entry-point plugin from its entry point's distribution;
    a class registered with :func:`register` elsewhere from the distribution owning its top-level
    module, else ``(module, "unknown")``. A stored run then goes stale when its plugin is upgraded.
    An in-project wrapper of another library names it in a ``wraps`` class attribute (distribution
    names); its version then carries theirs, ``0.1.0+nevergrad-1.0.12``, since upgrading the
    wrapped library changes the runs as much as upgrading a plugin does.
    """
    cls = get(name)
    module = cls.__module__
    if module == __package__ or module.startswith(f"{__package__}."):
        wrapped = "".join(f"+{dist}-{_version(dist)}" for dist in getattr(cls, "wraps", ()))
        return "mount-env", _version("mount-env") + wrapped
    for ep in _entry_points():
        dist = getattr(ep, "dist", None)
        if ep.name == name and dist is not None:
            return str(dist.name), str(dist.version)
    owners = importlib.metadata.packages_distributions().get(module.split(".")[0], [])
    if owners:
        try:
            return owners[0], importlib.metadata.version(owners[0])
        except importlib.metadata.PackageNotFoundError:
            pass
    return module, "unknown"

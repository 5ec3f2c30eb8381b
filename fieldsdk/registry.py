"""The plugin manager: loads plugins from the ``fieldsdk`` entry-point group, validates
their hooks, and looks stages up by kind and name with errors that list what exists.

``FIELDSDK_LOAD_PLUGINS`` controls autoloading of third-party plugins: unset loads every
installed plugin; a comma-separated list of distribution names loads only those; an empty
string loads none. fieldsdk's own built-ins (distribution ``fieldsdk``) always load, through
the same entry-point group.
"""

from __future__ import annotations

import importlib.metadata as md
import os
import threading
from dataclasses import dataclass
from typing import Any

import pluggy

from . import hookspecs
from .errors import PluginError
from .stages import STAGE_BASES, Stage

ENTRY_POINT_GROUP = "fieldsdk"
ENV_LOAD = "FIELDSDK_LOAD_PLUGINS"
BUILTIN_DIST = "fieldsdk"


@dataclass(frozen=True)
class PluginInfo:
    """One registered stage class and where it came from."""

    kind: str
    name: str
    cls: type[Stage]
    package: str
    version: str

    @property
    def description(self) -> str:
        return (self.cls.description or (self.cls.__doc__ or "").strip().split("\n")[0]).strip()


class Registry:
    """Stage classes by ``(kind, name)``, built from a pluggy manager."""

    def __init__(self) -> None:
        self.pm = pluggy.PluginManager(hookspecs.PROJECT)
        self.pm.add_hookspecs(hookspecs)
        self._sources: dict[Any, tuple[str, str]] = {}
        self._stages: dict[tuple[str, str], PluginInfo] | None = None

    # -- loading -----------------------------------------------------------------------
    def add_plugin(self, plugin: Any, name: str | None = None, package: str = "<local>",
                   version: str = "") -> None:
        """Register a plugin object or module in-process (what entry points do for installs)."""
        try:
            self.pm.register(plugin, name=name)
            self.pm.check_pending()
        except (pluggy.PluginValidationError, ValueError) as exc:
            self.pm.unregister(plugin)
            raise PluginError(f"plugin {name or plugin!r} from {package}: {exc}") from None
        self._sources[plugin] = (package, version)
        self._stages = None

    def load_entry_points(self) -> None:
        selected = os.environ.get(ENV_LOAD)
        wanted = None if selected is None else {s.strip() for s in selected.split(",") if s.strip()}
        for ep in md.entry_points(group=ENTRY_POINT_GROUP):
            dist = ep.dist.name if ep.dist is not None else "<unknown>"
            version = ep.dist.version if ep.dist is not None else ""
            if dist != BUILTIN_DIST and wanted is not None and dist not in wanted:
                continue
            if self.pm.get_plugin(f"{dist}:{ep.name}") is not None:
                continue
            try:
                module = ep.load()
            except Exception as exc:  # a broken third-party plugin must say who it is
                raise PluginError(f"could not load plugin '{ep.name}' from {dist} "
                                  f"({ep.value}): {type(exc).__name__}: {exc}") from exc
            self.add_plugin(module, name=f"{dist}:{ep.name}", package=dist, version=version)

    # -- lookup ------------------------------------------------------------------------
    def _collect(self) -> dict[tuple[str, str], PluginInfo]:
        stages: dict[tuple[str, str], PluginInfo] = {}
        for hook_name, kind in hookspecs.HOOK_KINDS.items():
            base = STAGE_BASES[kind]
            for impl in getattr(self.pm.hook, hook_name).get_hookimpls():
                package, version = self._sources.get(impl.plugin, ("<local>", ""))

                def register(cls: type, _kind=kind, _base=base, _pkg=package, _ver=version) -> None:
                    if not (isinstance(cls, type) and issubclass(cls, _base)):
                        raise PluginError(f"{_pkg} registered {cls!r} as a {_kind}; expected a "
                                          f"subclass of fieldsdk.stages.{_base.__name__}")
                    if not cls.name:
                        raise PluginError(f"{_pkg}: {cls.__name__} has no 'name'")
                    key = (_kind, cls.name)
                    if key in stages:
                        raise PluginError(f"duplicate {_kind} '{cls.name}': registered by "
                                          f"{stages[key].package} and {_pkg}")
                    stages[key] = PluginInfo(_kind, cls.name, cls, _pkg, _ver)

                impl.function(register=register)
        return stages

    @property
    def stages(self) -> dict[tuple[str, str], PluginInfo]:
        if self._stages is None:
            self._stages = self._collect()
        return self._stages

    def names(self, kind: str) -> list[str]:
        return sorted(n for k, n in self.stages if k == kind)

    def list(self, kind: str | None = None) -> list[PluginInfo]:
        return [info for (k, n), info in sorted(self.stages.items()) if kind in (None, k)]

    def get(self, kind: str, name: str) -> PluginInfo:
        if kind not in STAGE_BASES:
            raise PluginError(f"unknown stage kind '{kind}'; kinds are: {', '.join(STAGE_BASES)}")
        try:
            return self.stages[(kind, name)]
        except KeyError:
            known = ", ".join(self.names(kind)) or "(none installed)"
            raise PluginError(f"unknown {kind} '{name}'; available: {known}") from None

    def create(self, kind: str, name: str, config: Any = None) -> Stage:
        return self.get(kind, name).cls(config)


_lock = threading.Lock()
_registry: Registry | None = None


def get_registry() -> Registry:
    """The process-wide registry, loaded from entry points on first use."""
    global _registry
    with _lock:
        if _registry is None:
            reg = Registry()
            reg.load_entry_points()
            _registry = reg
        return _registry


def reset_registry() -> None:
    """Forget loaded plugins (the next :func:`get_registry` reloads; for tests)."""
    global _registry
    with _lock:
        _registry = None

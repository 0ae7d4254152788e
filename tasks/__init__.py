"""Task packages and the task registry: ``task=<name>`` on the command line looks names up here.

A task folder (``tasks/<name>/``) holds its env config, its own mdp terms (the generic ones,
which any task may use, are ``wbpose.envs.mdp``) and its agent config, and registers itself
with ``register`` when imported; ``load_all`` imports every folder, then the entry points of the
group ``wbpose.tasks`` of every installed distribution: another package's tasks, registered the
same way when its module is imported, or a ``TaskSpec`` (or a list of them) that the entry point
names (docs/extending.md).
"""

from __future__ import annotations

import difflib
import importlib
import pkgutil
import sys
import types
from dataclasses import dataclass
from importlib import metadata
from typing import Any, Callable

ENTRY_POINTS = "wbpose.tasks"


@dataclass(frozen=True)
class TaskSpec:
    name: str
    env_cfg: Callable[[], Any]
    """Factory of the task's env config (a fresh, mutable dataclass each call)."""
    agent_cfg: Callable[[], Any]
    description: str = ""


_REGISTRY: dict[str, TaskSpec] = {}


def register(spec: TaskSpec) -> TaskSpec:
    if spec.name in _REGISTRY and _REGISTRY[spec.name] != spec:
        raise ValueError(f"task {spec.name!r} is registered twice")
    _REGISTRY[spec.name] = spec
    return spec


def load_all() -> None:
    for mod in pkgutil.iter_modules(__path__):
        if mod.ispkg:
            importlib.import_module(f"{__name__}.{mod.name}")
    for ep in metadata.entry_points(group=ENTRY_POINTS):
        if (ep.name, ep.value) not in _LOADED:
            _load_entry_point(ep)


_LOADED: set[tuple[str, str]] = set()
"""Entry points loaded (or failed) already: each is imported once per process."""


def _load_entry_point(ep: metadata.EntryPoint) -> None:
    """Import one ``wbpose.tasks`` entry point and register what it names. One that fails is
    reported on stderr and skipped: another package's broken plugin does not stop the tasks
    of this one (its own tasks are then unknown, and the line above says why)."""
    _LOADED.add((ep.name, ep.value))
    where = f"{ep.value}" + (f" of {ep.dist.name}" if getattr(ep, "dist", None) is not None else "")
    try:
        loaded = ep.load()
        if isinstance(loaded, types.ModuleType):
            return  # importing it has registered its tasks
        specs = list(loaded) if isinstance(loaded, (list, tuple)) else [loaded]
        for spec in specs:
            if not isinstance(spec, TaskSpec):
                raise TypeError(f"it names a {type(spec).__name__}: name a module, a TaskSpec or a list of them")
            register(spec)
    except Exception as exc:  # noqa: BLE001  any error of foreign code: reported, not raised
        print(f"warning: task entry point {ep.name!r} ({where}) not loaded: {type(exc).__name__}: {exc}",
              file=sys.stderr)


def names() -> list[str]:
    load_all()
    return sorted(_REGISTRY)


def get(name: str) -> TaskSpec:
    """The registered task; an unknown name raises KeyError listing the registered ones."""
    known = names()
    if name not in _REGISTRY:
        close = difflib.get_close_matches(name, known, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        listing = ", ".join(known) if known else "none yet"
        raise KeyError(f"unknown task {name!r}{hint} (registered tasks: {listing})")
    return _REGISTRY[name]

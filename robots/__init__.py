"""Robots by name: the folders shipped with wbpose (MJCF + ``RobotCfg``), and those that other
installed packages declare as entry points of the group ``wbpose.robots`` (docs/extending.md).

An entry point's name is the robot's name (``env.scene.robot=<name>``); it names either a
module holding one ``RobotCfg``, as a shipped folder's ``__init__`` does, or the ``RobotCfg``
itself (``my_package.robots:MY_ROBOT``). Listing the robots imports nothing; a plugin robot is
imported when it is first asked for.
"""

from __future__ import annotations

import difflib
import importlib
import sys
import types
from importlib import metadata
from pathlib import Path

from wbpose.errors import ConfigError
from wbpose.robot import RobotCfg

_HERE = Path(__file__).parent
ENTRY_POINTS = "wbpose.robots"
_SHADOWED: set[tuple[str, str]] = set()
"""Entry points whose name a shipped robot has, already reported."""


def _shipped() -> list[str]:
    return sorted(p.name for p in _HERE.iterdir() if (p / "config.py").is_file())


def _plugins() -> dict[str, metadata.EntryPoint]:
    """The robots other packages declare, by name; a name a shipped robot has stays the shipped
    robot's (reported once on stderr)."""
    shipped = set(_shipped())
    found: dict[str, metadata.EntryPoint] = {}
    for ep in metadata.entry_points(group=ENTRY_POINTS):
        if ep.name in shipped:
            if (ep.name, ep.value) not in _SHADOWED:
                _SHADOWED.add((ep.name, ep.value))
                print(f"warning: robot entry point {ep.name!r} ({ep.value}) has the name of a robot wbpose ships; "
                      f"the shipped one is used", file=sys.stderr)
            continue
        found.setdefault(ep.name, ep)
    return found


def available() -> list[str]:
    return sorted({*_shipped(), *_plugins()})


def _config_in(module: types.ModuleType) -> RobotCfg | None:
    return next((v for v in vars(module).values() if isinstance(v, RobotCfg)), None)


def get(name: str) -> RobotCfg:
    """The ``RobotCfg`` of a robot; an unknown name lists the known ones. A plugin that cannot
    be loaded, or that names no RobotCfg, is a ConfigError naming its entry point."""
    if name in _shipped():
        return _config_in(importlib.import_module(f"{__name__}.{name}"))
    plugins = _plugins()
    if name not in plugins:
        names = available()
        close = difflib.get_close_matches(name, names, n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        raise KeyError(f"unknown robot {name!r}; available: {', '.join(names)}.{hint}")
    ep = plugins[name]
    try:
        loaded = ep.load()
    except Exception as exc:  # noqa: BLE001  any error of another package's import
        raise ConfigError(f"robot {name!r}: its entry point {ep.value} cannot be loaded: "
                          f"{type(exc).__name__}: {exc}") from None
    cfg = _config_in(loaded) if isinstance(loaded, types.ModuleType) else loaded
    if not isinstance(cfg, RobotCfg):
        raise ConfigError(f"robot {name!r}: its entry point {ep.value} names no RobotCfg")
    if cfg.name != name:  # an exported policy records cfg.name, and deploy.py looks the robot up by it
        raise ConfigError(f"robot {name!r}: its entry point {ep.value} names a RobotCfg called {cfg.name!r}; "
                          f"the entry point and the RobotCfg need the same name")
    return cfg

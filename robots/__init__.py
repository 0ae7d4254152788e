"""Robots shipped with wbpose: one folder per robot (MJCF + ``RobotCfg``), found by name."""

from __future__ import annotations

import difflib
import importlib
from pathlib import Path

from wbpose.robot import RobotCfg

_HERE = Path(__file__).parent


def available() -> list[str]:
    return sorted(p.name for p in _HERE.iterdir() if (p / "config.py").is_file())


def get(name: str) -> RobotCfg:
    """The ``RobotCfg`` of a shipped robot; an unknown name lists the known ones."""
    names = available()
    if name not in names:
        close = difflib.get_close_matches(name, names, n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        raise KeyError(f"unknown robot {name!r}; available: {', '.join(names)}.{hint}")
    module = importlib.import_module(f"{__name__}.{name}")
    cfg = next(v for v in vars(module).values() if isinstance(v, RobotCfg))
    return cfg

"""Command manager: commands that are resampled on a timer and when their world resets.

A command term is a class built as ``cls(env, **params)``, best a subclass of ``CommandTerm``,
with
- ``ended``: a bool tensor, one per world, True where the command's time is up;
- ``update(dt)``: advance its timer and compute what rewards and observations read this step;
  sets ``ended``;
- ``resample(mask)``: draw new commands for the worlds in ``mask``;
- ``log()``: scalars for the training log (means over worlds, no host sync);
- optionally ``evaluation()`` (play.py's figures, ``wbpose.apps.evaluation``) and
  ``export_metadata()`` (what policy.json states of the command).
"""

from __future__ import annotations

import torch

from wbpose.managers.base import Manager, TermConfigError
from wbpose.managers.terms import CommandTermCfg


class CommandTerm:
    """The base of a command term: ``ended`` at False for every world, no log, and
    ``update``/``resample`` to write. play.py reports the figures every task has for a command
    without an ``evaluation()`` (episodes, how they ended, their lengths and returns), and an
    export states the command's class for one without an ``export_metadata()``."""

    def __init__(self, env):
        self.env = env
        self.ended = torch.zeros(env.num_envs, dtype=torch.bool, device=env.device)

    def update(self, dt: float) -> None:
        raise NotImplementedError(f"{type(self).__name__}.update(dt)")

    def resample(self, mask: torch.Tensor) -> None:
        raise NotImplementedError(f"{type(self).__name__}.resample(mask)")

    def log(self) -> dict[str, torch.Tensor]:
        return {}


class CommandManager(Manager):
    def __init__(self, cfg: dict[str, CommandTermCfg], env):
        super().__init__(cfg, env)
        for name, t in self.terms.items():  # what the step calls, checked once it is built, by name
            inst, cls = t.instance, t.cfg.func.__name__
            # absent, or CommandTerm's own that only says it is to be written
            missing = [m for m in ("update", "resample", "log") if not callable(getattr(inst, m, None))
                       or m != "log" and getattr(type(inst), m, None) is getattr(CommandTerm, m)]
            if missing:
                raise TermConfigError(f"command term {name!r} ({cls}) has no {', '.join(f'{m}()' for m in missing)} "
                                      f"(wbpose.managers.CommandTerm: the methods a command term has)")
            ended = getattr(inst, "ended", None)
            if not (isinstance(ended, torch.Tensor) and ended.dtype == torch.bool and tuple(ended.shape) == (env.num_envs,)):
                got = (f"{tuple(ended.shape)} {ended.dtype}" if isinstance(ended, torch.Tensor) else
                       "none" if ended is None else type(ended).__name__)
                raise TermConfigError(f"command term {name!r} ({cls}): ended must be a bool tensor of shape "
                                      f"({env.num_envs},), one per world, got {got}")

    def term(self, name: str):
        return self.terms[name].instance

    @property
    def primary(self):
        """The first command term (the task's command), or None when there is none."""
        return next((t.instance for t in self.terms.values()), None)

    def update(self, dt: float) -> None:
        for t in self.terms.values():
            t.instance.update(dt)

    def resample(self, reset_mask: torch.Tensor) -> None:
        """New commands where the world was reset or the current command's time is up."""
        for t in self.terms.values():
            inst = t.instance
            inst.resample(reset_mask | inst.ended)

    def log(self) -> dict[str, torch.Tensor]:
        out = {}
        for t in self.terms.values():
            out.update(t.instance.log())
        return out

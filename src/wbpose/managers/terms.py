"""Term configs: what a task writes to declare its actions, observations, rewards, ...

A term is a function ``f(env, **params) -> Tensor`` or a class built as ``cls(env, **params)``
and then called as ``term(env)``; a class term may define ``reset(mask)`` to clear its state
for the worlds being reset. ``params`` hold everything else the term needs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from wbpose.config import FINITE, NON_NEGATIVE, Bound, bounded, finite


@dataclasses.dataclass
class TermCfg:
    func: Callable[..., Any]
    params: dict[str, Any] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass
class RewardTermCfg(TermCfg):
    weight: float = dataclasses.field(kw_only=True, metadata={"bounds": FINITE})
    """Multiplies the term, and the policy step dt multiplies both (Isaac Lab's convention).
    Required, as in Isaac Lab: a default would turn a penalty whose weight was forgotten into a
    bonus without a word. Keyword-only, the one way a field without a default can follow
    ``params``; a term added from the command line takes it from ``+env.rewards.<name>.weight=``."""
    scale_by_dt: bool = True
    """False for terms that are already per step (e.g. a progress in metres closed this step)."""


@dataclasses.dataclass
class ObservationTermCfg(TermCfg):
    noise: float = bounded(0.0, NON_NEGATIVE)
    """Half-width of uniform noise added in training (off when the group's noise is off)."""
    scale: float = finite(1.0)
    clip: tuple[float, float] | None = bounded(None, Bound(ordered=True, finite=False))
    """[lo, hi] (an end may be infinite); None: no clip."""
    frame: str = ""
    """Frame of the values, written into exported metadata (e.g. "base", "joint")."""
    units: str = ""


@dataclasses.dataclass
class ObservationGroupCfg:
    terms: dict[str, ObservationTermCfg]
    enable_noise: bool = True


@dataclasses.dataclass
class TerminationTermCfg(TermCfg):
    time_out: bool = False
    """A time-out ends the episode but is not a failure: the value is bootstrapped."""


@dataclasses.dataclass
class EventTermCfg(TermCfg):
    mode: str = "reset"
    """startup (once, after the scene is built), reset (worlds being reset) or interval."""
    interval_range_s: tuple[float, float] = bounded((0.0, 0.0), lambda cfg: _INTERVAL if cfg.mode == "interval" else None)
    """For interval events: each world draws its next firing time from this range."""


_INTERVAL = Bound(low=0, low_open=True, ordered=True)
"""Seconds between two firings of an interval event: a range of 0 would fire it every step."""


@dataclasses.dataclass
class CurriculumTermCfg(TermCfg):
    pass


@dataclasses.dataclass
class CommandTermCfg(TermCfg):
    """``func`` is the command class; it is built as ``func(env, **params)``."""


@dataclasses.dataclass
class JointPositionActionCfg:
    joint_names: tuple[str, ...] = ()
    """Joints this term drives, in action order; empty: all actuated joints in robot order."""
    scale: float = finite(0.5)
    use_default_offset: bool = True
    """PD target q* = scale * a + q_def (else q* = scale * a)."""
    clip: tuple[float, float] | None = bounded((-100.0, 100.0), Bound(ordered=True, finite=False))

"""What every manager shares: building terms from their configs, resetting stateful ones."""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from typing import Any

import torch

from wbpose.config import params_misfit
from wbpose.errors import ConfigError, closest
from wbpose.managers.terms import TermCfg


class TermConfigError(ConfigError):
    """A term refused its configuration (the message names the term)."""


def resolve_joints(joints: Sequence[str], names: Sequence[str], owner: str) -> list[int]:
    """The positions in ``joints`` (a robot's joint order) of ``names`` (all joints when empty),
    each an exact joint name or, as in Isaac Lab, a regular expression matched against whole
    names (``".*_HAA"``): entry by entry, a pattern's matches in the robot's order. A name that is
    no joint and a pattern that matches none are refused with the closest joint, ``owner`` saying
    whose list it was; a joint named twice is refused too (its column would be driven twice)."""
    if not names:
        return list(range(len(joints)))
    out: list[int] = []
    for name in names:
        if name in joints:
            found = [joints.index(name)]
        else:
            try:
                pattern = re.compile(name)
            except re.error:
                pattern = None
            found = [i for i, j in enumerate(joints) if pattern is not None and pattern.fullmatch(j)]
        if not found:
            raise TermConfigError(f"{owner}: unknown joint {name!r}{closest(name, list(joints))} "
                                  f"(joints: {', '.join(joints)}; a regular expression matches whole names)")
        out += found
    twice = sorted({joints[i] for i in out if out.count(i) > 1})
    if twice:
        raise TermConfigError(f"{owner}: names some joints twice: {', '.join(twice)}")
    return out


def joint_indices(robot: Any, names: Sequence[str], owner: str) -> list[int]:
    """``resolve_joints`` on the robot's joints."""
    return resolve_joints(list(robot.joint_names), names, owner)


def refusal_text(exc: Exception) -> str:
    """The message of a refusal: a KeyError's own text, not its repr in quotes."""
    return str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)


class Term:
    """A built term: ``term(env) -> Tensor`` whatever its config was (function or class)."""

    def __init__(self, name: str, cfg: TermCfg, env: Any):
        self.name = name
        self.cfg = cfg
        # params that do not fit the signature are named now, with the closest keyword: a function
        # term would raise a bare TypeError only at its first call, in the first step (the commands
        # check this before the build; an env built in Python gets here without that check)
        why = params_misfit(cfg.func, cfg.params)
        if why:
            raise TermConfigError(f"term {name!r} ({self.label}): {why}")
        if isinstance(cfg.func, type):
            try:
                self._instance = cfg.func(env, **cfg.params)
            except (ValueError, KeyError) as exc:  # a parameter (or a named term) it refused: say which term
                raise TermConfigError(f"term {name!r} ({self.label}): {refusal_text(exc)}") from exc
            self._call: Callable[[Any], torch.Tensor] = self._instance
        else:
            self._instance = None
            self._params = params = dict(cfg.params)
            func = cfg.func
            self._call = lambda env: func(env, **params)

    def __call__(self, env: Any) -> torch.Tensor:
        return self._call(env)

    @property
    def label(self) -> str:
        """The name of the term's function or class, as messages give it."""
        return getattr(self.cfg.func, "__name__", type(self.cfg.func).__name__)

    @property
    def instance(self) -> Any:
        """The object of a class term (None for a function term)."""
        return self._instance

    def set_param(self, key: str, value: Any) -> None:
        """Replace one keyword of a function term, e.g. with a device tensor a curriculum then
        updates in place (a captured CUDA graph keeps reading the same memory)."""
        if self._instance is not None:
            raise TypeError(f"term '{self.name}' is a class term: set its attributes instead")
        if key not in self._params:
            raise KeyError(f"term '{self.name}' has no parameter '{key}' (it has {sorted(self._params)})")
        self._params[key] = value

    def reset(self, mask: torch.Tensor) -> None:
        reset = getattr(self._instance, "reset", None)
        if reset is not None:
            reset(mask)


def output_text(value: Any) -> str:
    """What a term returned, as a refusal names it: ``shape (4, 18) float32``, or its type."""
    if isinstance(value, torch.Tensor):
        return f"shape {tuple(value.shape)} {str(value.dtype).removeprefix('torch.')}"
    return "None" if value is None else f"a {type(value).__name__}"


def first_value(term: Term, env: Any, owner: str, fits: Callable[[Any], bool], expected: str,
                value: Any = None) -> torch.Tensor:
    """A term's value on its manager's first computation, checked (``value``: one computed already,
    by a term of equal key). That computation is eager: the env steps a few times before it captures
    the step as a CUDA graph, so the check costs the replayed step nothing; later calls skip it. A
    value that ``fits`` refuses, or a refusal from inside the term (``env.command`` of an unknown
    name), is a TermConfigError naming ``owner`` ("reward term 'x'") and the term's function,
    instead of a bare error from the stack or concatenation of the values."""
    who = f"{owner} ({term.label})"
    if value is None:
        try:
            value = term(env)
        except TermConfigError as exc:
            raise TermConfigError(f"{who}: {exc}") from exc
    if not fits(value):
        raise TermConfigError(f"{who} returned {output_text(value)}; expected {expected}")
    return value


class Manager:
    def __init__(self, cfg: dict[str, TermCfg], env: Any):
        self.env = env
        self.terms = {name: Term(name, term_cfg, env) for name, term_cfg in cfg.items() if term_cfg is not None}

    def reset(self, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        for term in self.terms.values():
            term.reset(mask)
        return {}


def masked_assign(dst: torch.Tensor, mask: torch.Tensor, src: torch.Tensor) -> None:
    """dst[mask] = src[mask], in place and without indexing (no host sync; the same memory,
    so a captured CUDA graph keeps reading and writing the live state)."""
    m = mask.view(mask.shape + (1,) * (dst.dim() - mask.dim()))
    dst.copy_(torch.where(m, src, dst))


def masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``values`` over the worlds in ``mask`` (0 when empty), with no host sync."""
    m = mask.to(values.dtype)
    return (values * m).sum() / m.sum().clamp(min=1.0)


def masked_median(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Median of ``values`` over the worlds in ``mask`` (the lower of the middle two; 0 when
    empty), with no host sync: a log that one far-off world cannot move."""
    return torch.where(mask, values, torch.nan).nanmedian().nan_to_num(0.0)

"""What every manager shares: building terms from their configs, resetting stateful ones."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch

from wbpose.errors import ConfigError, closest
from wbpose.managers.terms import TermCfg


class TermConfigError(ConfigError):
    """A term refused its configuration (the message names the term)."""


def joint_indices(robot: Any, names: Sequence[str], owner: str) -> list[int]:
    """The positions of ``names`` in the robot's joint order (all joints when empty); an unknown
    name is refused with the closest valid one, ``owner`` saying whose list it was."""
    if not names:
        return list(range(len(robot.joint_names)))
    unknown = [j for j in names if j not in robot.joint_names]
    if unknown:
        raise TermConfigError(f"{owner}: unknown joint {unknown[0]!r}{closest(unknown[0], robot.joint_names)} "
                              f"(joints: {', '.join(robot.joint_names)})")
    return [robot.joint_names.index(j) for j in names]


def refusal_text(exc: Exception) -> str:
    """The message of a refusal: a KeyError's own text, not its repr in quotes."""
    return str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)


class Term:
    """A built term: ``term(env) -> Tensor`` whatever its config was (function or class)."""

    def __init__(self, name: str, cfg: TermCfg, env: Any):
        self.name = name
        self.cfg = cfg
        if isinstance(cfg.func, type):
            try:
                self._instance = cfg.func(env, **cfg.params)
            except (ValueError, KeyError) as exc:  # a parameter (or a named term) it refused: say which term
                raise TermConfigError(f"term {name!r} ({cfg.func.__name__}): {refusal_text(exc)}") from exc
            self._call: Callable[[Any], torch.Tensor] = self._instance
        else:
            self._instance = None
            self._params = params = dict(cfg.params)
            func = cfg.func
            self._call = lambda env: func(env, **params)

    def __call__(self, env: Any) -> torch.Tensor:
        return self._call(env)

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

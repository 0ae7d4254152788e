"""Contact options that replace the robot MJCF's: the friction cone and impratio.

Shared by the simulation (env.sim's ``cone`` and ``impratio``), export (policy.json's
``contact_options``, written when a policy was trained with options of its own) and deploy.py,
which must not import the GPU stack: this module needs MuJoCo alone.
"""

from __future__ import annotations

from typing import Any

import mujoco

CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}
OPTIONS = ("cone", "impratio")
"""The names, alike in env.sim, policy.json's ``contact_options`` and apply_contact_options."""


def check_contact_options(cone: str | None, impratio: float | None) -> None:
    """None (the MJCF's), or a known cone and a ratio > 0."""
    if cone is not None and cone not in CONES:
        raise ValueError(f"unknown friction cone {cone!r}; choose from {', '.join(CONES)}")
    if impratio is not None and not (isinstance(impratio, (int, float)) and impratio > 0.0):
        raise ValueError(f"impratio must be > 0, got {impratio!r}")


def contact_options(sim_cfg: Any) -> dict[str, Any]:
    """The options a config sets in place of the MJCF's (an empty dict: the MJCF's own)."""
    return {k: getattr(sim_cfg, k) for k in OPTIONS if getattr(sim_cfg, k) is not None}


def apply_contact_options(mjm: mujoco.MjModel, cone: str | None = None, impratio: float | None = None) -> None:
    """Set them on a compiled model, after checking them; None leaves the model's value."""
    check_contact_options(cone, impratio)
    if cone is not None:
        mjm.opt.cone = CONES[cone]
    if impratio is not None:
        mjm.opt.impratio = float(impratio)

"""Event terms: reset states, start-up randomisation of the end-effector's payload, and
interval disturbances (impulses on the end-effector, pushes of the base).

Reset terms write the env's full-size reset buffers (``env.reset_qpos``, ``env.reset_qvel``);
the env applies them where its reset mask is set. Interval terms act where ``env.event_mask``
is set (the worlds whose timer fired).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import torch

from wbpose.config import COUNT, NON_NEGATIVE, POSITIVE, Bound

__all__ = ["EEImpulse", "RandomizeEEMass", "ResetFromDataset", "push_base", "reset_to_default"]

TILT = Bound(low=0, low_open=True, high=180)
"""Degrees of base tilt: a settled state tilted more than the limit is dropped."""


def reset_to_default(env, joint_pos_noise: Annotated[float, NON_NEGATIVE] = 0.0) -> None:
    """Reset states: standing at q_def at the centre of the world's terrain cell, optionally
    with the joints perturbed by U[-joint_pos_noise, joint_pos_noise] rad."""
    env.reset_qpos[:, :3] += env.env_origins
    if joint_pos_noise > 0.0:
        cols = env.sim.joint_qpos_slice()
        noise = (2.0 * torch.rand(env.num_envs, env.robot.num_joints, device=env.device) - 1.0) * joint_pos_noise
        env.reset_qpos[:, cols] += noise


class ResetFromDataset:
    """Reset states drawn per terrain cell from a dataset (``wbpose.envs.initial_states``):
    ``source="settle"`` builds (and caches) it by holding q_def on every cell; ``source="file"``
    reads one written by another controller, e.g. a locomotion policy. With ``walked`` (the
    default), ``settle`` takes the states a locomotion policy walked on this terrain when the
    cache holds them (``python -m wbpose.tasks.locomotion.collect_states``) and says so in one
    line; the settled states are the fallback. States with velocities (walked ones) reset qvel too."""

    def __init__(self, env, source: str = "settle", path: str = "", per_cell: Annotated[int, COUNT] = 16,
                 duration_s: Annotated[float, POSITIVE] = 2.0, max_tilt_deg: Annotated[float, TILT] = 55.0,
                 spot_range: Annotated[float, NON_NEGATIVE] = 0.75, seed: int = 0, walked: bool = True):
        from wbpose.contacts import contact_options
        from wbpose.envs import initial_states as ist

        if env.terrain is None:
            raise ValueError("ResetFromDataset needs a terrain (env.scene.terrain)")
        data = _walked_states(env, ist.walked_path(env.robot, env.terrain)) if source == "settle" and walked else None
        if data is None and source == "settle":
            # settling runs on the env's model (its contact options) at the default timestep and iterations
            data = ist.load_or_settle(env.robot, env.terrain, env.sim.mjm, device=env.sim.device,
                                      solver=contact_options(env.cfg.sim),
                                      per_cell=per_cell, duration_s=duration_s, max_tilt_deg=max_tilt_deg,
                                      spot_range=spot_range, seed=seed)
        elif data is None and source == "file":
            data, meta = ist.load(Path(path))
            _check_dataset(env, data, meta, path)
        elif data is None:
            raise ValueError(f"unknown initial-state source {source!r}; choose settle or file")
        self.states = ist.InitialStates(data, env.sim.home_qpos_t, env.terrain_origins, env.device)

    def __call__(self, env) -> None:
        qpos, qvel = self.states.sample_state(env.terrain_levels, env.terrain_types)
        env.reset_qpos.copy_(qpos)
        if qvel is not None:
            env.reset_qvel.copy_(qvel)


def _walked_states(env, path: Path) -> dict | None:
    """The walked states cached for this robot and terrain, with one line saying where they come
    from; None (the settled states then) where there are none, or where the file does not fit
    this env (one line says why)."""
    from wbpose.envs import initial_states as ist

    if not path.is_file():
        return None
    try:
        data, meta = ist.load(path)
        _check_dataset(env, data, meta, path)
    except ValueError as exc:
        print(f"initial states: walked states not used, {exc}; the settled ones instead")
        return None
    print(f"initial states: {int(data['valid'].sum())} walked by locomotion policy "
          f"{str(meta.get('policy_sha256', '?'))[:12]} ({path}); the settled ones with "
          f"env.events.<reset term>.params.walked=false")
    return data


def _check_dataset(env, data: dict, meta: dict, path) -> None:
    """ValueError unless the dataset was made for this robot, terrain and model size."""
    if meta.get("robot") != env.robot.name or meta.get("terrain_key") != env.terrain.key():
        raise ValueError(f"initial-state file {path} was made for robot {meta.get('robot')!r} and terrain "
                         f"{meta.get('terrain_key')!r}, not {env.robot.name!r} / {env.terrain.key()!r}")
    rows, cols = env.terrain_origins.shape[:2]
    nq, nv = env.sim.mjm.nq, env.sim.mjm.nv
    if data["qpos"].shape[:2] != (rows, cols) or data["qpos"].shape[3] != nq or \
            ("qvel" in data and data["qvel"].shape[3] != nv):
        raise ValueError(f"initial-state file {path} holds {tuple(data['qpos'].shape)} states; this env needs "
                         f"({rows}, {cols}, K, {nq})")


class RandomizeEEMass:
    """Startup: add U[lo, hi] kg to the end-effector body of each world, inertia scaled by the
    mass ratio (a payload). The added mass stays readable as ``env.ee_added_mass`` (the critic
    may observe it: ``observations.ee_added_mass``)."""

    def __init__(self, env, mass_range: tuple[float, float] = (0.0, 2.0)):
        self.env = env
        self.mass_range = lo, hi = tuple(float(m) for m in mass_range)
        self.base_mass = float(env.sim.mjm.body_mass[env.sim.ee_body_id])
        if not lo <= hi or self.base_mass + lo <= 0.0:
            raise ValueError(f"mass_range must be [lo, hi] kg with lo <= hi and lo > -{self.base_mass:g} (the end-effector's "
                             f"own mass), got {list(mass_range)}")
        field = env.sim.model_field("body_inertia")
        self.base_inertia = torch.as_tensor(env.sim.mjm.body_inertia[env.sim.ee_body_id], dtype=field.dtype,
                                            device=field.device)
        env.ee_added_mass = torch.zeros(env.num_envs, device=env.device)

    def __call__(self, env) -> None:
        sim, n, ee = env.sim, env.num_envs, env.sim.ee_body_id
        lo, hi = self.mass_range
        added = lo + (hi - lo) * torch.rand(n, device=env.device)
        mass = sim.model_field("body_mass")
        inertia = sim.model_field("body_inertia")
        mass = mass.expand(n, -1).clone() if mass.shape[0] == 1 else mass.clone()
        inertia = inertia.expand(n, -1, -1).clone() if inertia.shape[0] == 1 else inertia.clone()
        mass[:, ee] = self.base_mass + added
        inertia[:, ee] = self.base_inertia * ((self.base_mass + added) / self.base_mass)[:, None]
        sim.set_model_field("body_mass", mass)
        sim.set_model_field("body_inertia", inertia)
        env.ee_added_mass.copy_(added)


class EEImpulse:
    """Interval: a force U[-f, f] N per axis on the end-effector for one policy step."""

    def __init__(self, env, force: Annotated[float, NON_NEGATIVE] = 10.0):
        self.force = force
        self.xfrc = env.sim.view("xfrc_applied")
        self.ee = env.sim.ee_body_id

    def __call__(self, env) -> None:
        fire = env.event_mask[:, None]
        new = (2.0 * torch.rand(env.num_envs, 3, device=env.device) - 1.0) * self.force
        # the force of a world that fired last step is cleared now: each push lasts one step
        self.xfrc[:, self.ee, :3] = torch.where(fire, new, torch.zeros_like(new))

    def reset(self, mask: torch.Tensor) -> None:
        self.xfrc[:, self.ee, :3] = self.xfrc[:, self.ee, :3].masked_fill(mask[:, None], 0.0)


def push_base(env, velocity: Annotated[float, NON_NEGATIVE] = 0.5) -> None:
    """Interval: add U[-v, v] m/s to the base's x and y velocity (a push)."""
    qvel = env.sim.qvel
    push = (2.0 * torch.rand(env.num_envs, 2, device=env.device) - 1.0) * velocity
    qvel[:, 0:2] += push * env.event_mask[:, None].to(push.dtype)

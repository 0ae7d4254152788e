"""The base velocity command: v_x, v_y (base frame, m/s) and the yaw rate (rad/s) to walk at.

Each command is drawn uniformly from its ranges and held for ``resampling_time_s`` (or until the
world resets). A ``standing_share`` of the commands are zero (the robot must learn to stand
still), and with ``heading_command`` a ``heading_share`` of them give a heading instead of a yaw
rate: the yaw rate is then ``heading_stiffness`` x the heading error (wrapped to [-pi, pi]),
clipped to the yaw-rate range, recomputed every step (Isaac Lab's velocity command works so).

The step order of ``ManagerBasedRLEnv`` is update (after the physics) -> terminations -> rewards
-> resets -> ``resample`` (every step, with the worlds whose command is due): ``update`` measures
the tracking error against the command the policy observed, and ``resample`` both draws the new
commands and recomputes the heading-controlled yaw rates for the next observation, so that the
rewards and the observation read the same command.

Everything is tensor work (no host sync): the step is captured as a CUDA graph on a GPU.

``set_command`` fixes the command of some worlds from outside (the initial-state collector's
stop command, probes, tests) until ``release``; ``evaluation()`` gives play.py the task's own
figures (``VelocityEvaluation``).
"""

from __future__ import annotations

import math
from typing import Annotated

import torch

from wbpose.config import NON_NEGATIVE, ORDERED, POSITIVE, UNIT
from wbpose.managers.base import masked_mean
from wbpose.managers.command import CommandTerm


def base_yaw(quat_w: torch.Tensor) -> torch.Tensor:
    """Yaw of wxyz quaternions (rad, in [-pi, pi])."""
    w, x, y, z = quat_w.unbind(-1)
    return torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def wrap_to_pi(angle: torch.Tensor) -> torch.Tensor:
    return torch.remainder(angle + math.pi, 2.0 * math.pi) - math.pi


class BaseVelocityCommand(CommandTerm):
    AXES = ("x", "y", "yaw")

    def __init__(
        self,
        env,
        resampling_time_s: Annotated[float, POSITIVE] = 10.0,
        lin_vel_x: Annotated[tuple[float, float], ORDERED] = (-1.0, 1.0),
        lin_vel_y: Annotated[tuple[float, float], ORDERED] = (-1.0, 1.0),
        ang_vel_z: Annotated[tuple[float, float], ORDERED] = (-1.0, 1.0),
        standing_share: Annotated[float, UNIT] = 0.02,
        heading_command: bool = True,
        heading_share: Annotated[float, UNIT] = 1.0,
        heading_range: Annotated[tuple[float, float], ORDERED] = (-math.pi, math.pi),
        heading_stiffness: Annotated[float, POSITIVE] = 0.5,
        settle_s: Annotated[float, NON_NEGATIVE] = 1.0,
    ):
        for name, (lo, hi) in (("lin_vel_x", lin_vel_x), ("lin_vel_y", lin_vel_y), ("ang_vel_z", ang_vel_z),
                               ("heading_range", heading_range)):
            if not lo <= hi:
                raise ValueError(f"{name} must be [lo, hi] with lo <= hi, got {[lo, hi]}")
        if not 0.0 <= standing_share <= 1.0 or not 0.0 <= heading_share <= 1.0:
            raise ValueError(f"standing_share and heading_share must lie in [0, 1], got {standing_share}, "
                             f"{heading_share}")
        super().__init__(env)
        n, dev = env.num_envs, env.device
        self.resampling_time_s = float(resampling_time_s)
        self.settle_s = float(settle_s)
        """Seconds after a new command whose steps the error metrics leave out (the robot speeds up)."""
        self.heading_command = bool(heading_command)
        self.heading_share = float(heading_share) if heading_command else 0.0
        self.standing_share = float(standing_share)
        self.heading_stiffness = float(heading_stiffness)
        self.heading_range = tuple(float(h) for h in heading_range)
        self._lo = torch.tensor([lin_vel_x[0], lin_vel_y[0], ang_vel_z[0]], device=dev)
        self._span = torch.tensor([lin_vel_x[1], lin_vel_y[1], ang_vel_z[1]], device=dev) - self._lo
        self.ranges = {"lin_vel_x": tuple(lin_vel_x), "lin_vel_y": tuple(lin_vel_y), "ang_vel_z": tuple(ang_vel_z)}

        self.command = torch.zeros(n, 3, device=dev)
        """(N, 3) v_x, v_y (base frame, m/s), yaw rate (rad/s): what the policy observes."""
        self.heading_target = torch.zeros(n, device=dev)
        self.is_heading = torch.zeros(n, dtype=torch.bool, device=dev)
        self.is_standing = torch.zeros(n, dtype=torch.bool, device=dev)
        self.time_in_command = torch.zeros(n, device=dev)
        self.step_error = torch.zeros(n, 3, device=dev)
        """Command minus measured (v_x, v_y, yaw rate) at this step, against the observed command."""
        self.step_time = torch.zeros(n, device=dev)
        """How long the command of ``step_error`` had been on at this step (s)."""
        # this command's sums of |error| per axis over its steps past settle_s, and their count
        self._sums = torch.zeros(n, 4, device=dev)
        self.last_error = torch.zeros(n, 3, device=dev)
        """Mean |error| per axis of each world's last finished command (steps past settle_s)."""
        self.has_completed = torch.zeros(n, dtype=torch.bool, device=dev)
        self._fixed = torch.zeros(n, dtype=torch.bool, device=dev)
        self._fixed_value = torch.zeros(n, 3, device=dev)

    # --------------------------------------------------------------- per step
    def update(self, dt: float) -> None:
        s = self.env.state
        self.time_in_command += dt
        torch.ge(self.time_in_command, self.resampling_time_s, out=self.ended)
        measured = torch.cat((s.base_lin_vel_b[:, :2], s.base_ang_vel_b[:, 2:3]), dim=-1)
        self.step_error.copy_(self.command - measured)
        self.step_time.copy_(self.time_in_command)
        tracked = (self.time_in_command > self.settle_s).to(measured.dtype)[:, None]
        self._sums[:, :3] += self.step_error.abs() * tracked
        self._sums[:, 3:] += tracked

    def resample(self, mask: torch.Tensor) -> None:
        """New commands for the worlds in ``mask`` (reset or due), then every heading-controlled
        world's yaw rate from its current heading."""
        n, dev = self.env.num_envs, self.command.device
        count = self._sums[:, 3]
        finished = mask & (count > 0)
        mean = self._sums[:, :3] / count.clamp(min=1.0)[:, None]
        self.last_error.copy_(torch.where(finished[:, None], mean, self.last_error))
        self.has_completed.logical_or_(finished)

        drawn = self._lo + self._span * torch.rand(n, 3, device=dev)
        standing = torch.rand(n, device=dev) < self.standing_share
        heading = torch.rand(n, device=dev) < self.heading_share
        h0, h1 = self.heading_range
        target = h0 + (h1 - h0) * torch.rand(n, device=dev)
        m = mask[:, None]
        self.command.copy_(torch.where(m, drawn, self.command))
        self.is_standing.copy_(torch.where(mask, standing, self.is_standing))
        self.is_heading.copy_(torch.where(mask, heading, self.is_heading))
        self.heading_target.copy_(torch.where(mask, target, self.heading_target))
        self.time_in_command.masked_fill_(mask, 0.0)
        self._sums.masked_fill_(m, 0.0)
        self.ended.logical_and_(~mask)
        self._apply_heading_and_fixed()

    def _apply_heading_and_fixed(self) -> None:
        yaw = base_yaw(self.env.state.base_quat_w)
        lo, hi = self._lo[2], self._lo[2] + self._span[2]
        rate = torch.clamp(self.heading_stiffness * wrap_to_pi(self.heading_target - yaw), lo, hi)
        self.command[:, 2] = torch.where(self.is_heading, rate, self.command[:, 2])
        self.command.masked_fill_(self.is_standing[:, None], 0.0)
        self.command.copy_(torch.where(self._fixed[:, None], self._fixed_value, self.command))

    def reset(self, mask: torch.Tensor) -> None:
        pass  # a reset resamples (the manager calls resample with the reset mask)

    # --------------------------------------------------------------- from outside
    def set_command(self, value: torch.Tensor, worlds: torch.Tensor | None = None) -> None:
        """Hold ``value`` ((N, 3) or (3,): v_x, v_y, yaw rate) in the worlds of the boolean mask
        ``worlds`` (all when None) from now on, through resamples, until ``release``."""
        mask = torch.ones_like(self._fixed) if worlds is None else worlds.to(torch.bool)
        value = torch.as_tensor(value, dtype=self.command.dtype, device=self.command.device)
        value = value.expand(self.env.num_envs, 3)
        self._fixed_value.copy_(torch.where(mask[:, None], value, self._fixed_value))
        self._fixed.logical_or_(mask)
        self._apply_heading_and_fixed()

    def release(self) -> None:
        """Drawn commands again from the next resample on."""
        self._fixed.zero_()

    def export_metadata(self) -> dict:
        """The command's settings as an exported policy's policy.json records them."""
        return {"observation": "v_x, v_y (base frame, m/s), yaw rate (rad/s)",
                **{k: list(v) for k, v in self.ranges.items()},
                "resampling_time_s": self.resampling_time_s, "standing_share": self.standing_share,
                "heading_command": self.heading_command, "heading_share": self.heading_share,
                "heading_range": list(self.heading_range), "heading_stiffness": self.heading_stiffness,
                "heading_rule": "yaw rate = clip(heading_stiffness * wrap_to_pi(heading - base yaw), ang_vel_z)",
                "episode_length_s": self.env.cfg.episode_length_s}

    # --------------------------------------------------------------- metrics
    def log(self) -> dict[str, torch.Tensor]:
        done = self.has_completed
        return {f"Metrics/velocity_error_{axis}": masked_mean(self.last_error[:, i], done)
                for i, axis in enumerate(self.AXES)}

    def evaluation(self) -> "VelocityEvaluation":
        """play.py's figures for this task (``wbpose.apps.evaluation``)."""
        return VelocityEvaluation(self.env, self)


class VelocityEvaluation:
    """Gathers, after each step of an evaluation rollout, the tracking errors of every control
    step past ``settle_s`` into its command (worlds still playing, not falling in that step), the
    falls with the term that caused them, and each terrain type's levels; ``summary()`` reduces
    them to mean / median / p90 per axis, overall and per terrain type."""

    def __init__(self, env, cmd: BaseVelocityCommand):
        self.env, self.cmd = env, cmd
        self.errors: list[list[float]] = []
        self.terrain: list[int] = []
        self.falls: dict[str, list] = {"world": [], "terrain": [], "cause": [], "level": []}

    def step(self, extras: dict, active: torch.Tensor) -> None:
        env, cmd = self.env, self.cmd
        fell = extras["terminated"] & active
        keep = active & ~fell & (cmd.step_time > cmd.settle_s)
        self.errors += cmd.step_error[keep].abs().tolist()
        self.terrain += env.terrain_types[keep].tolist()
        worlds = fell.nonzero().flatten()
        if len(worlds):
            terms = env.termination_manager
            self.falls["world"] += worlds.tolist()
            self.falls["cause"] += terms.failure_causes(worlds)
            self.falls["terrain"] += [env.terrain_col_types[int(t)] for t in env.terrain_types[worlds].tolist()]
            self.falls["level"] += env.terrain_levels[worlds].tolist()

    def summary(self) -> dict:
        import numpy as np

        from wbpose.utils.stats import percentiles

        env = self.env
        errors = np.asarray(self.errors, dtype=float).reshape(-1, 3)
        types = np.asarray(self.terrain, dtype=int)
        names = env.terrain_col_types
        keys = ("velocity_error_x_mps", "velocity_error_y_mps", "velocity_error_yaw_radps")

        def figures(rows: np.ndarray) -> dict:
            return {key: percentiles(rows[:, i].tolist()) for i, key in enumerate(keys)}

        levels, world_types = env.terrain_levels.tolist(), env.terrain_types.tolist()
        per_terrain = {}
        for name in sorted(set(names)):
            cols = [i for i, t in enumerate(names) if t == name]
            worlds = [w for w, t in enumerate(world_types) if t in cols]
            if not worlds:
                continue
            per_terrain[name] = {
                "worlds": len(worlds),
                "levels": sorted({levels[w] for w in worlds}),
                "mean_level": float(np.mean([levels[w] for w in worlds])),
                "steps": int(np.isin(types, cols).sum()),
                "falls": sum(t == name for t in self.falls["terrain"]),
                **figures(errors[np.isin(types, cols)]),
            }
        return {"steps_tracked": int(len(errors)), "settle_s": self.cmd.settle_s, "failures": len(self.falls["world"]),
                **figures(errors), "command_ranges": {k: list(v) for k, v in self.cmd.ranges.items()},
                "per_terrain": per_terrain, "per_failure": self.falls}

    @staticmethod
    def format(result: dict) -> str:
        from collections import Counter

        causes = Counter(result["per_failure"]["cause"])
        by_cause = f" ({', '.join(f'{c} {n}' for c, n in sorted(causes.items()))})" if causes else ""
        lines = [f"episodes {result['episodes']}   control steps tracked {result['steps_tracked']} "
                 f"(from {result['settle_s']:g} s into each command)   failures {result['failures']}{by_cause}",
                 f"{'velocity error |command - measured|':<36}{'mean':>9}{'median':>9}{'p90':>9}"]
        for key in ("velocity_error_x_mps", "velocity_error_y_mps", "velocity_error_yaw_radps"):
            s = result[key]
            lines.append(f"{key:<36}{s['mean']:>9.3f}{s['median']:>9.3f}{s['p90']:>9.3f}")
        table = result["per_terrain"]
        if table:
            lines.append(f"{'per terrain':<16}{'worlds':>7}{'levels':>12}{'falls':>7}{'x mean':>9}{'y mean':>9}"
                         f"{'yaw mean':>9}")
            for name, r in table.items():
                lv = r["levels"]
                span = f"{lv[0]}-{lv[-1]}" if len(lv) > 1 else f"{lv[0]}"
                lines.append(f"{name:<16}{r['worlds']:>7}{span:>12}{r['falls']:>7}"
                             f"{r['velocity_error_x_mps']['mean']:>9.3f}{r['velocity_error_y_mps']['mean']:>9.3f}"
                             f"{r['velocity_error_yaw_radps']['mean']:>9.3f}")
        return "\n".join(lines)

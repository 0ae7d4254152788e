"""Action manager: policy actions -> PD position targets written to the actuators' ctrl.

Each term drives a set of joints: q* = scale * a (+ q_def). Joints no term covers hold q_def.
The manager keeps the current and previous raw actions (observations and the action-rate
penalty read them) and the PD targets (the joint-limit penalty reads those).
"""

from __future__ import annotations

import torch

from wbpose.managers.base import TermConfigError, joint_indices, masked_assign
from wbpose.managers.terms import JointPositionActionCfg


class ActionManager:
    def __init__(self, cfg: dict[str, JointPositionActionCfg], env):
        self.env = env
        robot = env.robot
        n, dev = env.num_envs, env.device
        self.default_targets = torch.tensor(robot.default_joint_pos, device=dev)
        cols, scale, offset = [], [], []
        lo, hi = [], []
        self.term_slices: dict[str, slice] = {}
        start = 0
        for name, term in cfg.items():
            idx = joint_indices(robot, term.joint_names, f"action term {name!r}")
            cols += idx
            scale += [term.scale] * len(idx)
            offset += [robot.default_joint_pos[i] if term.use_default_offset else 0.0 for i in idx]
            clip = term.clip or (-float("inf"), float("inf"))
            lo += [clip[0]] * len(idx)
            hi += [clip[1]] * len(idx)
            self.term_slices[name] = slice(start, start + len(idx))
            start += len(idx)
        if len(set(cols)) != len(cols):
            twice = sorted({robot.joint_names[i] for i in cols if cols.count(i) > 1})
            raise TermConfigError(f"action terms drive some joints twice: {', '.join(twice)}")
        self.num_actions = len(cols)
        self.joint_ids = torch.tensor(cols, dtype=torch.long, device=dev)
        self.scale = torch.tensor(scale, device=dev)
        self.offset = torch.tensor(offset, device=dev)
        self.clip_lo = torch.tensor(lo, device=dev)
        self.clip_hi = torch.tensor(hi, device=dev)
        self.action = torch.zeros(n, self.num_actions, device=dev)
        self.prev_action = torch.zeros_like(self.action)
        self.targets = self.default_targets.expand(n, -1).clone()
        self.joint_names = tuple(robot.joint_names[i] for i in cols)

    def process(self, action: torch.Tensor) -> None:
        self.prev_action.copy_(self.action)
        self.action.copy_(torch.clamp(action, self.clip_lo, self.clip_hi))
        self.targets[:, self.joint_ids] = self.action * self.scale + self.offset
        self.env.sim.ctrl.copy_(self.targets)

    def reset(self, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        m = mask[:, None]
        self.action.masked_fill_(m, 0.0)
        self.prev_action.masked_fill_(m, 0.0)
        masked_assign(self.targets, mask, self.default_targets.expand_as(self.targets))
        return {}

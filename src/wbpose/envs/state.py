"""Robot quantities derived from the simulation once per step, read by every term."""

from __future__ import annotations

import torch

from wbpose.utils.math import quat_apply_inverse, quat_mul


class RobotState:
    """Views into the simulation and quantities derived from them, refreshed by ``update()``.

    Frames are suffixes: _w world, _b base. Joint quantities are in the robot's joint order.
    """

    def __init__(self, sim):
        self.sim = sim
        n, dev = sim.num_worlds, sim.torch_device
        nj = sim.robot.num_joints
        self._jq = sim.joint_qpos_slice()
        self._jv = sim.joint_qvel_slice()
        self._qacc = sim.view("qacc")
        self._xquat = sim.view("xquat")
        self._site_xpos = sim.view("site_xpos")
        self._actuator_force = sim.view("actuator_force")
        self.gravity_w = torch.tensor([0.0, 0.0, -1.0], device=dev).expand(n, 3)
        site_quat = torch.as_tensor(sim.mjm.site_quat[sim.ee_site_id], dtype=torch.float32, device=dev)
        self._ee_site_quat = site_quat.expand(n, 4)
        self.default_joint_pos = torch.tensor(sim.robot.default_joint_pos, device=dev)
        lim = torch.as_tensor(sim.mjm.jnt_range[[sim.mjm.joint(j).id for j in sim.robot.joint_names]],
                              dtype=torch.float32, device=dev)
        self.joint_lower, self.joint_upper = lim[:, 0], lim[:, 1]
        self.base_pos_w = torch.zeros(n, 3, device=dev)
        self.base_quat_w = torch.zeros(n, 4, device=dev)
        self.base_lin_vel_b = torch.zeros(n, 3, device=dev)
        self.base_ang_vel_b = torch.zeros(n, 3, device=dev)
        self.projected_gravity_b = torch.zeros(n, 3, device=dev)
        self.joint_pos = torch.zeros(n, nj, device=dev)
        self.joint_vel = torch.zeros(n, nj, device=dev)
        self.ee_pos_w = torch.zeros(n, 3, device=dev)
        self.ee_quat_w = torch.zeros(n, 4, device=dev)

    # raw views: current without a refresh
    @property
    def joint_acc(self) -> torch.Tensor:
        return self._qacc[:, self._jv]

    @property
    def joint_torque(self) -> torch.Tensor:
        return self._actuator_force

    @property
    def foot_forces_w(self) -> torch.Tensor:
        return self.sim.contact_forces("feet")

    @property
    def knee_forces_w(self) -> torch.Tensor:
        return self.sim.contact_forces("knees")

    @property
    def base_forces_w(self) -> torch.Tensor:
        return self.sim.contact_forces("base")

    def update(self) -> None:
        qpos, qvel = self.sim.qpos, self.sim.qvel
        self.base_pos_w.copy_(qpos[:, 0:3])
        self.base_quat_w.copy_(qpos[:, 3:7])
        # free joint: linear velocity in world, angular velocity already in the body frame
        self.base_lin_vel_b.copy_(quat_apply_inverse(self.base_quat_w, qvel[:, 0:3]))
        self.base_ang_vel_b.copy_(qvel[:, 3:6])
        self.projected_gravity_b.copy_(quat_apply_inverse(self.base_quat_w, self.gravity_w))
        self.joint_pos.copy_(qpos[:, self._jq])
        self.joint_vel.copy_(qvel[:, self._jv])
        self.ee_pos_w.copy_(self._site_xpos[:, self.sim.ee_site_id])
        self.ee_quat_w.copy_(quat_mul(self._xquat[:, self.sim.ee_body_id], self._ee_site_quat))

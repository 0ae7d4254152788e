"""Robot quantities derived from the simulation once per step, read by every term."""

from __future__ import annotations

import torch
import warp as wp


@wp.kernel(enable_backward=False)
def _refresh(
    qpos: wp.array2d(dtype=wp.float32),
    qvel: wp.array2d(dtype=wp.float32),
    site_xpos: wp.array3d(dtype=wp.float32),
    xquat: wp.array3d(dtype=wp.float32),
    ee_site: int,
    ee_body: int,
    site_quat: wp.quat,
    num_joints: int,
    joint_q0: int,
    joint_v0: int,
    base_pos: wp.array2d(dtype=wp.float32),
    base_quat: wp.array2d(dtype=wp.float32),
    lin_vel_b: wp.array2d(dtype=wp.float32),
    ang_vel_b: wp.array2d(dtype=wp.float32),
    gravity_b: wp.array2d(dtype=wp.float32),
    joint_pos: wp.array2d(dtype=wp.float32),
    joint_vel: wp.array2d(dtype=wp.float32),
    ee_pos: wp.array2d(dtype=wp.float32),
    ee_quat: wp.array2d(dtype=wp.float32),
):
    """One thread per world: every derived quantity of RobotState.update() (quaternions w, x, y, z)."""
    i = wp.tid()
    q = wp.quat(qpos[i, 4], qpos[i, 5], qpos[i, 6], qpos[i, 3])
    v = wp.quat_rotate_inv(q, wp.vec3(qvel[i, 0], qvel[i, 1], qvel[i, 2]))  # free joint: world linear velocity
    g = wp.quat_rotate_inv(q, wp.vec3(0.0, 0.0, -1.0))
    for c in range(3):
        base_pos[i, c] = qpos[i, c]
        lin_vel_b[i, c] = v[c]
        ang_vel_b[i, c] = qvel[i, 3 + c]  # already in the body frame
        gravity_b[i, c] = g[c]
        ee_pos[i, c] = site_xpos[i, ee_site, c]
    for c in range(4):
        base_quat[i, c] = qpos[i, 3 + c]
    for j in range(num_joints):
        joint_pos[i, j] = qpos[i, joint_q0 + j]
        joint_vel[i, j] = qvel[i, joint_v0 + j]
    b = wp.quat(xquat[i, ee_body, 1], xquat[i, ee_body, 2], xquat[i, ee_body, 3], xquat[i, ee_body, 0])
    e = b * site_quat
    ee_quat[i, 0] = e[3]
    ee_quat[i, 1] = e[0]
    ee_quat[i, 2] = e[1]
    ee_quat[i, 3] = e[2]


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
        self._site_quat_host = [float(x) for x in sim.mjm.site_quat[sim.ee_site_id]]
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
        """Refresh the derived quantities from the simulation's current state: one kernel."""
        sim, f = self.sim, wp.from_torch
        sq = self._site_quat_host
        wp.launch(_refresh, dim=sim.num_worlds, device=sim.device, inputs=[
            f(sim.qpos), f(sim.qvel), f(self._site_xpos), f(self._xquat), int(sim.ee_site_id), int(sim.ee_body_id),
            wp.quat(sq[1], sq[2], sq[3], sq[0]), int(sim.robot.num_joints),
            self._jq.start, self._jv.start,
            f(self.base_pos_w), f(self.base_quat_w), f(self.base_lin_vel_b), f(self.base_ang_vel_b),
            f(self.projected_gravity_b), f(self.joint_pos), f(self.joint_vel), f(self.ee_pos_w), f(self.ee_quat_w)])

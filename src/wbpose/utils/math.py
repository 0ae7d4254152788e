"""Batched rigid-body math in torch. Quaternions are (w, x, y, z), MuJoCo's convention."""

from __future__ import annotations

import torch


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack((
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ), dim=-1)


def quat_conj(q: torch.Tensor) -> torch.Tensor:
    return torch.cat((q[..., :1], -q[..., 1:]), dim=-1)


def quat_apply(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v by unit quaternions q (broadcasting over leading dims)."""
    shape = torch.broadcast_shapes(q.shape[:-1], v.shape[:-1])
    q, v = q.expand(*shape, 4), v.expand(*shape, 3)
    w, xyz = q[..., :1], q[..., 1:]
    t = 2.0 * torch.linalg.cross(xyz, v, dim=-1)
    return v + w * t + torch.linalg.cross(xyz, t, dim=-1)


def quat_apply_inverse(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Express world vectors v in the frame of q (rotate by q's inverse)."""
    return quat_apply(quat_conj(q), v)


def quat_from_euler_xyz(roll: torch.Tensor, pitch: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Rotation R = Rz(yaw) Ry(pitch) Rx(roll) as a quaternion."""
    cr, sr = torch.cos(roll * 0.5), torch.sin(roll * 0.5)
    cp, sp = torch.cos(pitch * 0.5), torch.sin(pitch * 0.5)
    cy, sy = torch.cos(yaw * 0.5), torch.sin(yaw * 0.5)
    return torch.stack((
        cy * cp * cr + sy * sp * sr,
        cy * cp * sr - sy * sp * cr,
        cy * sp * cr + sy * cp * sr,
        sy * cp * cr - cy * sp * sr,
    ), dim=-1)


def euler_xyz(q: torch.Tensor) -> torch.Tensor:
    """(roll, pitch, yaw) of q, (..., 3), the inverse of ``quat_from_euler_xyz``: roll and yaw in
    (-pi, pi], pitch in [-pi/2, pi/2]."""
    w, x, y, z = q.unbind(-1)
    roll = torch.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = torch.asin((2.0 * (w * y - z * x)).clamp(-1.0, 1.0))
    yaw = torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return torch.stack((roll, pitch, yaw), dim=-1)


def rotation_6d(q: torch.Tensor) -> torch.Tensor:
    """The first two columns of q's rotation matrix, (..., 6) (Zhou et al. 2019's continuous
    representation): R e_x, then R e_y."""
    ex = torch.zeros(q.shape[:-1] + (3,), dtype=q.dtype, device=q.device)
    ey = ex.clone()
    ex[..., 0] = 1.0
    ey[..., 1] = 1.0
    return torch.cat((quat_apply(q, ex), quat_apply(q, ey)), dim=-1)


def quat_error_angle(q_meas: torch.Tensor, q_cmd: torch.Tensor) -> torch.Tensor:
    """Angle (rad, in [0, pi]) of q_meas * conj(q_cmd): the orientation error metric."""
    dq = quat_mul(q_meas, quat_conj(q_cmd))
    return 2.0 * torch.atan2(dq[..., 1:].norm(dim=-1), dq[..., 0].abs())


def normalize(q: torch.Tensor, eps: float = 1e-9) -> torch.Tensor:
    return q / q.norm(dim=-1, keepdim=True).clamp(min=eps)


def transform_points(pos: torch.Tensor, quat: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Points given in the frame (pos, quat), (N, K, 3), expressed in the parent frame."""
    return pos[..., None, :] + quat_apply(quat[..., None, :], points)


def yaw_quat(q: torch.Tensor) -> torch.Tensor:
    """The heading part of q: rotation about world z by q's yaw."""
    w, x, y, z = q.unbind(-1)
    yaw = torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    zero = torch.zeros_like(yaw)
    return torch.stack((torch.cos(yaw * 0.5), zero, zero, torch.sin(yaw * 0.5)), dim=-1)

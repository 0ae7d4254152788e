"""Whether the arm's PD drives move or chatter when their torque saturates (C MuJoCo, no env): 40
moves from q_def to a random workspace configuration, 4 s each, counting the substeps where a
drive's torque is at its limit and flipped sign since the last substep, and how far each arm
joint ends from its target. With armature too small for Kd x timestep / 2 the clamped torque
flips every substep and the joint stalls: the reason for the MJCF's arm armature (docs/training.md).

    python scripts/analysis/drive_chatter.py [arm_armature wrist_armature]   (default: the MJCF's)
"""

import sys

import mujoco
import numpy as np

from wbpose.robots import get
from wbpose.sim import build_model, torque_flips
from wbpose.tasks.pose_tracking import workspace

WRIST = ("FA_ROT", "WRIST_1", "WRIST_2")


def main(armature: tuple[float, float] | None, moves: int = 40, seconds: float = 4.0) -> None:
    robot = get("alma")
    m = build_model(robot)
    arm = [m.actuator(n).id for n in robot.arm_joint_names]
    dofs = [m.jnt_dofadr[m.joint(n).id] for n in robot.arm_joint_names]
    qadr = [m.jnt_qposadr[m.joint(n).id] for n in robot.arm_joint_names]
    if armature is not None:
        for name, dof in zip(robot.arm_joint_names, dofs):
            m.dof_armature[dof] = armature[1] if name in WRIST else armature[0]
    d = mujoco.MjData(m)
    limit = np.abs(m.actuator_forcerange[arm, 1])
    configs = workspace.load_workspace(workspace.default_path(robot.name))[0]["joint_pos"]
    picks = configs[np.random.default_rng(0).integers(0, len(configs), moves)]
    flips, short = np.zeros(len(arm), dtype=int), []
    for target in picks:
        mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
        d.ctrl[arm] = target
        prev = np.zeros(len(arm))
        for _ in range(int(seconds / m.opt.timestep)):
            mujoco.mj_step(m, d)
            force = d.actuator_force[arm]
            flips += torque_flips(force, prev, limit)
            prev = force.copy()
        short.append(np.abs(d.qpos[qadr] - target))
    short = np.array(short)
    arms = ", ".join(f"{n} {m.dof_armature[i]:g}" for n, i in zip(robot.arm_joint_names, dofs))
    print(f"armature {arms}; {moves} moves of {seconds:g} s from q_def to workspace configurations")
    print(f"  {'joint':8s} {'sign flips at the limit':>24s} {'short of target, mean / max (rad)':>36s}")
    for i, name in enumerate(robot.arm_joint_names):
        print(f"  {name:8s} {flips[i]:24d} {short[:, i].mean():22.3f} / {short[:, i].max():.3f}")


def cli(argv: list[str]) -> int:
    from wbpose.cli import positional
    from wbpose.config import NON_NEGATIVE
    from wbpose.errors import ConfigError

    if len(argv) == 1:
        raise ConfigError("give both armatures (arm_armature wrist_armature) or neither (the MJCF's)")
    arm, wrist = positional(argv, [("arm_armature", float, None, NON_NEGATIVE),
                                   ("wrist_armature", float, None, NON_NEGATIVE)])
    main(None if arm is None else (arm, wrist))
    return 0


if __name__ == "__main__":
    from wbpose.cli import run

    sys.exit(run(cli))

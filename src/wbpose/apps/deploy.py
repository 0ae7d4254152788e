"""The exported policy alone, on C MuJoCo, as it would run on the robot.

    python deploy.py policy=<exported/policy.pt> [targets=<poses.yaml|json>] [num_targets=10]
                     [seed=0] [hold_s=4.0] [viewer=false] [report=<file.json>] [mjcf=<robot.xml>]
                     [integral_gain=<1/s>] [suite=transitions suite_moves=12] [progress_s=15]

Reads only policy.pt (TorchScript) and policy.json beside it, or policy.onnx alone (through
onnxruntime, the contract from its metadata: ``pip install -e '.[onnx]'``); imports neither the environment
nor the managers (a test checks), so it is the reference for integrating the policy on
hardware. Before the first step, policy.json is held against the robot file (its joints, each
driven by the actuator of its name) and against the policy (one number per joint in every
per-joint list, an observation layout of known terms at their widths filling ``observation.dim``,
which the TorchScript must take, giving one action per joint); a mismatch names the field.
Per control step (``control_dt`` from policy.json, 50 Hz) it builds the 54-value
observation from what the robot has:
- projected gravity from the IMU orientation (sensor ``imu_quat``),
- base linear velocity in the base frame, as a state estimator gives it (``imu_linvel``),
- base angular velocity from the gyro (``imu_gyro``),
- joint encoders relative to q_def, the previous action,
- the keypoint command: for each of the 3 keypoints, target minus current position in the
  base frame; current keypoints come from forward kinematics of the encoders placed at the
  estimated base pose (here the simulator's; on the robot, the state estimator's),
  with the targets moved by policy.json's command integrator when it has one
  (``command.integrator``, its rule spelled out there; ``integral_gain=0`` turns it off, another
  value replaces the file's gain),
and writes PD targets q* = action_scale * a + q_def, which the MJCF's position actuators track at
the simulation rate (``sim_dt``); the leg drives' torque follows policy.json's ``motor_model``
(the DC-motor torque-speed line), applied before every substep as in training; the policy's
output is clipped first where ``actuation.action_clip`` says so, and each observation term where
its layout row has a ``clip``. The ground is policy.json's ``ground`` (a plane of its friction,
condim, solref and solimp), the solver's iterations, cone and impratio its ``solver_options``,
then its ``contact_options`` where the policy was trained with its own; a policy.json without
the newer fields gets the plane training has always added and the MJCF's options.

Targets: a YAML/JSON list of ``{pos: [x, y, z], quat: [w, x, y, z]}`` in the heading frame of
the base at the start (yaw only, base position), as in training (each quat a unit quaternion, to
within 1e-3 of norm 1: a zero, non-finite or longer one is refused, not normalised); or sampled from the task's
arm workspace with the training body transform. ``episode_targets=k`` splits the sequence into
episodes of k targets, as in training and play.py: before each the robot is put back standing
(``home`` keyframe, ``settle_s``) and the frame is taken anew. The default: episodes of
episode length / command time (12 s / 4 s = 3) for sampled targets, one run (0) for a file's,
whose poses all refer to the start. A fall ends its target at once, at any control step: one of
policy.json's ``fall.ground_contact_n`` geoms (training's terminations: the trunk or a knee) on
the ground, or the base tilted past 60 degrees. As in training, the robot is then put back
standing and its episode ends: the episode's later targets are skipped (``skipped_targets``; a
one-run file goes on with its next target, the frame taken anew). A fallen target's errors are
those of its window so far, or where it fell before its window; the report counts the fallen
targets (``fallen_targets``) and gives the figures with and without them. Each is held
``hold_s`` seconds; errors are
averaged over the last ``reward_window_s`` (2 s), like play.py. The report also gives the share of
targets more than 5 and 20 cm off, the figures without the fallen targets, and how long an arm
link touched the trunk, a leg or the arm itself.

``suite=transitions`` is the transition benchmark: episodes of two targets from a standing reset,
the first in one region and the second in a distant one (low in front to high behind, across the
body, left to right, high to ground level, and back: ``TRANSITIONS``), ``suite_moves`` episodes of
each move, drawn from training's target distribution with ``seed``; the table and the report's
``per_move`` give the second targets' figures per move and over all of them.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from wbpose.cli import parse_overrides, resolve
from wbpose.config import COUNT, NON_NEGATIVE, POSITIVE, Bound
from wbpose.contacts import apply_contact_options
from wbpose.errors import ConfigError, closest
from wbpose.export import OnnxPolicy, check_policy_path, load_policy_metadata, load_torchscript, onnx_policy_metadata
from wbpose.io import check_output_path
from wbpose.robot import arm_and_body_geoms, dc_motor_limits
from wbpose.targets import (SAMPLER, SUITES, angle_between, format_per_move, heading, per_move, quat_mul, rotate,
                            rotate_inverse, sample_targets, transition_targets)
from wbpose.utils.stats import format_tail, percentiles, tail_shares, write_report

FALL_TILT_DEG = 60.0
"""A base tilted more than this at any control step is a fall, whatever touches the ground."""

DEFAULTS = {"policy": "", "targets": "", "num_targets": 10, "seed": 0, "hold_s": 4.0, "settle_s": 1.0,
            "viewer": False, "report": "", "mjcf": "", "episode_targets": -1, "integral_gain": -1.0, "progress_s": 15.0,
            "suite": "", "suite_moves": 12}
# episode_targets -1: the default episodes (a file's targets: one run); integral_gain -1: policy.json's
# gain. suite_moves is the suite's check (it goes with suite=).
BOUNDS = {"num_targets": COUNT, "seed": NON_NEGATIVE, "hold_s": POSITIVE, "settle_s": NON_NEGATIVE,
          "episode_targets": Bound(low=0, allow=(-1,)), "integral_gain": Bound(low=0, allow=(-1,)),
          "progress_s": NON_NEGATIVE}


# ----------------------------------------------------------------------------- the robot side
GROUND_DEFAULTS = {"friction": [1.0, 0.005, 0.0001], "condim": 3, "solref": [0.02, 1.0],
                   "solimp": [0.9, 0.95, 0.001, 0.5, 2.0], "margin": 0.0, "gap": 0.0, "priority": 0,
                   "contype": 1, "conaffinity": 0, "height_m": 0.0}
"""The ground a policy.json without a ``ground`` field gets: the plane the training simulation
has always added (wbpose.sim.model.add_ground, MuJoCo's default contact parameters)."""


def add_contract_ground(spec: mujoco.MjSpec, ground: dict) -> None:
    """policy.json's ``ground`` as a plane in the world body: its friction, condim, solref,
    solimp, margin, gap, priority and collision bits (a training terrain's too: deploy.py stands
    on flat ground), each field missing from the contract at ``GROUND_DEFAULTS``."""
    g = {**GROUND_DEFAULTS, **{k: v for k, v in ground.items() if k in GROUND_DEFAULTS and v is not None}}
    try:
        spec.worldbody.add_geom(
            name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[50, 50, 0.1], pos=[0.0, 0.0, float(g["height_m"])],
            friction=[float(x) for x in g["friction"]], condim=int(g["condim"]),
            solref=[float(x) for x in g["solref"]], solimp=[float(x) for x in g["solimp"]],
            margin=float(g["margin"]), gap=float(g["gap"]), priority=int(g["priority"]),
            contype=int(g["contype"]), conaffinity=int(g["conaffinity"]))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"policy.json's ground: {exc}") from None


SOLVER_OPTIONS = {"iterations": int, "ls_iterations": int, "noslip_iterations": int}
"""policy.json ``solver_options`` that deploy.py sets on the model beside the cone and impratio
(``contact_options``) and the timestep (``sim_dt``); the integrator and solver are the MJCF's."""


def apply_solver_options(mjm: mujoco.MjModel, options: dict) -> None:
    """Training's solver iterations and contact options from policy.json's ``solver_options``
    (where present; a contract without them keeps the MJCF's)."""
    try:
        for key, kind in SOLVER_OPTIONS.items():
            if options.get(key) is not None:
                setattr(mjm.opt, key, kind(options[key]))
        apply_contact_options(mjm, options.get("cone"), options.get("impratio"))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"policy.json's solver_options: {exc}") from None


class Robot:
    """C MuJoCo model of the robot on flat ground, read through its sensors."""

    def __init__(self, mjcf: Path, meta: dict):
        if not mjcf.is_file():
            raise ConfigError(f"robot file not found: {mjcf}")
        try:
            spec = mujoco.MjSpec.from_file(str(mjcf))
        except Exception as exc:
            raise ConfigError(f"could not compile robot file {mjcf}: {exc}") from None
        add_contract_ground(spec, meta.get("ground") or {})
        try:
            self.model = spec.compile()
        except Exception as exc:
            raise ConfigError(f"could not compile robot file {mjcf}: {exc}") from None
        self.model.opt.timestep = float(meta["sim_dt"])
        apply_solver_options(self.model, meta.get("solver_options") or {})
        try:  # the cone and impratio the policy was trained with, where not the MJCF's
            apply_contact_options(self.model, **(meta.get("contact_options") or {}))
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"policy.json's contact_options: {exc}") from None
        self.data = mujoco.MjData(self.model)
        m = self.model
        field = "joint_names"
        try:  # the policy's joints, drives, EE site and IMU sensors, by name
            self.joint_qpos = np.array([m.jnt_qposadr[m.joint(j).id] for j in meta["joint_names"]])
            field = "joint_names (the actuators of those names)"
            self.actuators = np.array([m.actuator(j).id for j in meta["joint_names"]])
            field = "ee_site"
            self.ee_site = m.site(meta.get("ee_site", "ee")).id
            field = "the IMU sensors"
            self.sensor = {name: (int(m.sensor_adr[m.sensor(name).id]), int(m.sensor_dim[m.sensor(name).id]))
                           for name in ("imu_quat", "imu_gyro", "imu_linvel")}
        except KeyError as exc:
            raise ConfigError(f"robot file {mjcf} does not fit the policy: {field}: {exc.args[0]}") from None
        sat = np.asarray(meta.get("motor_model", {}).get("saturation_effort") or [0.0], dtype=float)
        self.motors = np.nonzero(sat > 0)[0]  # joints (policy order) under the torque-speed line
        if len(self.motors):  # policy.json then also holds the joints' effort and velocity limits
            self._motor = tuple(np.asarray(x, dtype=float)[self.motors]
                                for x in (sat, meta["effort_limit"], meta["velocity_limit"]))
        self._motor_dofs = np.array([m.jnt_dofadr[m.joint(meta["joint_names"][i]).id] for i in self.motors], int)
        self._arm_geom, self._body_geom = arm_and_body_geoms(m, self.ee_site)
        # training's fall rule (policy.json ``fall``): these geoms on the ground end the episode
        limits = (meta.get("fall") or {}).get("ground_contact_n") or {}
        try:
            self._fall_limit = np.full(m.ngeom, np.inf)
            for name, limit in limits.items():
                self._fall_limit[m.geom(name).id] = float(limit)
        except KeyError as exc:
            raise ConfigError(f"robot file {mjcf} does not fit the policy: fall.ground_contact_n: {exc.args[0]}") from None
        self._ground = m.geom_bodyid == 0
        self._force = np.zeros(6)
        self.reset()

    def reset(self) -> None:
        """Back to the MJCF's ``home`` keyframe (standing at q_def)."""
        m = self.model
        key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
        if key >= 0:
            mujoco.mj_resetDataKeyframe(m, self.data, key)
        else:
            mujoco.mj_resetData(m, self.data)
        mujoco.mj_forward(m, self.data)

    def arm_touches_body(self) -> bool:
        """Whether an arm geom touches the trunk or a leg (or another arm link) now."""
        d = self.data
        if d.ncon == 0:
            return False
        g1, g2 = d.contact.geom1[:d.ncon], d.contact.geom2[:d.ncon]
        arm1, arm2 = self._arm_geom[g1], self._arm_geom[g2]
        return bool(np.any((arm1 & (self._body_geom[g2] | arm2)) | (arm2 & self._body_geom[g1])))

    def stand(self, q_def: np.ndarray, settle_s: float) -> None:
        """Hold the PD targets at q_def for ``settle_s`` seconds: how every episode starts."""
        self.data.ctrl[self.actuators] = q_def
        for _ in range(int(round(settle_s / self.model.opt.timestep))):
            self.step()

    def fell(self) -> bool:
        """Fallen now: a geom of policy.json's ``fall.ground_contact_n`` pressed on the ground (a
        world geom) harder than its threshold, as training's terminations rule it (the length of
        the geom's net contact force, normal and friction, summed over its contacts with the
        ground), or the base tilted past FALL_TILT_DEG (for a contract without the rule, and a
        robot on its side)."""
        if self.tilt_deg() > FALL_TILT_DEG:
            return True
        d = self.data
        net: dict[int, np.ndarray] = {}
        for i in range(d.ncon):
            g1, g2 = int(d.contact.geom1[i]), int(d.contact.geom2[i])
            robot_geom = g2 if self._ground[g1] else g1 if self._ground[g2] else -1
            if robot_geom >= 0 and np.isfinite(self._fall_limit[robot_geom]):
                mujoco.mj_contactForce(self.model, d, i, self._force)
                # the contact frame's rows are its normal and tangents: the force in the world frame
                world = d.contact.frame[i].reshape(3, 3).T @ self._force[:3]
                net[robot_geom] = net.get(robot_geom, 0.0) + world
        return any(float(np.linalg.norm(f)) > self._fall_limit[g] for g, f in net.items())

    def tilt_deg(self) -> float:
        """Angle between the base's z axis and the vertical."""
        w, x, y, z = self.data.qpos[3:7]
        return math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y)))))

    def step(self) -> None:
        """One physics substep, the DC-motor torque-speed line applied as the simulation does."""
        if len(self.motors):
            low, high = dc_motor_limits(self.data.qvel[self._motor_dofs], *self._motor)
            self.model.actuator_forcerange[self.actuators[self.motors]] = np.stack((low, high), -1)
        mujoco.mj_step(self.model, self.data)

    def read(self, name: str) -> np.ndarray:
        adr, dim = self.sensor[name]
        return self.data.sensordata[adr:adr + dim].copy()

    def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The state estimator's base pose (here: the simulator's)."""
        return self.data.qpos[0:3].copy(), self.data.qpos[3:7].copy()

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        q = np.empty(4)
        mujoco.mju_mat2Quat(q, self.data.site_xmat[self.ee_site])
        return self.data.site_xpos[self.ee_site].copy(), q


def rotation_difference_np(rep: str, q_cmd: np.ndarray, q_ee: np.ndarray) -> np.ndarray:
    """The pose command's rotation difference (w, x, y, z quaternions in the base frame):
    ``quaternion`` q_cmd * conj(q_ee) with w >= 0, ``euler`` the XYZ Euler angles of q_cmd minus
    those of q_ee (roll and yaw by atan2, pitch by asin; not wrapped), ``rot6d`` the first two
    columns of the rotation matrices, q_cmd's minus q_ee's."""
    if rep == "quaternion":
        dq = quat_mul(q_cmd, np.array([q_ee[0], -q_ee[1], -q_ee[2], -q_ee[3]]))
        return dq if dq[0] >= 0.0 else -dq
    if rep == "euler":
        def euler(q):
            w, x, y, z = q
            return np.array([math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
                             math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))),
                             math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))])
        return euler(q_cmd) - euler(q_ee)
    six = lambda q: np.concatenate([rotate(q, np.array([1.0, 0.0, 0.0])), rotate(q, np.array([0.0, 1.0, 0.0]))])  # noqa: E731
    return six(q_cmd) - six(q_ee)


class ObservationBuilder:
    """The policy input from sensors, term by term in policy.json's layout."""

    def __init__(self, meta: dict):
        self.layout = meta["observation"]["layout"]
        self.dim = int(meta["observation"]["dim"])
        self.q_def = np.asarray(meta["default_joint_pos"], dtype=float)
        self.keypoints_ee = np.asarray(meta["keypoints"]["offsets_ee"], dtype=float)
        self.representation = representation(meta)
        self.terms = {
            "projected_gravity": self._projected_gravity, "base_lin_vel": self._lin_vel,
            "base_ang_vel": self._ang_vel, "joint_pos": self._joint_pos, "last_action": self._last_action,
            "keypoint_error": self._keypoint_error, "pose_error": self._pose_error,
        }
        unknown = [row["name"] for row in self.layout if row["name"] not in self.terms]
        if unknown:
            raise ConfigError(f"policy.json names observation terms this deployment does not know: {unknown}")

    def keypoints_w(self, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
        return np.stack([pos + rotate(quat, k) for k in self.keypoints_ee])

    def _projected_gravity(self, robot, ctx):
        return rotate_inverse(robot.read("imu_quat"), np.array([0.0, 0.0, -1.0]))

    def _lin_vel(self, robot, ctx):
        return robot.read("imu_linvel")

    def _ang_vel(self, robot, ctx):
        return robot.read("imu_gyro")

    def _joint_pos(self, robot, ctx):
        return robot.data.qpos[robot.joint_qpos] - self.q_def

    def _last_action(self, robot, ctx):
        return ctx["last_action"]

    def _keypoint_error(self, robot, ctx):
        base_pos, base_quat = robot.base_pose()
        current = self.keypoints_w(*robot.ee_pose())
        return np.concatenate([rotate_inverse(base_quat, t - c) for t, c in zip(ctx["target_keypoints_w"], current)])

    def _pose_error(self, robot, ctx):
        """Position difference in the base frame, then the representation's rotation difference
        of the commanded and current orientations in the base frame."""
        _, base_quat = robot.base_pose()
        ee_pos, ee_quat = robot.ee_pose()
        target_pos, target_quat = ctx["target_pose_w"]
        base_conj = np.array([base_quat[0], *(-np.asarray(base_quat[1:]))])
        q_cmd, q_ee = quat_mul(base_conj, target_quat), quat_mul(base_conj, ee_quat)
        return np.concatenate([rotate_inverse(base_quat, target_pos - ee_pos),
                               rotation_difference_np(self.representation, q_cmd, q_ee)])

    def __call__(self, robot: Robot, last_action: np.ndarray, target_keypoints_w: np.ndarray,
                 target_pose_w: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        ctx = {"last_action": last_action, "target_keypoints_w": target_keypoints_w, "target_pose_w": target_pose_w}
        obs = np.zeros(self.dim)
        for row in self.layout:
            lo, hi = row["slice"]
            value = np.asarray(self.terms[row["name"]](robot, ctx))
            if row.get("clip") is not None:  # as the env's observation manager: clip, then scale
                value = np.clip(value, *row["clip"])
            obs[lo:hi] = value * float(row.get("scale", 1.0))
        return obs


class CommandIntegrator:
    """policy.json's ``command.integrator``: the integral term on the observed target keypoints
    (the task's command, mdp/commands.py, in numpy). ``gain`` replaces the file's when given."""

    def __init__(self, settings: dict, control_dt: float, gain: float | None = None):
        self.gain = float(settings.get("gain", 0.0) if gain is None else gain)
        if self.gain < 0.0:
            raise ConfigError(f"integral_gain must be >= 0, got {self.gain}")
        if self.gain > 0.0 and not {"start_s", "limit_m", "max_error_m"} <= settings.keys():
            raise ConfigError("policy.json has no command.integrator settings to run integral_gain with "
                              "(re-export it: python play.py checkpoint=<model_N.pt> export=true)")
        self.start_s = float(settings.get("start_s", 0.0))
        self.limit = float(settings.get("limit_m", 0.0))
        self.max_error = float(settings.get("max_error_m", 0.0))
        self.dt = control_dt
        self.offset: np.ndarray | float = 0.0

    def settings(self) -> dict | None:
        if self.gain == 0.0:
            return None
        return {"gain": self.gain, "start_s": self.start_s, "limit_m": self.limit, "max_error_m": self.max_error}

    def restart(self) -> None:
        self.offset = 0.0

    def observed(self, target_kp: np.ndarray) -> np.ndarray:
        return target_kp + self.offset

    def update(self, target_kp: np.ndarray, current_kp: np.ndarray, time_s: float) -> None:
        if time_s < self.start_s:
            return
        err = target_kp - current_kp
        on = np.linalg.norm(err, axis=1, keepdims=True) < self.max_error
        off = self.offset + self.gain * self.dt * on * err
        length = np.linalg.norm(off, axis=1, keepdims=True)
        self.offset = off * (self.limit / np.maximum(length, self.limit))


# ----------------------------------------------------------------------------- targets
QUAT_NORM_TOL = 1e-3
"""How far from 1 a target quaternion's norm may be (rounding in a written file); farther is refused."""


def load_targets(path: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    import yaml

    if not path.is_file():
        raise ConfigError(f"targets file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())  # JSON is YAML too
        if not isinstance(data, list) or not data:
            raise ValueError("not a non-empty list")
        out = [(np.asarray(t["pos"], dtype=float), np.asarray(t["quat"], dtype=float)) for t in data]
    except Exception as exc:
        raise ConfigError(f"malformed targets file {path}: expected a list of {{pos: [x, y, z], quat: [w, x, y, z]}} "
                          f"({exc})") from None
    for i, (pos, quat) in enumerate(out):
        if pos.shape != (3,) or quat.shape != (4,):
            raise ConfigError(f"malformed targets file {path}: every pos needs 3 numbers and every quat 4 "
                              f"(target {i}: pos {pos.tolist()}, quat {quat.tolist()})")
        for field, value in (("pos", pos), ("quat", quat)):
            if not np.isfinite(value).all():
                raise ConfigError(f"malformed targets file {path}: target {i}: {field} {value.tolist()} is not finite")
        norm = float(np.linalg.norm(quat))
        # a quaternion far from unit length is a wrong pose (or the order x, y, z, w), not one to normalise
        if abs(norm - 1.0) > QUAT_NORM_TOL:
            raise ConfigError(f"malformed targets file {path}: target {i}: quat {quat.tolist()} has norm {norm:.6g}; "
                              f"write a unit quaternion (w, x, y, z)")
    return [(p, q / np.linalg.norm(q)) for p, q in out]


# ----------------------------------------------------------------------------- the loop
# what deploy reads from policy.json (play.py export=true writes all of it)
METADATA_KEYS = {"robot": (), "sim_dt": (), "control_dt": (), "joint_names": (), "action_scale": (),
                 "default_joint_pos": (), "observation": ("layout", "dim"), "keypoints": ("offsets_ee",)}


def contract_source(policy_path: Path) -> str:
    """Where a policy's contract is read from, as messages name it."""
    if policy_path.suffix.lower() == ".onnx":
        return f"{policy_path}'s metadata"
    return str(policy_path.with_suffix(".json"))


def _check_metadata(meta: dict, policy_path: Path) -> None:
    command = meta.get("command")
    if "keypoints" not in meta and not (isinstance(command, dict) and "reward_window_s" in command):
        # not an older pose export that lacks fields (re-exporting mends that), another task's policy
        raise ConfigError(f"{contract_source(policy_path)} is of a policy of task {meta.get('task', '(not stated)')!r}: "
                          f"deploy.py runs pose-tracking policies (an end-effector pose command and its keypoints)")
    missing = []
    for key, inner in METADATA_KEYS.items():
        if key not in meta or inner and not isinstance(meta[key], dict):
            missing.append(key)
        else:
            missing += [f"{key}.{s}" for s in inner if s not in meta[key]]
    if missing:
        raise ConfigError(f"{contract_source(policy_path)} lacks {', '.join(missing)} "
                          f"(re-export it: python play.py checkpoint=<model_N.pt> export=true)")


ROTATION_WIDTHS = {"quaternion": 4, "euler": 3, "rot6d": 6}
"""The rotation part of ``pose_error`` per command representation (policy.json ``command.representation``)."""
OBSERVATION_WIDTHS = {"projected_gravity": lambda n, k, r: 3, "base_lin_vel": lambda n, k, r: 3,
                      "base_ang_vel": lambda n, k, r: 3, "joint_pos": lambda n, k, r: n,
                      "last_action": lambda n, k, r: n, "keypoint_error": lambda n, k, r: 3 * k,
                      "pose_error": lambda n, k, r: 3 + ROTATION_WIDTHS.get(r, 0)}
"""The width of each observation term ObservationBuilder knows, for n joints, k keypoints and
the command's representation r."""


def representation(meta: dict) -> str:
    """The command's representation policy.json states (``keypoints`` where it states none)."""
    rep = (meta.get("command") or {}).get("representation") or {}
    return rep.get("name", "keypoints") if isinstance(rep, dict) else str(rep)
PER_JOINT = ("default_joint_pos", "action_scale", "effort_limit", "velocity_limit", "pd_gains.stiffness",
             "pd_gains.damping", "motor_model.saturation_effort")
"""policy.json's lists with one number per joint (in joint_names' order), where present."""


def _field(meta: dict, dotted: str) -> Any:
    value = meta
    for part in dotted.split("."):
        if not isinstance(value, dict) or part not in value:
            return None
        value = value[part]
    return value


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def check_contract(meta: dict, policy_path: Path) -> None:
    """policy.json's sizes and observation layout, each against the others: one number per joint
    in every per-joint list, rates a control step can be stepped at, and a layout whose terms
    this deployment builds, at their widths, filling [0, observation.dim) once. A ConfigError
    names the file and the field."""
    where = contract_source(policy_path)
    names = meta["joint_names"]
    if not isinstance(names, list) or not names or not all(isinstance(j, str) for j in names):
        raise ConfigError(f"{where}: joint_names must be a non-empty list of joint names, got {names!r}")
    if len(set(names)) != len(names):
        twice = sorted({j for j in names if names.count(j) > 1})
        raise ConfigError(f"{where}: joint_names names a joint twice: {twice}")
    n = len(names)
    for key in PER_JOINT:
        value = _field(meta, key)
        if key in ("default_joint_pos", "action_scale") or value is not None:
            if not isinstance(value, list) or len(value) != n or not all(_is_number(x) for x in value):
                got = f"{len(value)} values" if isinstance(value, list) and len(value) != n else repr(value)
                raise ConfigError(f"{where}: {key} must be {n} finite numbers, one per joint of joint_names; "
                                  f"got {got}")
    clip = _field(meta, "actuation.action_clip")
    if clip is not None and not (isinstance(clip, list) and len(clip) == 2 and all(
            isinstance(b, list) and len(b) == n and all(isinstance(x, (int, float)) for x in b) for b in clip)):
        raise ConfigError(f"{where}: actuation.action_clip must be null or [low, high], {n} numbers each (one per "
                          f"joint of joint_names); got {clip!r}")
    if "num_actions" in meta and meta["num_actions"] != n:
        raise ConfigError(f"{where}: num_actions is {meta['num_actions']!r} but joint_names has {n} joints")
    sim_dt, control_dt = meta["sim_dt"], meta["control_dt"]
    if not (_is_number(sim_dt) and _is_number(control_dt) and 0 < sim_dt <= control_dt):
        raise ConfigError(f"{where}: sim_dt and control_dt must be numbers with 0 < sim_dt <= control_dt, "
                          f"got {sim_dt!r} and {control_dt!r}")
    decimation = round(control_dt / sim_dt)
    if abs(decimation * sim_dt - control_dt) > 1e-6 * control_dt:
        raise ConfigError(f"{where}: control_dt={control_dt} is not a whole number of sim_dt={sim_dt} steps")
    if meta.get("decimation", decimation) != decimation:
        raise ConfigError(f"{where}: decimation={meta['decimation']!r} but control_dt / sim_dt = {decimation}")
    offsets = np.asarray(meta["keypoints"]["offsets_ee"], dtype=object)
    if offsets.ndim != 2 or offsets.shape[1] != 3 or not all(_is_number(x) for x in offsets.flat):
        raise ConfigError(f"{where}: keypoints.offsets_ee must be a list of [x, y, z] offsets, got "
                          f"{meta['keypoints']['offsets_ee']!r}")
    dim, layout = meta["observation"]["dim"], meta["observation"]["layout"]
    if not isinstance(dim, int) or isinstance(dim, bool) or dim < 1:
        raise ConfigError(f"{where}: observation.dim must be a positive integer, got {dim!r}")
    if not isinstance(layout, list) or not all(isinstance(row, dict) and "name" in row for row in layout):
        raise ConfigError(f"{where}: observation.layout must be a list of terms, each with a name and a slice")
    filled = np.zeros(dim, dtype=int)
    for row in layout:
        name, span = row["name"], row.get("slice")
        if name not in OBSERVATION_WIDTHS:
            raise ConfigError(f"policy.json names observation terms this deployment does not know: {[name]}")
        if not (isinstance(span, list) and len(span) == 2 and all(isinstance(x, int) for x in span)
                and 0 <= span[0] < span[1] <= dim):
            raise ConfigError(f"{where}: observation.layout {name}: slice {span!r} is not [start, end) within "
                              f"observation.dim={dim}")
        rep = representation(meta)
        if name == "pose_error" and rep not in ROTATION_WIDTHS:
            raise ConfigError(f"{where}: observation.layout pose_error needs command.representation, one of "
                              f"{', '.join(ROTATION_WIDTHS)} (got {rep!r})")
        width = OBSERVATION_WIDTHS[name](n, len(offsets), rep)
        if span[1] - span[0] != width:
            raise ConfigError(f"{where}: observation.layout {name}: slice {span} holds {span[1] - span[0]} values; "
                              f"the term has {width} ({n} joints, {len(offsets)} keypoints)")
        if not _is_number(row.get("scale", 1.0)):
            raise ConfigError(f"{where}: observation.layout {name}: scale must be a finite number, "
                              f"got {row['scale']!r}")
        clip = row.get("clip")
        if clip is not None and not (isinstance(clip, list) and len(clip) == 2 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in clip) and clip[0] <= clip[1]):
            raise ConfigError(f"{where}: observation.layout {name}: clip must be null or [low, high], got {clip!r}")
        filled[span[0]:span[1]] += 1
    if (filled != 1).any():
        bad = np.flatnonzero(filled != 1)
        raise ConfigError(f"{where}: observation.layout does not fill observation.dim={dim} exactly once "
                          f"(entries {bad[0]}..{bad[-1]} are {'overlapped' if filled.max() > 1 else 'missing'})")


def check_policy_io(policy, meta: dict, policy_path: Path) -> None:
    """The TorchScript run once on a zero observation of policy.json's size: it must take it and
    give one action per joint."""
    import torch

    where = contract_source(policy_path)
    dim, n = int(meta["observation"]["dim"]), len(meta["joint_names"])
    try:
        with torch.no_grad():
            out = policy(torch.zeros(1, dim))
    except Exception as exc:
        reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"{where}: observation.dim={dim} does not fit {policy_path}'s input ({reason})") from None
    shape = tuple(getattr(out, "shape", ()))
    if shape != (1, n):
        raise ConfigError(f"{where}: {policy_path} gives actions of shape {shape} for one observation; joint_names "
                          f"has {n} joints")


def check_robot_fits(robot: "Robot", meta: dict, mjcf: Path) -> None:
    """Every joint of the policy a one-angle joint of the robot file, driven by the actuator of
    its name."""
    m = robot.model
    for name, act in zip(meta["joint_names"], robot.actuators):
        joint = m.joint(name)
        if int(joint.type[0]) not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            raise ConfigError(f"robot file {mjcf} does not fit the policy: joint_names' {name!r} is not a hinge "
                              f"or slide joint there")
        if m.actuator_trntype[act] != mujoco.mjtTrn.mjTRN_JOINT or m.actuator_trnid[act, 0] != joint.id:
            raise ConfigError(f"robot file {mjcf} does not fit the policy: its actuator {name!r} does not drive "
                              f"the joint {name!r}")


def load_policy(policy_path: Path) -> tuple[Any, dict]:
    """(policy, contract) of ``policy=``, each checked and then against the other, before the
    robot is built: a TorchScript file and policy.json beside it, or a policy.onnx alone (run
    through onnxruntime, its contract read from its metadata)."""
    check_policy_path(policy_path, "policy")
    if policy_path.suffix.lower() == ".onnx":
        meta = onnx_policy_metadata(policy_path)
        policy = OnnxPolicy(policy_path)
        _check_metadata(meta, policy_path)
        check_contract(meta, policy_path)
        check_policy_io(policy, meta, policy_path)
        return policy, meta
    # the pair first (a policy.json of another policy.pt names that), then the TorchScript, then
    # the metadata's presence: a text file named .pt is not a TorchScript, whether or not a json is there
    meta = load_policy_metadata(policy_path)
    policy = load_torchscript(policy_path, "policy")
    if not meta:
        load_policy_metadata(policy_path, required=True)  # says where it was looked for
    _check_metadata(meta, policy_path)
    check_contract(meta, policy_path)
    check_policy_io(policy, meta, policy_path)
    return policy, meta


def run(policy_path: Path, targets: list | None, num_targets: int, seed: int, hold_s: float, settle_s: float,
        viewer: bool, mjcf: str, episode_targets: int = -1, integral_gain: float | None = None,
        suite: str = "", suite_moves: int = 12, progress_s: float = 0.0) -> dict[str, Any]:
    import torch

    policy, meta = load_policy(policy_path)
    torch.set_num_threads(1)

    if not mjcf:
        from wbpose.robots import get  # the shipped robot files (no env, no managers)

        try:
            mjcf = str(get(meta["robot"]).mjcf)
        except KeyError as exc:
            raise ConfigError(f"{contract_source(policy_path)}: {exc.args[0]} (or pass mjcf=<robot.xml>)") from None
    robot = Robot(Path(mjcf), meta)
    check_robot_fits(robot, meta, Path(mjcf))
    build = ObservationBuilder(meta)
    decimation = int(round(float(meta["control_dt"]) / float(meta["sim_dt"])))
    control_dt = float(meta["control_dt"])
    integ = CommandIntegrator((meta.get("command") or {}).get("integrator") or {}, control_dt, integral_gain)
    scale = np.asarray(meta["action_scale"], dtype=float)
    q_def = np.asarray(meta["default_joint_pos"], dtype=float)
    clip = (meta.get("actuation") or {}).get("action_clip")
    clip = None if clip is None else np.asarray(clip, dtype=float)
    window_s = float(meta.get("command", {}).get("reward_window_s", 2.0))
    hold_steps = int(round(hold_s / float(meta["control_dt"])))
    window_steps = int(round(window_s / float(meta["control_dt"])))
    if hold_steps < 1:
        raise ConfigError(f"hold_s={hold_s} is shorter than one control step ({meta['control_dt']} s)")

    if episode_targets < 0:  # sampled targets: episodes as in training; a file's: one run
        cmd = meta.get("command", {})
        per_episode = float(cmd.get("episode_length_s", 0.0)) / float(cmd.get("resampling_time_s", 1.0))
        episode_targets = 0 if targets is not None else max(int(round(per_episode)), 0)
    labels = None
    if targets is None:  # above the ground as training's targets are: the standing base's height first
        robot.stand(q_def, settle_s)
        base_height = float(robot.base_pose()[0][2])
        robot.reset()
        if suite == "transitions":
            targets, labels = transition_targets(meta, suite_moves, seed, base_height)
            episode_targets = 2
        else:
            targets = sample_targets(meta, num_targets, seed, base_height)

    handle = _open_viewer(robot) if viewer else None
    action = np.zeros(len(q_def))
    latencies, records, falls = [], [], 0
    ran: list[int] = []  # the targets run: a fall ends its episode, whose later targets never come
    skip_until, after_fall = 0, False
    started = last_line = time.monotonic()
    for index, (pos_h, quat_h) in enumerate(targets):
        if index < skip_until:
            continue
        if index == 0 or after_fall or (episode_targets and index % episode_targets == 0):
            if index:
                robot.reset()
            action = np.zeros(len(q_def))
            robot.stand(q_def, settle_s)
            start_pos, start_quat = robot.base_pose()
            frame = heading(start_quat)
            after_fall = False
        target_pos = start_pos + rotate(frame, pos_h)
        target_quat = quat_mul(frame, quat_h)
        target_kp = build.keypoints_w(target_pos, target_quat)
        integ.restart()
        pos_err, rot_err, touching, fallen = [], [], 0, False
        for step in range(hold_steps):
            obs = build(robot, action, integ.observed(target_kp), (target_pos, target_quat))
            x = torch.as_tensor(obs, dtype=torch.float32)[None]
            t0 = time.perf_counter()
            with torch.no_grad():
                out = policy(x)
            latencies.append(time.perf_counter() - t0)
            action = out[0].numpy().astype(float)
            if clip is not None:  # training's clip on the policy output, before scaling
                action = np.clip(action, clip[0], clip[1])
            robot.data.ctrl[robot.actuators] = scale * action + q_def
            for _ in range(decimation):
                robot.step()
            if handle is not None:
                handle.sync()
            touching += robot.arm_touches_body()
            ee_pos, ee_quat = robot.ee_pose()
            if integ.gain > 0.0:
                integ.update(target_kp, build.keypoints_w(ee_pos, ee_quat), (step + 1) * control_dt)
            fallen = robot.fell()
            # the window's errors; a fall before the window: its error where the command ended
            if step >= hold_steps - window_steps or (fallen and not pos_err):
                pos_err.append(float(np.linalg.norm(ee_pos - target_pos)))
                rot_err.append(angle_between(ee_quat, target_quat))
            if fallen:
                break
        final_pos, final_rot = float(np.linalg.norm(ee_pos - target_pos)), angle_between(ee_quat, target_quat)
        records.append((float(np.mean(pos_err)), float(np.mean(rot_err)), final_pos, final_rot, fallen,
                        touching / (step + 1)))
        ran.append(index)
        if fallen:  # as in training: the episode ends, the robot stands again for the next one
            falls += 1
            after_fall = True
            if episode_targets:
                skip_until = (index // episode_targets + 1) * episode_targets
        if progress_s and time.monotonic() - last_line >= progress_s:
            last_line = time.monotonic()
            print(f"  {last_line - started:.0f} s: target {index + 1} of {len(targets)}, {falls} fallen", flush=True)
    if handle is not None:
        handle.close()
    lat = np.asarray(latencies[5:] or latencies) * 1e3
    deg = 180.0 / math.pi
    pos_cm, rot_deg = [100 * r[0] for r in records], [deg * r[1] for r in records]
    standing = [i for i, r in enumerate(records) if not r[4]]
    contact = [r[5] for r in records]
    return {
        "evaluation": "deploy", "policy": str(policy_path), "backend": f"mujoco {mujoco.__version__} (C, CPU)",
        "targets": len(records), "skipped_targets": len(targets) - len(records), "seed": seed,
        "episode_targets": episode_targets, "fallen_targets": falls, "fall_tilt_deg": FALL_TILT_DEG,
        "fall_rule": (meta.get("fall") or {}).get("ground_contact_n") or {},
        "hold_s": hold_s, "window_s": window_s, "integrator": integ.settings(),
        "position_error_window_cm": percentiles(pos_cm),
        "orientation_error_window_deg": percentiles(rot_deg),
        "position_error_final_cm": percentiles([100 * r[2] for r in records]),
        "orientation_error_final_deg": percentiles([deg * r[3] for r in records]),
        "position_tail": tail_shares(pos_cm),
        # a fallen target's error is where the arm lay on the ground: the figures without them too
        "not_fallen": {"targets": len(standing),
                       "position_error_window_cm": percentiles([pos_cm[i] for i in standing]),
                       "orientation_error_window_deg": percentiles([rot_deg[i] for i in standing]),
                       "position_tail": tail_shares([pos_cm[i] for i in standing])},
        # the share of control steps in which an arm link touches the trunk, a leg or the arm
        "arm_body_contact": {"mean_share": float(np.mean(contact)),
                             "targets_touching": int(sum(c > 0 for c in contact))},
        **({"suite": suite, "per_move": per_move([labels[i] for i in ran], pos_cm, rot_deg, [r[4] for r in records],
                                                 contact)} if labels else {}),
        "inference_latency_ms": {"mean": float(lat.mean()), "p99": float(np.percentile(lat, 99)),
                                 "calls": int(lat.size), "batch": 1, "threads": 1},
        # each target's errors, as play.py's per_command: one robot (world 0), the target's index as
        # its command, so that `python -m wbpose.tools.compare` pairs two policies' runs target by target
        "per_command": {"world": [0] * len(records), "command": ran,
                        "pos_window_cm": pos_cm, "rot_window_deg": rot_deg, "fallen": [r[4] for r in records],
                        "arm_body_contact_share": contact, **({"label": [labels[i] for i in ran]} if labels else {})},
    }


def _open_viewer(robot: Robot):
    from wbpose.apps.media import check_display

    check_display()
    import mujoco.viewer

    return mujoco.viewer.launch_passive(robot.model, robot.data)


def main(argv: list[str]) -> int:
    args = resolve(parse_overrides(argv), DEFAULTS, BOUNDS)
    if not args["policy"]:
        raise ConfigError("policy=<exported policy.pt> is required (play.py export=true writes one)")
    targets = load_targets(Path(args["targets"])) if args["targets"] else None
    if args["suite"] and (args["suite"] not in SUITES or targets is not None or args["suite_moves"] < 1):
        raise ConfigError(f"suite={args['suite']!r}: choose from {', '.join(SUITES)}, with suite_moves >= 1 and "
                          f"no targets= file" if args["suite"] in SUITES else
                          f"unknown suite {args['suite']!r}{closest(args['suite'], SUITES)}; choose from "
                          f"{', '.join(SUITES)}")
    report = (Path(args["report"]) if args["report"]
              else Path("logs/deploy") / (Path(args["policy"]).stem + "_report.json"))
    check_output_path(report, "report")  # the default place too: checked before the run, not after it
    result = run(Path(args["policy"]), targets, args["num_targets"], args["seed"], args["hold_s"], args["settle_s"],
                 args["viewer"], args["mjcf"], args["episode_targets"],
                 None if args["integral_gain"] == -1.0 else args["integral_gain"], args["suite"], args["suite_moves"],
                 args["progress_s"])
    skipped = f" (and {result['skipped_targets']} skipped after a fall)" if result["skipped_targets"] else ""
    print(f"policy {result['policy']}   backend {result['backend']}   targets {result['targets']}{skipped}   "
          f"fallen {result['fallen_targets']}")
    print(f"{'metric':<42}{'mean':>9}{'median':>9}{'p90':>9}")
    rows = [(key, result[key]) for key in ("position_error_window_cm", "orientation_error_window_deg",
                                           "position_error_final_cm", "orientation_error_final_deg")]
    rows += [(f"{key} (not fallen)", result["not_fallen"][key])
             for key in ("position_error_window_cm", "orientation_error_window_deg")]
    for key, s in rows:
        print(f"{key:<42}{s['mean']:>9.2f}{s['median']:>9.2f}{s['p90']:>9.2f}")
    print(f"window position error {format_tail(result['position_tail'])} of the targets; an arm link on the "
          f"body in {result['arm_body_contact']['targets_touching']} targets, "
          f"{100 * result['arm_body_contact']['mean_share']:.1f} % of the steps")
    if "per_move" in result:
        print(format_per_move(result["per_move"]))
    lat = result["inference_latency_ms"]
    print(f"inference latency (CPU, batch 1, 1 thread): mean {lat['mean']:.3f} ms, p99 {lat['p99']:.3f} ms")
    # what drew the targets, so that wbpose.tools.compare pairs only runs of the same ones (the seed
    # says which, when drawn)
    result["targets_from"] = args["targets"] or (f"suite {args['suite']}, {args['suite_moves']} per move"
                                                 if args["suite"] else SAMPLER)
    write_report(report, result)
    print(f"report written to {report}")
    return 0


if __name__ == "__main__":  # python -m wbpose.apps.deploy, as python deploy.py
    import sys

    from wbpose.cli import run as run_command

    sys.exit(run_command(main))

"""Exported policies: writing them, and the metadata that travels with them.

An export is three files in one folder: ``policy.pt`` (TorchScript, the observation normaliser
inside), ``policy.onnx`` and ``policy.json``. The JSON is the contract with whoever runs the
policy without wbpose (deploy.py, a robot-side integration): the joint order, q_def, action
scale and offset, PD gains, effort and velocity limits, the motor model, control and
simulation rates, the observation layout with each term defined in words, the command's
settings and keypoints, the contact options where the training had its own, the ground and
solver options training stepped with, the actuation (what the PD gains are, clips and
clamps), the episode start in training and in deploy.py, the fall rule, the payload, the
observation noise, the previous action's start value, the error metrics, the training's
action std, and the SHA-256 of the policy.pt it describes (docs/deployment.md, field by
field). ``python -m wbpose.tools.ship`` copies both files into policies/ with the
evaluation added.

``policy.onnx`` is one self-contained file (the weights inside, whatever exporter torch used) and
carries the contract too, in its ``metadata_props``: see ``onnx_metadata_props``.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import warnings
from pathlib import Path
from typing import Any

from wbpose.errors import ConfigError
from wbpose.io import atomic_path, file_sha256

# Fields of policy.json that policy.onnx does not carry: the checkpoint is a path on the
# training machine, meaningless to whoever holds only the .onnx.
ONNX_METADATA_OMITTED = ("checkpoint",)
ONNX_STRING_FIELDS = ("task", "robot", "mjcf", "ee_site", "imu_site", "action_offset", "action_to_target",
                      "policy_sha256")
"""policy.json's text fields: stored in the .onnx as they are, every other field JSON-encoded."""


@contextlib.contextmanager
def quiet_torchscript_deprecation():
    """Silence torch's DeprecationWarning for ``torch.jit.*`` inside the block, and only it.

    policy.pt is TorchScript by design (libtorch and deploy.py load it without Python model
    code); the warning asks for a migration we are not making, so on every export, play and
    ship it would only be noise. Anything else torch warns about still shows."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"`torch\.jit\.\w+` is deprecated", category=DeprecationWarning)
        yield


def load_policy_metadata(policy: str | Path, required: bool = False) -> dict:
    """The metadata an export writes beside its TorchScript policy, ``<stem>.json``
    (exported/policy.json, policies/<name>.json), parsed; ``{}`` when there is none and it is
    not ``required``.

    Policy and metadata are two files, each replaced atomically but not both at once: the
    metadata names its policy's ``policy_sha256``, and a policy file that does not match it (an
    export or ship stopped between the two, or one file copied without the other) is refused.
    """
    policy = Path(policy)
    path = policy.with_suffix(".json")
    if not path.is_file():
        if required:
            raise ConfigError(f"policy metadata not found: {path} (export writes it beside policy.pt)")
        return {}
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ConfigError(f"malformed policy metadata {path}: {exc}") from None
    if not isinstance(meta, dict):
        raise ConfigError(f"malformed policy metadata {path}: not a JSON object")
    expected = meta.get("policy_sha256")
    if expected is not None and policy.is_file() and file_sha256(policy) != expected:
        raise ConfigError(f"{path} describes another policy than {policy} (policy_sha256 differs): the two "
                          f"files must come from one export or ship; export or ship again")
    return meta


def check_policy_path(policy: str | Path, key: str = "policy") -> Path:
    """``policy`` as an exported TorchScript file to read: a file, and not its policy.json (the
    metadata, which is read from beside the .pt); else ConfigError naming ``key``."""
    policy = Path(policy)
    if policy.suffix.lower() == ".json":
        beside = policy.with_suffix(".pt")
        raise ConfigError(f"{key}={policy} is a policy's metadata, not the policy: pass the TorchScript file beside "
                          f"it ({beside}{'' if beside.is_file() else ', not found here'})")
    if policy.is_dir():
        raise ConfigError(f"{key}={policy} is a folder; pass the exported TorchScript file (a run's is "
                          f"<run>/exported/policy.pt; a run itself plays as checkpoint=<run>)")
    if not policy.is_file():
        raise ConfigError(f"{key} file not found: {policy}")
    return policy


def _is_checkpoint(path: Path) -> bool:
    """A file torch.save wrote (a zip with a data.pkl and no TorchScript constants): what rsl_rl's
    runner saves, given where an exported policy was expected."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as z:
            names = [n.split("/", 1)[-1] for n in z.namelist()]
    except (OSError, zipfile.BadZipFile):
        return False
    return "data.pkl" in names and "constants.pkl" not in names


def load_torchscript(policy: str | Path, key: str = "policy", map_location: str = "cpu"):
    """The TorchScript module of an exported policy, in eval mode; a file that is not one (a
    text file, a training checkpoint, a truncated copy) is a ConfigError naming ``key``."""
    import torch

    policy = check_policy_path(policy, key)
    try:
        with quiet_torchscript_deprecation():
            module = torch.jit.load(str(policy), map_location=map_location)
    except Exception as exc:
        # torch's first sentence says what is wrong; the rest is advice about corrupted checkpoints
        reason = str(exc).strip().split(". ")[0].splitlines()[0] if str(exc).strip() else type(exc).__name__
        hint = "; it is a training checkpoint: play or resume it with checkpoint=" if _is_checkpoint(policy) else ""
        raise ConfigError(f"{key}={policy}: not a TorchScript policy ({reason}){hint}") from None
    module.eval()
    return module


class OnnxPolicy:
    """An exported policy.onnx run through onnxruntime on the CPU, called as the TorchScript
    policy is: a (batch, observation) float tensor in, a (batch, actions) tensor out."""

    def __init__(self, path: Path, key: str = "policy"):
        from wbpose.extras import require

        require("onnxruntime", f"{key}={path} (an ONNX policy)")
        import onnxruntime

        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = options.inter_op_num_threads = 1  # batch 1: as on the robot's computer
        options.log_severity_level = 3  # its warnings about unused initialisers are not the user's concern
        try:
            self.runtime = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        except Exception as exc:
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ConfigError(f"{key}={path}: not an ONNX policy onnxruntime can run ({reason})") from None
        self.input = self.runtime.get_inputs()[0].name

    def __call__(self, obs):
        import numpy as np
        import torch

        out = self.runtime.run(None, {self.input: np.ascontiguousarray(obs.detach().cpu().numpy(), dtype=np.float32)})
        return torch.from_numpy(out[0])


def onnx_policy_metadata(path: str | Path, key: str = "policy") -> dict[str, Any]:
    """policy.json's fields as the .onnx carries them in its ``metadata_props``
    (``onnx_metadata_props``, decoded): the contract of a policy given as the .onnx alone."""
    import onnx

    try:
        model = onnx.load(str(path), load_external_data=False)
    except Exception as exc:
        raise ConfigError(f"{key}={path}: not an ONNX model ({type(exc).__name__})") from None
    meta: dict[str, Any] = {}
    for prop in model.metadata_props:
        if prop.key in ONNX_STRING_FIELDS:
            meta[prop.key] = prop.value
            continue
        try:
            meta[prop.key] = json.loads(prop.value)
        except json.JSONDecodeError:
            meta[prop.key] = prop.value  # a string field this version does not know of
    if not meta:
        raise ConfigError(f"{key}={path} carries no policy contract in its metadata (export it again with "
                          f"play.py export=true)")
    return meta


def onnx_metadata_props(metadata: dict[str, Any]) -> dict[str, str]:
    """The ``metadata_props`` policy.onnx carries: every field of policy.json (``metadata``, as
    written) but those in ``ONNX_METADATA_OMITTED``, under the same names, so that whoever has
    only the .onnx reads the same contract: task, robot, mjcf, ee_site, imu_site, joint_names,
    default_joint_pos, action_scale, action_offset, action_to_target, pd_gains, effort_limit,
    velocity_limit, motor_model, control_dt, sim_dt, decimation, observation (dim, layout,
    quaternion_convention, timing), num_actions, ground, solver_options, actuation,
    episode_start, payload, observation_noise, previous_action, and where the export has them
    contact_options, command, fall, keypoints, metrics, action_std and policy_sha256 (of the
    policy.pt exported with it).

    ONNX metadata values are strings: a string field is stored as it is, every other value
    (numbers, lists, objects, null) JSON-encoded."""
    return {key: value if isinstance(value, str) else json.dumps(value)
            for key, value in metadata.items() if key not in ONNX_METADATA_OMITTED}


def write_onnx(exported: Path, dest: Path, metadata: dict[str, Any]) -> None:
    """``dest``: the ONNX model torch exported to ``exported`` as one file, its weights inside
    and ``onnx_metadata_props(metadata)`` added, written atomically.

    torch's dynamo exporter (its default in recent releases) writes most weights to ``<name>.data``
    beside the model; a file moved away from it no longer loads. The actor is about a
    megabyte, far below protobuf's 2 GB limit, so the weights always fit inside."""
    import onnx

    model = onnx.load(str(exported), load_external_data=True)  # reads <name>.data beside it, if any
    props = {p.key: p.value for p in model.metadata_props}
    onnx.helper.set_model_props(model, {**props, **onnx_metadata_props(metadata)})
    onnx.checker.check_model(model)
    with atomic_path(dest) as tmp:
        onnx.save_model(model, str(tmp), save_as_external_data=False)


def export_policy(runner, env, out_dir: Path, metadata: dict[str, Any]) -> dict[str, Path]:
    """policy.pt (TorchScript, normalizer inside), policy.onnx and policy.json, atomically.

    Files are written into a temporary folder beside ``out_dir`` and moved in one by one, so
    an interrupted export leaves the previous files whole. policy.onnx holds its weights and
    policy.json's fields (``onnx_metadata_props``); policy.json stays the full contract.
    """
    from wbpose.rl import action_std  # torch and rsl_rl: not for load_policy_metadata's readers

    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out_dir.parent, prefix=".export."))
    try:
        with quiet_torchscript_deprecation():  # rsl_rl calls torch.jit.script
            runner.export_policy_to_jit(str(tmp), "policy.pt")
        std = action_std(runner.alg.actor)
        if std is not None:  # the policy runs deterministic; this is for fine-tuning from it
            metadata = {**metadata, "action_std": std}
        metadata = {**metadata, "policy_sha256": file_sha256(tmp / "policy.pt")}
        # torch's own folder, so that its external-data file cannot be taken for ours; torch's
        # legacy ONNX exporter traces with torch.jit
        with quiet_torchscript_deprecation():
            runner.export_policy_to_onnx(str(tmp / "torch_onnx"), "policy.onnx")
        write_onnx(tmp / "torch_onnx" / "policy.onnx", tmp / "policy.onnx", metadata)
        (tmp / "policy.json").write_text(json.dumps(metadata, indent=2) + "\n")
        written = {}
        for name in ("policy.pt", "policy.onnx", "policy.json"):
            os.replace(tmp / name, out_dir / name)
            written[name] = out_dir / name
        return written
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


REPRESENTATION_WORDS = {
    "keypoints": "the observation's keypoint_error term: for each keypoint, target minus current position in "
                 "the base frame",
    "quaternion": "the observation's pose_error term: R_base^T (p_target - p_ee), then q_c * conj(q_e) with its "
                  "w >= 0, where q_c = conj(q_base) * q_target and q_e = conj(q_base) * q_ee (w, x, y, z)",
    "euler": "the observation's pose_error term: R_base^T (p_target - p_ee), then euler(q_c) - euler(q_e), "
             "q_c = conj(q_base) * q_target, q_e = conj(q_base) * q_ee, euler = (roll, pitch, yaw) of "
             "R = Rz(yaw) Ry(pitch) Rx(roll): roll = atan2(2(wx + yz), 1 - 2(x^2 + y^2)), pitch = "
             "asin(2(wy - zx)), yaw = atan2(2(wz + xy), 1 - 2(y^2 + z^2)), not wrapped",
    "rot6d": "the observation's pose_error term: R_base^T (p_target - p_ee), then six(q_c) - six(q_e), "
             "q_c = conj(q_base) * q_target, q_e = conj(q_base) * q_ee, six(q) = the first two columns of "
             "q's rotation matrix (R e_x, then R e_y)",
}
"""policy.json's words for each command representation (``command.representation.rule``)."""


def fall_rule(env) -> dict[str, Any]:
    """Training's falls as policy.json states them (``{}`` when the task has no contact
    termination): the robot's geoms whose contact with the ground ends an episode, each with its
    force threshold (N), from the task's base_contact and knee_contact terminations."""
    from wbpose.apps.deploy import FALL_TILT_DEG  # numpy and MuJoCo only
    from wbpose.envs.mdp.terminations import base_contact, knee_contact

    groups = {base_contact: env.robot.base_geoms, knee_contact: env.robot.knee_geoms}
    limits: dict[str, float] = {}
    for term in env.cfg.terminations.values():
        for geom in groups.get(term.func, ()):
            limits[geom] = float((term.params or {}).get("threshold", 1.0))
    if not limits:
        return {}
    return {"ground_contact_n": limits,
            "rule": f"the episode ends (fallen) at the first control step in which one of these geoms presses on the "
                    "ground harder than its threshold (N): the length of the geom's net contact force with the "
                    "world body (normal and friction parts, summed over its contacts), as MuJoCo's contact sensor "
                    "gives it in the control step's last physics substep; the "
                    "robot is then reset and stands again: as at any episode start (episode_start), the previous "
                    "action is 0, a new command is drawn and the target frame taken anew, and the episode's later "
                    f"commands never come. deploy.py also counts a base tilted past {FALL_TILT_DEG:g} deg as a fall"}


def policy_metadata(env, task: str, checkpoint: Path | None) -> dict[str, Any]:
    """What a robot-side integration needs: joint order, q_def, scales, gains, rates, layout."""
    robot = env.robot
    am = env.action_manager
    cmd = env.command_manager.primary
    meta = {
        "task": task,
        "checkpoint": str(checkpoint) if checkpoint else None,
        "robot": robot.name,
        "mjcf": Path(robot.mjcf).name,
        "ee_site": robot.ee_site,
        "imu_site": robot.imu_site,
        "joint_names": list(am.joint_names),
        "default_joint_pos": [float(robot.default_pose[j]) for j in am.joint_names],
        "action_scale": [float(x) for x in am.scale.tolist()],
        "action_offset": "default_joint_pos",
        "action_to_target": "q_target = action_scale * action + default_joint_pos",
        "pd_gains": {"stiffness": list(robot.stiffness), "damping": list(robot.damping)},
        "effort_limit": list(robot.effort_limit),
        "velocity_limit": list(robot.velocity_limit),
        "motor_model": {
            "saturation_effort": list(robot.saturation_effort),
            "rule": "per substep, joints with saturation > 0: torque clipped to "
                    "[clip(sat*(-1 - v/velocity_limit), -effort, 0), clip(sat*(1 - v/velocity_limit), 0, effort)]",
        },
        "control_dt": env.step_dt,
        "sim_dt": env.sim.cfg.timestep,
        "decimation": env.sim.cfg.decimation,
        "observation": {
            "dim": int(env.obs_buf["policy"].shape[-1]),
            "layout": observation_layout(env),
            "quaternion_convention": "wxyz",
            "timing": "read at each control step after that step's physics (the state the previous action led to), "
                      "before the policy runs; every row is the term's value, clipped to its clip (null: none), "
                      "times its scale",
        },
        "num_actions": env.num_actions,
    }
    from wbpose.contacts import contact_options

    contacts = contact_options(env.cfg.sim)
    if contacts:  # trained on other contact options than the MJCF's: deploy.py and play.py use them too
        meta["contact_options"] = contacts
    meta.update(contract_fields(env, cmd, checkpoint))
    if cmd is not None and hasattr(cmd, "export_metadata"):  # a command that states its own settings
        meta["command"] = cmd.export_metadata()
    elif cmd is not None and hasattr(cmd, "sampler") and hasattr(cmd, "reward_window_s"):  # the pose command
        meta["command"] = {
            "resampling_time_s": cmd.resampling_time_s, "reward_window_s": cmd.reward_window_s,
            "episode_length_s": env.cfg.episode_length_s,
            "body_offset_xy": cmd.body_offset_xy, "body_offset_z": list(cmd.body_offset_z),
            "body_offset_rpy": cmd.body_offset_rpy, "min_height": cmd.min_height,
            "num_bins": cmd.sampler.num_bins,
            "target_frame": "heading frame of the base at the episode's start (yaw only, base position)",
        }
        if hasattr(cmd, "integrator"):
            meta["command"]["integrator"] = {**cmd.integrator(), "rule": cmd.INTEGRATOR_RULE, **INTEGRATOR_WORDS}
        if hasattr(cmd, "representation"):
            meta["command"]["representation"] = {"name": cmd.representation, "rule": REPRESENTATION_WORDS.get(
                cmd.representation, "")}
    elif cmd is not None:  # a command of its own that states nothing more: its class, to find its code by
        meta["command"] = {"term": f"{type(cmd).__module__}:{type(cmd).__qualname__}"}
    fall = fall_rule(env)
    if fall:
        meta["fall"] = fall
    if cmd is not None and hasattr(cmd, "keypoints_ee"):
        meta["keypoints"] = {
            "offsets_ee": cmd.keypoints_ee.cpu().tolist(),
            "frame": "end-effector site " + robot.ee_site,
            "command": "for each keypoint k: R_base^T (p_target_k - p_current_k), p_k = p_ee + R_ee offset_k "
                       "(p_target_k = p_target + R_target offset_k); observation.layout's keypoint_error says it "
                       "with the integrator's offset",
        }
    return meta


# ----------------------------------------------------------------------------- the contract in words
# policy.json is read by integrators who never see this code: each field below gives the values the
# training used, read from the env, its model and its config at export time, with a rule in plain
# words wherever the values alone leave a choice open.

def _enum_name(enum, value: int) -> str:
    """A MuJoCo enum value as the MJCF writes it: mjINT_IMPLICITFAST -> implicitfast."""
    return enum(int(value)).name.split("_", 1)[1].lower()


def _floats(values) -> list[float]:
    return [float(x) for x in values]


def ground_contract(env) -> dict[str, Any]:
    """The ground the training simulation added to the robot's MJCF (which has none): its geom's
    type and contact parameters as compiled, and how MuJoCo combines them with a robot geom's."""
    import mujoco
    import numpy as np

    from wbpose.sim.model import GROUND_CONTYPE

    m = env.sim.mjm
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == 0 and m.geom_contype[g] & GROUND_CONTYPE]
    if not geoms:
        return {}
    g = geoms[0]
    kind = _enum_name(mujoco.mjtGeom, m.geom_type[g])
    out = {
        "geom": m.geom(g).name,
        "type": kind,
        "height_m": float(m.geom_pos[g][2]) if kind == "plane" else None,
        "friction": _floats(m.geom_friction[g]),
        "condim": int(m.geom_condim[g]),
        "solref": _floats(m.geom_solref[g]),
        "solimp": _floats(m.geom_solimp[g]),
        "margin": float(m.geom_margin[g]),
        "gap": float(m.geom_gap[g]),
        "priority": int(m.geom_priority[g]),
        "contype": int(m.geom_contype[g]),
        "conaffinity": int(m.geom_conaffinity[g]),
        "rule": "add this geom to the MJCF's world body (the MJCF has no ground): a plane at height_m with "
                "normal +z, or the training terrain (hfield) whose deployment counterpart is such a plane; "
                "friction is (sliding, torsional, rolling). A robot geom's contact with it takes MuJoCo's "
                "combination of the two geoms' parameters (the larger condim, the larger of each friction value, "
                "solref and solimp mixed; robot_geoms_alike: every robot geom that touches the ground has these "
                "same friction, condim, solref and solimp, so the contact has them as they are) and is solved "
                "with solver_options",
    }
    robot = [r for r in range(m.ngeom) if m.geom_bodyid[r] != 0 and m.geom_conaffinity[r] & GROUND_CONTYPE]
    out["robot_geoms_alike"] = bool(robot) and all(
        np.allclose(getattr(m, f)[r], getattr(m, f)[g]) for r in robot
        for f in ("geom_friction", "geom_condim", "geom_solref", "geom_solimp"))
    if kind != "plane":
        out["training_terrain"] = f"{kind} of {len(geoms)} geom(s); deploy.py stands on a plane of these parameters"
    return out


def solver_options(env) -> dict[str, Any]:
    """The solver and contact options the training simulation stepped with (the MJCF's
    ``<option>`` with env.sim's settings applied), every time, whether or not they differ from
    the MJCF's."""
    import mujoco

    opt = env.sim.mjm.opt
    disabled = [name[len("mjDSBL_"):].lower() for name, flag in mujoco.mjtDisableBit.__members__.items()
                if name.startswith("mjDSBL_") and opt.disableflags & int(flag)]
    return {
        "timestep": float(opt.timestep),
        "integrator": _enum_name(mujoco.mjtIntegrator, opt.integrator),
        "solver": _enum_name(mujoco.mjtSolver, opt.solver),
        "cone": _enum_name(mujoco.mjtCone, opt.cone),
        "impratio": float(opt.impratio),
        "iterations": int(opt.iterations),
        "ls_iterations": int(opt.ls_iterations),
        "noslip_iterations": int(opt.noslip_iterations),
        "disabled": disabled,
        "rule": "the options training stepped with: the MJCF's <option> with contact_options (where present) "
                "in place of its cone and impratio; set all of them on the compiled model",
    }


def actuation_contract(env) -> dict[str, Any]:
    """How an action becomes joint torque in training: the action clip, the MJCF's position
    actuators (whose kp and kv are ``pd_gains``), their control-range clamp and force range."""
    import mujoco

    m, am = env.sim.mjm, env.action_manager
    acts = [m.actuator(j).id for j in am.joint_names]
    jnts = [m.actuator_trnid[a, 0] for a in acts]
    biastype = {_enum_name(mujoco.mjtBias, m.actuator_biastype[a]) for a in acts}
    clamped = not opt_disabled(m, mujoco.mjtDisableBit.mjDSBL_CLAMPCTRL)
    lo, hi = am.clip_lo.tolist(), am.clip_hi.tolist()
    clip = None if all(x == float("-inf") for x in lo) and all(x == float("inf") for x in hi) else [lo, hi]
    integrator = _enum_name(mujoco.mjtIntegrator, m.opt.integrator)
    return {
        "pd": "mjcf_position_actuators" if biastype == {"affine"} else "mjcf_actuators",
        "kp": _floats(m.actuator_gainprm[acts, 0]),
        "kv": _floats(-m.actuator_biasprm[acts, 2]),
        "action_clip": clip,
        "ctrl_range": [_floats(m.actuator_ctrlrange[a]) if m.actuator_ctrllimited[a] and clamped else None
                       for a in acts],
        "force_range": [_floats(m.actuator_forcerange[a]) if m.actuator_forcelimited[a] else None for a in acts],
        "joint_damping": _floats(m.dof_damping[[m.jnt_dofadr[j] for j in jnts]]),
        "joint_armature": _floats(m.dof_armature[[m.jnt_dofadr[j] for j in jnts]]),
        "damping_implicit": integrator in ("implicit", "implicitfast"),
        "rule": "pd_gains ARE the MJCF's <position> actuators (kp = stiffness, kv = damping): write q* to their "
                "ctrl and add no PD of your own on top, or the gains count twice. Per control step: "
                "a = policy output, clipped to action_clip (null: not clipped) before scaling; q* = action_scale "
                "* a + default_joint_pos; MuJoCo then clamps q* to ctrl_range (null: no clamp) and at every "
                f"substep applies tau = kp (q* - q) - kv qdot (target velocity 0), clipped to force_range and to "
                f"the motor_model's torque-speed line. kv, joint_damping and joint_armature are the MJCF's; "
                f"damping_implicit: the {integrator} integrator treats the kv and joint damping terms implicitly, "
                f"so on hardware the drive's D gain is kv on the measured joint velocity. last_action observes "
                f"the clipped a, not the clamped q*",
    }


def opt_disabled(m, bit) -> bool:
    return bool(m.opt.disableflags & int(bit))


def training_events(env, checkpoint: Path | None) -> tuple[list[dict[str, Any]], str]:
    """The event terms training ran, with where they were read: the run's ``params/env.yaml``
    beside the checkpoint when there is one (an evaluation env, which exports, leaves out the
    training-only terms and may change a payload range), else the export env's config. Each:
    name, func (the term's class or function name), mode, params, interval_range_s."""
    params_file = Path(checkpoint).parent / "params" / "env.yaml" if checkpoint else None
    if params_file is not None and params_file.is_file():
        from wbpose.io import load_yaml

        try:
            events = (load_yaml(params_file) or {}).get("events") or {}
        except Exception:
            events = None
        if isinstance(events, dict):
            out = []
            for name, term in events.items():
                if not isinstance(term, dict):
                    continue  # a term switched off (null)
                path = str(term.get("func", ""))
                out.append({"name": name, "func": path.rsplit(":", 1)[-1], "callable": _resolve(path),
                            "mode": term.get("mode", "reset"), "params": dict(term.get("params") or {}),
                            "interval_range_s": list(term.get("interval_range_s") or [])})
            return out, f"the run's {params_file.parent.name}/{params_file.name}"
    out = [{"name": name, "func": getattr(term.func, "__name__", str(term.func)), "callable": term.func,
            "mode": term.mode, "params": dict(term.params or {}),
            "interval_range_s": list(term.interval_range_s or [])}
           for name, term in env.cfg.events.items() if term is not None]
    return out, "the export's env config"


def _resolve(path: str):
    """The function or class a run's env.yaml names as ``module:name``; None if it does not import."""
    import importlib

    module, _, name = path.partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError, ValueError):
        return None


def _param(term: dict[str, Any], key: str) -> Any:
    """A term's parameter: the config's value, else the default of the term's own signature."""
    from wbpose.config import param_default

    if key in term["params"]:
        return term["params"][key]
    func = term.get("callable")
    return None if func is None else param_default(func, key)


def _describe_reset(term: dict[str, Any], env) -> str:
    p, func = term["params"], term["func"]
    if func == "reset_to_default":
        noise = float(_param(term, "joint_pos_noise") or 0.0)
        return ("standing at q_def: the MJCF's home keyframe qpos (base at height "
                f"{float(env.sim.home_qpos[2]):g} m over the cell's ground, yaw 0), joints at default_joint_pos"
                + (f" + U[-{noise:g}, {noise:g}] rad each" if noise else "") + ", every velocity 0")
    if func == "ResetFromDataset":
        if _param(term, "source") == "file":
            return f"a state drawn from the dataset file {p.get('path')!r} (another controller's), every velocity 0"
        return ("a state drawn from a set settled before training: robots spawned at q_def just above random "
                f"spots of every terrain cell (random yaw) held their PD targets at default_joint_pos for "
                f"{_param(term, 'duration_s')} s, and those tilted less than {_param(term, 'max_tilt_deg')} deg "
                f"were kept; the episode starts at its base pose and joint angles with every velocity 0")
    if func == "RandomArmStart":
        return (f"in a {_param(term, 'probability')} share of the training episodes the arm joints then start "
                f"at a stored collision-free workspace configuration instead of the state above (training only)")
    return f"{func} with {p}"


def episode_start(env, events: list[dict[str, Any]], source: str) -> dict[str, Any]:
    """What state an episode starts in, in training and in deploy.py, and when the target frame is
    taken in each."""
    from wbpose.apps.deploy import DEFAULTS as DEPLOY_DEFAULTS  # numpy and MuJoCo only

    resets = [e for e in events if e["mode"] == "reset"]
    settle_s = float(DEPLOY_DEFAULTS["settle_s"])
    return {
        "training": {
            "reset": [{"term": e["name"], "func": e["func"], "params": _jsonable(e["params"]),
                       "state": _describe_reset(e, env)} for e in resets],
            "settling": "none inside the episode: its first control step runs from the reset state",
            "target_frame": "taken at the reset state, before the first control step",
            "source": source,
        },
        "deploy": {
            "reset": "the MJCF's home keyframe (standing at q_def, every velocity 0)",
            "settle_s": settle_s,
            "settling": f"PD targets held at default_joint_pos for settle_s ({settle_s:g} s by default; deploy.py "
                        f"settle_s=) before the first control step",
            "target_frame": "taken after settling, from the settled base",
        },
        "previous_action": "0 for every joint at an episode start, in both",
        "rule": "an episode starts in training's reset state with the previous action 0; its commands' targets are "
                "placed in the heading frame (yaw only, base position) of the base taken then. deploy.py stands the "
                "robot first and takes the frame from the settled base: on flat ground that is training's state "
                "after settle_s of standing, not the keyframe's",
    }


def _jsonable(params: dict[str, Any]) -> dict[str, Any]:
    """A term's parameters as JSON holds them (tuples as lists, anything else as its text)."""
    return json.loads(json.dumps(params, default=str))


def payload_contract(env, events: list[dict[str, Any]]) -> dict[str, Any]:
    """The end-effector payload of training (the RandomizeEEMass event): its body and range."""
    ee = env.robot.ee_body
    mass = float(env.sim.mjm.body_mass[env.sim.mjm.body(ee).id])
    terms = [e for e in events if e["func"] == "RandomizeEEMass"]
    if not terms:
        return {"body": ee, "mjcf_mass_kg": mass, "added_mass_range_kg": None,
                "rule": "no payload in training"}
    lo, hi = (float(x) for x in _param(terms[0], "mass_range"))
    return {"body": ee, "mjcf_mass_kg": mass, "added_mass_range_kg": [lo, hi],
            "rule": f"training: at start-up each world's body {ee} got U[{lo:g}, {hi:g}] kg added to its MJCF mass, "
                    f"kept for the whole run, its inertia scaled by the mass ratio and its centre of mass where the "
                    f"MJCF has it; deploy.py adds none (the MJCF's mass), a robot carries its real payload"}


OBSERVATION_DEFINITIONS = {
    "projected_gravity": "R_base^T (0, 0, -1): the unit gravity direction in the frame of body {base} (R_base from "
                         "the free joint's qpos[3:7], w x y z){imu_quat}",
    "base_lin_vel": "R_base^T v: v the world linear velocity of the origin of body {base} (the free joint's "
                    "qvel[0:3]), expressed in the frame of body {base}{imu_linvel}",
    "base_ang_vel": "the angular velocity of body {base} expressed in its own frame (the free joint's "
                    "qvel[3:6]){imu_gyro}",
    "joint_pos_rel": "q_j - default_joint_pos_j for each joint j of joint_names, in that order (rad)",
    "last_action": "the previous control step's policy output a after action_clip, before action_scale (not the "
                   "PD target); 0 for every joint at an episode start",
    "keypoint_error": "for each keypoint k of keypoints.offsets_ee in order: R_base^T (p_target_k + offset_k - p_k), "
                      "x y z; p_k = p_ee + R_ee o_k with p_ee, R_ee the world position and orientation of site "
                      "{ee}; p_target_k = p_target + R_target o_k; offset_k the command integrator's (0 while its "
                      "gain is 0); R_base as above",
}


def _imu_equivalence(env) -> dict[str, str]:
    """Where the IMU site's sensors read what the base terms observe: the site at the base's
    origin with the base's orientation; the sensors' names from the MJCF."""
    import mujoco
    import numpy as np

    m, robot = env.sim.mjm, env.robot
    site = m.site(robot.imu_site)
    at_origin = (int(site.bodyid[0]) == env.sim.base_body_id and np.allclose(site.pos, 0.0)
                 and np.allclose(site.quat, [1.0, 0.0, 0.0, 0.0]))
    sensors = {}
    for s in range(m.nsensor):
        if m.sensor_objtype[s] == mujoco.mjtObj.mjOBJ_SITE and m.sensor_objid[s] == site.id:
            sensors[_enum_name(mujoco.mjtSensor, m.sensor_type[s])] = m.sensor(s).name
    out = {"imu_quat": "", "imu_linvel": "", "imu_gyro": ""}
    if not at_origin:
        return out
    for key, kind, how in (("imu_quat", "framequat", "its rotation"), ("imu_linvel", "velocimeter", "it"),
                           ("imu_gyro", "gyro", "it")):
        if kind in sensors:
            out[key] = (f"; site {robot.imu_site} sits at that origin with that orientation, so {how} is what its "
                        f"{kind} sensor {sensors[kind]} reads")
    return out


def observation_layout(env) -> list[dict[str, Any]]:
    """The policy group's layout with each term's clip and its definition in words."""
    rows = env.observation_manager.layout("policy")
    terms = env.observation_manager.groups["policy"]
    words = {"base": env.robot.base_body, "ee": env.robot.ee_site, **_imu_equivalence(env)}
    for row in rows:
        term = terms[row["name"]]
        clip = term.cfg.clip
        row["clip"] = None if clip is None else [float(clip[0]), float(clip[1])]
        func = getattr(term.cfg.func, "__name__", "")
        if func in OBSERVATION_DEFINITIONS:
            row["definition"] = OBSERVATION_DEFINITIONS[func].format(**words)
        else:
            doc = (getattr(term.cfg.func, "__doc__", None) or "").strip().split("\n\n")[0]
            row["definition"] = " ".join(doc.split()) or func
    return rows


def metrics_contract(cmd, control_dt: float) -> dict[str, Any]:
    """How training (and play.py, deploy.py) measure the tracking errors."""
    steps = int(round(cmd.reward_window_s / control_dt))
    return {
        "position_error": "|p_ee - p_target| (m): p_ee the world position of the end-effector site's origin",
        "orientation_error": "the rotation angle of q_ee * conj(q_target), 2 atan2(|(x, y, z)|, |w|) (rad): q_ee the "
                             "site's world orientation, q_target the target's (w x y z)",
        "window": f"the mean of each error over a command's control steps whose time into the command, read after "
                  f"the step's physics, exceeds resampling_time_s - reward_window_s: its last {steps} control steps "
                  f"(reward_window_s / control_dt); deploy.py: the last {steps} steps of each held target",
        "final": "the value at the command's last control step",
        "window_steps": steps,
    }


INTEGRATOR_WORDS = {
    "norm": "the Euclidean length of each keypoint's 3-vector (one per keypoint, not per axis), both in the "
            "|p_target_k - p_current_k| < max_error_m test and in the limit_m cap",
    "first_step": "a command's offsets are 0 for its first observation; the update of control step n of the command "
                  "(n = 1, 2, ...) runs after that step's physics and before its observation, with t = n * "
                  "control_dt, and acts when t >= start_s; p_current_k are the keypoints after that step's physics",
}


def contract_fields(env, cmd, checkpoint: Path | None) -> dict[str, Any]:
    """policy.json's fields that say in words what the values alone leave open: the ground and
    solver options, the actuation, the episode start, the payload, the observation's noise and
    previous action, and the error metrics."""
    events, source = training_events(env, checkpoint)
    layout = env.observation_manager.layout("policy")
    fields: dict[str, Any] = {
        "ground": ground_contract(env),
        "solver_options": solver_options(env),
        "actuation": actuation_contract(env),
        "episode_start": episode_start(env, events, source),
        "payload": payload_contract(env, events),
        "observation_noise": {
            "deployment": "none: build the observation without noise",
            "training_half_width": {row["name"]: row["noise"] for row in layout},
            "rule": "training only (the actor's observations, not evaluations): each value got U[-w, w] added, w its "
                    "term's half-width, after the term's clip and scale",
        },
        "previous_action": {
            "initial": [0.0] * env.num_actions,
            "rule": "last_action at an episode start (and after a fall, which ends one) is 0 for every joint; "
                    "afterwards the previous control step's clipped policy output",
        },
    }
    if cmd is not None and hasattr(cmd, "reward_window_s"):
        fields["metrics"] = metrics_contract(cmd, env.step_dt)
    return fields

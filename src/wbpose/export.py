"""Exported policies: writing them, and the metadata that travels with them.

An export is three files in one folder: ``policy.pt`` (TorchScript, the observation normaliser
inside), ``policy.onnx`` and ``policy.json``. The JSON is the contract with whoever runs the
policy without wbpose (deploy.py, a robot-side integration): the joint order, q_def, action
scale and offset, PD gains, effort and velocity limits, the motor model, control and
simulation rates, the observation layout, the command's settings and keypoints, the contact
options where the training had its own, the training's action std, and the SHA-256 of the
policy.pt it describes. ``python -m wbpose.tools.ship`` copies both files into policies/ with the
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
    if not policy.is_file():
        raise ConfigError(f"{key} file not found: {policy}")
    return policy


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
        raise ConfigError(f"{key}={policy}: not a TorchScript policy ({reason})") from None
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
            self.session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        except Exception as exc:
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ConfigError(f"{key}={path}: not an ONNX policy onnxruntime can run ({reason})") from None
        self.input = self.session.get_inputs()[0].name

    def __call__(self, obs):
        import numpy as np
        import torch

        out = self.session.run(None, {self.input: np.ascontiguousarray(obs.detach().cpu().numpy(), dtype=np.float32)})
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
    quaternion_convention), num_actions, and where the export has them contact_options,
    command, keypoints, action_std and policy_sha256 (of the policy.pt exported with it).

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


def fall_rule(env) -> dict[str, Any]:
    """Training's falls as policy.json states them (``{}`` when the task has no contact
    termination): the robot's geoms whose contact with the ground ends an episode, each with its
    force threshold (N), from the task's base_contact and knee_contact terminations."""
    from wbpose.envs.mdp.terminations import base_contact, knee_contact

    groups = {base_contact: env.robot.base_geoms, knee_contact: env.robot.knee_geoms}
    limits: dict[str, float] = {}
    for term in env.cfg.terminations.values():
        for geom in groups.get(term.func, ()):
            limits[geom] = float((term.params or {}).get("threshold", 1.0))
    if not limits:
        return {}
    return {"ground_contact_n": limits,
            "rule": "the episode ends (fallen) at the first control step in which one of these geoms presses on the "
                    "ground with a normal force above its threshold (N); the robot is then reset and stands again"}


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
            "layout": env.observation_manager.layout("policy"),
            "quaternion_convention": "wxyz",
        },
        "num_actions": env.num_actions,
    }
    from wbpose.contacts import contact_options

    contacts = contact_options(env.cfg.sim)
    if contacts:  # trained on other contact options than the MJCF's: deploy.py and play.py use them too
        meta["contact_options"] = contacts
    if cmd is not None and hasattr(cmd, "export_metadata"):  # a command that states its own settings
        meta["command"] = cmd.export_metadata()
    elif cmd is not None and hasattr(cmd, "resampling_time_s"):
        meta["command"] = {
            "resampling_time_s": cmd.resampling_time_s, "reward_window_s": cmd.reward_window_s,
            "episode_length_s": env.cfg.episode_length_s,
            "body_offset_xy": cmd.body_offset_xy, "body_offset_z": list(cmd.body_offset_z),
            "body_offset_rpy": cmd.body_offset_rpy, "min_height": cmd.min_height,
            "num_bins": cmd.sampler.num_bins,
            "target_frame": "heading frame of the base at the episode's start (yaw only, base position)",
        }
        if hasattr(cmd, "integrator"):
            meta["command"]["integrator"] = {**cmd.integrator(), "rule": cmd.INTEGRATOR_RULE}
    fall = fall_rule(env)
    if fall:
        meta["fall"] = fall
    if cmd is not None and hasattr(cmd, "keypoints_ee"):
        meta["keypoints"] = {
            "offsets_ee": cmd.keypoints_ee.cpu().tolist(),
            "frame": "end-effector site " + robot.ee_site,
            "command": "for each keypoint k: R_base^T (p_target_k - p_current_k), p_k = p_ee + R_ee offset_k",
        }
    return meta

"""export_policy on a small rsl_rl actor, no simulation: policy.onnx is one loadable file that
carries policy.json's fields and computes what policy.pt computes."""

import functools
import json
import warnings
from types import SimpleNamespace

import numpy as np
import onnx
import pytest
import torch
from rsl_rl.models import MLPModel
from rsl_rl.runners.on_policy_runner import OnPolicyRunner
from tensordict import TensorDict

from wbpose.export import ONNX_METADATA_OMITTED, export_policy, load_torchscript

OBS, ACTIONS = 9, 4

METADATA = {  # the shape of policy_metadata's output, small
    "task": "pose_tracking_flat",
    "checkpoint": "/somewhere/on/the/training/machine/model_1.pt",
    "robot": "alma",
    "joint_names": ["LF_HAA", "LF_HFE", "LF_KFE", "WRIST_2"],
    "default_joint_pos": [0.0, 0.4, -0.8, 0.0],
    "action_scale": [0.25, 0.25, 0.25, 0.5],
    "action_offset": "default_joint_pos",
    "pd_gains": {"stiffness": [40.0] * 4, "damping": [2.0] * 4},
    "control_dt": 0.02,
    "decimation": 4,
    "observation": {"dim": OBS, "layout": [{"name": "base_ang_vel", "slice": [0, 3]},
                                           {"name": "joint_pos", "slice": [3, 9]}],
                    "quaternion_convention": "wxyz"},
    "num_actions": ACTIONS,
    "command": None,
}


class _Runner:
    """What export_policy uses of an OnPolicyRunner: its export methods and alg's actor."""

    export_policy_to_jit = OnPolicyRunner.export_policy_to_jit
    export_policy_to_onnx = OnPolicyRunner.export_policy_to_onnx

    def __init__(self, actor):
        self.alg = SimpleNamespace(actor=actor, get_policy=lambda: actor)


@pytest.fixture(scope="module", params=["dynamo", "legacy"])
def exported(request, tmp_path_factory):
    """An export through each of torch's ONNX exporters: the dynamo one (torch's default, which
    puts the weights in an external-data file) and the TorchScript-based one."""
    torch.manual_seed(0)
    obs = TensorDict({"policy": torch.zeros(2, OBS), "critic": torch.zeros(2, OBS)}, batch_size=[2])
    actor = MLPModel(obs, {"actor": ["policy"], "critic": ["critic"]}, "actor", ACTIONS, hidden_dims=[32, 16],
                     activation="elu", obs_normalization=True,
                     distribution_cfg={"class_name": "GaussianDistribution", "init_std": 0.7})
    # a normaliser away from identity, so that leaving it out of either file shows
    actor.obs_normalizer._mean.copy_(torch.randn(1, OBS))
    actor.obs_normalizer._std.copy_(torch.rand(1, OBS) + 0.5)
    actor.eval()
    out = tmp_path_factory.mktemp("run") / "exported"
    with warnings.catch_warnings(record=True) as caught, pytest.MonkeyPatch.context() as mp:
        warnings.simplefilter("always")
        if request.param == "legacy":
            mp.setattr(torch.onnx, "export", functools.partial(torch.onnx.export, dynamo=False))
        written = export_policy(_Runner(actor), None, out, dict(METADATA))
    return out, written, caught


def test_onnx_is_one_checked_file_and_nothing_else_is_left(exported):
    out, written, _ = exported
    assert sorted(p.name for p in out.iterdir()) == ["policy.json", "policy.onnx", "policy.pt"]
    assert not list(out.parent.glob(".export.*"))  # the temporary folder is gone
    path = written["policy.onnx"]
    onnx.checker.check_model(str(path), full_check=True)
    model = onnx.load(str(path), load_external_data=False)  # nothing left to fetch from beside it
    assert model.graph.initializer
    assert all(t.data_location == onnx.TensorProto.DEFAULT and not t.external_data for t in model.graph.initializer)


def test_onnx_metadata_is_policy_json_fields(exported):
    out, written, _ = exported
    meta = json.loads((out / "policy.json").read_text())
    props = {p.key: p.value for p in onnx.load(str(written["policy.onnx"])).metadata_props}
    expected = {k for k in meta if k not in ONNX_METADATA_OMITTED}
    assert expected <= set(props) and "checkpoint" not in props
    assert {"action_std", "policy_sha256", "joint_names", "default_joint_pos", "observation"} <= expected
    for key in expected:
        value = props[key] if isinstance(meta[key], str) else json.loads(props[key])
        assert value == meta[key], key
    assert props["task"] == "pose_tracking_flat" and json.loads(props["control_dt"]) == 0.02


def _onnx_runner(path):
    """x -> actions of the ONNX model: onnxruntime where installed, onnx's reference evaluator else."""
    try:
        import onnxruntime
    except ImportError:
        from onnx.reference import ReferenceEvaluator

        ref = ReferenceEvaluator(str(path))
        return lambda x: ref.run(None, {"obs": x})[0]
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return lambda x: session.run(None, {"obs": x})[0]


def test_onnx_computes_what_the_torchscript_computes(exported):
    _, written, _ = exported
    jit = load_torchscript(written["policy.pt"])
    run_onnx = _onnx_runner(written["policy.onnx"])
    rng = np.random.default_rng(0)
    for _ in range(4):
        x = rng.normal(size=(1, OBS)).astype(np.float32)  # the exported graph's batch is 1
        with torch.no_grad():
            want = jit(torch.from_numpy(x)).numpy()
        np.testing.assert_allclose(run_onnx(x), want, atol=1e-5, rtol=1e-5)


def test_export_and_load_say_nothing_about_torch_jit_deprecation(exported):
    _, written, caught = exported
    with warnings.catch_warnings(record=True) as loading:
        warnings.simplefilter("always")
        load_torchscript(written["policy.pt"])
    jit_warnings = [w for w in [*caught, *loading] if "torch.jit" in str(w.message)]
    assert not jit_warnings, [str(w.message) for w in jit_warnings]

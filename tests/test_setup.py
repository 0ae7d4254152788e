"""What the machine and the installation give a run: the device it falls back to, the code state
its folder records, and tasks and robots that other installed packages register."""

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

from conftest import Built, run_script

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "policies" / "pose_tracking_alma.pt"
NOTE = "note: no CUDA GPU found, running on the CPU (device=cpu chooses it without this note)"
TRAIN = ["wbpose.apps.train", "task=pose_tracking_flat", "num_envs=2"]
PLAY = ["wbpose.apps.play", f"policy={SHIPPED}", "task=pose_tracking_flat", "num_envs=2"]


# ----------------------------------------------------------------------------- the device
@pytest.fixture
def no_gpu(monkeypatch):
    monkeypatch.setattr("warp.is_cuda_available", lambda: False)


@pytest.mark.parametrize("command", [TRAIN, PLAY], ids=["train", "play"])
def test_a_run_that_falls_back_to_the_cpu_says_so_once(cli, capsys, no_gpu, command):
    with pytest.raises(Built):
        cli(*command)
    assert capsys.readouterr().err.splitlines().count(NOTE) == 1


@pytest.mark.parametrize("command", [TRAIN, PLAY], ids=["train", "play"])
@pytest.mark.parametrize("asked", [["device=cpu"], ["backend=mujoco"], ["env.device=cpu"]])
def test_a_run_asked_to_use_the_cpu_prints_no_note(cli, capsys, no_gpu, command, asked):
    with pytest.raises(Built):
        cli(*command, *asked)
    assert "no CUDA GPU" not in capsys.readouterr().err


@pytest.mark.parametrize("command", [TRAIN, PLAY], ids=["train", "play"])
@pytest.mark.parametrize("asked", [[], ["device=cuda"]], ids=["default", "device=cuda"])
def test_a_gpu_that_torch_cannot_use_is_refused_before_the_build(cli, monkeypatch, command, asked):
    import torch
    import warp

    class Device:
        alias = "cuda:0"

    monkeypatch.setattr(warp, "is_cuda_available", lambda: True)
    monkeypatch.setattr(warp, "get_devices", lambda: [Device()])
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    rc, err = cli(*command, *asked)
    assert rc == 2 and err.startswith("error: device cuda:0: Warp finds a CUDA GPU but torch") and \
        "device=cpu" in err and len(err.strip().splitlines()) == 1


# ----------------------------------------------------------------------------- the code state
def git(folder, *args):
    out = subprocess.run(["git", "-C", str(folder), "-c", "user.name=t", "-c", "user.email=t@t", *args],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return out.stdout


@pytest.fixture
def checkout(tmp_path):
    """A git repository with a package of one committed module, then changed: the module edited,
    a new file staged, an untracked one beside them."""
    repo = tmp_path / "repo"
    (repo / "pkg").mkdir(parents=True)
    (repo / "pkg" / "mod.py").write_text("A = 1\n")
    git(repo, "init", "-q")
    git(repo, "add", ".")
    git(repo, "commit", "-qm", "first")
    (repo / "pkg" / "mod.py").write_text("A = 2\n")
    (repo / "pkg" / "staged.py").write_text("B = 1\n")
    git(repo, "add", "pkg/staged.py")
    (repo / "notes.txt").write_text("untracked\n")
    return repo


def test_the_code_state_is_the_commit_and_a_diff_that_rebuilds_the_tree(checkout, tmp_path):
    from wbpose.io import dump_code_state

    record, diff = dump_code_state(tmp_path / "run" / "git", "wbpose", source=checkout / "pkg")
    assert record["commit"] == git(checkout, "rev-parse", "HEAD").strip()
    assert record["dirty"] is True and "?? notes.txt" in record["status"]
    assert yaml.safe_load((tmp_path / "run" / "git" / "wbpose.yaml").read_text()) == record
    saved = tmp_path / "run" / "git" / "wbpose.diff"
    assert saved.read_text() == diff and record["diff"] == "wbpose.diff"
    assert sorted(p.name for p in saved.parent.iterdir()) == ["wbpose.diff", "wbpose.yaml"]  # no temporaries
    # the commit and the diff give back the tree the run used, staged changes included
    git(checkout, "reset", "-q", "--hard", record["commit"])
    assert not (checkout / "pkg" / "staged.py").exists()
    git(checkout, "apply", str(saved))
    assert (checkout / "pkg" / "mod.py").read_text() == "A = 2\n"
    assert (checkout / "pkg" / "staged.py").read_text() == "B = 1\n"


def test_outside_a_git_checkout_the_record_says_so(tmp_path, monkeypatch, checkout):
    from wbpose.io import dump_code_state

    plain = tmp_path / "site-packages" / "pkg"
    plain.mkdir(parents=True)
    record, diff = dump_code_state(tmp_path / "a", "wbpose", source=plain)
    assert diff is None and record["commit"] is None and record["reason"].startswith("not a git checkout")
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["wbpose.yaml"]
    # installed into a folder that some other checkout holds, untracked there: not that checkout's code
    (checkout / "venv" / "pkg").mkdir(parents=True)
    (checkout / "venv" / "pkg" / "mod.py").write_text("")
    record, diff = dump_code_state(tmp_path / "b", "wbpose", source=checkout / "venv" / "pkg")
    assert diff is None and record["commit"] is None and "is not tracked" in record["reason"]
    monkeypatch.setenv("PATH", str(tmp_path / "no-programs-here"))
    record, diff = dump_code_state(tmp_path / "c", "wbpose", source=checkout / "pkg")
    assert diff is None and record == {"source": str(checkout / "pkg"), "commit": None,
                                       "reason": "git is not installed"}


def test_a_training_run_records_its_code_state(flat_run):
    _, run_dir = flat_run
    record = yaml.safe_load((run_dir / "git" / "wbpose.yaml").read_text())
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode == 0:
        assert record["commit"] == head.stdout.strip() and (run_dir / "git" / "wbpose.diff").is_file()
    else:
        assert record["commit"] is None and record["reason"]


# ----------------------------------------------------------------------------- entry points
PLUGIN = {
    "__init__.py": "",
    "tasks.py": '''
        import dataclasses

        from wbpose.tasks import TaskSpec, register
        from wbpose.tasks.pose_tracking.agent_cfg import PoseTrackingFlatAgentCfg
        from wbpose.tasks.pose_tracking.flat_env_cfg import PoseTrackingFlatEnvCfg


        @dataclasses.dataclass
        class ReachEnvCfg(PoseTrackingFlatEnvCfg):
            def __post_init__(self):
                super().__post_init__()
                self.scene = dataclasses.replace(self.scene, robot="fakebot")


        register(TaskSpec("fake_reach", ReachEnvCfg, PoseTrackingFlatAgentCfg, "a task another package registers"))
        SPEC = TaskSpec("fake_named", ReachEnvCfg, PoseTrackingFlatAgentCfg, "a TaskSpec its entry point names")
    ''',
    "robot.py": '''
        import dataclasses

        from wbpose.robots.alma import ALMA

        FAKEBOT = dataclasses.replace(ALMA, name="fakebot")
        MISNAMED = dataclasses.replace(ALMA, name="other")
    ''',
}
ENTRY_POINTS = """
[wbpose.tasks]
reach = wbpose_fake_plugin.tasks
named = wbpose_fake_plugin.tasks:SPEC
broken = wbpose_fake_plugin.no_such_module

[wbpose.robots]
fakebot = wbpose_fake_plugin.robot:FAKEBOT
misnamed = wbpose_fake_plugin.robot:MISNAMED
alma = wbpose_fake_plugin.robot:FAKEBOT
"""


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    """An installed distribution, wbpose-fake-plugin, as pip leaves one in site-packages: its
    package and its dist-info with the entry points, on sys.path. The registry is put back after."""
    from wbpose import robots, tasks

    site = tmp_path / "site"
    (site / "wbpose_fake_plugin").mkdir(parents=True)
    for name, text in PLUGIN.items():
        (site / "wbpose_fake_plugin" / name).write_text(textwrap.dedent(text))
    info = site / "wbpose_fake_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: wbpose-fake-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setattr(tasks, "_REGISTRY", dict(tasks._REGISTRY))
    monkeypatch.setattr(tasks, "_LOADED", set())
    monkeypatch.setattr(robots, "_SHADOWED", set())
    yield site
    for name in [m for m in sys.modules if m.startswith("wbpose_fake_plugin")]:
        del sys.modules[name]


def test_tasks_and_robots_of_another_package_are_listed_and_load(plugin, capsys, tmp_path):
    from wbpose import robots, tasks

    names = tasks.names()
    assert {"fake_reach", "fake_named", "pose_tracking", "pose_tracking_flat"} <= set(names)
    err = capsys.readouterr().err
    # the broken entry point: one line naming it, and the other tasks are there all the same
    assert err.count("warning: task entry point 'broken' (wbpose_fake_plugin.no_such_module of "
                     "wbpose-fake-plugin) not loaded: ModuleNotFoundError") == 1
    tasks.names()
    assert "broken" not in capsys.readouterr().err  # reported once
    assert tasks.get("fake_reach").env_cfg().scene.robot == "fakebot"
    assert set(robots.available()) == {"alma", "fakebot", "misnamed"}
    assert robots.get("fakebot").name == "fakebot" and robots.get("fakebot").mjcf == robots.get("alma").mjcf
    assert robots.get("alma").mjcf.parent.name == "alma"  # the shipped robot keeps its name
    assert "has the name of a robot wbpose ships" in capsys.readouterr().err
    from wbpose.errors import ConfigError

    with pytest.raises(ConfigError, match="names a RobotCfg called 'other'"):
        robots.get("misnamed")
    # the command line: --help lists the task, and its configs resolve with the plugin's robot
    env = {**os.environ, "PYTHONPATH": str(plugin)}  # for WBPOSE_TEST_SUBPROCESS=1's interpreters
    out = run_script("train.py", "--help", cwd=tmp_path, env=env).stdout
    assert re.search(r"^ +fake_reach +a task another package registers$", out, re.MULTILINE), out[-800:]
    printed = run_script("train.py", "task=fake_reach", "print_config=true", cwd=tmp_path, env=env).stdout
    assert yaml.safe_load(printed)["env"]["scene"]["robot"] == "fakebot"

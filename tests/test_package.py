"""The project's promises about itself: packaging, CI, command-line behaviour."""

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from conftest import run_script

ROOT = Path(__file__).resolve().parents[1]


def test_ci_runs_the_readme_test_command_exactly():
    readme = (ROOT / "README.md").read_text()
    quick = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    commands = [line.strip() for line in quick.splitlines() if line.startswith("    ")]
    assert len(commands) == 2, commands
    assert "python play.py" in commands[0]
    test_cmd = commands[1]
    ci = (ROOT / ".ci" / "run").read_text()
    assert f"TEST_CMD='{test_cmd}'" in ci


def test_the_python_versions_declared_are_the_tested_ones():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    declared = sorted(tuple(int(x) for x in c.rsplit(" :: ", 1)[1].split(".")) for c in project["classifiers"]
                      if re.fullmatch(r"Programming Language :: Python :: 3\.\d+", c))
    assert declared, "no Python version classifier"
    assert project["requires-python"] == f">={declared[0][0]}.{declared[0][1]}"  # the oldest one declared
    # this suite's interpreter: a version it passes on is declared (add the classifier with the run)
    assert sys.version_info[:2] in declared, (sys.version_info[:2], declared)


def test_the_readme_installs_torch_for_the_machine_before_the_project():
    install = (ROOT / "README.md").read_text().split("## Installation", 1)[1].split("\n## ", 1)[0]
    commands = [line.strip() for line in install.splitlines() if line.startswith("    ")]
    cpu = commands.index("pip install torch --index-url https://download.pytorch.org/whl/cpu")
    assert commands[cpu + 1] == "pip install -e ."  # the CPU wheel first: pip keeps it
    assert "R580" in install and "download.pytorch.org/whl/cu" in install  # the CUDA choice: driver and index
    for extra in tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]:
        assert f"`.[{extra}]`" in install, extra
    ci = (ROOT / ".ci" / "run").read_text()
    assert ci.index("pip install -q \"torch==") < ci.index("bash -c \"$TEST_CMD\"")


def test_every_package_folder_is_listed_in_pyproject():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    roots = {"wbpose": ROOT / "src" / "wbpose"}
    roots.update({name: ROOT / path for name, path in cfg["package-dir"].items() if name})
    found = set()
    for name, root in roots.items():
        for init in root.rglob("__init__.py"):
            rel = init.parent.relative_to(root).parts
            found.add(".".join((name, *rel)))
    assert found <= listed, found - listed


def test_installed_package_finds_its_robot_files_from_any_directory(tmp_path):
    code = "from wbpose.robots import get; r = get('alma'); print(r.mjcf.is_file())"
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True"


def _cli(script, *args, cwd=ROOT):
    """The script itself in a new interpreter (its exit status); the other refusals run in-process."""
    return subprocess.run([sys.executable, str(ROOT / script), *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def test_play_rejects_a_mistyped_key_with_a_suggestion_and_exit_2():
    out = _cli("play.py", "num_env=3")
    assert out.returncode == 2
    assert "did you mean 'num_envs'" in out.stderr
    assert "Traceback" not in out.stderr


def test_play_rejects_a_value_of_the_wrong_type_and_an_unknown_device(tmp_path):
    out = run_script("play.py", "episodes=many", cwd=tmp_path, check=False)
    assert out.returncode == 2 and "expected int" in out.stderr
    out = run_script("play.py", "device=tpu", cwd=tmp_path, check=False)
    assert out.returncode == 2 and "valid choices" in out.stderr


@pytest.mark.slow
def test_train_with_an_unknown_task_exits_2_listing_the_tasks():
    out = _cli("train.py", "task=no_such_task")
    assert out.returncode == 2
    assert "unknown task 'no_such_task'" in out.stderr and "registered tasks" in out.stderr


def test_train_rejects_unknown_and_mistyped_arguments_with_exit_2(tmp_path):
    out = run_script("train.py", "task=pose_tracking", "max_iteration=3", cwd=tmp_path, check=False)
    assert out.returncode == 2 and "did you mean 'max_iterations'" in out.stderr
    out = run_script("train.py", "task=pose_tracking", "env.episode_length_s=long", cwd=tmp_path, check=False)
    assert out.returncode == 2 and "expected float" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.slow
def test_the_benchmarks_run_and_print_their_tables(tmp_path):
    md = tmp_path / "bench.md"
    out = run_script("-m", "wbpose.bench", "ppo", "task=pose_tracking_flat", "worlds=4", "iterations=1",
                     "device=cpu", "agent.algorithm.num_mini_batches=2", f"markdown={md}", cwd=tmp_path)
    assert "samples/s" in out.stdout and "| pose_tracking_flat | 4 |" in md.read_text()
    assert "algorithm.num_mini_batches=2" in out.stdout  # the override is applied and named
    out = run_script("-m", "wbpose.bench", "ppo", "task=pose_tracking_flat", "worlds=4", "iterations=1",
                     "device=cpu", "bookkeeping=rsl_rl", cwd=tmp_path)
    assert "samples/s" in out.stdout and "rsl_rl" in out.stdout  # rsl_rl's logger and NaN check, named
    out = run_script("-m", "wbpose.bench", "ppo", "device=cpu", "agent.algorithm.num_mini_batch=2",
                     cwd=tmp_path, check=False)
    assert out.returncode == 2 and "did you mean 'num_mini_batches'" in out.stderr
    out = run_script("-m", "wbpose.bench", "sim", "worlds=2", "steps=2", "device=cpu", cwd=tmp_path)
    assert "physics steps/s" in out.stdout
    out = run_script("-m", "wbpose.bench", "env", "task=pose_tracking_flat", "worlds=2", "steps=2",
                     "backend=mujoco", cwd=tmp_path)  # no device: the host backend's cpu
    row = [line.split() for line in out.stdout.splitlines() if line.startswith("pose_tracking_flat")]
    assert len(row) == 1 and row[0][1] == "2" and "C MuJoCo physics)" in out.stdout
    # python -m wbpose.bench itself, in a new interpreter: its exit status
    out = subprocess.run([sys.executable, "-m", "wbpose.bench", "sim", "device=tpu"], capture_output=True, text=True,
                         timeout=60, cwd=tmp_path)
    assert out.returncode == 2 and "valid choices" in out.stderr


def test_help_prints_each_commands_usage_and_exits_0_without_running_it(capsys, monkeypatch):
    import importlib

    from wbpose.cli import run

    def refuse(argv):
        raise AssertionError(f"main ran with {argv}")

    for module, words in (("wbpose.apps.train", "task=pose_tracking"), ("wbpose.apps.play", "export=true"),
                          ("wbpose.apps.deploy", "policy=<exported/policy.pt>"), ("wbpose.tools.ship", "exported="),
                          ("wbpose.tools.logs", "runs=<run>"), ("wbpose.tools.compare", "a=<play.py report.json>")):
        mod = importlib.import_module(module)
        assert words in mod.__doc__
        for flag in ("--help", "-h", "help"):
            monkeypatch.setattr(refuse, "__module__", module)
            assert run(refuse, ["num_envs=3", flag]) == 0
            assert words in capsys.readouterr().out
    assert run(lambda argv: None, ["num_envs=3"]) == 0  # no flag: main runs


def test_help_of_train_and_play_ends_with_the_registered_tasks(tmp_path):
    from wbpose import tasks

    for script in ("train.py", "play.py"):
        out = run_script(script, "--help", cwd=tmp_path).stdout
        docs, listing = out.split("\nTasks (task=):\n", 1)
        assert docs.strip()  # the module docstring comes first
        lines = listing.strip().splitlines()
        assert [line.split()[0] for line in lines] == tasks.names()
        for line, name in zip(lines, tasks.names()):
            assert line.split(None, 1)[1] == tasks.get(name).description


def test_print_config_prints_the_resolved_configs_as_yaml_and_builds_and_writes_nothing(tmp_path):
    import yaml

    out = run_script("train.py", "task=pose_tracking_flat", "num_envs=7", "agent.algorithm.learning_rate=3e-4",
                     "print_config=true", cwd=tmp_path)
    cfg = yaml.safe_load(out.stdout)
    assert set(cfg) == {"env", "agent"}
    assert cfg["env"]["scene"]["num_envs"] == 7
    assert cfg["agent"]["algorithm"]["learning_rate"] == 3e-4
    assert cfg["agent"]["experiment_name"] == "pose_tracking_flat"
    # the form config= reads back: the same configs again
    (tmp_path / "printed.yaml").write_text(out.stdout)
    again = run_script("train.py", "task=pose_tracking_flat", f"config={tmp_path / 'printed.yaml'}",
                       "print_config=true", cwd=tmp_path)
    assert yaml.safe_load(again.stdout) == cfg
    (tmp_path / "printed.yaml").unlink()
    # play: the shipped policy's evaluation, with no curriculum
    played = yaml.safe_load(run_script("play.py", "num_envs=5", "print_config=true", cwd=tmp_path).stdout)
    assert played["env"]["scene"]["num_envs"] == 5 and played["env"]["curriculum"] == {}
    assert "agent" in played
    assert list(tmp_path.iterdir()) == []


_ORDINALS = ("first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth|eleventh|twelfth|thirteenth|"
             "fourteenth|fifteenth|sixteenth|seventeenth|eighteenth|nineteenth|twentieth|thirtieth|fortieth|"
             "fiftieth|sixtieth|seventieth|eightieth|ninetieth|hundredth")
_DIARY = re.compile(rf"\b(\d+(st|nd|rd|th)|({_ORDINALS})|((twenty|thirty|forty|fifty|sixty|seventy|eighty|ninety)-\w+))"
                    rf" sessions?\b|training-log|\bissues? #?\d+", re.IGNORECASE)


SKIP_DIRS = {".git", "__pycache__", ".pytest_cache", "logs", "build", "dist", ".runs"}


def _user_text_files():
    """Every text file of the project: docs, scripts, code and its comments, configs, the shipped
    policy's metadata (this file, which spells the patterns out, aside)."""
    for path in sorted(ROOT.rglob("*")):
        rel = path.relative_to(ROOT)
        if path.is_file() and not SKIP_DIRS.intersection(rel.parts) and not rel.parts[0].startswith(".") \
                and not rel.parts[0].endswith(".egg-info") and path != Path(__file__).resolve():
            yield path


def test_the_project_reads_as_user_docs_not_a_run_diary():
    """No numbered sessions, no run log and no issue numbers anywhere in the project, comments
    included: the docs say what the project is and what was measured, and a comment why the code
    is as it is, not when or in which sitting it changed."""
    found = []
    for path in _user_text_files():
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for number, line in enumerate(text.splitlines(), 1):
            if _DIARY.search(line):
                found.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()[:100]}")
    assert not found, "\n".join(found)


def test_the_readme_stays_short_and_links_its_docs():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) < 150
    for doc in ("docs/results.md", "docs/training.md", "docs/extending.md", "docs/benchmarks.md"):
        assert f"]({doc})" in readme, doc
        assert (ROOT / doc).is_file(), doc

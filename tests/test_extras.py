"""Optional packages: each argument that needs one is refused, naming the pip extra, before any
rollout or training run starts, when the package is missing (simulated here by a None entry in
sys.modules, which makes its import fail as an uninstalled package's does)."""

import sys
import tomllib
import types
from pathlib import Path

import pytest

from wbpose.errors import ConfigError
from wbpose.extras import EXTRAS, require

from conftest import Built

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "policies" / "pose_tracking_alma.pt"


def uninstalled(monkeypatch, *modules):
    for name in modules:
        monkeypatch.setitem(sys.modules, name, None)


def installed(monkeypatch, *modules):
    """Stand-ins for packages this machine may lack: enough for an import to succeed."""
    for name in modules:
        monkeypatch.setitem(sys.modules, name, types.ModuleType(name))


def test_require_names_the_package_and_the_extra(monkeypatch):
    uninstalled(monkeypatch, "wandb")
    with pytest.raises(ConfigError) as exc:
        require("wandb", "agent.logger=wandb")
    assert str(exc.value) == ("agent.logger=wandb needs wandb, which is not installed: pip install -e '.[wandb]' "
                              "in wbpose's clone (or pip install wandb)")
    require("yaml", "anything")  # installed: nothing to say
    installed(monkeypatch, "av")
    uninstalled(monkeypatch, "imageio_ffmpeg")
    require(("imageio_ffmpeg", "av"), "an mp4")  # any one of the alternatives will do
    uninstalled(monkeypatch, "av")
    with pytest.raises(ConfigError, match=r"an mp4 needs imageio-ffmpeg, which is not installed: pip install -e "
                                          r"'\.\[video\]'"):
        require(("imageio_ffmpeg", "av"), "an mp4")


def test_require_tells_a_broken_package_from_a_missing_one(tmp_path, monkeypatch):
    (tmp_path / "wbpose_broken_pkg.py").write_text("import wbpose_no_such_dependency\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ConfigError, match=r"needs wbpose-broken-pkg, which cannot be imported \(No module named "
                                          r"'wbpose_no_such_dependency'\): pip install wbpose-broken-pkg"):
        require("wbpose_broken_pkg", "x=y")


def test_every_extra_the_messages_name_installs_the_package():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for module, (package, extra) in EXTRAS.items():
        assert extra in extras, (module, extra)
        names = [req.split(";")[0].split("[")[0].split("=")[0].split(">")[0].split("<")[0].strip()
                 for req in extras[extra]]
        assert package in names, (module, extra, extras[extra])


PLAY = ["wbpose.apps.play", f"policy={SHIPPED}", "task=pose_tracking_flat", "device=cpu", "num_envs=2"]


def test_play_plot_without_matplotlib_is_refused_before_the_rollout(cli, monkeypatch):
    uninstalled(monkeypatch, "matplotlib")
    rc, err = cli(*PLAY, "plot=true")
    assert rc == 2 and err.startswith("error: plot=true needs matplotlib, which is not installed") and \
        "'.[plot]'" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(Built):  # plot_file= alone plots nothing: matplotlib is not needed for it
        cli(*PLAY, "plot_file=p.png")


@pytest.fixture
def gl(monkeypatch):
    """play.py's OpenGL probe passed, so that the check of the video writer is what answers."""
    monkeypatch.setattr("wbpose.apps.media.choose_gl_backend", lambda: "egl")


def test_play_an_mp4_without_an_encoder_is_refused_before_the_rollout(cli, monkeypatch, gl):
    uninstalled(monkeypatch, "imageio")
    rc, err = cli(*PLAY, "video=true", "video_file=v.mp4")
    assert rc == 2 and err.startswith("error: video_file=v.mp4 needs imageio, which is not installed") and \
        "'.[video]'" in err
    installed(monkeypatch, "imageio")
    uninstalled(monkeypatch, "imageio_ffmpeg", "av")
    rc, err = cli(*PLAY, "video=true", "video_file=v.mp4")
    assert rc == 2 and "video_file=v.mp4 (an ffmpeg encoder) needs imageio-ffmpeg" in err
    installed(monkeypatch, "imageio_ffmpeg")
    with pytest.raises(Built):
        cli(*PLAY, "video=true", "video_file=v.mp4")
    assert list(Path(".").iterdir()) == []


def test_play_a_gif_needs_pillow_alone(cli, monkeypatch, gl):
    uninstalled(monkeypatch, "imageio", "imageio_ffmpeg", "av")
    with pytest.raises(Built):  # a GIF is written with pillow alone
        cli(*PLAY, "video=true", "video_file=v.gif")
    uninstalled(monkeypatch, "PIL")
    rc, err = cli(*PLAY, "video=true")
    assert rc == 2 and err.startswith("error: video=true (a GIF) needs pillow, which is not installed")


def test_train_with_wandb_missing_is_refused_before_the_env_is_built(cli, monkeypatch):
    uninstalled(monkeypatch, "wandb")
    rc, err = cli("wbpose.apps.train", "task=pose_tracking_flat", "device=cpu", "num_envs=2", "agent.logger=wandb")
    assert rc == 2 and err.startswith("error: agent.logger=wandb needs wandb, which is not installed") and \
        "'.[wandb]'" in err and len(err.strip().splitlines()) == 1
    assert not Path("logs").exists()
    installed(monkeypatch, "wandb")
    with pytest.raises(Built):
        cli("wbpose.apps.train", "task=pose_tracking_flat", "device=cpu", "num_envs=2", "agent.logger=wandb")
    rc, err = cli("wbpose.apps.train", "task=pose_tracking_flat", "device=cpu", "agent.logger=tensorbord")
    assert rc == 2 and "agent.logger='tensorbord': choose from tensorboard, wandb; did you mean 'tensorboard'?" in err


def test_the_logger_reaches_rsl_rl_in_the_form_its_runner_takes():
    import inspect

    from rsl_rl.utils.utils import resolve_class
    from rsl_rl.utils.wandb_log_writer import WandbLogWriter

    from wbpose.agents import AgentCfg

    assert AgentCfg().to_rsl_rl()["logger"] == "tensorboard"
    cfg = AgentCfg(logger="wandb", wandb_project="arms").to_rsl_rl()
    writer, kwargs = resolve_class(cfg["logger"])  # what rsl_rl's Logger does with it
    assert writer is WandbLogWriter and kwargs == {"project_name": "arms"}
    inspect.signature(WandbLogWriter.__init__).bind(None, log_dir="run", **kwargs)
    with pytest.raises(ConfigError, match="needs agent.wandb_project"):
        AgentCfg(logger="wandb", wandb_project="").to_rsl_rl()


def test_curve_checks_matplotlib_before_it_writes(tmp_path, monkeypatch):
    from wbpose.tools import curve

    uninstalled(monkeypatch, "matplotlib")
    report = tmp_path / "r.json"
    report.write_text("{}")
    with pytest.raises(ConfigError, match=r"out=<png> needs matplotlib"):
        curve.main([f"reports={report}", f"out={tmp_path / 'c.png'}", f"json={tmp_path / 'c.json'}"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_an_mp4_and_a_gif_are_written_where_the_packages_are(tmp_path):
    import numpy as np

    from wbpose.apps.media import write_video

    frames = [np.full((16, 16, 3), 40 * i, dtype=np.uint8) for i in range(4)]
    pytest.importorskip("PIL")
    from PIL import Image

    with Image.open(write_video(frames, tmp_path / "v.gif", fps=10)) as im:
        assert im.n_frames == 4
    pytest.importorskip("imageio")
    pytest.importorskip("imageio_ffmpeg")
    path = write_video(frames, tmp_path / "v.mp4", fps=10)
    assert path.stat().st_size > 0 and path.read_bytes()[4:8] == b"ftyp"


def test_the_env_config_reaches_the_wandb_writer_as_plain_data(monkeypatch):
    import types as t

    import yaml
    from rsl_rl.utils import wandb_log_writer

    from wbpose import tasks
    from wbpose.config import to_dict
    from wbpose.envs.rsl_rl import EnvCfgRecord

    uploaded = {}
    fake = t.SimpleNamespace(config=t.SimpleNamespace(update=uploaded.update))
    monkeypatch.setattr(wandb_log_writer, "wandb", fake)
    record = EnvCfgRecord(to_dict(tasks.get("pose_tracking_flat").env_cfg()))  # what RslRlVecEnv.cfg holds
    # what rsl_rl's Logger does with the runner's env.cfg once the writer is made
    wandb_log_writer.WandbLogWriter.store_config(None, record, {"logger": "wandb"})
    assert uploaded["env_cfg"] == record and type(uploaded["env_cfg"]) is dict
    yaml.safe_dump(uploaded["env_cfg"])  # plain data all through

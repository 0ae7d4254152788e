"""The tools refuse bad input with one line and exit 2, before they write anything: a damaged or
hostile cache archive, a ship name that leaves out=, negative counts and seeds, a terrain too
large to allocate, a report whose per-command errors are no numbers."""

import io
import json
import os
import re
import shutil
import tarfile

import pytest
from conftest import ROOT

from wbpose.cli import run
from wbpose.errors import ConfigError


def tree(folder):
    """Every path below ``folder`` (relative), hidden ones included: what a refusal must not change."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*")) if folder.exists() else []


# ---------------------------------------------------------------------- python -m wbpose.tools.cache
@pytest.fixture
def caches(tmp_path, monkeypatch):
    """A Warp kernel cache of version 9.9.9 and a wbpose cache, each with a file that does not
    compress (so that a cut archive is cut inside it); ``where`` points the tool at them."""
    from wbpose.tools import cache as tool

    warp = tmp_path / "here" / "warp" / "9.9.9"
    (warp / "mod_abc1234").mkdir(parents=True)
    (warp / "mod_abc1234" / "mod_abc1234.sm90.cubin").write_bytes(os.urandom(64 * 1024))
    states = tmp_path / "here" / "wbpose"
    (states / "initial_states").mkdir(parents=True)
    (states / "initial_states" / "alma_0123.npz").write_bytes(os.urandom(64 * 1024))
    where = {"warp": warp, "states": states}
    monkeypatch.setattr(tool, "warp_cache", lambda: where["warp"])
    monkeypatch.setattr(tool, "states_cache", lambda: where["states"])
    return tool, where, tmp_path


def another_host(where, tmp):
    """Point the tool at the caches of a host that has one state file of its own."""
    where["warp"], where["states"] = tmp / "there" / "warp" / "9.9.9", tmp / "there" / "wbpose"
    (where["states"] / "initial_states").mkdir(parents=True)
    (where["states"] / "initial_states" / "own.npz").write_bytes(b"its own")
    return tmp / "there"


@pytest.mark.parametrize("suffix, cut", [(".tar.gz", 0.5), (".tar.gz", 0.9), (".tar.xz", 0.5), (".tar", 0.5),
                                         (".tar", "member")])
def test_a_truncated_archive_is_refused_and_unpacks_nothing(caches, capsys, suffix, cut):
    tool, where, tmp = caches
    good = tmp / f"good{suffix}"
    tool.pack(good)
    data = good.read_bytes()
    if cut == "member":  # a plain tar cut where its last member starts: its headers all read
        with tarfile.open(good) as tar:
            end = tar.getmembers()[-1].offset
    else:
        end = int(len(data) * cut)
    truncated = tmp / f"cut{suffix}"
    truncated.write_bytes(data[:end])
    there = another_host(where, tmp)
    before = tree(tmp)
    assert run(tool.main, [f"unpack={truncated}"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: unpack={truncated}: the archive is truncated or corrupt")
    assert "nothing was unpacked" in err[0]
    assert tree(tmp) == before  # no file, no folder, no staging folder left
    assert tree(there) == ["wbpose", "wbpose/initial_states", "wbpose/initial_states/own.npz"]
    # the whole archive still unpacks beside the file that was there
    assert "unpacked 2 files" in tool.unpack(good)


def evil_archive(path, warp_folder):
    """An archive of this tool's layout whose manifest names ``warp_folder``, with one kernel file."""
    with tarfile.open(path, "w:gz") as tar:
        for name, data in (("manifest.json", json.dumps({"versions": {}, "warp_folder": warp_folder}).encode()),
                           (f"warp/{warp_folder}/mod/mod.cubin", b"cubin")):
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return path


@pytest.mark.parametrize("folder", ["../../somewhere", "{tmp}/absolute", "..", "9.9.9/../../x", "", 7])
def test_an_archive_whose_manifest_leaves_the_warp_cache_is_refused(caches, folder):
    tool, where, tmp = caches
    folder = folder.format(tmp=tmp) if isinstance(folder, str) else folder
    archive = evil_archive(tmp / "evil.tar.gz", folder)
    there = another_host(where, tmp)
    before = tree(tmp)
    with pytest.raises(ConfigError, match=r"evil\.tar\.gz: the manifest's warp_folder .* is not a folder name"):
        tool.unpack(archive)
    assert tree(tmp) == before and not list(tmp.rglob("mod.cubin"))
    assert tree(there / "warp") == []


def test_an_archive_of_another_warp_version_still_unpacks_beside_this_one(caches):
    tool, where, tmp = caches
    archive = evil_archive(tmp / "other.tar.gz", "1.0.0")
    another_host(where, tmp)
    assert "Warp 1.0.0's" in tool.unpack(archive)
    assert (tmp / "there" / "warp" / "1.0.0" / "mod" / "mod.cubin").read_bytes() == b"cubin"


# ---------------------------------------------------------------------- python -m wbpose.tools.ship
@pytest.fixture
def ship_inputs(tmp_path):
    """An export (the shipped policy as play.py export=true writes it) and an eval folder with a
    flat.json: everything a ship needs, so that only the argument under test is wrong."""
    exported = tmp_path / "run" / "exported"
    exported.mkdir(parents=True)
    for suffix in (".pt", ".json"):
        shutil.copy(ROOT / "policies" / f"pose_tracking_alma{suffix}", exported / f"policy{suffix}")
    evals = tmp_path / "eval"
    evals.mkdir()
    figure = {"mean": 1.0, "median": 1.0, "p90": 2.0}
    (evals / "flat.json").write_text(json.dumps({"commands": 3, **{k: figure for k in (
        "position_error_window_cm", "orientation_error_window_deg", "position_error_final_cm",
        "orientation_error_final_deg")}}))
    out = tmp_path / "deep" / "er" / "policies"
    return [f"exported={exported}", f"eval={evals}", f"out={out}"], tmp_path


@pytest.mark.parametrize("name", ["../../escape", "", "..", ".hidden", "sub/policy", "a\\b"])
def test_ship_refuses_a_name_that_is_no_plain_file_name(ship_inputs, name):
    from wbpose.tools.ship import main

    args, tmp = ship_inputs
    before = tree(tmp)
    with pytest.raises(ConfigError, match="name must be a plain file name"):
        main([*args, f"name={name}"])
    assert tree(tmp) == before


@pytest.mark.parametrize("arg, message", [("iterations=-5", "iterations must be >= 0, got -5"),
                                          ("gpu_minutes=-1", "gpu_minutes must be >= 0, got -1.0"),
                                          ("gpu_minutes=.nan", "gpu_minutes must be >= 0, got nan")])
def test_ship_refuses_negative_training_figures(ship_inputs, capsys, arg, message):
    from wbpose.tools.ship import main

    args, tmp = ship_inputs
    before = tree(tmp)
    assert run(main, [*args, arg]) == 2
    assert capsys.readouterr().err.splitlines() == [f"error: {message}"]
    assert tree(tmp) == before


# ---------------------------------------------------------------------- python -m wbpose.tools.workspace
@pytest.mark.parametrize("args, message", [(["num=5", "seed=-1"], "seed must be >= 0, got -1"),
                                           (["num=0"], "num must be >= 1, got 0")])
def test_workspace_refuses_a_negative_seed_before_the_model_is_built(tmp_path, monkeypatch, args, message):
    from wbpose import sim
    from wbpose.tools.workspace import main

    def no_model(*_, **__):
        raise AssertionError("the model was built before the arguments were checked")

    monkeypatch.setattr(sim, "build_model", no_model)
    with pytest.raises(ConfigError, match=message):
        main([*args, f"out={tmp_path / 'w.npz'}"])
    assert tree(tmp_path) == []


# ---------------------------------------------------------------------- python -m wbpose.terrains export
@pytest.mark.parametrize("arg, message", [
    ("seed=-1", "seed must be >= 0, got -1"),
    ("border=-5", "border must be >= 0, got -5.0"),
    ("cell_size=0", "cell_size must be > 0, got 0.0"),
    ("cell_size=.nan", "cell_size must be > 0, got nan"),
    ("horizontal_scale=-0.1", "horizontal_scale must be > 0, got -0.1"),
    ("cols=0", "cols must be >= 1, got 0"),
    ("horizontal_scale=0.00001", r"the terrain would be 1800001 x 1800001 = 3\.24e\+12 height samples .*"
                                 r"more than the 100,000,000 an export builds"),
    ("cell_size=1e300", "height samples"),
])
def test_terrain_export_names_the_key_it_refuses(tmp_path, capsys, arg, message):
    from wbpose.terrains.__main__ import main

    out = tmp_path / "t.obj"
    assert run(main, ["export", f"out={out}", "rows=1", arg] + ([] if arg.startswith("cols") else ["cols=1"])) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    assert re.search(message, err[0]), err[0]
    assert tree(tmp_path) == []


def test_a_negative_terrain_seed_is_refused_in_a_config_too():
    from wbpose.config import check_bounds
    from wbpose.terrains.generator import TerrainCfg

    with pytest.raises(ConfigError, match=r"terrain\.seed=-1: must be >= 0"):
        check_bounds(TerrainCfg(seed=-1), "terrain")


# ---------------------------------------------------------------------- python -m wbpose.tools.compare
def report(path, **per_command):
    """A play.py-shaped report of two commands, ``per_command`` fields replaced."""
    per = {"world": [0, 1], "command": [1, 1], "pos_window_cm": [2.0, 4.0], "rot_window_deg": [10.0, 20.0],
           **per_command}
    path.write_text(json.dumps({"task": "pose_tracking_flat", "num_envs": 2, "device": "cpu", "seed": 42,
                                "terrain": "flat", "level": 0, "failures": 0, "per_command": per}))
    return path


@pytest.mark.parametrize("field, values, message", [
    ("rot_window_deg", [10.0, "x"], r"per_command\.rot_window_deg\[1\] is 'x', not a number"),
    ("pos_window_cm", [None, 4.0], r"per_command\.pos_window_cm\[0\] is None, not a number"),
    ("pos_window_cm", [True, 4.0], r"per_command\.pos_window_cm\[0\] is True, not a number"),
    ("world", [0, "w"], r"per_command\.world\[1\] is 'w', not an integer"),
    ("command", [1, 0.5], r"per_command\.command\[1\] is 0\.5, not an integer"),
    ("rot_window_deg", "abc", r"per_command\.rot_window_deg is str 'abc', not a list"),
    ("world", {"0": 1}, r"per_command\.world is dict .*, not a list"),
])
def test_compare_refuses_per_command_values_that_are_no_numbers(tmp_path, field, values, message):
    from wbpose.tools.compare import main

    good = report(tmp_path / "a.json")
    bad = report(tmp_path / "b.json", **{field: values})
    before = tree(tmp_path)
    with pytest.raises(ConfigError, match=r"b\.json: " + message):
        main([f"a={good}", f"b={bad}", f"json={tmp_path / 'c.json'}"])
    assert tree(tmp_path) == before

"""The startup record: phases in order, timed blocks summed, kernel modules compiled counted."""

import json
import time

import pytest

from wbpose import startup


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "warp"
    (folder / "old_module_1234567").mkdir(parents=True)
    monkeypatch.setattr(startup, "kernel_cache_dir", lambda: folder)
    monkeypatch.setattr(startup, "_PHASES", {})
    return folder


def test_the_clock_counts_only_the_modules_compiled_after_its_start(cache):
    clock = startup.StartupClock()
    (cache / "new_module_a_1111111").mkdir()
    (cache / "new_module_b_2222222").mkdir()
    (cache / "new_module_b_3333333").mkdir()  # module b again, for another block size: one module
    (cache / "wp_unhashed").mkdir()  # Warp's strip_hash option: no hash in the name
    (cache / "a_stray_file").write_text("")  # a file is no module
    record = clock.stop()
    assert record["kernel_modules"]["compiled"] == 3
    assert record["kernel_modules"]["cache"] == str(cache)


def test_marked_phases_follow_one_another_and_timed_blocks_add_up(cache):
    clock = startup.StartupClock()
    with startup.timed("settle"):
        time.sleep(0.02)
    clock.mark("env build")
    time.sleep(0.03)
    with startup.timed("settle"):
        time.sleep(0.02)
    clock.mark("first update")
    record = clock.stop()
    assert list(record["phases"]) == ["imports", "env build", "first update"]
    assert record["phases"]["env build"] >= 0.02 and record["phases"]["first update"] >= 0.05
    assert record["within"]["settle"] == pytest.approx(0.04, abs=0.02)
    assert record["seconds"] >= record["phases"]["imports"] + 0.06
    assert clock.stop() is record  # the first stop's record is kept
    line = clock.line()
    assert line.startswith("startup: ") and "env build" in line and "settle" in line and "2 kernel" not in line
    json.dumps(record)


def test_the_process_age_is_read_on_linux():
    age = startup.process_age_s()
    assert age is None or 0.0 < age < 7 * 24 * 3600.0


@pytest.fixture
def caches(tmp_path, monkeypatch):
    """A Warp kernel cache of version 9.9.9 with one module and a wbpose cache with one state file."""
    from wbpose.tools import cache as tool

    warp = tmp_path / "here" / "warp" / "9.9.9"
    (warp / "mod_abc1234").mkdir(parents=True)
    (warp / "mod_abc1234" / "mod_abc1234.sm90.cubin").write_bytes(b"cubin")
    states = tmp_path / "here" / "wbpose"
    (states / "initial_states").mkdir(parents=True)
    (states / "initial_states" / "alma_0123.npz").write_bytes(b"npz")
    where = {"warp": warp, "states": states}
    monkeypatch.setattr(tool, "warp_cache", lambda: where["warp"])
    monkeypatch.setattr(tool, "states_cache", lambda: where["states"])
    return tool, where, tmp_path


def test_caches_packed_on_one_host_unpack_on_another_and_keep_what_is_there(caches):
    tool, where, tmp = caches
    archive = tmp / "caches.tar.gz"
    assert "packed 2 files" in tool.pack(archive)
    # another host: the same Warp version, a state file of its own with the packed one's name
    where["warp"], where["states"] = tmp / "there" / "warp" / "9.9.9", tmp / "there" / "wbpose"
    (where["states"] / "initial_states").mkdir(parents=True)
    (where["states"] / "initial_states" / "alma_0123.npz").write_bytes(b"its own")
    message = tool.unpack(archive)
    assert "unpacked 1 files" in message and "kept 1" in message and "note" not in message
    assert (where["warp"] / "mod_abc1234" / "mod_abc1234.sm90.cubin").read_bytes() == b"cubin"
    assert (where["states"] / "initial_states" / "alma_0123.npz").read_bytes() == b"its own"
    # under another Warp version the kernels go to their own version's folder, and it says so
    where["warp"] = tmp / "third" / "warp" / "10.0.0"
    message = tool.unpack(archive)
    assert "Warp 9.9.9's" in message and (tmp / "third" / "warp" / "9.9.9" / "mod_abc1234").is_dir()
    assert "removed" in tool.clear("all") and not where["states"].exists()


def test_the_cache_tool_refuses_bad_archives_and_arguments(caches, capsys):
    from wbpose.cli import run

    tool, where, tmp = caches
    junk = tmp / "junk.tar.gz"
    junk.write_bytes(b"not an archive")
    assert run(tool.main, [f"unpack={junk}"]) == 2
    assert run(tool.main, [f"unpack={tmp / 'none.tar.gz'}"]) == 2
    assert run(tool.main, [f"pack={tmp / 'caches.zip'}"]) == 2
    assert run(tool.main, ["clear=everything"]) == 2
    assert run(tool.main, [f"pack={tmp / 'a.tar'}", "clear=all"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 5 and all(line.startswith("error: ") for line in err)
    assert not (tmp / "caches.zip").exists() and where["warp"].is_dir()

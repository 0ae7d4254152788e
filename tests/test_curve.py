"""wbpose.tools.curve: a run's learning curve from play.py reports of its checkpoints."""

import json

import pytest
import torch

from wbpose.errors import ConfigError
from wbpose.tools import curve


def report(tmp_path, it, mean, over5, minutes=None, terrain="flat"):
    ck = tmp_path / "run" / f"model_{it}.pt"
    ck.parent.mkdir(exist_ok=True)
    segments = [] if minutes is None else [{"device": "NVIDIA H100", "num_envs": 4096, "from_iteration": 0,
                                            "to_iteration": it, "seconds": 60.0 * minutes}]
    torch.save({"iter": it, "infos": {"train_time": segments}}, ck)
    path = tmp_path / f"r{it}.json"
    path.write_text(json.dumps({
        "task": "pose_tracking", "num_envs": 64, "device": "cpu", "seed": 42, "terrain": terrain, "level": 0,
        "backend": "warp", "mass_range": [0, 2], "integrator": None, "policy": str(ck), "commands": 100,
        "failures": 1, "position_error_window_cm": {"mean": mean, "median": mean / 2},
        "orientation_error_window_deg": {"mean": 3 * mean, "median": mean},
        "position_tail": {"over_5cm": over5, "over_20cm": over5 / 4}}))
    return path


def test_rows_follow_the_iterations_with_the_checkpoints_own_minutes(tmp_path):
    paths = [report(tmp_path, 800, 9.0, 0.5, minutes=10), report(tmp_path, 250, 30.0, 0.9)]
    rows = curve.curve_rows(paths, {250: 3.5})
    assert [r["iteration"] for r in rows] == [250, 800]
    assert rows[0]["minutes"] == {"given": 3.5} and rows[1]["minutes"] == {"NVIDIA H100": pytest.approx(10.0)}
    assert rows[1]["position_cm"] == {"mean": 9.0, "median": 4.5} and rows[1]["over_20cm"] == 0.125
    assert [r["checkpoint"] for r in rows] == ["run/model_250.pt", "run/model_800.pt"]  # the run's, not the path
    table = curve.format_rows(rows)
    assert table.splitlines()[1].split()[:3] == ["250", "3.5", "30.00"]
    assert curve.main([f"reports={paths[0]},{paths[1]}", f"out={tmp_path / 'c.png'}", f"json={tmp_path / 'c.json'}",
                       "gpu_minutes=250@3.5"]) == 0
    assert (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"
    assert [r["iteration"] for r in json.loads((tmp_path / "c.json").read_text())] == [250, 800]


def test_reports_of_other_protocols_or_without_a_checkpoint_are_refused(tmp_path):
    a, b = report(tmp_path, 250, 30.0, 0.9), report(tmp_path, 800, 9.0, 0.5, terrain="stairs_up")
    with pytest.raises(ConfigError, match="different protocols \\(terrain\\)"):
        curve.curve_rows([a, b])
    data = json.loads(a.read_text())
    data["policy"] = "policies/pose_tracking_alma.pt"
    a.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match="not a checkpoint file"):
        curve.curve_rows([a])
    (tmp_path / "run" / "model_800.pt").unlink()  # a checkpoint not kept: its minutes must be given
    with pytest.raises(ConfigError, match="is not here; give its training minutes \\(gpu_minutes=800@<minutes>\\)"):
        curve.curve_rows([b])
    assert curve.curve_rows([b], {800: 12.5})[0]["minutes"] == {"given": 12.5}
    with pytest.raises(ConfigError, match="gpu_minutes: write"):
        curve.main([f"reports={b}", "gpu_minutes=800"])


def test_a_curve_extends_its_earlier_table(tmp_path):
    early, late = report(tmp_path, 250, 30.0, 0.9), report(tmp_path, 800, 9.0, 0.5, minutes=10)
    assert curve.main([f"reports={early}", "gpu_minutes=250@3.5", f"json={tmp_path / 'c.json'}"]) == 0
    (tmp_path / "run" / "model_250.pt").unlink()  # the early report and its checkpoint gone; its row kept
    early.unlink()
    assert curve.main([f"table={tmp_path / 'c.json'}", f"reports={late}", f"json={tmp_path / 'd.json'}"]) == 0
    rows = json.loads((tmp_path / "d.json").read_text())
    assert [(r["iteration"], r["position_cm"]["mean"]) for r in rows] == [(250, 30.0), (800, 9.0)]
    assert rows[0]["minutes"] == {"given": 3.5} and rows[0]["protocol"]["terrain"] == "flat"
    # a report replaces the table's row of its iteration
    again = report(tmp_path, 800, 7.0, 0.4, minutes=11)
    joined = curve.join_table(rows, curve.curve_rows([again]))
    assert [(r["iteration"], r["position_cm"]["mean"]) for r in joined] == [(250, 30.0), (800, 7.0)]


def test_a_table_of_another_protocol_or_not_a_curve_is_refused(tmp_path):
    flat = curve.curve_rows([report(tmp_path, 250, 30.0, 0.9, minutes=3)])
    stairs = curve.curve_rows([report(tmp_path, 800, 9.0, 0.5, minutes=10, terrain="stairs_up")])
    with pytest.raises(ConfigError, match="iteration 250 is of another protocol than the reports \\(terrain\\)"):
        curve.join_table(flat, stairs)
    with pytest.raises(ConfigError, match="records no protocol"):
        curve.join_table([{k: v for k, v in flat[0].items() if k != "protocol"}], stairs)
    with pytest.raises(ConfigError, match="iteration 250 is of another protocol than iteration 800 \\(terrain\\)"):
        curve.join_table(flat + stairs, [])
    with pytest.raises(ConfigError, match="not a learning curve's table"):
        curve.join_table({"iteration": 1}, [])
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ConfigError, match="cannot read table"):
        curve.main([f"table={tmp_path / 'bad.json'}"])
    (tmp_path / "empty.json").write_text("[]")
    with pytest.raises(ConfigError, match="an empty table, and no reports"):
        curve.main([f"table={tmp_path / 'empty.json'}"])
    with pytest.raises(ConfigError, match="or table=<curve.json> is required"):
        curve.main([])


def test_every_pair_of_table_rows_is_compared(tmp_path):
    """A condition counts only where both rows record it: a row without the payload range
    matches both of two rows that differ in it, which must still be refused."""
    (row,) = curve.curve_rows([report(tmp_path, 250, 30.0, 0.9, minutes=3)])
    bare = dict(row, protocol={k: v for k, v in row["protocol"].items() if k != "mass_range"})
    heavy = dict(row, iteration=800, protocol=dict(row["protocol"], mass_range=[3, 3]))
    assert curve.join_table([bare, row], [])  # no disagreement: joined
    with pytest.raises(ConfigError, match="iteration 250 is of another protocol than iteration 800 \\(mass_range\\)"):
        curve.join_table([bare, row, heavy], [])

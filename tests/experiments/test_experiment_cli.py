import json
import subprocess
import sys
from pathlib import Path

FEATURES = Path(__file__).parents[2] / "scenarios" / "features" / "planar-paper.json"


def test_experiment_planar_writes_table_and_theta(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "tendril", "experiment", "planar", "--features", str(FEATURES),
                           "--out", str(tmp_path), "--seed", "1"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    table = json.loads((tmp_path / "table.json").read_text())
    assert table["actions"] == ["up", "stay", "down", "left", "stay", "right"]
    assert table["states"] == [f"S{k}" for k in range(1, 16)]
    assert len(table["percent"]) == 6 and all(len(row) == 15 for row in table["percent"])
    theta = json.loads((tmp_path / "theta.json").read_text())
    assert len(theta["final_theta"]) == 150 and len(theta["mean_theta"]) == 1501
    assert "mean absolute difference" in proc.stdout


def test_snapshot_then_experiment_on_its_features(tmp_path):
    snap = subprocess.run([sys.executable, "-m", "tendril", "snapshot", "--scenario", "planar", "--out",
                           str(tmp_path / "snap")], capture_output=True, text=True, timeout=180)
    assert snap.returncode == 0, snap.stderr
    assert "3 see the goal" in snap.stdout
    run = subprocess.run([sys.executable, "-m", "tendril", "experiment", "planar", "--features",
                          str(tmp_path / "snap" / "features.json"), "--out", str(tmp_path / "out")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "stay only in S5, S9, S12" in run.stdout

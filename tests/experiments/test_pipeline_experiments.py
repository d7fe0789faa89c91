"""The paper's experiments through the real pipeline, shrunk to seconds: files, figures, reports."""

import json
import subprocess
import sys

import cv2


def tendril(*args, timeout=240):
    done = subprocess.run([sys.executable, "-m", "tendril", *args], capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


def test_planar_through_the_pipeline(tmp_path):
    out = tendril("experiment", "planar", "--out", str(tmp_path), "--runs-per-state", "1", "--iterations", "100",
                  "--robots", "3")
    assert "15 runs on 3 robots over Zenoh" in out and "mean absolute difference" in out
    table = json.loads((tmp_path / "table.json").read_text())
    assert len(table["percent"]) == 6 and len(table["percent"][0]) == 15
    assert (tmp_path / "logs" / "sim.log").exists()  # the robot service ran as its own process


def test_several_seeds_give_their_spread(tmp_path):
    out = tendril("experiment", "planar", "--out", str(tmp_path / "planar"), "--runs-per-state", "1",
                  "--iterations", "60", "--robots", "3", "--seed", "0", "--seed", "7")
    assert "seed 7: 15 runs on 3 robots" in out and "distance from the paper (scene reading)" in out
    seeds = json.loads((tmp_path / "planar" / "seeds.json").read_text())
    assert seeds["seeds"] == [0, 7] and len(seeds["distance"]["memory"]["per_seed"]) == 2
    seven = json.loads((tmp_path / "planar" / "seed-7" / "table.json").read_text())
    first = json.loads((tmp_path / "planar" / "table.json").read_text())
    assert seven["percent"] != first["percent"] and first["reading"] == "scene" and "percent_memory" in first
    tendril("experiment", "spatial", "--out", str(tmp_path / "spatial"), "--runs", "2", "--iterations", "40",
            "--seed", "0", "--seed", "1", "--seed", "2")
    spread = json.loads((tmp_path / "spatial" / "seeds.json").read_text())
    assert spread["seeds"] == [0, 1, 2] and spread["half"] == 20 and spread["last"] == 40
    assert len(spread["theta_at"]["40"]["per_seed"]) == 3 and len(spread["theta_2_growth_second_half"]["per_seed"]) == 3


def test_spatial_and_a_sweep_write_their_figures(tmp_path):
    tendril("experiment", "spatial", "--out", str(tmp_path / "spatial"), "--runs", "2", "--iterations", "40")
    data = json.loads((tmp_path / "spatial" / "theta.json").read_text())
    assert len(data["mean"]) == 41 and len(data["starts"]) == 2 and data["beta"] == 0.2
    assert cv2.imread(str(tmp_path / "spatial" / "fig4_spatial_theta.png")) is not None
    tendril("experiment", "sweep-alpha", "--out", str(tmp_path / "alpha"), "--samples", "1", "--iterations", "10")
    sweep = json.loads((tmp_path / "alpha" / "sweep_alpha.json").read_text())
    assert list(sweep["values"]) == ["0.001", "0.01", "0.1", "0.5", "1"] and sweep["fixed"] == {"beta": 0.2}
    assert cv2.imread(str(tmp_path / "alpha" / "fig_sweep_alpha.png")) is not None

"""`tendril experiment uncertain` at a tiny size: its conditions, files and report."""

import json
import subprocess
import sys

import cv2
import pytest

from tendril.core.scenario import Motion
from tendril.experiments.uncertain import DETERMINISTIC, conditions


def tendril(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "tendril", *args], capture_output=True, text=True, timeout=timeout)


def test_conditions_start_with_the_deterministic_case_and_skip_zero():
    plan = conditions([0.1, 0.0], [0.3], motion_seed=4)
    assert list(plan) == [DETERMINISTIC, "fail-0.1", "slip-0.3"]
    assert plan[DETERMINISTIC] == Motion()
    assert plan["slip-0.3"] == Motion(slip_probability=0.3, seed=4)


def test_uncertain_writes_each_condition_against_the_paper_and_the_deterministic_case(tmp_path):
    done = tendril("experiment", "uncertain", "--out", str(tmp_path), "--runs-per-state", "1", "--iterations", "80",
                   "--fail", "0.3", "--slip", "0.3", "--seed", "0", "--seed", "2")
    assert done.returncode == 0, done.stdout + done.stderr
    report = json.loads((tmp_path / "uncertain.json").read_text())
    results = report["results"]
    assert list(results) == ["deterministic", "fail-0.3", "slip-0.3"] and report["seeds"] == [0, 2]
    assert results["deterministic"]["mae_deterministic_mean"] == 0.0
    for name in ("fail-0.3", "slip-0.3"):
        assert results[name]["mae_deterministic_mean"] > 0.0  # the motion model changed what was learned
        for seed in ("0", "2"):
            row = results[name]["per_seed"][seed]
            moves = sum(row["outcomes"].values())
            kind = "failed" if name.startswith("fail") else "slipped"
            assert 0.2 < row["outcomes"][kind] / moves < 0.4 and set(row["structure"]) >= {"stay_states"}
            table = json.loads((tmp_path / name / f"seed-{seed}" / "table.json").read_text())
            assert len(table["percent"]) == 6 and len(table["percent"][0]) == 15
    again = tendril("experiment", "uncertain", "--out", str(tmp_path / "again"), "--runs-per-state", "1",
                    "--iterations", "80", "--fail", "0.3", "--slip", "0.3", "--seed", "0", "--seed", "2")
    assert json.loads((tmp_path / "again" / "uncertain.json").read_text())["results"] == results  # seeded
    assert cv2.imread(str(tmp_path / "uncertain.png")) is not None


@pytest.mark.parametrize("args, words", [
    (["--scenario", "spatial"], "not on Table I's planar lattice"),
    (["--fail", "1.5"], "less than or equal to 1"),
])
def test_uncertain_refuses_what_it_cannot_measure(tmp_path, args, words):
    done = tendril("experiment", "uncertain", "--out", str(tmp_path), *args)
    assert done.returncode != 0 and words in done.stdout + done.stderr

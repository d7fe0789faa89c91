"""`tendril experiment centring` at tiny size, on a feature table where only C tells two goal views apart."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tendril.core.feature_table import FeatureTable
from tendril.errors import InputError
from tendril.experiments.centring import arm_learning, best_centred_state, centring_report
from tendril.files import load_scenario

PAPER_FEATURES = Path(__file__).parents[2] / "scenarios" / "features" / "planar-paper.json"
# S8 and S9 (0-based 7, 8) are neighbours and both fill S_obj; S8 has the goal near the centre, S9 near the edge.
VIEWS = {7: (1.0, 0.05), 8: (1.0, 0.6), 4: (0.2, 0.3)}


def two_view_table() -> FeatureTable:
    names = [f"S{k}" for k in range(1, 16)]
    s_obj = [VIEWS.get(k, (0.0, 1.0))[0] for k in range(15)]
    return FeatureTable(states=names, I_avg=[0.3 + 0.3 * s for s in s_obj], S_obj=s_obj,
                        C=[VIEWS.get(k, (0.0, 1.0))[1] for k in range(15)])


def test_the_best_centred_view_is_the_goal_view_nearest_the_centre():
    assert best_centred_state(two_view_table()) == 7
    with pytest.raises(InputError, match="no C"):
        best_centred_state(two_view_table().model_copy(update={"C": None}))


def test_the_arms_differ_only_in_their_features():
    learning = load_scenario("planar-centring").learning
    paper, centring = arm_learning(learning, ("dI_avg", "dS_obj", "B")), arm_learning(learning, learning.features)
    assert paper.features == ("dI_avg", "dS_obj", "B") and len(paper.theta0) == 3 and not paper.centring
    assert centring == learning
    assert paper.model_dump(exclude={"theta0", "w0"}) == centring.model_dump(exclude={"features", "theta0", "w0"})


def test_the_centring_feature_settles_more_episodes_at_the_best_centred_view():
    report = centring_report(load_scenario("planar-centring"), two_view_table(), [0, 1], runs_per_state=2,
                             iterations=400, episodes_per_start=4, steps=30)
    assert report["best_centred"] == "S8"
    paper, centring = report["arms"]["paper"], report["arms"]["centring"]
    assert [len(r["mean_theta"]) for r in paper["seeds"] + centring["seeds"]] == [3, 3, 4, 4]
    assert all(r["mean_theta"][3] < 0 for r in centring["seeds"])  # a smaller distance from the centre is wanted
    for arm in (paper, centring):
        for run in arm["seeds"]:
            assert sum(run["end_share"].values()) == pytest.approx(1.0, abs=0.03)
            assert 0.0 <= run["share_at_best_centred"] <= run["share_at_goal_view"] <= 1.0
    assert centring["share_at_best_centred"]["mean"] > paper["share_at_best_centred"]["mean"] + 0.1
    assert np.mean([r["mean_centre_distance_at_end"] for r in centring["seeds"]]) < \
        np.mean([r["mean_centre_distance_at_end"] for r in paper["seeds"]])


def test_the_command_writes_its_report_and_refuses_a_table_without_c(tmp_path):
    features = tmp_path / "two-views.json"
    features.write_text(two_view_table().model_dump_json())
    command = [sys.executable, "-m", "tendril", "experiment", "centring", "--features", str(features), "--seed", "3",
               "--runs-per-state", "1", "--iterations", "150", "--episodes", "2", "--steps", "20"]
    proc = subprocess.run([*command, "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    report = json.loads((tmp_path / "out" / "centring.json").read_text())
    assert report["best_centred"] == "S8" and set(report["arms"]) == {"paper", "centring"}
    assert report["arms"]["centring"]["features"] == ["dI_avg", "dS_obj", "B", "dC"]
    assert report["protocol"] == {"runs_per_state": 1, "iterations": 150, "episodes_per_start": 2, "steps": 20}
    assert FeatureTable.model_validate_json((tmp_path / "out" / "features.json").read_text()).C is not None
    assert "where the learned policy settles" in proc.stdout
    refused = subprocess.run([sys.executable, "-m", "tendril", "experiment", "centring", "--features",
                              str(PAPER_FEATURES), "--out", str(tmp_path / "refused")],
                             capture_output=True, text=True, timeout=300)
    assert refused.returncode != 0 and "has no C" in refused.stdout + refused.stderr

"""`tendril experiment baseline`: the exact evaluation, and PPO and SAC at tiny size writing their report."""

import json
import subprocess
import sys

import numpy as np
import pytest

from tendril.experiments.baseline_eval import reach_probability, steps_to


def test_reach_probability_is_exact_on_a_small_chain():
    # states 0 - 1 - 2, actions (back, forward); 2 is the goal; a uniform policy
    next_state = np.array([[0, 1], [0, 2], [2, 2]])
    goal = np.array([False, False, True])
    uniform = np.full((3, 2), 0.5)
    assert reach_probability(uniform, next_state, goal, 1).tolist() == [0.0, 0.5, 1.0]
    assert reach_probability(uniform, next_state, goal, 2).tolist() == [0.25, 0.5, 1.0]
    # a third step adds 0 -> 0 -> 1 -> 2 and 1 -> 0 -> 1 -> 2, 1/8 each
    assert reach_probability(uniform, next_state, goal, 3).tolist() == [0.375, 0.625, 1.0]
    forward = np.array([[0.0, 1.0], [0.0, 1.0], [1.0, 0.0]])
    batch = reach_probability(np.stack([uniform, forward]), next_state, goal, 2)
    assert batch.shape == (2, 3) and batch[1].tolist() == [1.0, 1.0, 1.0]


def test_steps_to_takes_the_first_point_at_the_threshold():
    curve = [{"steps": 0, "x": 0.1}, {"steps": 10, "x": 0.96}, {"steps": 20, "x": 0.9}, {"steps": 30, "x": 0.99}]
    assert steps_to(curve, "x") == 10
    assert steps_to(curve, "x", 0.98) == 30
    assert steps_to(curve, "x", 1.0) is None


def _baseline(tmp_path, *args, timeout=300):
    return subprocess.run([sys.executable, "-m", "tendril", "experiment", "baseline", "--out", str(tmp_path),
                           "--qac-iterations", "40", "--points", "4", *args],
                          capture_output=True, text=True, timeout=timeout)


def _check_method(report, name, min_steps):
    method = report["methods"][name]
    percent = np.array(method["percent"])
    assert percent.shape == (6, 15) and (percent >= 0).all()
    np.testing.assert_allclose(percent.sum(axis=0), 100.0, atol=0.05)  # a distribution in every state
    steps = [p["steps"] for p in method["curve"]]
    assert steps[0] == 0 and steps == sorted(steps)
    assert method["steps"] == steps[-1] >= min_steps
    for point in method["curve"]:
        assert 0.0 <= point["best_view"] <= point["goal_in_view"] <= 1.0  # the best view is a goal view
    assert method["final"] == {k: round(method["curve"][-1][k], 4) for k in ("best_view", "goal_in_view")}
    assert method["wall_time_s"] >= 0


@pytest.mark.parametrize("algo, steps", [("ppo", 256), ("sac", 100)])
def test_tiny_run_writes_its_report(tmp_path, algo, steps):
    proc = _baseline(tmp_path, "--algo", algo, "--steps", str(steps), "--seed", "3")
    assert proc.returncode == 0, proc.stderr
    report = json.loads((tmp_path / "baseline.json").read_text())
    assert set(report["methods"]) == {algo, "qac"} and report["seed"] == 3 and report["horizon"] == 20
    assert report["goal_views"] == {"best_view": ["S12"], "goal_in_view": ["S5", "S9", "S12"]}
    assert report["actions"] == ["up", "stay", "down", "left", "stay", "right"]
    _check_method(report, algo, steps)
    _check_method(report, "qac", 40)
    assert report["methods"]["qac"]["executions"] == 15
    assert "reaching the goal in 20 steps" in proc.stdout and algo.upper() in (tmp_path / "table.md").read_text()
    assert (tmp_path / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_seeded_training_repeats(planar_scene_for_baseline):
    from tendril.experiments.baseline_eval import render_truth
    from tendril.experiments.baseline_sb3 import train_baseline

    truth = render_truth(planar_scene_for_baseline)
    tables = {}
    for algo, steps, seed in (("ppo", 128, 11), ("ppo", 128, 11), ("ppo", 128, 12), ("sac", 60, 11), ("sac", 60, 11)):
        trained = train_baseline(algo, planar_scene_for_baseline, truth, steps, seed, steps, 20)
        tables.setdefault((algo, seed), []).append((trained.curve, trained.table))
    for runs in tables.values():
        assert all(curve == runs[0][0] and np.array_equal(table, runs[0][1]) for curve, table in runs)
    assert not np.array_equal(tables["ppo", 11][0][1], tables["ppo", 12][0][1])


@pytest.fixture(scope="module")
def planar_scene_for_baseline():
    from tendril.files import load_scenario
    from tendril.robot_sim.scene import TendrilScene

    with TendrilScene(load_scenario("planar")) as scene:
        yield scene


def test_bad_algo_and_missing_packages_say_what_to_do(tmp_path):
    proc = _baseline(tmp_path, "--algo", "dqn")
    assert proc.returncode == 2 and "choose ppo or sac" in proc.stderr
    # stable-baselines3 made unimportable: the command names the extra to install, in one line
    code = ("import sys; sys.modules['stable_baselines3'] = None; sys.argv = ['tendril', 'experiment', 'baseline', "
            f"'--out', {str(tmp_path)!r}]; from tendril.cli import main; main()")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert 'pip install -e ".[baseline]"' in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "baseline.json").exists()

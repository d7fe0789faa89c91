"""The acceptance test of the core: Table I's structure from the paper's S_obj."""

import numpy as np

from tendril.experiments.table_protocol import (
    mean_absolute_difference,
    paper_table,
    run_table_protocol,
    table_one_structure,
)

UP, STAY, DOWN, LEFT, STAY2, RIGHT = range(6)
INTO_GOAL = {  # state index -> action into S9 (8) or S12 (11)
    3: DOWN, 7: RIGHT, 9: LEFT, 13: UP,  # neighbours of S9
    6: DOWN, 10: RIGHT, 12: LEFT,  # neighbours of S12
}


def test_mean_policy_has_table_one_structure(planar, paper_env):
    lat = planar.lattice()
    result = run_table_protocol(lat, paper_env, planar.learning, seed=0)
    pct = result.percent
    assert pct.shape == (6, 15)
    assert np.allclose(pct.sum(axis=0), 100.0)
    stays = pct[STAY] + pct[STAY2]
    assert set(np.flatnonzero(stays > 0)) == {4, 8, 11}  # S5, S9, S12 only
    off = lat.neighbours.T == -1
    assert pct[off].max() < 0.5
    for state, action in INTO_GOAL.items():
        assert pct[action, state] > 70.0, (lat.state_names[state], lat.action_names[action])
    assert mean_absolute_difference(pct, paper_table()["percent"]) < 5.0


def test_structure_report_of_the_papers_own_table(planar):
    report = table_one_structure(planar.lattice(), paper_table()["percent"])
    assert report["stay_states"] == ["S5", "S9", "S12"] and report["stay_only_where_goal_seen"]
    assert report["max_off_lattice_percent"] == 0.1 and report["min_into_goal_percent"] == 72.7

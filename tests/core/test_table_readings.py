"""The feature rule for the current state, and Table I's two readings (core/tables.py)."""

import numpy as np
import pytest

from tendril.core.features import FeatureMemory, state_action_features
from tendril.core.qac import policy_table, train_offline
from tendril.core.tables import memory_tables, merged_memory, scene_tables, stack_memories
from tendril.core.vectorized import train_vectorized

S4, S5, S9, S10 = 3, 4, 8, 9


def test_an_unvisited_current_state_changes_nothing_rather_than_taking_its_neighbours_values(planar):
    lat = planar.lattice()
    mem = FeatureMemory.empty(lat)
    mem.seen[S4], mem.i_avg[S4] = True, 0.8  # S5's left neighbour seen, S5 itself not
    phi = state_action_features(lat, mem, np.asarray(S5))
    assert np.all(phi[..., :2] == 0.0)  # not [0.8, 0]: that would be S4's absolute value


def test_the_table_uses_each_states_own_features_as_seen_there(planar):
    lat = planar.lattice()
    mem = FeatureMemory.empty(lat)
    for state, i_avg, s_obj in [(S4, 0.8, 0.0), (S10, 0.0, 0.0)]:
        mem.seen[state], mem.i_avg[state], mem.s_obj[state] = True, i_avg, s_obj
    here_i, here_s = np.full(lat.n_states, 0.4), np.zeros(lat.n_states)
    here_s[S5] = 0.05
    theta = np.array([2.0, 5.0, -10.0])
    row = policy_table(lat, mem, theta, here=(here_i, here_s))[S5]
    left, down = lat.action_names.index("left"), lat.action_names.index("down")
    weights = np.exp(np.array([0.8 - 0.4, 0.0 - 0.4]) * theta[0])  # left to S4 brightens, down to S10 darkens
    assert row[left] / row[down] == pytest.approx(weights[0] / weights[1])
    stays = lat.stay_actions
    assert row[stays].sum() > 0  # Eq. 9 with S5's own S_obj, though the memory never saw S5
    assert policy_table(lat, mem, theta)[S5][stays].sum() == 0.0  # without it: S_obj unknown, no stay


def test_merged_memory_takes_every_state_any_execution_saw(planar):
    lat = planar.lattice()
    a, b = FeatureMemory.empty(lat), FeatureMemory.empty(lat)
    a.seen[1], a.i_avg[1] = True, 0.3
    b.seen[[1, 2]], b.i_avg[[1, 2]], b.blocked[2, 0] = True, 0.3, True
    merged = merged_memory([a, b])
    assert merged.seen.tolist()[:3] == [False, True, True] and merged.i_avg[2] == 0.3 and merged.blocked[2, 0]
    assert np.array_equal(merged_memory(stack_memories([a, b])).seen, merged.seen)


def test_both_trainers_give_the_same_tables_both_ways(planar, paper_env):
    lat = planar.lattice()
    starts = [0, 4, 8, 11, 14]
    res = train_vectorized(lat, paper_env, planar.learning, 7, starts, iterations=300)
    agents = [train_offline(lat, paper_env, planar.learning, 7, k, s, iterations=300)[0] for k, s in enumerate(starts)]
    loop_memory = stack_memories([agent.memory for agent in agents])
    loop_theta = np.stack([agent.theta for agent in agents])
    assert np.array_equal(scene_tables(lat, res.memory, res.theta), scene_tables(lat, loop_memory, loop_theta))
    assert np.array_equal(memory_tables(lat, res.memory, res.theta), memory_tables(lat, loop_memory, loop_theta))
    # the rule touches only states an execution never visited: on visited ones the memory reading is the raw table
    raw = res.policy_tables(lat)
    visited = res.memory.seen
    assert np.array_equal(memory_tables(lat, res.memory, res.theta)[visited], raw[visited])

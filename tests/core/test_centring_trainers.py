"""Both trainers with the centring feature: the same bits, the sign theta_4 learns, the policy file that keeps it."""

import json

import numpy as np
import pytest
from pydantic import ValidationError

from tendril.core.feature_table import FeatureTable, FeatureTableEnv
from tendril.core.qac import QAC, Convergence, execution_rng, train_offline
from tendril.core.scenario import Learning
from tendril.core.tables import memory_tables, scene_tables
from tendril.core.vectorized import train_vectorized
from tendril.files import load_scenario
from tendril.policy_file import PolicyFile, Provenance, build_policy_file

# S5, S9 and S12 see the goal (0-based 4, 8, 11) with it at different places in the frame; the rest see none.
VIEWS = {4: (0.3, 0.15), 8: (1.0, 0.5), 11: (1.0, 0.1)}  # state -> (S_obj, C)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("planar-centring")


def centring_env(lattice, blocked=(), forbidden=None) -> FeatureTableEnv:
    s_obj = [VIEWS.get(k, (0.0, 1.0))[0] for k in range(lattice.n_states)]
    table = FeatureTable(states=lattice.state_names, I_avg=[0.3 + 0.2 * s for s in s_obj], S_obj=s_obj,
                         C=[VIEWS.get(k, (0.0, 1.0))[1] for k in range(lattice.n_states)], blocked=list(blocked))
    return FeatureTableEnv(lattice, table, forbidden)


def test_four_features_the_loop_and_the_vectorised_trainer_agree_bit_for_bit(scenario):
    lattice = scenario.lattice()
    env = centring_env(lattice, blocked=[(3, 5), (8, 0)], forbidden=[6])
    starts, executions = [0, 4, 8, 11, 14], [3, 4, 5, 6, 7]
    res = train_vectorized(lattice, env, scenario.learning, 5, starts, executions=executions, iterations=400)
    assert res.theta.shape == (5, 4) and res.theta_history.shape == (401, 5, 4)
    for k, (start, execution) in enumerate(zip(starts, executions)):
        agent, history = train_offline(lattice, env, scenario.learning, 5, execution, start, iterations=400)
        assert np.array_equal(agent.theta, res.theta[k]) and np.array_equal(agent.w, res.w[k])
        assert np.array_equal(history, res.theta_history[:, k])
        assert np.array_equal(agent.memory.centre, res.memory.centre[k])
        assert np.array_equal(agent.policy_table(), res.policy_tables(lattice)[k])
    assert res.memory.blocked.any()


def test_a_warm_start_and_the_exit_condition_agree_too(scenario):
    lattice, env = scenario.lattice(), centring_env(scenario.lattice())
    theta0 = np.array([0.5, 3.0, -4.0, -1.0])
    res = train_vectorized(lattice, env, scenario.learning, 2, [1, 9], iterations=600, patience=40, theta0=theta0)
    for k, start in enumerate([1, 9]):
        i0, s0 = env.features(np.asarray(start))
        agent = QAC.start(lattice, scenario.learning.model_copy(update={"iterations": 600}), execution_rng(2, k),
                          start, float(i0), float(s0), theta0=theta0, convergence=Convergence(40),
                          centre=float(env.centre_distances(np.asarray(start))))
        while not agent.done:
            nxt, valid = env.step(np.asarray(agent.state), np.asarray(agent.action))
            i, s = env.features(nxt)
            agent.observe(int(nxt), bool(valid), float(i), float(s), float(env.centre_distances(nxt)))
        assert np.array_equal(agent.theta, res.theta[k])
        assert (agent.convergence.converged_at or -1) == res.converged_at[k]


def test_theta_4_learns_that_centring_pays(scenario):
    lattice = scenario.lattice()
    res = train_vectorized(lattice, centring_env(lattice), scenario.learning, 0, np.repeat(np.arange(15), 2))
    assert res.theta[:, 3].mean() < -1.0  # a smaller distance from the centre is wanted
    three = Learning(alpha=0.1, beta=0.3, gamma=0.95, iterations=1500)
    plain = train_vectorized(lattice, centring_env(lattice), three, 0, np.repeat(np.arange(15), 2))
    assert plain.theta.shape == (30, 3) and not np.allclose(plain.theta, res.theta[:, :3])


def test_an_observation_without_c_is_refused_by_a_four_feature_agent(scenario):
    lattice = scenario.lattice()
    with pytest.raises(ValueError, match="centre distance exactly when learning.features names 'dC'"):
        QAC.start(lattice, scenario.learning, execution_rng(0), 0, 0.3, 0.0)
    with pytest.raises(ValueError, match="theta0 has 3 components"):
        QAC.start(lattice, scenario.learning, execution_rng(0), 0, 0.3, 0.0, theta0=[0, 0, 0], centre=1.0)
    with pytest.raises(ValueError, match="theta0 has"):
        train_vectorized(lattice, centring_env(lattice), scenario.learning, 0, [0], iterations=5, theta0=[0, 0, 0])


def four_feature_policy(scenario, history=True) -> PolicyFile:
    lattice = scenario.lattice()
    res = train_vectorized(lattice, centring_env(lattice), scenario.learning, 1, [0, 8], iterations=300)
    memories = [type(res.memory)(*(x[k] for x in res.memory.arrays())) for k in range(2)]
    provenance = Provenance(run_id="c1", seed=1, alpha=0.1, beta=0.3, gamma=0.95, iterations=300, executions=2,
                            robot=["tendril-1"])
    return build_policy_file(scenario, res.theta, res.w, memories, [0, 8], res.states.tolist(),
                             res.theta_history.mean(axis=1) if history else None, provenance)


def test_a_policy_file_keeps_four_components_and_c(scenario):
    policy = four_feature_policy(scenario)
    again = PolicyFile.model_validate_json(policy.model_dump_json())
    assert len(again.theta) == 4 and len(again.theta_history[0]) == 4 and again.memory.C[8] == 0.5
    memory = again.feature_memory()
    assert memory.n_features == 4 and memory.centre[8] == 0.5
    assert np.allclose(again.probabilities().sum(axis=1), 1.0)
    assert four_feature_policy(scenario, history=False).theta_history == []


def test_a_policy_file_refuses_components_that_do_not_match_its_features(scenario):
    data = json.loads(four_feature_policy(scenario).model_dump_json())
    bad = {**data, "theta": data["theta"][:3]}
    with pytest.raises(ValidationError, match="theta has 3 components; scenario.learning.features names 4"):
        PolicyFile.model_validate(bad)
    no_c = {**data, "memory": {k: v for k, v in data["memory"].items() if k != "C"}}
    with pytest.raises(ValidationError, match="memory.C is there exactly when"):
        PolicyFile.model_validate(no_c)
    plain = {**data, "scenario": load_scenario("planar").model_dump(mode="json")}
    with pytest.raises(ValidationError, match="theta has 4 components; scenario.learning.features names 3"):
        PolicyFile.model_validate(plain)


def test_both_table_readings_take_c(scenario):
    lattice = scenario.lattice()
    res = train_vectorized(lattice, centring_env(lattice), scenario.learning, 3, [0, 11], iterations=200)
    for tables in (scene_tables(lattice, res.memory, res.theta), memory_tables(lattice, res.memory, res.theta)):
        assert tables.shape == (2, 15, 6) and np.allclose(tables.sum(axis=-1), 1.0)

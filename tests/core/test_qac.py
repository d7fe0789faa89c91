import json

import numpy as np

from tendril.core.qac import QAC, Convergence, execution_rng, train_offline
from tendril.core.vectorized import train_vectorized


def test_vectorized_equals_the_loop_bit_for_bit(planar, paper_env):
    lat = planar.lattice()
    starts = [0, 4, 8, 11, 14, 7]
    res = train_vectorized(lat, paper_env, planar.learning, 3, starts, executions=[10, 11, 12, 13, 14, 15],
                           iterations=400)
    for k, (start, execution) in enumerate(zip(starts, range(10, 16))):
        agent, history = train_offline(lat, paper_env, planar.learning, 3, execution, start, iterations=400)
        assert np.array_equal(agent.theta, res.theta[k]) and np.array_equal(agent.w, res.w[k])
        assert np.array_equal(history, res.theta_history[:, k])
        assert np.array_equal(agent.policy_table(), res.policy_tables(lat)[k])


def test_bit_equality_with_obstacles_on_the_spatial_lattice(spatial, random_spatial_env):
    lat = spatial.lattice()
    res = train_vectorized(lat, random_spatial_env, spatial.learning, 9, [0, 50, 134], iterations=300)
    for k, start in enumerate([0, 50, 134]):
        agent, _ = train_offline(lat, random_spatial_env, spatial.learning, 9, k, start, iterations=300)
        assert np.array_equal(agent.theta, res.theta[k]) and np.array_equal(agent.w, res.w[k])
        assert np.array_equal(agent.memory.blocked, res.memory.blocked[k])
    assert res.memory.blocked.any()  # obstacles were met and remembered


def test_seeded_runs_repeat_and_seeds_differ(planar, paper_env):
    lat = planar.lattice()
    a, _ = train_offline(lat, paper_env, planar.learning, 1, 0, 2, iterations=300)
    b, _ = train_offline(lat, paper_env, planar.learning, 1, 0, 2, iterations=300)
    c, _ = train_offline(lat, paper_env, planar.learning, 2, 0, 2, iterations=300)
    assert np.array_equal(a.theta, b.theta) and not np.array_equal(a.theta, c.theta)


def test_checkpoint_resumes_exactly(planar, paper_env):
    lat, hp = planar.lattice(), planar.learning
    whole, _ = train_offline(lat, paper_env, hp, 4, 2, 6, iterations=500)
    i0, s0 = paper_env.features(np.asarray(6))
    agent = QAC.start(lat, hp, execution_rng(4, 2), 6, float(i0), float(s0))

    def advance(ag, n):
        for _ in range(n):
            nxt, valid = paper_env.step(np.asarray(ag.state), np.asarray(ag.action))
            i, o = paper_env.features(nxt)
            ag.observe(int(nxt), bool(valid), float(i), float(o))

    advance(agent, 200)
    resumed = QAC.from_dict(lat, hp, json.loads(json.dumps(agent.to_dict())))
    advance(resumed, 300)
    assert np.array_equal(resumed.theta, whole.theta) and np.array_equal(resumed.w, whole.w)


def test_exit_condition_stops_once_the_policy_is_still(planar, paper_env):
    lat, hp = planar.lattice(), planar.learning
    i0, s0 = paper_env.features(np.asarray(0))
    agent = QAC.start(lat, hp, execution_rng(0, 0), 0, float(i0), float(s0), convergence=Convergence(50, 1e-3))
    while not agent.done:
        nxt, valid = paper_env.step(np.asarray(agent.state), np.asarray(agent.action))
        i, o = paper_env.features(nxt)
        agent.observe(int(nxt), bool(valid), float(i), float(o))
    assert agent.convergence.converged_at is not None and agent.iteration < hp.iterations
    res = train_vectorized(lat, paper_env, hp, 0, [0], patience=50, tolerance=1e-3)
    assert res.converged_at[0] == agent.convergence.converged_at
    assert np.array_equal(res.theta[0], agent.theta)


def test_theta_learns_the_papers_signs(planar, paper_env):
    res = train_vectorized(planar.lattice(), paper_env, planar.learning, 0, list(range(15)))
    theta = res.theta.mean(axis=0)
    assert theta[1] > 1.0 and theta[0] > 0.0  # seeing more of the goal attracts, brightness too
    assert theta[2] < -5.0  # crossing a boundary is strongly avoided
    assert abs(theta[2]) > abs(theta[1])  # Sec. III.C: the boundary outweighs the goal
    assert not np.array_equal(res.theta[0], res.theta[1])  # executions are independent

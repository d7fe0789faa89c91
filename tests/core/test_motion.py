"""The motion model (core/motion.py): its draws, outcomes, neighbours and the offline environment."""

import numpy as np
import pytest
from pydantic import ValidationError

from tendril.core.feature_table import FeatureTableEnv
from tendril.core.lattice import OFF_LATTICE
from tendril.core.motion import (
    MotionEnv,
    motion_uniforms,
    resolve_move,
    slip_candidates,
    step_key,
)
from tendril.core.scenario import Motion, Scenario
from tendril.core.vectorized import train_vectorized

from tests.conftest import paper_feature_table

S8, S9 = 7, 8


def test_motion_is_off_by_default_and_absent_from_a_dump(planar):
    assert planar.motion == Motion()
    assert not planar.motion.uncertain
    assert "motion" not in planar.model_dump_json()
    on = planar.model_copy(update={"motion": Motion(fail_probability=0.1, seed=4)})
    assert Scenario.model_validate_json(on.model_dump_json()).motion == on.motion


@pytest.mark.parametrize("fields, words", [
    ({"fail_probability": 1.5}, "less than or equal to 1"),
    ({"slip_probability": -0.1}, "greater than or equal to 0"),
    ({"fail_probability": 0.6, "slip_probability": 0.6}, "must not exceed 1"),
    ({"duration_s": -1}, "greater than or equal to 0"),
    ({"seed": -1}, "greater than or equal to 0"),
    ({"fail": 0.1}, "Extra inputs"),
])
def test_bad_motion_settings_are_refused(fields, words):
    with pytest.raises(ValidationError, match=words):
        Motion(**fields)


def test_step_keys_are_fixed_by_seed_execution_and_iteration_and_fit_the_wire():
    keys = {step_key(seed, e, t) for seed in (0, 1) for e in range(5) for t in range(50)}
    assert len(keys) == 2 * 5 * 50
    assert all(0 <= k < 2**63 for k in keys)
    assert step_key(3, 2, 9) == step_key(3, 2, 9)
    assert motion_uniforms(5, 123) == motion_uniforms(5, 123) != motion_uniforms(6, 123)


def test_slip_candidates_are_the_targets_lattice_neighbours_but_the_start(planar, spatial):
    lattice = planar.lattice()
    assert [s for _, s in slip_candidates(lattice, S8, S9)] == [3, 9, 13]  # S4, S10, S14; not S8
    assert [s for _, s in slip_candidates(lattice, 1, 0)] == [5]  # a corner: S1's only other neighbour, S6
    spatial_lattice = spatial.lattice()
    for here, target in [(0, 1), (40, 41), (100, 103)]:
        found = slip_candidates(spatial_lattice, here, target)
        for action, state in found:
            assert spatial_lattice.neighbours[target, action] == state
            assert not spatial_lattice.stay_actions[action]
        states = [s for _, s in found]
        assert states == sorted(set(states)) and here not in states and target not in states


def test_outcomes_follow_the_probabilities_over_many_seeded_draws():
    motion = Motion(fail_probability=0.2, slip_probability=0.3, seed=11)
    landings = [3, 9, 13]
    counts = {"reached": 0, "failed": 0, "slipped": 0}
    landed = {s: 0 for s in landings}
    n = 20_000
    for key in range(n):
        state, outcome = resolve_move(motion, motion_uniforms(motion.seed, key), S8, S9, landings)
        counts[outcome] += 1
        if outcome == "failed":
            assert state == S8  # a failed move keeps the state
        elif outcome == "reached":
            assert state == S9
        else:
            landed[state] += 1
    tolerance = 4 * np.sqrt(0.25 / n)  # four standard errors at worst
    assert abs(counts["failed"] / n - 0.2) < tolerance
    assert abs(counts["slipped"] / n - 0.3) < tolerance
    for state in landings:  # the landing is uniform among the candidates
        assert abs(landed[state] / counts["slipped"] - 1 / 3) < 4 * np.sqrt(0.25 / counts["slipped"])


def test_a_slip_with_nowhere_to_land_reaches_the_target():
    motion = Motion(slip_probability=1.0)
    assert resolve_move(motion, (0.5, 0.5), S8, S9, []) == (S9, "reached")
    assert resolve_move(Motion(), (0.0, 0.0), S8, S9, [3]) == (S9, "reached")


def test_motion_env_moves_only_to_the_target_its_start_or_a_neighbour(planar):
    lattice = planar.lattice()
    env = MotionEnv(FeatureTableEnv(lattice, paper_feature_table(lattice)),
                    Motion(fail_probability=0.3, slip_probability=0.3, seed=2), seed=0, executions=range(15))
    rng = np.random.default_rng(1)
    states = np.arange(15)
    for _ in range(200):
        actions = rng.integers(0, lattice.n_actions, 15)
        target = lattice.neighbours[states, actions]
        nxt, valid = env.step(states, actions)
        for s, t, n, v in zip(states, target, nxt, valid):
            if t == OFF_LATTICE:
                assert not v and n == s
            else:
                assert v and (n in (s, t) or n in lattice.neighbours[t])
        states = nxt
    assert env.outcomes["failed"] > 0 and env.outcomes["slipped"] > 0 and env.outcomes["reached"] > 0


def test_a_slip_never_lands_where_the_table_blocks_it(planar):
    lattice = planar.lattice()
    table = paper_feature_table(lattice).model_copy(update={"blocked": [(S9, 0)]})  # S9 up, to S4, is blocked
    env = MotionEnv(FeatureTableEnv(lattice, table, forbidden_states=[13]), Motion(slip_probability=1.0, seed=3),
                    seed=0, executions=[0])
    assert env.landings(S8, S9) == [9]  # S10 only: S4 blocked, S14 forbidden
    landed = {int(env.step(np.array([S8]), np.array([5]))[0][0]) for _ in range(20)}
    assert landed == {9}


def test_training_with_motion_is_reproducible_and_differs_from_without(planar):
    lattice = planar.lattice()
    base = FeatureTableEnv(lattice, paper_feature_table(lattice))
    motion = Motion(fail_probability=0.2, slip_probability=0.2, seed=5)
    runs = [train_vectorized(lattice, MotionEnv(base, motion, 3, range(4)), planar.learning, 3, [0, 4, 8, 14],
                             iterations=300) for _ in range(2)]
    plain = train_vectorized(lattice, base, planar.learning, 3, [0, 4, 8, 14], iterations=300)
    assert np.array_equal(runs[0].theta_history, runs[1].theta_history)
    assert not np.array_equal(runs[0].theta, plain.theta)
    off = train_vectorized(lattice, MotionEnv(base, Motion(), 3, range(4)), planar.learning, 3, [0, 4, 8, 14],
                           iterations=300)
    assert np.array_equal(off.theta_history, plain.theta_history)  # switched off, bit for bit as before


def test_motion_composes_with_the_centring_feature(planar):
    lattice = planar.lattice()
    s_obj = paper_feature_table(lattice).S_obj
    table = paper_feature_table(lattice).model_copy(update={"C": [0.3 if s > 0 else 1.0 for s in s_obj]})
    learning = type(planar.learning).model_validate({"features": ["dI_avg", "dS_obj", "B", "dC"]})
    env = MotionEnv(FeatureTableEnv(lattice, table), Motion(fail_probability=0.2, slip_probability=0.2, seed=1),
                    seed=0, executions=range(3))
    result = train_vectorized(lattice, env, learning, 0, [0, 7, 14], iterations=200)
    assert result.theta.shape == (3, 4) and env.outcomes["slipped"] > 0

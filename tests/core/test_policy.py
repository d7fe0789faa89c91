import numpy as np
import pytest

from tendril.core.policy import (
    actor_update,
    critic_update,
    critic_value,
    sample_action,
    score_function,
    softmax_policy,
    stay_weight,
    td_error,
)

STAY = np.array([False, True, False, False, True, False])


def log_pi(phi, theta, factor, a):
    return np.log(softmax_policy(phi, theta, factor)[a])


@pytest.mark.parametrize("seed", range(5))
def test_score_function_is_the_gradient_of_log_pi(seed):
    rng = np.random.default_rng(seed)
    phi = rng.normal(size=(6, 3))
    phi[STAY] = 0.0
    theta = rng.normal(size=3) * 2
    factor = stay_weight(STAY, 0.36)
    probs = softmax_policy(phi, theta, factor)
    for a in range(6):
        analytic = score_function(phi[a], phi, probs)
        h = 1e-6
        numeric = np.array([(log_pi(phi, theta + h * e, factor, a) - log_pi(phi, theta - h * e, factor, a)) / (2 * h)
                            for e in np.eye(3)])
        assert np.abs(analytic - numeric).max() < 1e-6


def test_stay_is_impossible_without_the_goal_and_scaled_with_it():
    phi = np.zeros((6, 3))
    assert softmax_policy(phi, np.ones(3), stay_weight(STAY, 0.0))[STAY].sum() == 0.0
    probs = softmax_policy(phi, np.ones(3), stay_weight(STAY, 0.5))
    assert probs[1] == pytest.approx(0.5 / (4 + 2 * 0.5))
    assert probs.sum() == pytest.approx(1.0)


def test_sampling_follows_the_probabilities_and_skips_zero_weights():
    probs = np.array([0.1, 0.0, 0.4, 0.2, 0.0, 0.3])
    u = np.random.default_rng(0).random(200_000)
    counts = np.bincount(sample_action(np.broadcast_to(probs, (len(u), 6)), u), minlength=6) / len(u)
    assert counts[1] == counts[4] == 0.0
    assert np.abs(counts - probs).max() < 0.005
    assert sample_action(probs, np.nextafter(1.0, 0.0)) == 5


def test_algorithm_one_updates():
    phi_sa, w = np.array([0.1, -0.2, 1.0]), np.array([1.0, 2.0, -3.0])
    q = critic_value(phi_sa, w)
    assert q == pytest.approx(0.1 - 0.4 - 3.0)
    assert td_error(-100.0, 0.95, 2.0, q) == pytest.approx(-100 + 1.9 - q)
    assert critic_update(w, 0.3, 2.0, phi_sa) == pytest.approx(w + 0.6 * phi_sa)
    assert actor_update(np.zeros(3), 0.1, phi_sa, q) == pytest.approx(0.1 * phi_sa * q)


def test_huge_logits_stay_finite():
    phi = np.array([[1e4, 0, 0]] + [[0, 0, 0]] * 5, float)
    probs = softmax_policy(phi, np.ones(3), stay_weight(STAY, 1.0))
    assert np.isfinite(probs).all() and probs[0] == pytest.approx(1.0)
    every_move_blocked = np.array([[0, 0, 1.0], [0, 0, 0]] * 3)
    probs = softmax_policy(every_move_blocked, np.array([0, 0, -900.0]), stay_weight(STAY, 0.0))
    assert np.isfinite(probs).all() and probs.sum() == pytest.approx(1.0)

import numpy as np

from tendril.core.rewards import reward


def test_each_case_of_eq1():
    assert reward(False, False, 0.0, 0.0) == -100  # invalid
    assert reward(True, True, 0.0, 0.4) == 5  # new state sees goal
    assert reward(True, True, 0.4, 0.0) == -5  # leaves the goal
    assert reward(True, True, 0.0, 0.0) == -0.05  # general movement


def test_precedence_and_staying():
    assert reward(False, False, 1.0, 1.0) == -100  # invalid wins, even in a goal state
    assert reward(True, True, 0.05, 0.36) == 5  # goal to goal counts as a new goal view
    assert reward(True, False, 1.0, 1.0) == -0.05  # staying in a goal state is no new view
    assert reward(True, False, 0.0, 0.0) == -0.05


def test_broadcasts_over_executions():
    r = reward(np.array([True, False, True]), np.array([True, False, True]), np.array([0, 0, 0.3]), np.array([0.2, 0, 0]))
    assert r.tolist() == [5, -100, -5]

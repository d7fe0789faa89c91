"""The reward of Eq. 1, computed from what the robot reports and shows.

Cases are checked in this order (docs/interpretation.md): an invalid move
(-100) wins; then entering a state that sees the goal (+5), including a move
from one goal-viewing state to another; then leaving a goal-viewing state for
one that does not (-5); everything else, staying included, costs -0.05.

With the centring feature (Sec. IV.A) a transition also earns
``centring_reward``: CENTRING_REWARD per unit the goal came closer to the
image centre, as much taken for one that moved it away.
"""

from __future__ import annotations

import numpy as np

INVALID = -100.0
NEW_STATE_SEES_GOAL = 5.0
LEAVES_GOAL = -5.0
MOVEMENT_COST = -0.05
# Sec. IV.A names a reward for centring but no size. At 5, as much as a new goal view, bringing the
# goal from the frame's edge to its centre (C from about 1 to 0) is worth finding it.
CENTRING_REWARD = 5.0


def sees_goal(s_obj: np.ndarray | float) -> np.ndarray:
    """A state sees the goal when any goal pixel was segmented (S_obj > 0)."""
    return np.asarray(s_obj) > 0.0


def reward(valid, moved, s_obj_before, s_obj_after) -> np.ndarray:
    """Eq. 1: R_s^a for a transition; arguments broadcast over executions."""
    valid, moved = np.asarray(valid, bool), np.asarray(moved, bool)
    before, after = sees_goal(s_obj_before), sees_goal(s_obj_after)
    return np.where(
        ~valid,
        INVALID,
        np.where(
            moved & after,
            NEW_STATE_SEES_GOAL,
            np.where(moved & before & ~after, LEAVES_GOAL, MOVEMENT_COST),
        ),
    )


def centring_reward(centre_before, centre_after) -> np.ndarray:
    """Sec. IV.A's reward for centring the goal: -CENTRING_REWARD * dC, dC = C(s') - C(s).

    Positive when the goal's distance from the image centre shrinks. Zero for
    a move between two states that do not see the goal (both C = 1), for
    staying and for a refused move (s' = s).
    """
    return -CENTRING_REWARD * (np.asarray(centre_after, np.float64) - np.asarray(centre_before, np.float64))

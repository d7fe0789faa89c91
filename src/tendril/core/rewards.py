"""The reward of Eq. 1, computed from what the robot reports and shows.

Cases are checked in this order (docs/interpretation.md): an invalid move
(-100) wins; then entering a state that sees the goal (+5), including a move
from one goal-viewing state to another; then leaving a goal-viewing state for
one that does not (-5); everything else, staying included, costs -0.05.
"""

from __future__ import annotations

import numpy as np

INVALID = -100.0
NEW_STATE_SEES_GOAL = 5.0
LEAVES_GOAL = -5.0
MOVEMENT_COST = -0.05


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

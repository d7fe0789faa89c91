"""Image features (Eq. 7) and state-action features (Eq. 8).

The learner is model-free: it knows the lattice (which moves leave it) and
what it has itself observed, nothing of the simulator. ``FeatureMemory``
holds that knowledge; ``state_action_features`` turns it into Phi(s, a) for
every action of a state (docs/interpretation.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .lattice import OFF_LATTICE, Lattice
from .scenario import Segmentation

N_FEATURES = 3  # [dI_avg, dS_obj, B]


def goal_mask(rgb: np.ndarray, seg: Segmentation) -> np.ndarray:
    """Pixels whose colour falls in the scenario's HSV range (the goal object)."""
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    return cv2.inRange(hsv, np.array(seg.hsv_low, np.uint8), np.array(seg.hsv_high, np.uint8)) > 0


def image_features(rgb: np.ndarray, seg: Segmentation) -> tuple[float, float]:
    """Eq. 7: Phi(s) = [I_avg, S_obj], both in [0, 1].

    I_avg is the mean grey intensity; S_obj the goal's share of the frame,
    scaled so that ``seg.saturation_fraction`` (1/10 in the paper) gives 1.
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 RGB image, got {rgb.shape} {rgb.dtype}")
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    i_avg = float(grey.mean()) / 255.0
    pixels = int(goal_mask(rgb, seg).sum())
    if pixels < seg.min_pixels:
        return i_avg, 0.0
    share = pixels / (rgb.shape[0] * rgb.shape[1])
    return i_avg, min(share / seg.saturation_fraction, 1.0)


@dataclass
class FeatureMemory:
    """What a learner knows: features of observed states, transitions found blocked.

    Arrays carry any leading batch shape, so one memory can serve N executions.
    """

    seen: np.ndarray  # (..., n_states) bool
    i_avg: np.ndarray  # (..., n_states)
    s_obj: np.ndarray  # (..., n_states)
    blocked: np.ndarray  # (..., n_states, n_actions) bool

    @classmethod
    def empty(cls, lattice: Lattice, batch: tuple[int, ...] = ()) -> FeatureMemory:
        return cls(
            seen=np.zeros(batch + (lattice.n_states,), bool),
            i_avg=np.zeros(batch + (lattice.n_states,)),
            s_obj=np.zeros(batch + (lattice.n_states,)),
            blocked=np.zeros(batch + (lattice.n_states, lattice.n_actions), bool),
        )

    def to_dict(self) -> dict:
        return {k: getattr(self, k).tolist() for k in ("seen", "i_avg", "s_obj", "blocked")}

    @classmethod
    def from_dict(cls, data: dict) -> FeatureMemory:
        return cls(
            seen=np.asarray(data["seen"], bool),
            i_avg=np.asarray(data["i_avg"], np.float64),
            s_obj=np.asarray(data["s_obj"], np.float64),
            blocked=np.asarray(data["blocked"], bool),
        )


def state_action_features(lattice: Lattice, memory: FeatureMemory, state: np.ndarray) -> np.ndarray:
    """Eq. 8: Phi(s, a) = [dI_avg, dS_obj, B] for every action a of ``state``.

    ``state`` has the memory's batch shape; the result is (..., n_actions, 3).
    B = 1 for a move off the lattice (known from the lattice) or one the robot
    reported invalid; such a move changes nothing, so its deltas are 0. An
    unobserved neighbour counts as no change, [0, 0, 0]. The current state's
    own features are the memory's: a robot deciding in ``state`` has just seen
    it, so during learning it is always observed; were it not, every delta is
    0 (nothing is known to change), never a neighbour's absolute value.
    """
    state = np.asarray(state)
    n_states = memory.seen.shape[-1]
    # Flat indexing: the batch's k-th row starts at k * n_states (faster than take_along_axis).
    row = (np.arange(state.size) * n_states).reshape(state.shape)
    here = row + state
    target = lattice.neighbours[state]  # (..., A)
    boundary = (target == OFF_LATTICE) | memory.blocked.reshape(-1, lattice.n_actions)[here]
    there = row[..., None] + np.where(target == OFF_LATTICE, state[..., None], target)
    seen_flat = memory.seen.reshape(-1)
    seen = seen_flat[there] & seen_flat[here][..., None] & ~boundary

    def delta(values: np.ndarray) -> np.ndarray:
        flat = values.reshape(-1)
        return np.where(seen, flat[there] - flat[here][..., None], 0.0)

    return np.stack([delta(memory.i_avg), delta(memory.s_obj), boundary.astype(np.float64)], axis=-1)

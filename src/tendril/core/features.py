"""Image features (Eq. 7) and state-action features (Eq. 8), with the optional centring feature.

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
NO_GOAL_CENTRE_DISTANCE = 1.0  # C when no goal is seen: as far from the centre as a view can put it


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


def centre_distance(rgb: np.ndarray, seg: Segmentation) -> float:
    """Sec. IV.A's centring cue: C = |goal centroid - image centre| / half-diagonal, in [0, 1].

    The centroid is that of the goal pixels the segmentation finds (the
    pixels S_obj counts), taken at pixel centres. With fewer than
    ``seg.min_pixels`` of them S_obj is 0 and C is NO_GOAL_CENTRE_DISTANCE
    (1): no view is worse centred than none (docs/interpretation.md).
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 RGB image, got {rgb.shape} {rgb.dtype}")
    rows, cols = np.nonzero(goal_mask(rgb, seg))
    if rows.size < seg.min_pixels:
        return NO_GOAL_CENTRE_DISTANCE
    height, width = rgb.shape[:2]
    dx, dy = float(cols.mean()) + 0.5 - width / 2, float(rows.mean()) + 0.5 - height / 2
    return min(float(np.hypot(dx, dy) / (np.hypot(width, height) / 2)), 1.0)


@dataclass
class FeatureMemory:
    """What a learner knows: features of observed states, transitions found blocked.

    Arrays carry any leading batch shape, so one memory can serve N executions.
    """

    seen: np.ndarray  # (..., n_states) bool
    i_avg: np.ndarray  # (..., n_states)
    s_obj: np.ndarray  # (..., n_states)
    blocked: np.ndarray  # (..., n_states, n_actions) bool
    # (..., n_states) C of each state, only when Phi carries dC: None keeps the paper's three features
    centre: np.ndarray | None = None

    @classmethod
    def empty(cls, lattice: Lattice, batch: tuple[int, ...] = (), centring: bool = False) -> FeatureMemory:
        return cls(
            seen=np.zeros(batch + (lattice.n_states,), bool),
            i_avg=np.zeros(batch + (lattice.n_states,)),
            s_obj=np.zeros(batch + (lattice.n_states,)),
            blocked=np.zeros(batch + (lattice.n_states, lattice.n_actions), bool),
            centre=np.zeros(batch + (lattice.n_states,)) if centring else None,
        )

    @property
    def n_features(self) -> int:
        """The length of Phi(s, a) this memory gives: 3, or 4 with the centring feature."""
        return N_FEATURES if self.centre is None else N_FEATURES + 1

    def arrays(self) -> tuple[np.ndarray, ...]:
        """Its arrays in field order, ``centre`` only when present: for slicing and stacking alike."""
        base = (self.seen, self.i_avg, self.s_obj, self.blocked)
        return base if self.centre is None else base + (self.centre,)

    def to_dict(self) -> dict:
        # "centre" only when present: a 3-feature checkpoint is written as it always was
        keys = ("seen", "i_avg", "s_obj", "blocked") + (() if self.centre is None else ("centre",))
        return {k: getattr(self, k).tolist() for k in keys}

    @classmethod
    def from_dict(cls, data: dict) -> FeatureMemory:
        return cls(
            seen=np.asarray(data["seen"], bool),
            i_avg=np.asarray(data["i_avg"], np.float64),
            s_obj=np.asarray(data["s_obj"], np.float64),
            blocked=np.asarray(data["blocked"], bool),
            centre=np.asarray(data["centre"], np.float64) if "centre" in data else None,
        )


def state_action_features(lattice: Lattice, memory: FeatureMemory, state: np.ndarray) -> np.ndarray:
    """Eq. 8: Phi(s, a) = [dI_avg, dS_obj, B] for every action a of ``state``, then dC if the memory has C.

    ``state`` has the memory's batch shape; the result is (..., n_actions, 3)
    (or 4: dC, the change of the goal's distance from the image centre, Sec. IV.A).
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

    columns = [delta(memory.i_avg), delta(memory.s_obj), boundary.astype(np.float64)]
    if memory.centre is not None:
        columns.append(delta(memory.centre))
    return np.stack(columns, axis=-1)

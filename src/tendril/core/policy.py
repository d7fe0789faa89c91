"""The softmax policy and its linear critic: Eq. 4, 5, 6 and 9, and Algorithm 1's updates.

Every function broadcasts over leading batch axes, so the one-execution loop
(qac.py) and the vectorised trainer (vectorized.py) call the very same code.
Reductions over actions use cumulative sums, which add in a fixed order
whatever the batch shape: that keeps the two bit-for-bit equal.
"""

from __future__ import annotations

import numpy as np


MAX_LOGIT = 700.0


def linear(phi: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Phi(s, a)^T params over the last axis; params (..., 3) or (..., 4) broadcasts over actions.

    Summed left to right, component by component: for three features exactly
    the arithmetic it always had, and the same in every trainer.
    """
    p = params[..., None, :]
    total = phi[..., 0] * p[..., 0] + phi[..., 1] * p[..., 1] + phi[..., 2] * p[..., 2]
    for k in range(3, phi.shape[-1]):
        total = total + phi[..., k] * p[..., k]
    return total


def stay_weight(stay_mask: np.ndarray, s_obj_here: np.ndarray) -> np.ndarray:
    """Eq. 9's factor: S_obj(s) for the actions that stay, 1 for the others."""
    return np.where(stay_mask, np.asarray(s_obj_here)[..., None], 1.0)


def softmax_policy(phi: np.ndarray, theta: np.ndarray, factor: np.ndarray) -> np.ndarray:
    """Eq. 4 with Eq. 9: pi(a|s) proportional to c_a exp(Phi(s, a)^T theta).

    ``factor`` is c_a from ``stay_weight`` (Eq. 9). Returns (..., n_actions).
    """
    # exp overflows past 709 and underflows to 0 below -745 (a state whose every
    # move is blocked, with a large negative theta_3); clipping keeps the
    # probabilities finite without a costly max-shift, changing them by < 1e-300.
    weights = factor * np.exp(np.clip(linear(phi, theta), -MAX_LOGIT, MAX_LOGIT))
    total = np.add.accumulate(weights, axis=-1)[..., -1:]
    return weights / total


def sample_action(probs: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Inverse-CDF draw of an action from uniform numbers ``u`` in [0, 1)."""
    cdf = np.add.accumulate(probs, axis=-1)
    total = cdf[..., -1:]
    # The cap keeps the threshold below the total when u * total rounds up to it.
    threshold = np.minimum(np.asarray(u)[..., None] * total, np.nextafter(total, 0.0))
    return np.argmax(cdf > threshold, axis=-1)


def expected_features(phi: np.ndarray, probs: np.ndarray) -> np.ndarray:
    """E[Phi(s, .)] under the policy, (..., n_features)."""
    return np.add.accumulate(probs[..., None] * phi, axis=-2)[..., -1, :]


def score_function(phi_sa: np.ndarray, phi: np.ndarray, probs: np.ndarray) -> np.ndarray:
    """Eq. 5: grad_theta log pi(s, a) = Phi(s, a) - E[Phi(s, .)].

    Eq. 9's constant factor does not depend on theta, so the formula holds for
    the modified policy too, with the expectation under it.
    """
    return phi_sa - expected_features(phi, probs)


def critic_value(phi_sa: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Eq. 6: Q_w(s, a) = Phi(s, a)^T w for one chosen action, phi_sa (..., n_features)."""
    return linear(phi_sa[..., None, :], w)[..., 0]


def td_error(r, gamma: float, q_next, q_here) -> np.ndarray:
    """Algorithm 1, line 7: delta = r + gamma Q_w(s', a') - Q_w(s, a)."""
    return r + gamma * q_next - q_here


def actor_update(theta: np.ndarray, alpha: float, score: np.ndarray, q_here) -> np.ndarray:
    """Algorithm 1, line 8: theta + alpha grad log pi(s, a) Q_w(s, a)."""
    return theta + alpha * score * np.asarray(q_here)[..., None]


def critic_update(w: np.ndarray, beta: float, delta, phi_sa: np.ndarray) -> np.ndarray:
    """Algorithm 1, line 9: w + beta delta Phi(s, a)."""
    return w + beta * np.asarray(delta)[..., None] * phi_sa

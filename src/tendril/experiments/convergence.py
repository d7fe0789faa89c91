"""Sec. III.C and III.D: theta against iteration (Fig. 4) and the learning-rate sweeps (Figs. 5, 6)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from tendril.core.scenario import Scenario  # noqa: E402

THETA_LABELS = (r"$\theta_1$ ($\Delta I_{avg}$)", r"$\theta_2$ ($\Delta S_{obj}$)", r"$\theta_3$ ($B$)")
SWEEPS = {
    "alpha": {"values": [0.001, 0.01, 0.1, 0.5, 1.0], "fixed": {"beta": 0.2}},
    "beta": {"values": [0.002, 0.02, 0.2, 0.3, 0.6, 1.0], "fixed": {"alpha": 0.1}},
}


def with_learning(scenario: Scenario, **changes: float) -> Scenario:
    return scenario.model_copy(update={"learning": scenario.learning.model_copy(update=changes)})


def summary(history: np.ndarray) -> dict:
    """Mean and standard deviation over executions of a (T + 1, N, 3) theta history."""
    return {"mean": history.mean(axis=1).tolist(), "std": history.std(axis=1).tolist(),
            "final": history[-1].tolist()}


REPORTED_ITERATIONS = (100, 400, 800, 1000, 2000)


def seeds_convergence(histories: dict[int, np.ndarray]) -> dict:
    """Spread over seeds of each seed's mean theta at the reported iterations, and of theta_2's settling.

    ``histories`` maps a seed to its (T + 1, runs, 3) theta history. Settling is
    theta_2's relative growth over the second half of the run (Fig. 4: from
    1000 to 2000 iterations), where the paper's curve plateaus.
    """
    last = min(len(h) for h in histories.values()) - 1
    half = last // 2
    means = {seed: h.mean(axis=1) for seed, h in histories.items()}
    at = [it for it in REPORTED_ITERATIONS if it <= last] + ([last] if last not in REPORTED_ITERATIONS else [])
    growth = [float(m[last, 1] / m[half, 1] - 1.0) if m[half, 1] else float("inf") for m in means.values()]
    stack = np.stack([means[seed] for seed in histories])  # (seeds, T + 1, 3)
    return {
        "seeds": list(histories),
        "half": half,
        "last": last,
        "theta_at": {str(it): {"per_seed": stack[:, it].tolist(), "mean": stack[:, it].mean(axis=0).tolist(),
                               "std": stack[:, it].std(axis=0).tolist()} for it in at},
        "theta_2_growth_second_half": {"per_seed": growth, "mean": float(np.mean(growth)), "std": float(np.std(growth))},
    }


def plot_convergence(history: np.ndarray, path: Path, title: str) -> None:
    """Fig. 4: each theta's mean over executions, with one standard deviation shaded."""
    mean, std = history.mean(axis=1), history.std(axis=1)
    steps = np.arange(len(mean))
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    for k, label in enumerate(THETA_LABELS):
        ax.plot(steps, mean[:, k], label=label, lw=1.6)
        ax.fill_between(steps, mean[:, k] - std[:, k], mean[:, k] + std[:, k], alpha=0.25)
    ax.set(xlabel="iteration", ylabel="policy parameter", title=title)
    ax.axhline(0, color="0.6", lw=0.6)
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_sweep(name: str, results: dict[float, np.ndarray], path: Path, title: str) -> None:
    """Figs. 5 and 6: one panel per theta, one line per learning-rate value (mean over samples)."""
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), dpi=110)
    for k, ax in enumerate(axes):
        for value, history in results.items():
            ax.plot(history.mean(axis=1)[:, k], label=f"{name} = {value:g}", lw=1.3)
        ax.set(xlabel="iteration", title=THETA_LABELS[k])
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("policy parameter (mean of samples)")
    axes[-1].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)

"""The deep-RL baseline's report: a summary per method, the policies beside each other, the learning curves."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from rich.console import Console
from rich.table import Table

from .baseline_eval import steps_to

GOALS = {"best_view": "best view (S_obj max)", "goal_in_view": "any goal view (S_obj > 0)"}
LABELS = {"qac": "QAC (Algorithm 1)", "ppo": "PPO, CNN on pixels", "sac": "SAC, CNN on pixels"}
STYLE = {"qac": "tab:blue", "ppo": "tab:orange", "sac": "tab:green"}


def method_summary(curve: list[dict], table: np.ndarray, wall_time_s: float, steps: int) -> dict:
    """One method's part of baseline.json: its curve, steps to 95 %, final rates and table (actions x states, %)."""
    return {
        "steps": int(steps),
        "wall_time_s": round(float(wall_time_s), 2),
        "steps_to_95": {goal: steps_to(curve, goal) for goal in GOALS},
        "final": {goal: round(curve[-1][goal], 4) for goal in GOALS},
        "curve": [{"steps": p["steps"], **{g: round(p[g], 4) for g in GOALS}} for p in curve],
        "percent": np.round(np.asarray(table).T * 100.0, 2).tolist(),
    }


def _order(report: dict) -> list[str]:
    return [m for m in ("ppo", "sac", "qac") if m in report["methods"]]


def _steps_cell(value: int | None, trained: int) -> str:
    return f"{value:,}" if value is not None else f"not within {trained:,}"


def summary_rows(report: dict) -> list[list[str]]:
    rows = []
    for m in _order(report):
        data = report["methods"][m]
        rows.append([LABELS[m], f"{data['steps']:,}", f"{data['wall_time_s']:.0f} s",
                     *(_steps_cell(data["steps_to_95"][g], data["steps"]) for g in GOALS),
                     *(f"{100 * data['final'][g]:.1f} %" for g in GOALS)])
    return rows


SUMMARY_HEADER = ["method", "steps trained", "wall time", "steps to 95 %, best view", "steps to 95 %, any view",
                  "final, best view", "final, any view"]


def policy_rows(report: dict) -> list[list[str]]:
    """Per state, per action: the methods' probabilities in percent, 'ppo / sac / qac'."""
    order = _order(report)
    rows = []
    for s, state in enumerate(report["states"]):
        cells = [" / ".join(f"{report['methods'][m]['percent'][a][s]:.1f}" for m in order)
                 for a in range(len(report["actions"]))]
        rows.append([state, *cells])
    return rows


def table_markdown(report: dict) -> str:
    order = " / ".join(m.upper() for m in _order(report))
    lines = [f"# Deep-RL baseline on {report['scenario']} (seed {report['seed']})", "",
             f"Evaluation: one episode from every start that is not a goal view, {report['horizon']} steps; "
             f"best view = {', '.join(report['goal_views']['best_view'])}; "
             f"any goal view = {', '.join(report['goal_views']['goal_in_view'])}.", "",
             "| " + " | ".join(SUMMARY_HEADER) + " |", "|" + "---|" * len(SUMMARY_HEADER)]
    lines += ["| " + " | ".join(row) + " |" for row in summary_rows(report)]
    lines += ["", f"Final policy, percent ({order}):", "",
              "| state | " + " | ".join(report["actions"]) + " |", "|" + "---|" * (len(report["actions"]) + 1)]
    lines += ["| " + " | ".join(row) + " |" for row in policy_rows(report)]
    return "\n".join(lines) + "\n"


def print_report(report: dict, console: Console) -> None:
    summary = Table(title=f"{report['scenario']}: reaching the goal in {report['horizon']} steps")
    for column in SUMMARY_HEADER:
        summary.add_column(column)
    for row in summary_rows(report):
        summary.add_row(*row)
    console.print(summary)
    if len(report["states"]) > 30:  # the spatial lattice's table is in baseline.json and table.md
        return
    policy = Table(title="final policy, percent (" + " / ".join(m.upper() for m in _order(report)) + ")")
    for column in ["state", *report["actions"]]:
        policy.add_column(column)
    for row in policy_rows(report):
        policy.add_row(*row)
    console.print(policy)


def plot_curves(report: dict, path: Path) -> None:
    """Success rate against environment steps, one panel per goal definition, the 95 % line dashed."""
    fig = Figure(figsize=(10, 4))  # no pyplot: no GUI backend, no global state
    axes = fig.subplots(1, 2, sharey=True)
    for ax, (goal, title) in zip(axes, GOALS.items()):
        for m in _order(report):
            curve = report["methods"][m]["curve"]
            ax.plot([p["steps"] for p in curve], [100 * p[goal] for p in curve], color=STYLE[m], label=LABELS[m],
                    marker="o", markersize=2.5, linewidth=1.2)
        ax.axhline(100 * report["threshold"], color="0.5", linestyle="--", linewidth=0.8)
        ax.set_xscale("symlog", linthresh=100)  # linear to 100 (step 0 is the untrained policy), then log
        ax.set_xlim(left=0)
        ax.set_xlabel("environment steps (QAC: iterations of one execution)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"episodes reaching it within {report['horizon']} steps (%)")
    axes[0].set_ylim(0, 102)
    axes[0].legend(loc="lower right", fontsize=8)
    fig.suptitle(f"{report['scenario']}: learning curves, seed {report['seed']}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)

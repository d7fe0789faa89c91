"""`tendril experiment uncertain`: Table I when moves may fail or slip (Sec. IV, core/motion.py).

Each condition (a fail or a slip probability) runs Table I's protocol on the
planar scene's rendered features through ``MotionEnv``, which draws every
move's outcome exactly as the robot service does; tests/learner/test_pipeline_motion.py
holds the pipeline to the same bits. ``--pipeline`` runs the conditions
through the router and robot service instead (minutes each, not seconds).
Reported per condition and seed: Table I's structure, the distance from the
paper's table and from the deterministic case's on the same seed, and how many
moves failed or slipped.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich import box
from rich.console import Console
from rich.table import Table

from tendril.core.scenario import Motion, Scenario
from tendril.errors import InputError
from tendril.files import check_writable_dir, load_scenario, write_json
from tendril.options import ZenohConfig
from tendril.paper import mean_absolute_difference, paper_table

DETERMINISTIC = "deterministic"


def conditions(fails: list[float], slips: list[float], motion_seed: int) -> dict[str, Motion]:
    """The deterministic case first, then one condition per fail and per slip probability (0: none)."""
    found = {DETERMINISTIC: Motion()}
    found.update({f"fail-{p:g}": Motion(fail_probability=p, seed=motion_seed) for p in fails if p > 0})
    found.update({f"slip-{p:g}": Motion(slip_probability=p, seed=motion_seed) for p in slips if p > 0})
    return found


def with_motion(scenario: Scenario, motion: Motion) -> Scenario:
    return scenario.model_copy(update={"motion": motion})


def offline_table(scenario: Scenario, env, motion: Motion, seed: int, runs_per_state: int, steps: int):
    """Table I's protocol on ``env`` under ``motion``: (TableResult, the moves' outcome counts)."""
    from tendril.core.motion import MotionEnv
    from tendril.core.vectorized import train_vectorized

    from .table_protocol import protocol_starts, table_from_result

    lattice = scenario.lattice()
    starts = protocol_starts(lattice, runs_per_state)
    moving = MotionEnv(env, motion, seed, range(len(starts)))
    result = train_vectorized(lattice, moving, scenario.learning, seed, starts, iterations=steps)
    return table_from_result(lattice, result, seed), dict(moving.outcomes)


def pipeline_table(scenario: Scenario, motion: Motion, seed: int, runs_per_state: int, steps: int, robots: int,
                   folder: Path, zenoh_config: Path | None):
    """The same through the router and a robot service serving the condition's scenario file."""
    from tendril.core.tables import stack_memories

    from .pipeline import pipeline_session, records_memories, records_theta, run_remote
    from .table_protocol import TableResult, protocol_starts

    lattice = scenario.lattice()
    condition = with_motion(scenario, motion)
    scenario_file = folder / "scenario.json"
    write_json(scenario_file, json.loads(condition.model_dump_json()))
    ids = [f"uncertain-{k}" for k in range(robots)]
    starts = protocol_starts(lattice, runs_per_state).tolist()
    with pipeline_session(str(scenario_file), ids, log_dir=folder / "logs", zenoh_config=zenoh_config) as session:
        records = run_remote(session, condition, ids, starts, seed, steps, f"uncertain-{seed}")
    final, history = records_theta(records)
    table = TableResult.from_runs(lattice, stack_memories(records_memories(records)), final, history, seed)
    return table, None  # the robots count their outcomes, not the learner


def summarise(lattice, tables: dict[str, dict[int, object]], outcomes: dict) -> dict:
    """Per condition and seed: structure, distance from the paper and from the deterministic case."""
    from .table_protocol import table_one_structure

    paper = np.asarray(paper_table()["percent"])
    report = {}
    for name, by_seed in tables.items():
        rows = {}
        for seed, table in by_seed.items():
            base = tables[DETERMINISTIC][seed].percent
            rows[str(seed)] = {"mae_paper": mean_absolute_difference(table.percent, paper),
                               "mae_deterministic": mean_absolute_difference(table.percent, base),
                               "structure": table_one_structure(lattice, table.percent),
                               "outcomes": outcomes[name][seed]}
        report[name] = {"per_seed": rows,
                        "mae_paper_mean": float(np.mean([r["mae_paper"] for r in rows.values()])),
                        "mae_deterministic_mean": float(np.mean([r["mae_deterministic"] for r in rows.values()]))}
    return report


def print_report(report: dict, console: Console) -> None:
    table = Table(title="Table I under uncertain transitions (scene reading; means over seeds)", box=box.SIMPLE_HEAD)
    for column in ("condition", "MAE vs paper", "MAE vs deterministic", "stays in", "max off-lattice %",
                   "min into S9/S12 %", "moves failed / slipped"):
        table.add_column(column, justify="left" if column in ("condition", "stays in") else "right")
    for name, entry in report.items():
        rows = list(entry["per_seed"].values())
        stays = sorted({s for r in rows for s in r["structure"]["stay_states"]}, key=lambda s: int(s[1:]))
        counts = [r["outcomes"] for r in rows if r["outcomes"]]
        share = ("-" if not counts else
                 "{:.1%} / {:.1%}".format(*(sum(c[k] for c in counts) / sum(sum(c.values()) for c in counts)
                                           for k in ("failed", "slipped"))))
        table.add_row(name, f"{entry['mae_paper_mean']:.2f}", f"{entry['mae_deterministic_mean']:.2f}",
                      ", ".join(stays), f"{max(r['structure']['max_off_lattice_percent'] for r in rows):.2f}",
                      f"{min(r['structure']['min_into_goal_percent'] for r in rows):.1f}", share)
    console.print(table)


def plot_report(report: dict, path: Path) -> None:
    """Each condition's distance from the paper and from the deterministic case, one dot per seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(report)
    fig, ax = plt.subplots(figsize=(7, 3.6), dpi=120)
    for offset, (key, label) in zip((-0.12, 0.12), (("mae_paper", "from the paper's Table I"),
                                                    ("mae_deterministic", "from the deterministic case"))):
        for i, name in enumerate(names):
            values = [row[key] for row in report[name]["per_seed"].values()]
            ax.scatter([i + offset] * len(values), values, s=18, color="C0" if key == "mae_paper" else "C1",
                       label=label if i == 0 else None)
            ax.hlines(np.mean(values), i + offset - 0.1, i + offset + 0.1, color="0.2", lw=1.2)
    ax.set_xticks(range(len(names)), names)
    ax.set(ylabel="mean absolute difference (points)", ylim=(0, None),
           title="Table I under uncertain transitions (dots: seeds, bars: mean)")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def uncertain(
    out: Annotated[Path, typer.Option("--out", help="folder for uncertain.json and each condition's table.json")],
    seeds: Annotated[list[int] | None, typer.Option("--seed", help="base seed of Table I's runs; repeat it")] = None,
    fails: Annotated[list[float] | None, typer.Option(
        "--fail", min=0.0, max=1.0, help="a fail probability to measure (repeat it; 0: none); default 0.1 and 0.3")] = None,
    slips: Annotated[list[float] | None, typer.Option(
        "--slip", min=0.0, max=1.0, help="a slip probability to measure (repeat it; 0: none); default 0.1 and 0.3")] = None,
    motion_seed: Annotated[int, typer.Option("--motion-seed", min=0, help="motion.seed of every condition")] = 0,
    scenario: Annotated[str, typer.Option("--scenario", help="a planar scenario name or file")] = "planar",
    runs_per_state: Annotated[int, typer.Option("--runs-per-state", min=1)] = 10,
    iterations: Annotated[int | None, typer.Option("--iterations", min=1, help="override the scenario's")] = None,
    pipeline: Annotated[bool, typer.Option(
        "--pipeline", help="through the router and robot service (minutes a condition), not offline")] = False,
    robots: Annotated[int, typer.Option("--robots", min=1, max=64, help="with --pipeline: robots to start")] = 15,
    zenoh_config: ZenohConfig = None,
) -> None:
    """Table I's protocol with moves that fail (stay put) or slip (land beside the target), against the paper."""
    check_writable_dir(out)  # before any work: a typo in --out costs nothing
    from tendril.core.feature_table import FeatureTableEnv
    from tendril.robot_sim.scene import TendrilScene
    from tendril.robot_sim.snapshot import feature_table, state_images

    console = Console()
    sc = load_scenario(scenario)
    lattice = sc.lattice()
    if lattice.n_states != 15 or lattice.n_actions != 6:
        raise InputError(f"scenario {sc.name!r} is not on Table I's planar lattice (15 states, 6 actions)")
    seeds = list(dict.fromkeys(seeds or [0]))
    steps = iterations or sc.learning.iterations
    plan = conditions([0.1, 0.3] if fails is None else fails, [0.1, 0.3] if slips is None else slips, motion_seed)
    started = time.monotonic()
    env = None
    if not pipeline:
        with TendrilScene(sc) as scene:  # the robot's own pictures, rendered once for every condition
            env = FeatureTableEnv(lattice, feature_table(scene, state_images(scene)), sc.virtual_state_indices())
    tables: dict[str, dict[int, object]] = {}
    outcomes: dict[str, dict[int, dict | None]] = {}
    for name, motion in plan.items():
        tables[name], outcomes[name] = {}, {}
        for seed in seeds:
            folder = out / name / f"seed-{seed}"
            console.print(f"{name}, seed {seed}: {runs_per_state * lattice.n_states} runs x {steps} iterations"
                          f"{' through the pipeline' if pipeline else ''}")
            if pipeline:
                table, counts = pipeline_table(sc, motion, seed, runs_per_state, steps, robots, folder, zenoh_config)
            else:
                table, counts = offline_table(with_motion(sc, motion), env, motion, seed, runs_per_state, steps)
            write_json(folder / "table.json", table.table_json())
            tables[name][seed], outcomes[name][seed] = table, counts
    report = summarise(lattice, tables, outcomes)
    wall = time.monotonic() - started
    write_json(out / "uncertain.json", {"scenario": sc.name, "seeds": seeds, "iterations": steps,
                                        "runs_per_state": runs_per_state, "pipeline": pipeline,
                                        "motion_seed": motion_seed, "wall_s": round(wall, 1),
                                        "conditions": {k: v.model_dump() for k, v in plan.items()},
                                        "results": report})
    plot_report(report, out / "uncertain.png")
    print_report(report, console)
    console.print(f"wall time {wall:.1f} s; wrote {out / 'uncertain.json'} and {out / 'uncertain.png'}")

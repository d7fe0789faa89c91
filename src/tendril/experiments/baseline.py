"""`tendril experiment baseline`: PPO and SAC on raw pixels against the paper's QAC, on one rendered scene.

torch and stable-baselines3 come with the ``baseline`` extra and are imported
only here, inside the command, so the rest of Tendril works without them.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from tendril.console import progress_bar
from tendril.errors import InputError
from tendril.files import check_writable_dir, load_scenario, write_json

DEFAULT_STEPS = {"ppo": 50_000, "sac": 3_000}  # SAC updates its networks every step: 3000 take about as long


def require_baseline_packages() -> None:
    """InputError naming the extra to install when torch or stable-baselines3 is missing."""
    try:
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError:
        raise InputError('missing torch or stable-baselines3: pip install -e ".[baseline]"') from None


def baseline(
    out: Annotated[Path, typer.Option("--out", help="folder for baseline.json, table.md and learning_curve.png")],
    algos: Annotated[list[str] | None, typer.Option(
        "--algo", help="ppo (lattice actions) or sac (bending increments); repeat it for both")] = None,
    scenario: Annotated[str, typer.Option("--scenario", help="scenario name or file")] = "planar",
    seed: Annotated[int, typer.Option("--seed")] = 0,
    steps: Annotated[int | None, typer.Option(
        "--steps", min=1, help="environment steps per deep-RL method (default: ppo 50000, sac 3000)")] = None,
    qac_iterations: Annotated[int | None, typer.Option(
        "--qac-iterations", min=1, help="QAC's iterations per execution (default: the scenario's)")] = None,
    horizon: Annotated[int, typer.Option("--horizon", min=1, max=1000, help="steps per evaluation episode")] = 20,
    points: Annotated[int, typer.Option(
        "--points", min=2, max=1000, help="evaluations along each learning curve")] = 25,
) -> None:
    """Deep-RL baseline (Sec. IV's future work): PPO/SAC with a CNN on the tip image vs QAC (Algorithm 1).

    Each method is judged on the same rendered scene: the share of evaluation
    episodes (one from every start, --horizon steps) that reach the best view
    (S_obj at its maximum) or any goal view, as it learns; the steps to 95 %;
    wall time; and its final policy per state beside QAC's, as Table I.
    """
    algos = list(dict.fromkeys(algos or ["ppo"]))
    bad = [a for a in algos if a not in ("ppo", "sac")]
    if bad:
        raise InputError(f"--algo {bad[0]!r}: choose ppo or sac")
    check_writable_dir(out)  # before any work: a typo in --out costs nothing
    require_baseline_packages()
    from tendril.robot_sim.scene import TendrilScene
    from .baseline_report import plot_curves, print_report, table_markdown

    console = Console()
    sc = load_scenario(scenario)
    load = os.getloadavg()
    with TendrilScene(sc) as scene:  # one scene for every environment: a scene's first picture costs seconds
        report = _run(scene, sc, algos, seed, steps, qac_iterations, horizon, points, console)
    report["load_average_at_start"] = [round(v, 2) for v in load]
    write_json(out / "baseline.json", report)
    (out / "table.md").write_text(table_markdown(report), encoding="utf-8")
    plot_curves(report, out / "learning_curve.png")
    print_report(report, console)
    console.print(f"wrote {out / 'baseline.json'}, {out / 'table.md'} and {out / 'learning_curve.png'}")


def _run(scene, sc, algos: list[str], seed: int, steps: int | None, qac_iterations: int | None, horizon: int,
         points: int, console: Console) -> dict:
    from .baseline_eval import SUCCESS_THRESHOLD, qac_curve, render_truth
    from .baseline_report import method_summary
    from .baseline_sb3 import train_baseline

    truth = render_truth(scene)
    methods: dict[str, dict] = {}
    iterations = qac_iterations or sc.learning.iterations
    started = time.perf_counter()
    curve, table, theta = qac_curve(sc, truth, seed, iterations, max(1, iterations // points), horizon)
    methods["qac"] = method_summary(curve, table, time.perf_counter() - started, iterations)
    methods["qac"]["executions"] = int(truth.allowed.sum())
    methods["qac"]["final_theta_mean"] = theta.mean(axis=0).round(4).tolist()
    for algo in algos:
        n = steps or DEFAULT_STEPS[algo]
        with progress_bar(console) as bar:
            task = bar.add_task(f"{algo} on {sc.name} pixels", total=n)
            trained = train_baseline(algo, scene, truth, n, seed, max(1, n // points), horizon,
                                     progress=lambda done: bar.update(task, completed=min(done, n)))
        # PPO collects whole rollouts (4 x 128 steps), so it may take a few more steps than asked
        methods[algo] = method_summary(trained.curve, trained.table, trained.wall_time_s, trained.curve[-1]["steps"])
    lattice = truth.lattice
    views = {name: [lattice.state_name(s) for s in range(lattice.n_states) if goal[s]]
             for name, goal in truth.goal_views().items()}
    return {"scenario": sc.name, "seed": seed, "horizon": horizon, "threshold": SUCCESS_THRESHOLD,
            "goal_views": views, "actions": lattice.action_names, "states": lattice.state_names,
            "cpus": os.cpu_count(), "methods": methods}

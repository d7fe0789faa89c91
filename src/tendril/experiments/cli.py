"""`tendril experiment ...`: the paper's experiments."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console

from tendril.console import progress_bar
from tendril.errors import InputError
from tendril.files import check_writable_dir, load_feature_table, load_scenario, write_json
from tendril.options import ZenohConfig

from .baseline import baseline
from .calibrate import calibrate
from .centring import centring
from .uncertain import uncertain


def planar(
    out: Annotated[Path, typer.Option("--out", help="folder for table.json, theta.json and seeds.json")],
    features: Annotated[Path | None, typer.Option(
        "--features", help="feature-table JSON to learn on (offline)")] = None,
    seeds: Annotated[list[int] | None, typer.Option(
        "--seed", help="base seed; run r uses the stream (seed, r). Repeat it for the spread over seeds")] = None,
    scenario: Annotated[str, typer.Option("--scenario", help="scenario name or file")] = "planar",
    runs_per_state: Annotated[int, typer.Option("--runs-per-state", min=1, help="runs from each start state")] = 10,
    iterations: Annotated[int | None, typer.Option(
        "--iterations", min=1, help="override the scenario's iterations")] = None,
    connect: Annotated[str | None, typer.Option("--connect", help="use the robots of this running router")] = None,
    robots: Annotated[int, typer.Option("--robots", min=1, max=64, help="robots (parallel executions) to start")] = 15,
    robot: Annotated[list[str] | None, typer.Option("--robot", help="with --connect: the running robots' ids")] = None,
    zenoh_config: ZenohConfig = None,
) -> None:
    """Table I: 10 runs from each of the 15 start states, 1500 iterations each; the mean policy.

    With --features, learns offline on that feature table; otherwise through the
    real pipeline (router, robot service, learner as separate processes). With
    several --seed, each seed's table goes to seed-N/ and the first's also to
    DIR; seeds.json gives the distance from the paper per seed, mean and spread.
    """
    check_writable_dir(out)  # before any work: a typo in --out costs nothing
    from .report import print_beside_paper
    from .table_protocol import TableResult, protocol_starts

    console = Console()
    seeds = list(dict.fromkeys(seeds or [0]))
    sc = load_scenario(scenario)
    lattice = sc.lattice()
    steps = iterations or sc.learning.iterations
    results = []
    if features is None:
        from tendril.core.tables import stack_memories

        from .pipeline import pipeline_session, records_memories, records_theta, run_remote

        ids = list(robot) if connect and robot else [f"planar-{k}" for k in range(robots)]
        starts = protocol_starts(lattice, runs_per_state).tolist()
        with pipeline_session(scenario, ids, connect, log_dir=out / "logs", zenoh_config=zenoh_config) as session:
            for seed in seeds:
                with progress_bar(console) as bar:
                    task = bar.add_task(f"seed {seed}: {len(starts)} runs on {len(ids)} robots over Zenoh",
                                        total=len(starts) * steps)
                    records = run_remote(session, sc, ids, starts, seed, steps, f"planar-{seed}",
                                         progress=lambda done, total: bar.update(task, completed=done))
                final, history = records_theta(records)
                results.append(TableResult.from_runs(lattice, stack_memories(records_memories(records)), final,
                                                     history, seed))
    else:
        from tendril.core.feature_table import FeatureTableEnv
        from .table_protocol import run_table_protocol

        table = load_feature_table(features)
        try:
            env = FeatureTableEnv(lattice, table, sc.virtual_state_indices())
        except ValueError as exc:
            raise InputError(f"feature table {features} does not fit scenario {sc.name!r}: {exc}") from None
        runs = runs_per_state * lattice.n_states
        for seed in seeds:
            with progress_bar(console) as bar:
                task = bar.add_task(f"seed {seed}: {runs} runs in lock-step", total=steps)
                results.append(run_table_protocol(
                    lattice, env, sc.learning, seed, runs_per_state, steps,
                    progress=lambda t, total: bar.update(task, completed=t) if t % 50 == 0 or t == total else None))
    _write_tables(out, results, lattice, console, print_beside_paper)


def _write_tables(out: Path, results: list, lattice, console: Console, print_beside_paper) -> None:
    from .table_protocol import seeds_summary, table_one_structure

    paper_shaped = lattice.n_states == 15 and lattice.n_actions == 6
    for k, result in enumerate(results):
        folders = ([out] if k == 0 else []) + ([out / f"seed-{result.seed}"] if len(results) > 1 else [])
        for folder in folders:
            write_json(folder / "table.json", result.table_json())
            write_json(folder / "theta.json", result.theta_json())
        if paper_shaped:
            console.print(f"[bold]seed {result.seed}[/]")
            print_beside_paper(result.percent, console)
            s = table_one_structure(lattice, result.percent)
            console.print(f"Table I's structure: stay only in {', '.join(s['stay_states'])}; moves off the lattice "
                          f"at most {s['max_off_lattice_percent']:.2f} %; moves into S9 or S12 at least "
                          f"{s['min_into_goal_percent']:.1f} %")
    summary = seeds_summary(lattice, results) if paper_shaped else {"seeds": [r.seed for r in results]}
    write_json(out / "seeds.json", summary)
    if paper_shaped:
        for reading in ("scene", "memory"):
            d = summary["distance"][reading]
            console.print(f"distance from the paper ({reading} reading): {d['mean']:.2f} +- {d['std']:.2f} points "
                          f"over seeds {summary['seeds']} ({', '.join(f'{v:.2f}' for v in d['per_seed'])})")
    console.print(f"wrote {out / 'table.json'}, {out / 'theta.json'} and {out / 'seeds.json'}")


def random_start_runs(scenario: str, seed: int, runs: int, iterations: int | None, prefix: str,
                      connect: str | None, robot: list[str] | None):
    """(scenario, iterations, start states drawn from the seed, robot ids: the given ones with --connect,
    else one to start per run)."""
    from tendril.core.qac import default_start

    sc = load_scenario(scenario)
    starts = [default_start(seed, k, sc.lattice().n_states) for k in range(runs)]
    ids = list(robot) if connect and robot else [f"{prefix}-{k}" for k in range(runs)]
    return sc, iterations or sc.learning.iterations, starts, ids


def spatial(
    out: Annotated[Path, typer.Option("--out", help="folder for theta.json, seeds.json and fig4_spatial_theta.png")],
    seeds: Annotated[list[int] | None, typer.Option(
        "--seed", help="base seed; repeat it for the spread over seeds (the figure pools their runs)")] = None,
    runs: Annotated[int, typer.Option("--runs", min=1, help="executions from random start states")] = 5,
    iterations: Annotated[int | None, typer.Option("--iterations", min=1, help="override the scenario's 2000")] = None,
    scenario: Annotated[str, typer.Option("--scenario")] = "spatial",
    connect: Annotated[str | None, typer.Option("--connect", help="use the robots of this running router")] = None,
    robot: Annotated[list[str] | None, typer.Option("--robot", help="with --connect: the running robots' ids")] = None,
    zenoh_config: ZenohConfig = None,
) -> None:
    """Fig. 4: theta against iteration on the 135-state lattice, mean and spread over 5 runs."""
    check_writable_dir(out)  # before any work: a typo in --out costs nothing
    from .convergence import plot_convergence, seeds_convergence, summary
    from .pipeline import pipeline_session, records_theta, run_remote

    console = Console()
    seeds = list(dict.fromkeys(seeds or [0]))
    histories, all_starts = {}, {}
    sc, steps, _, ids = random_start_runs(scenario, seeds[0], runs, iterations, "spatial", connect, robot)
    with pipeline_session(scenario, ids, connect, log_dir=out / "logs", zenoh_config=zenoh_config) as session:
        for seed in seeds:
            _, _, starts, _ = random_start_runs(scenario, seed, runs, iterations, "spatial", connect, robot)
            with progress_bar(console) as bar:
                task = bar.add_task(f"seed {seed}: {runs} runs on {len(ids)} robots over Zenoh", total=runs * steps)
                records = run_remote(session, sc, ids, starts, seed, steps, f"spatial-{seed}",
                                     progress=lambda done, total: bar.update(task, completed=done))
            histories[seed], all_starts[seed] = records_theta(records)[1], starts
    first = seeds[0]
    write_json(out / "theta.json", {"scenario": sc.name, "seed": first, "starts": all_starts[first],
                                    "beta": sc.learning.beta, **summary(histories[first])})
    report = seeds_convergence(histories)
    write_json(out / "seeds.json", {"scenario": sc.name, "runs_per_seed": runs, "starts": all_starts, **report})
    pooled = np.concatenate([histories[s] for s in seeds], axis=1)
    plot_convergence(pooled, out / "fig4_spatial_theta.png",
                     f"{sc.lattice().n_states} states: theta over {pooled.shape[1]} runs"
                     f"{f' ({len(seeds)} seeds)' if len(seeds) > 1 else ''} (alpha {sc.learning.alpha:g}, "
                     f"beta {sc.learning.beta:g})")
    for seed in seeds:
        console.print(f"seed {seed}: final theta, mean over runs: "
                      f"{np.round(histories[seed][-1].mean(axis=0), 3).tolist()}")
    growth = report["theta_2_growth_second_half"]
    console.print(f"theta_2 from iteration {report['half']} to {report['last']}: "
                  f"{growth['mean'] * 100:+.1f} % +- {growth['std'] * 100:.1f} over seeds {seeds}")
    console.print(f"wrote {out / 'theta.json'}, {out / 'seeds.json'} and {out / 'fig4_spatial_theta.png'}")


def sweep(name: str, out: Path, seed: int, samples: int, iterations: int | None, scenario: str,
          connect: str | None, robot: list[str] | None, zenoh_config: Path | None = None) -> None:
    check_writable_dir(out)  # before any work: a typo in --out costs nothing
    from .convergence import SWEEPS, plot_sweep, summary, with_learning
    from .pipeline import pipeline_session, records_theta, run_remote

    console = Console()
    base, steps, starts, ids = random_start_runs(scenario, seed, samples, iterations, "sweep", connect, robot)
    plan = SWEEPS[name]
    results, data = {}, {}
    with (pipeline_session(scenario, ids, connect, log_dir=out / "logs", zenoh_config=zenoh_config) as session,
          progress_bar(console) as bar):
        task = bar.add_task(f"{name} sweep, {samples} samples per value", total=len(plan["values"]) * samples * steps)
        for i, value in enumerate(plan["values"]):
            sc = with_learning(base, **plan["fixed"], **{name: value})
            done_before = i * samples * steps
            records = run_remote(session, sc, ids, starts, seed, steps, f"sweep-{name}-{value:g}-{seed}",
                                 progress=lambda done, total: bar.update(task, completed=done_before + done))
            results[value] = records_theta(records)[1]
            data[f"{value:g}"] = summary(results[value])
    fixed = ", ".join(f"{k} {v:g}" for k, v in plan["fixed"].items())
    figure = out / f"fig_sweep_{name}.png"
    write_json(out / f"sweep_{name}.json", {"scenario": base.name, "seed": seed, "samples": samples,
                                           "fixed": plan["fixed"], "values": data})
    plot_sweep(name, results, figure, f"Impact of the learning rate {name} on convergence ({fixed})")
    console.print(f"wrote {out / f'sweep_{name}.json'} and {figure}")


def sweep_command(name: str):
    def command(
        out: Annotated[Path, typer.Option("--out")],
        seed: Annotated[int, typer.Option("--seed")] = 0,
        samples: Annotated[int, typer.Option("--samples", min=1, help="runs per value")] = 10,
        iterations: Annotated[int | None, typer.Option("--iterations", min=1)] = None,
        scenario: Annotated[str, typer.Option("--scenario")] = "spatial",
        connect: Annotated[str | None, typer.Option("--connect")] = None,
        robot: Annotated[list[str] | None, typer.Option("--robot")] = None,
        zenoh_config: ZenohConfig = None,
    ) -> None:
        sweep(name, out, seed, samples, iterations, scenario, connect, robot, zenoh_config)

    other = "beta 0.2" if name == "alpha" else "alpha 0.1"
    figure = "Fig. 5" if name == "alpha" else "Fig. 6"
    command.__doc__ = f"{figure}: theta against iteration for each {name} ({other}), {10} samples each."
    return command


def obstacles(
    out: Annotated[Path, typer.Option("--out", help="folder for obstacles.json")],
    seed: Annotated[int, typer.Option("--seed")] = 0,
    runs: Annotated[int, typer.Option("--runs", min=1, help="executions per scenario, from random start states")] = 30,
    scenario: Annotated[list[str] | None, typer.Option(
        "--scenario", help="obstacle scenarios (default: the four shipped)")] = None,
) -> None:
    """Virtual and physical obstacles: the learned policy avoids blocked moves and still finds the goal."""
    check_writable_dir(out)  # before any work: a typo in --out costs nothing
    from tendril.core.feature_table import FeatureTableEnv
    from tendril.core.qac import default_start
    from tendril.robot_sim.scene import TendrilScene
    from tendril.robot_sim.snapshot import feature_table, state_images
    from .obstacles import OBSTACLE_SCENARIOS, obstacle_report, run_policy
    from .pipeline import pipeline_session, records_memories, records_theta, run_remote

    console = Console()
    refs = list(scenario or OBSTACLE_SCENARIOS)
    report = {}
    for ref in refs:
        sc = load_scenario(ref)
        lattice = sc.lattice()
        with TendrilScene(sc) as scene:  # the scene's truth, which the learner never sees
            truth = FeatureTableEnv(lattice, feature_table(scene, state_images(scene)), sc.virtual_state_indices())
            allowed = [s for s in range(lattice.n_states) if not scene.forbidden(s)]
        starts = [allowed[default_start(seed, k, len(allowed))] for k in range(runs)]
        ids = [f"{sc.name}-{k}" for k in range(min(runs, 10))]
        steps = sc.learning.iterations
        with pipeline_session(ref, ids, log_dir=out / "logs" / sc.name) as session, progress_bar(console) as bar:
            task = bar.add_task(f"{sc.name}: {runs} runs", total=runs * steps)
            records = run_remote(session, sc, ids, starts, seed, steps, f"{sc.name}-{seed}",
                                 progress=lambda done, total: bar.update(task, completed=done))
        policy, merged = run_policy(lattice, records_memories(records), records_theta(records)[0])
        report[sc.name] = {"runs": runs, "iterations": steps,
                           **obstacle_report(truth, policy[None], starts, merged.seen, seed, merged.blocked)}
        console.print(f"{sc.name}: {report[sc.name]}")
    write_json(out / "obstacles.json", report)
    console.print(f"wrote {out / 'obstacles.json'}")


def reuse(
    out: Annotated[Path, typer.Option("--out", help="folder for reuse.json")],
    seed: Annotated[int, typer.Option("--seed")] = 0,
    episodes: Annotated[int, typer.Option("--episodes", min=2, help="episodes (a) and executions (b) per arm")] = 50,
    patience: Annotated[int, typer.Option(
        "--patience", min=1, help="(b): iterations without policy change to stop")] = 100,
) -> None:
    """Policy reuse: (a) steps to the goal, stored vs untrained; (b) after the goal moved, warm vs cold start."""
    check_writable_dir(out)  # before any work: a typo in --out costs nothing
    from tendril.core.qac import default_start
    from tendril.learner.train import train
    from .pipeline import pipeline_session, run_remote
    from .reuse import deployment_steps, spread

    console = Console()
    same, moved = load_scenario("planar"), load_scenario("planar-moved")
    goal = {4, 8, 11}
    ids = [f"reuse-{k}" for k in range(10)]
    report: dict = {"seed": seed, "episodes": episodes}
    with pipeline_session("planar", ids, log_dir=out / "logs" / "same") as session:
        console.print("training the stored policy: 15 executions x 1500 iterations on the planar scene")
        stored = train(session, same, ids, iterations=same.learning.iterations, seed=seed, executions=15,
                       run_id=f"reuse-store-{seed}", runs_dir=out / "runs")
        write_json(out / "stored_policy.json", json.loads(stored.model_dump_json()))
        non_goal = [s for s in range(same.lattice().n_states) if s not in goal]
        starts = [non_goal[default_start(seed, k, len(non_goal))] for k in range(episodes)]
        arms = {}
        for arm, untrained in (("stored", False), ("untrained", True)):
            console.print(f"(a) {episodes} deployments with the {arm} policy")
            arms[arm] = deployment_steps(session, ids[0], stored, starts, seed, untrained)
        report["same_scene"] = {arm: {"steps": spread([e["steps"] for e in eps]),
                                      "reached": sum(e["reached"] for e in eps)} for arm, eps in arms.items()}
    with pipeline_session("planar-moved", ids, log_dir=out / "logs" / "moved") as session, progress_bar(console) as bar:
        starts = [default_start(seed, k, moved.lattice().n_states) for k in range(episodes)]
        report["goal_moved"] = {"patience": patience, "tolerance": 1e-3}
        for arm, theta0 in (("warm", stored.theta), ("cold", None)):
            task = bar.add_task(f"(b) {arm} start, {episodes} executions", total=episodes * moved.learning.iterations)
            records = run_remote(session, moved, ids, starts, seed, moved.learning.iterations, f"reuse-{arm}-{seed}",
                                 theta0=theta0, patience=patience,
                                 progress=lambda done, total, task=task: bar.update(task, completed=done))
            converged = [r.final.converged_at for r in records]
            still = [c if c is not None else moved.learning.iterations for c in converged]
            report["goal_moved"][arm] = {"iterations_to_converge": spread(still),
                                         "never_converged": sum(c is None for c in converged)}
    write_json(out / "reuse.json", report)
    for part in ("same_scene", "goal_moved"):
        console.print(f"{part}: {json.dumps(report[part], indent=1)}")
    console.print(f"wrote {out / 'reuse.json'}")


def register(app: typer.Typer) -> None:
    experiment_app = typer.Typer(no_args_is_help=True, help="Reproduce the paper's experiments.")
    app.add_typer(experiment_app, name="experiment")
    experiment_app.command("reuse")(reuse)
    experiment_app.command("obstacles")(obstacles)
    experiment_app.command("planar")(planar)
    experiment_app.command("baseline")(baseline)
    experiment_app.command("calibrate")(calibrate)
    experiment_app.command("centring")(centring)
    experiment_app.command("spatial")(spatial)
    experiment_app.command("sweep-alpha")(sweep_command("alpha"))
    experiment_app.command("sweep-beta")(sweep_command("beta"))
    experiment_app.command("uncertain")(uncertain)

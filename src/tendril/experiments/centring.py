"""`tendril experiment centring`: does the centring feature make the policy settle at the best-centred view?

Sec. IV.A: when several states see the goal, the paper's features (Eq. 8) do
not drive the robot to the one with the "best" view; a feature rewarding the
goal's distance from the image centre could. This trains Table I's protocol
twice per seed on the same rendered scene, with the paper's three features and
with dC as a fourth, then follows each execution's final policy (the scene
reading, core/tables.py) from every start state and counts where the episodes
end. The best-centred view is the goal-viewing state whose picture puts the
goal nearest the image centre (smallest C).

It learns offline, on the robot's own pictures (robot_sim.views), through
core/vectorized.py: the pipeline learns the same bits (tests/learner).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich import box
from rich.console import Console
from rich.table import Table

from tendril.core.feature_table import FeatureTable, FeatureTableEnv
from tendril.core.lattice import Lattice
from tendril.core.policy import sample_action
from tendril.core.scenario import CENTRING_FEATURE, PAPER_FEATURES, Learning, Scenario
from tendril.core.tables import scene_tables
from tendril.core.vectorized import train_vectorized
from tendril.errors import InputError
from tendril.files import check_writable_dir, load_feature_table, load_scenario, write_json

from .table_protocol import RUNS_PER_STATE, protocol_starts

ARMS = {"paper": PAPER_FEATURES, "centring": PAPER_FEATURES + (CENTRING_FEATURE,)}


def arm_learning(learning: Learning, features: tuple[str, ...]) -> Learning:
    """The scenario's hyper-parameters with ``features``: theta0 and w0 cut or zero-padded to their length."""
    def fit(values: tuple[float, ...]) -> tuple[float, ...]:
        return tuple(values[:len(features)]) + (0.0,) * (len(features) - len(values))

    data = learning.model_dump(exclude={"features", "theta0", "w0"})
    return Learning.model_validate({**data, "features": features, "theta0": fit(learning.theta0),
                                    "w0": fit(learning.w0)})


def best_centred_state(table: FeatureTable) -> int:
    """The goal-viewing state whose picture puts the goal nearest the image centre (the first of equals)."""
    if table.C is None:
        raise InputError("the feature table has no C (the goal's centre distance); leave out --features and this "
                         "command renders the scene and writes its table with C to DIR/features.json")
    seen = np.asarray(table.S_obj) > 0
    if not seen.any():
        raise InputError("no state of the feature table sees the goal: nothing to centre")
    return int(np.argmin(np.where(seen, table.C, np.inf)))


def settle(env: FeatureTableEnv, policies: np.ndarray, seed: int, episodes_per_start: int, steps: int) -> np.ndarray:
    """Where episodes of each policy end: ``episodes_per_start`` from every state, ``steps`` steps each.

    ``policies`` is (N, n_states, n_actions); the scene's real transitions apply. The draws depend on
    the seed alone, so both arms of a seed meet the same random numbers.
    """
    n_exec, n_states = policies.shape[:2]
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, 0xCE47])))
    state = np.tile(np.repeat(np.arange(n_states), episodes_per_start), n_exec)
    which = np.repeat(np.arange(n_exec), n_states * episodes_per_start)
    for _ in range(steps):
        state, _valid = env.step(state, sample_action(policies[which, state], rng.random(len(state))))
    return state


def measure_arm(lattice: Lattice, env: FeatureTableEnv, learning: Learning, seed: int, best: int,
                runs_per_state: int, episodes_per_start: int, steps: int) -> dict:
    """One arm at one seed: Table I's protocol offline, then where its final policies settle."""
    result = train_vectorized(lattice, env, learning, seed, protocol_starts(lattice, runs_per_state))
    ends = settle(env, scene_tables(lattice, result.memory, result.theta), seed, episodes_per_start, steps)
    share = np.bincount(ends, minlength=lattice.n_states) / len(ends)
    return {
        "seed": seed,
        "share_at_best_centred": float(share[best]),
        "share_at_goal_view": float(share[env.s_obj > 0].sum()),
        "mean_centre_distance_at_end": float(share @ env.centre_distances(np.arange(lattice.n_states))),
        "end_share": {lattice.state_name(s): round(float(share[s]), 4) for s in np.flatnonzero(share >= 0.005)},
        "mean_theta": result.theta.mean(axis=0).tolist(),
    }


def centring_report(scenario: Scenario, table: FeatureTable, seeds: list[int], runs_per_state: int = RUNS_PER_STATE,
                    iterations: int | None = None, episodes_per_start: int = 5, steps: int = 50) -> dict:
    """Both arms over ``seeds`` on ``table``; the share of episodes ending at the best-centred view, per arm."""
    lattice = scenario.lattice()
    try:
        env = FeatureTableEnv(lattice, table, scenario.virtual_state_indices())
    except ValueError as exc:
        raise InputError(f"the feature table does not fit scenario {scenario.name!r}: {exc}") from None
    best = best_centred_state(table)
    base = scenario.learning if iterations is None else scenario.learning.model_copy(update={"iterations": iterations})
    arms = {}
    for arm, features in ARMS.items():
        learning = arm_learning(base, features)
        runs = [measure_arm(lattice, env, learning, seed, best, runs_per_state, episodes_per_start, steps)
                for seed in seeds]
        shares = [r["share_at_best_centred"] for r in runs]
        arms[arm] = {"features": list(features), "seeds": runs,
                     "share_at_best_centred": {"mean": float(np.mean(shares)), "std": float(np.std(shares))}}
    return {
        "scenario": scenario.name,
        "trainer": "offline (core/vectorized.py) on the rendered scene's features",
        "best_centred": lattice.state_name(best),
        "goal_views": {lattice.state_name(s): {"S_obj": table.S_obj[s], "C": table.C[s]}
                       for s in np.flatnonzero(np.asarray(table.S_obj) > 0)},
        "protocol": {"runs_per_state": runs_per_state, "iterations": base.iterations,
                     "episodes_per_start": episodes_per_start, "steps": steps},
        "arms": arms,
    }


def print_report(console: Console, report: dict) -> None:
    views = ", ".join(f"{name} (S_obj {v['S_obj']:.2f}, C {v['C']:.2f})" for name, v in report["goal_views"].items())
    console.print(f"{report['scenario']}: the goal is seen from {views}; best centred: {report['best_centred']}")
    table = Table(title="where the learned policy settles", box=box.SIMPLE_HEAD)
    for column in ("features", f"at {report['best_centred']} (mean ± std)", "per seed", "at any goal view",
                   "mean C at the end", "mean θ"):
        table.add_column(column, justify="left" if column in ("features", "mean θ") else "right")
    for arm in report["arms"].values():
        runs, share = arm["seeds"], arm["share_at_best_centred"]
        table.add_row(", ".join(arm["features"]), f"{100 * share['mean']:.1f} ± {100 * share['std']:.1f} %",
                      " ".join(f"{100 * r['share_at_best_centred']:.1f}" for r in runs),
                      f"{100 * np.mean([r['share_at_goal_view'] for r in runs]):.1f} %",
                      f"{np.mean([r['mean_centre_distance_at_end'] for r in runs]):.3f}",
                      ", ".join(f"{v:.2f}" for v in np.mean([r["mean_theta"] for r in runs], axis=0)))
    console.print(table)


def centring(
    out: Annotated[Path, typer.Option("--out", help="folder for centring.json and features.json")],
    seeds: Annotated[list[int] | None, typer.Option("--seed", help="base seed; repeat it (default 0, 1, 2)")] = None,
    scenario: Annotated[str, typer.Option("--scenario", help="scenario name or file")] = "planar-centring",
    features: Annotated[Path | None, typer.Option(
        "--features", help="feature table with C to learn on, instead of rendering the scenario")] = None,
    runs_per_state: Annotated[int, typer.Option("--runs-per-state", min=1, help="runs from each start state")] = 10,
    iterations: Annotated[int | None, typer.Option("--iterations", min=1, help="override the scenario's")] = None,
    episodes: Annotated[int, typer.Option("--episodes", min=1, help="episodes per start state and policy")] = 5,
    steps: Annotated[int, typer.Option("--steps", min=1, help="steps of each episode")] = 50,
) -> None:
    """With and without the centring feature dC: the share of episodes ending at the best-centred view."""
    check_writable_dir(out)
    started = time.monotonic()
    console = Console()
    sc = load_scenario(scenario)
    if features is not None:
        table = load_feature_table(features)
    else:
        from tendril.robot_sim.scene import RenderingUnavailable
        from tendril.robot_sim.views import rendered_feature_table

        try:
            table = rendered_feature_table(sc)
        except RenderingUnavailable as exc:
            raise InputError(f"cannot render: {exc}") from None
    report = centring_report(sc, table, list(dict.fromkeys(seeds or [0, 1, 2])), runs_per_state, iterations,
                             episodes, steps)
    report["wall_time_s"] = round(time.monotonic() - started, 1)
    write_json(out / "features.json", table.model_dump(mode="json"))
    write_json(out / "centring.json", report)
    print_report(console, report)
    console.print(f"wrote {out / 'centring.json'} and {out / 'features.json'} in {report['wall_time_s']} s")
